"""The run's summary and live view, and the per-step history read back from the mission log.

* :func:`format_step` — one line of the live view (actions, observations, rules, H(b_t), ρ);
* :func:`history_from_log` — the per-step history (b_t, actions, observations, rules, the
  policy records, the marginalised periods) streamed back from a mission log;
* :func:`summarise` — the summary of a run from that history and the final belief b_T: total
  reward under the mission's objective (:func:`episode_total`, the in-process simulator's
  formula :func:`rhodec_mav.returns.objective_total`), entropies, radar uses, steps on the
  policy and off it, solve and history-in → policy-out latency percentiles, rejected and late
  packets; :func:`format_summary` prints it.

The ground station computes its final summary with these from its log; ``rhodec-gcs replay``
with the beliefs it recomputes from the packets.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from rhodec_mav.model import Objective, RhoDecPOMDP, shannon_entropy
from rhodec_mav.returns import objective_total
from rhodec_mav.runtime.mission_log import MemoryLog, MissionLog, iter_records
from rhodec_mav.runtime.settings import RuntimeSettings
from rhodec_mav.runtime.step_resolution import off_policy, on_policy, radar_counts

_BITS = shannon_entropy(2.0)


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    return float(np.percentile(np.asarray(values), q))




def _name(names: tuple[tuple[str, ...], ...] | None, agent: int, idx: int | None) -> str:
    if idx is None:
        return "-"
    if names and agent < len(names) and 0 <= idx < len(names[agent]):
        return names[agent][idx]
    return str(idx)


def format_step(model: RhoDecPOMDP, t: int, acts: list[int] | tuple[int, ...],
                obs: list[int | None] | tuple[int | None, ...], rules: list[str] | tuple[str, ...],
                entropy: float, rho: float) -> str:
    parts = [f"step {t:3d}"]
    for i, (a, z, r) in enumerate(zip(acts, obs, rules, strict=True)):
        tag = "" if r == "policy" else f"[{r}]"
        parts.append(f"MAV{i + 1} {_name(model.action_names, i, a):6s} z="
                     f"{_name(model.observation_names, i, z):3s}{tag}")
    parts.append(f"H(b)={entropy:6.3f} bits")
    parts.append(f"rho={rho:8.4f}")
    return " | ".join(parts)


def format_plan(epoch: int, record: dict[str, Any], value: float, c: int) -> str:
    """The live view's line of a published epoch, from its ``policy`` record's figures
    (start step, solve and latency seconds, reason, missing agents)."""
    miss = (f", marginalised over MAV{'/MAV'.join(map(str, record['missing']))}"
            if record["missing"] else "")
    start = record["start_step"]
    return (f"  plan epoch {epoch} for steps {start}..{start + c - 1}: value {value:.4f}, solve "
            f"{1000 * record['solve_seconds']:.1f} ms, history-in→policy-out "
            f"{1000 * record['latency_seconds']:.1f} ms ({record['reason']}{miss})")


def episode_total(model: RhoDecPOMDP, beliefs: np.ndarray, joint_actions: np.ndarray,
                  objective: Objective) -> tuple[float, np.ndarray, np.ndarray]:
    """(total, expected_reward[t], uncertainty[t]) with the in-process simulator's formulas."""
    T = len(joint_actions)
    uncertainty = np.asarray(model.g(beliefs), dtype=float)
    expected = (np.einsum("ts,st->t", beliefs[:T], model.R[:, joint_actions]) if T
                else np.zeros(0))
    total = objective_total(expected, uncertainty, model.alpha, model.discount, objective)
    return total, expected, uncertainty


@dataclass
class LoggedHistory:
    """The per-step history of a run as its mission log has it (:func:`history_from_log`):
    b_t, actions, observations and rules of every closed step (the first record of a step
    counts), every policy record's solve and latency figures, the marginalised periods."""

    beliefs: list[np.ndarray] = field(default_factory=list)
    actions: list[tuple[int, ...]] = field(default_factory=list)
    observations: list[tuple[int | None, ...]] = field(default_factory=list)
    rules: list[tuple[str, ...]] = field(default_factory=list)
    plans: list[dict[str, Any]] = field(default_factory=list)
    marginalised: list[tuple[int, tuple[int, ...]]] = field(default_factory=list)


def history_from_log(log: str | Path | MissionLog | MemoryLog) -> LoggedHistory:
    """Read the per-step history back from a mission log (streamed: only the step, period and
    policy records are parsed, one at a time). The ground station's summary is computed from
    it; ``rhodec-gcs replay`` recomputes the same values from the packets instead."""
    h = LoggedHistory()
    seen: set[int] = set()
    for r in iter_records(log, ("step", "period", "policy")):
        kind = r["kind"]
        if kind == "step":
            t = int(r["step"])
            if t in seen:
                continue
            seen.add(t)
            h.beliefs.append(np.asarray(r["belief"], dtype=float))
            h.actions.append(tuple(int(a) for a in r["actions"]))
            h.observations.append(tuple(None if z is None else int(z)
                                        for z in r["observations"]))
            h.rules.append(tuple(str(x) for x in r["rules"]))
        elif kind == "policy":
            h.plans.append({k: r.get(k) for k in (
                "epoch", "start_step", "value", "upper_bound", "solve_seconds",
                "latency_seconds", "latency_excl_solve_seconds", "reason", "missing")})
        elif r["missing"]:
            h.marginalised.append((int(r["period"]), tuple(int(m) for m in r["missing"])))
    return h


def count_resends(log: str | Path | MissionLog | MemoryLog) -> int:
    """How many of the log's ``late`` packets are an agent's deliberate re-send: a history
    packet of (agent, period) with the same entries as one accepted before it (an agent
    re-sends its last histories while it waits for a policy; it cannot know they arrived).
    Streams the log's ``packet`` and ``late`` records; remembers at most ``RESEND_WINDOW``
    packets."""
    seen: set[tuple[int, int, str]] = set()
    repeat: dict[int, bool] = {}  # log seq of an accepted history packet -> a repeat?
    resends = 0
    for r in iter_records(log, ("packet", "late")):
        if r["kind"] == "late":
            resends += repeat.get(int(r.get("packet_seq", -1)), False)
            continue
        if not (r.get("accepted") and str(r.get("key", "")).endswith("/history")):
            continue
        try:
            d = json.loads(r["packet"]) if isinstance(r["packet"], str) else r["packet"]
            sig = (int(d["agent"]), int(d["period"]), json.dumps(d.get("entries")))
        except (KeyError, TypeError, ValueError):
            continue
        repeat[int(r["seq"])] = sig in seen
        seen.add(sig)
        if len(repeat) > RESEND_WINDOW:  # bounded memory on a long mission
            del repeat[next(iter(repeat))]
    return resends


#: Accepted history packets :func:`count_resends` remembers by log seq.
RESEND_WINDOW = 1 << 16


def summarise(model: RhoDecPOMDP, settings: RuntimeSettings, beliefs: list[np.ndarray],
              actions: list[tuple[int, ...]], observations: list[tuple[int | None, ...]],
              plans: list[dict[str, Any]], marginalised: list[tuple[int, tuple[int, ...]]],
              rejected: dict[str, int], late: int, rules: list[tuple[str, ...]],
              resends: int = 0) -> dict[str, Any]:
    """The run's summary (module docstring). ``late``: packets the ground station logged as
    late; ``resends``: how many of them were deliberate re-sends (:func:`count_resends`),
    reported apart (``resent_packets``) and not counted in ``late_packets``."""
    B = np.asarray(beliefs)
    joint = np.array([model.joint_action(a) for a in actions], dtype=int)
    total, expected, _ = episode_total(model, B, joint, model.objective)
    ent = np.asarray(_BITS(B), dtype=float)
    radar, both = radar_counts(model, actions)
    solves = [p["solve_seconds"] for p in plans]
    lat = [p["latency_seconds"] for p in plans[1:] if "latency_seconds" in p]
    lat_ex = [p["latency_excl_solve_seconds"] for p in plans[1:]
              if "latency_excl_solve_seconds" in p]
    return {
        "mission": settings.name, "steps": len(actions), "c": settings.c, "seed": settings.seed,
        "objective": model.objective.value,
        "total_reward": total,
        "expected_reward": float(expected.sum()),
        "mean_entropy_bits": float(ent[:-1].mean()) if len(ent) > 1 else float("nan"),
        "final_entropy_bits": float(ent[-1]),
        "radar_uses": radar, "interference_steps": both,
        "joint_actions": joint.tolist(),
        "actions": [list(a) for a in actions],
        "observations": [list(z) for z in observations],
        "policy_steps": sum(1 for r in rules if on_policy(r)),
        "fallback_steps": sum(1 for r in rules if off_policy(r)),
        "solves": len(plans),
        "solve_ms_median": 1000 * percentile(solves, 50),
        "solve_ms_p95": 1000 * percentile(solves, 95),
        "solve_ms_max": 1000 * max(solves) if solves else float("nan"),
        "latency_ms_median": 1000 * percentile(lat, 50),
        "latency_ms_p95": 1000 * percentile(lat, 95),
        "latency_excl_solve_ms_median": 1000 * percentile(lat_ex, 50),
        "latency_excl_solve_ms_p95": 1000 * percentile(lat_ex, 95),
        "marginalised_periods": [[k, list(m)] for k, m in marginalised],
        "rejected": {k: v for k, v in rejected.items() if v},
        "late_packets": late - resends,
        "resent_packets": resends,
    }


def format_summary(summary: dict[str, Any], title: str = "distributed run") -> str:
    """The summary's lines. A sector-tracking mission (``summary["model"]["kind"] ==
    "sector_tracking"``) has no radars: its KF figures (the provider's lines: mean position
    entropy, detections and those fed, overlap steps) replace the belief-entropy and radar
    lines (the grid of the belief moves with the KF every period, so its entropy does not
    compare across periods)."""
    s = summary
    sector = s.get("model", {}).get("kind") == "sector_tracking"
    packets = (f"  rejected packets: {s['rejected'] or 'none'}; late packets: "
               f"{s['late_packets']}; re-sent histories (deliberate, not late): "
               f"{s.get('resent_packets', 0)}")
    if sector:
        return "\n".join([
            f"{title}: mission {s['mission']}, {s['steps']} steps, c = {s['c']}, seed "
            f"{s['seed']}",
            *s["model"].get("lines", []),
            f"  steps on policy: {s['policy_steps']}, with fallback/missed/silent: "
            f"{s['fallback_steps']}",
            f"  solves: {s['solves']} (median {s['solve_ms_median']:.2f} ms, p95 "
            f"{s.get('solve_ms_p95', float('nan')):.2f} ms, max {s['solve_ms_max']:.2f} ms)",
            f"  history-in -> policy-out: median {s['latency_ms_median']:.2f} ms, p95 "
            f"{s['latency_ms_p95']:.2f} ms",
            packets])
    lines = [
        f"{title}: mission {s['mission']}, {s['steps']} steps, c = {s['c']}, seed {s['seed']}",
        f"  total reward ({s['objective']}): {s['total_reward']:.6f}",
        f"  expected state reward: {s['expected_reward']:.4f}; mean entropy "
        f"{s['mean_entropy_bits']:.4f} bits, final {s['final_entropy_bits']:.4f} bits",
        f"  radar uses per MAV: {s['radar_uses']}; both radars (interference): "
        f"{s['interference_steps']} steps",
        f"  steps on policy: {s['policy_steps']}, with fallback/missed/silent: "
        f"{s['fallback_steps']}",
        f"  solves: {s['solves']} (median {s['solve_ms_median']:.2f} ms, p95 "
        f"{s.get('solve_ms_p95', float('nan')):.2f} ms, max {s['solve_ms_max']:.2f} ms)",
        f"  history-in -> policy-out: median {s['latency_ms_median']:.2f} ms, p95 "
        f"{s['latency_ms_p95']:.2f} ms (excluding the solve: median "
        f"{s['latency_excl_solve_ms_median']:.2f} ms, p95 {s['latency_excl_solve_ms_p95']:.2f} ms)",
        f"  periods marginalised over a missing history: "
        f"{', '.join(_marg(k, m) for k, m in s['marginalised_periods']) or 'none'}",
        packets,
        *s.get("model", {}).get("lines", []),
    ]
    return "\n".join(lines)


def _marg(k: int, missing: list[int]) -> str:
    return f"{k} (MAV{'/MAV'.join(map(str, missing))})"


def print_summary(summary: dict[str, Any], out: TextIO = sys.stdout) -> None:
    print(format_summary(summary), file=out, flush=True)

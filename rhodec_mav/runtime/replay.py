"""``rhodec-gcs replay``: verify a mission log by recomputing the run from its packets.

From the logged packets alone (every accepted history and status packet is in the log, with
its seq), :func:`verify_log` recomputes, in log order,

* every period belief b_{(k+1)c} from b_{kc}, the epoch's logged joint policy and the history
  packets the ``period`` record names (:func:`.step_resolution.close_period_belief`), and for
  the sector mission the KF state from the same packets (the provider's ``next_epoch``);
* every step: the actions, observations and rules from the packets the ``step`` record names
  (:func:`.step_resolution.resolve_step`), b_t and ρ(b_t, a_t)
  (:func:`.step_resolution.advance_monitor`);
* the summary (:func:`.summary.summarise`),

and checks them against the logged values (to 1e-12), and the log itself: no step, period or
epoch record missing or duplicated, sequence numbers increasing. The live ground station uses
the same step-resolution functions, so a log that verifies is a run the service computed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rhodec_mav.policy import JointPolicy, LocalPolicy
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.mission_log import read_log
from rhodec_mav.runtime.providers import make_provider
from rhodec_mav.runtime.settings import camera_actions, runtime_settings
from rhodec_mav.runtime.step_resolution import (
    advance_monitor,
    assumed_local,
    close_period_belief,
    known_history,
    resolve_step,
)
from rhodec_mav.runtime.summary import count_resends, summarise

#: Largest difference between a recomputed and a logged value that still matches.
MATCH_TOLERANCE = 1e-12


class LogVerificationError(RuntimeError):
    """The log cannot be verified at all (no mission file, another mission or model, no step)."""


def _counts(values: list[int]) -> dict[int, int]:
    out: dict[int, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return out


def _integrity(records: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(duplicated, missing) step, period and epoch records, and seqs out of order."""
    steps = _counts([r["step"] for r in records if r["kind"] == "step"])
    periods = _counts([r["period"] for r in records if r["kind"] == "period"])
    epochs = _counts([r["epoch"] for r in records if r["kind"] == "policy"])
    seqs = [int(r["seq"]) for r in records]
    duplicates = {
        "steps": sorted(k for k, v in steps.items() if v > 1),
        "periods": sorted(k for k, v in periods.items() if v > 1),
        "epochs": sorted(k for k, v in epochs.items() if v > 1),
        "seq": sum(1 for i in range(1, len(seqs)) if seqs[i] <= seqs[i - 1]),
    }

    def gaps(seen: dict[int, int]) -> list[int]:
        return sorted(set(range(max(seen) + 1)) - set(seen)) if seen else []

    missing = {"steps": gaps(steps), "periods": gaps(periods), "epochs": gaps(epochs)}
    return duplicates, missing


def verify_log(log_path: str | Path, mission_path: str | None = None
               ) -> tuple[dict[str, Any], dict[str, Any], list[str]]:
    """:func:`_verify_log`; a record whose values cannot be computed with (a wrong type, a
    seq that names no record, an undecodable logged packet) raises LogVerificationError."""
    from rhodec_mav.errors import user_errors
    from rhodec_mav.runtime.mission_log import MissionLogError

    try:
        return _verify_log(log_path, mission_path)
    except (*user_errors(), MissionLogError, LogVerificationError):
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise LogVerificationError(f"{log_path}: malformed log ({type(exc).__name__}: "
                                   f"{str(exc)[:80]})") from None


def _verify_log(log_path: str | Path, mission_path: str | None = None
                ) -> tuple[dict[str, Any], dict[str, Any], list[str]]:
    """Recompute a run from its log and compare (module docstring): (summary, checks, problems).

    Parameters
    ----------
    log_path : the mission log written by ``rhodec-gcs run``
    mission_path : the mission file (default: the one the log's header names)

    ``checks`` has ``periods``, ``steps`` (counts recomputed), ``max_belief_diff``,
    ``max_rho_diff``, ``max_model_state_diff``, ``duplicates``, ``missing``, ``intact``,
    ``complete``, ``restarts``, ``matches`` (every recomputed value equals the logged one to
    :data:`MATCH_TOLERANCE` and the log is intact) and, if the log has a summary,
    ``summary_matches``; ``problems`` are the lines of the log that could not be read.
    Raises :class:`LogVerificationError`.
    """
    from rhodec_mav.mission import load_mission

    records, problems = read_log(log_path)
    header = records[0]
    path = mission_path or header.get("mission_file")
    if not path:
        raise LogVerificationError(f"{log_path}: the log names no mission file; pass --mission")
    mission = load_mission(path)
    if mission.name != header["mission"]:
        raise LogVerificationError(f"{path} is mission {mission.name!r}, the log is "
                                   f"{header['mission']!r}")
    settings = runtime_settings(mission, c=header["c"], steps=header["steps"],
                                seed=header["seed"], step_period=header["step_period"],
                                exact=True)
    model = settings.model
    if model.describe() != header["model"]:
        raise LogVerificationError(f"{path} describes another model than the log: "
                                   f"{model.describe()}")
    c, n = settings.c, model.n_agents
    limits = settings.limits
    by_seq = {r["seq"]: r for r in records}
    provider = make_provider(settings)  # the model of each epoch (re-mapped per planning step)

    def packet(seq: int | None, kind: str) -> Any:  # noqa: ANN401
        if seq is None:
            return None
        rec = by_seq[seq]
        return msg.decode(rec["packet"].encode(), limits, expect=kind, key=rec["key"])

    policies: dict[int, JointPolicy] = {}
    plans: list[dict[str, Any]] = []
    beliefs = {0: provider.step_prior(0, np.array(model.b0, dtype=float))}
    max_db = max_dkf = max_drho = 0.0
    periods = 0
    marginalised: list[tuple[int, tuple[int, ...]]] = []
    rejected: dict[str, int] = {}
    late = 0
    monitor = beliefs[0]
    step_beliefs: list[np.ndarray] = []
    actions: list[tuple[int, ...]] = []
    observations: list[tuple[int | None, ...]] = []
    rules: list[tuple[str, ...]] = []
    camera = camera_actions(model)
    closed: set[int] = set()
    for r in records:
        kind = r["kind"]
        if kind == "packet" and not r["accepted"]:
            rejected[r["reason"]] = rejected.get(r["reason"], 0) + 1
        elif kind == "late":
            late += 1
        elif kind == "policy":
            policies[r["epoch"]] = JointPolicy.from_dict(r["policy"], "log policy")
            if r["epoch"] in beliefs:
                max_db = max(max_db, float(np.abs(beliefs[r["epoch"]] - r["belief"]).max()))
            plans.append({"solve_seconds": r["solve_seconds"],
                          "latency_seconds": r["latency_seconds"],
                          "latency_excl_solve_seconds": r["latency_excl_solve_seconds"]})
        elif kind == "period":
            k = r["period"]
            hist = [known_history(packet(r["used"][str(a)], "history")) for a in range(1, n + 1)]
            pols: list[LocalPolicy | None] = list(policies[k].local)
            for a, spec in (r.get("assumed") or {}).items():  # continued older epochs' rules
                e = int(spec["epoch"])
                pols[int(a) - 1] = assumed_local(
                    provider.model(k) or model, settings.mission.fallback,
                    policies[e].local[int(a) - 1], int(a) - 1, e, k, c, spec["prefix"])
            res, _ = close_period_belief(provider.model(k), beliefs[k], pols, hist, c)
            beliefs[k + 1] = res.belief
            max_db = max(max_db, float(np.abs(res.belief - np.asarray(r["belief"])).max()))
            state = r.get("model_state")
            if state is not None:  # the provider's state (sector KF) recomputed from packets
                fed = {int(a): (packet(q, "history"), q) for a, q in state["packets"].items()}
                beliefs[k + 1], again = provider.next_epoch(k, res.belief, fed)
                max_dkf = max(max_dkf, *(float(np.abs(np.asarray(again[key], dtype=float)
                                                      - np.asarray(state[key])).max())
                                         for key in ("mean", "cov", "anchor")))
                max_db = max(max_db, float(np.abs(beliefs[k + 1] - r["plan_belief"]).max()))
            if res.missing:
                marginalised.append((k, tuple(m + 1 for m in res.missing)))
            periods += 1
        elif kind == "step" and r["step"] not in closed:  # the first record of a step counts
            t = r["step"]
            closed.add(t)
            subs = r.get("from_history") or {}

            def status_of(a: int, r: dict[str, Any] = r) -> tuple[msg.StatusPacket, int] | None:
                seq = r["used"][str(a)]
                return None if seq is None else (packet(seq, "status"), seq)

            def entry_of(a: int, t: int = t, subs: dict[str, int] = subs
                         ) -> tuple[msg.HistoryEntry, int] | None:
                if str(a) not in subs:
                    return None
                hp = packet(subs[str(a)], "history")
                return hp.entries[t - hp.start_step], subs[str(a)]

            step = resolve_step(n, camera, status_of, entry_of)
            b, rho, monitor = advance_monitor(provider, model, c, t, monitor, step.actions,
                                              step.observations)
            max_db = max(max_db, float(np.abs(b - np.asarray(r["belief"])).max()))
            max_drho = max(max_drho, abs(rho - r["rho"]))
            step_beliefs.append(b)
            actions.append(step.actions)
            observations.append(step.observations)
            rules.append(step.rules)
    if not actions:
        raise LogVerificationError(f"{log_path}: no step was recorded")
    summary = summarise(model, settings, [*step_beliefs, monitor], actions, observations, plans,
                        marginalised, rejected, late, rules,
                        resends=count_resends(log_path))
    if extra := provider.summary():
        summary["model"] = extra
    duplicates, missing = _integrity(records)
    intact = not any(duplicates.values()) and not any(missing.values())
    tol = MATCH_TOLERANCE
    checks = {"periods": periods, "steps": len(actions), "max_belief_diff": max_db,
              "max_rho_diff": max_drho, "max_model_state_diff": max_dkf,
              "matches": max_db <= tol and max_drho <= tol and max_dkf <= tol and intact,
              "complete": len(actions) == settings.steps, "duplicates": duplicates,
              "missing": missing, "intact": intact,
              "restarts": sum(1 for r in records if r["kind"] == "restart")}
    logged = [r for r in records if r["kind"] == "summary"]
    if logged:
        checks["summary_matches"] = (
            abs(logged[-1]["summary"]["total_reward"] - summary["total_reward"]) <= tol
            and logged[-1]["summary"]["joint_actions"] == summary["joint_actions"])
    return summary, checks, problems


def format_verification(summary: dict[str, Any], checks: dict[str, Any]) -> list[str]:
    """The lines ``rhodec-gcs replay`` prints under the summary."""
    ok = checks["matches"] and checks.get("summary_matches", True)
    lines = []
    if not checks["intact"]:
        lines.append(f"  log records duplicated: {checks['duplicates']}; missing: "
                     f"{checks['missing']}")
    if checks["restarts"]:
        lines.append(f"  the ground station was restarted {checks['restarts']} time(s) from this "
                     "log; no step, period or policy record is missing or duplicated")
    if "model" in summary:
        lines.append(f"  model states (sector KF) recomputed from the logged history packets: "
                     f"max |difference| {checks['max_model_state_diff']:.3g}")
    lines.append(f"  recomputed {checks['periods']} period beliefs and {checks['steps']} steps: "
                 f"max |belief difference| {checks['max_belief_diff']:.3g}, max |rho difference| "
                 f"{checks['max_rho_diff']:.3g}; "
                 + ("everything matches the log" if ok else "MISMATCH with the log")
                 + ("" if checks["complete"] else " (the run did not finish)"))
    return lines

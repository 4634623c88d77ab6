"""Candidate readings of the paper's Table II protocol, each run in full and set beside the paper.

    .venv/bin/python benchmarks/table2_readings.py                      # every candidate
    .venv/bin/python benchmarks/table2_readings.py --candidates protocol,plan_b0 --episodes 20
    .venv/bin/python benchmarks/table2_readings.py --markdown out.md --json out.json

Each candidate is one :class:`~rhodec_mav.experiments.readings.Reading` (an option of
``rhodec-gcs experiment table2``, printed as the equivalent command) and, for the penalty
readings, a variant of the mission's reward. Every candidate runs the seven rows of Table II
(optimal c = 1, 2, 3, cameras only, fixed roles and turn-taking pooled over both orders,
random) on the same episodes (seed 0, common random numbers) with the world's target hostile
unless the candidate says otherwise, and prints each row's mean ± 95 % CI, the paper's value
and the distance d = ours − paper; the summary gives per candidate the root mean square and
the largest |d| over the seven rows and the number of rows within the two CIs
(|d| ≤ √(ci_ours² + ci_paper²)).

No candidate changes a parameter of the model to fit: each is a reading of a sentence of the
paper's protocol that the paper leaves open (docs/reproduction.md gives the reasons).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from rhodec_mav.domains.mav_tracking import RADAR
from rhodec_mav.experiments.common import ExperimentSource, resolve_mission_path
from rhodec_mav.experiments.readings import Reading
from rhodec_mav.experiments.table2 import PAPER_TABLE_II, Table2Result, run_table2
from rhodec_mav.model import RhoDecPOMDP

SEVEN_ROWS = ("optimal_c1", "optimal_c2", "optimal_c3", "cameras_only", "fixed_roles",
              "turn_taking", "random")
SHORT = {"optimal_c1": "opt c=1", "optimal_c2": "opt c=2", "optimal_c3": "opt c=3",
         "cameras_only": "cameras", "fixed_roles": "fixed", "turn_taking": "turn",
         "random": "random"}


def penalty_for_any_sensor(model: RhoDecPOMDP) -> RhoDecPOMDP:
    """The hostile-proximity penalty charged to a MAV whatever its sensor (camera too), the
    radar cost to radar only: R(s, a) = Σ_i (−0.1·[a_i = radar] − [hostile]·penalty(d_i))."""
    L = model.n_states // 2
    R = np.zeros_like(model.R)
    positions = (0, L - 1)
    penalty = (1.0, 0.1)
    for a in range(model.n_joint_actions):
        acts = model.individual_actions(a)
        for s in range(model.n_states):
            status, loc = divmod(s, L)
            for i, act in enumerate(acts):
                if act == RADAR:
                    R[s, a] -= 0.1
                d = abs(loc - positions[i])
                if status == 1 and d < len(penalty):
                    R[s, a] -= penalty[d]
    return model.replace(R=R, name=model.name + " (penalty for any sensor)")


@dataclass(frozen=True)
class Candidate:
    """A reading to test: the protocol options, an optional mission edit (old → new line) or
    model transform, and why it is a reading of the paper."""

    name: str
    reading: Reading
    why: str
    mission_edit: tuple[str, str] | None = None
    transform: object = None
    episodes: int | None = None  # default: --episodes
    periods: tuple[int, ...] = (1, 2, 3)
    extra: dict[str, str] = field(default_factory=dict)

    def command(self, episodes: int) -> str:
        r = self.reading
        cmd = f"rhodec-gcs experiment table2 --episodes {episodes} --world-status {r.world_status}"
        if r.plan_from != "shared":
            cmd += f" --plan-from {r.plan_from}"
        if r.plan_objective is not None:
            cmd += f" --plan-objective {r.plan_objective}"
        if r.horizon_mode != "constant":
            cmd += f" --horizon-mode {r.horizon_mode}"
        if r.score != "belief":
            cmd += f" --score {r.score}"
        if self.mission_edit is not None:
            cmd += f"  # mission edited: {self.mission_edit[1]}"
        if self.transform is not None:
            cmd += f"  # model: {getattr(self.transform, '__name__', self.transform)}"
        return cmd


H = "hostile"
CANDIDATES: tuple[Candidate, ...] = (
    Candidate("sampled", Reading(world_status="sampled"),
              "the protocol of docs/reproduction.md: s_0 ~ b0, half the episodes hostile"),
    Candidate("protocol", Reading(world_status=H),
              "the same protocol, every episode's target hostile (b0 still 50/50)"),
    Candidate("plan_b0", Reading(world_status=H, plan_from="b0"),
              "the planner never uses the shared history: every period re-plans from b0"),
    Candidate("plan_location", Reading(world_status=H, plan_from="location"),
              "re-plans from the location marginal with the status prior (tracks location)"),
    Candidate("plan_status", Reading(world_status=H, plan_from="status"),
              "re-plans from the status posterior with the prior (uniform) location"),
    Candidate("shrinking", Reading(world_status=H, horizon_mode="shrinking"),
              "no plan looks past step 50: horizon min(3, 51 − t)"),
    Candidate("score_state", Reading(world_status=H, score="state"),
              "the simulation scores R(s_t, a_t) of the true state, not Σ_s R b_t"),
    Candidate("score_state_plan_b0", Reading(world_status=H, plan_from="b0", score="state"),
              "plan_b0 and score_state together"),
    Candidate("score_state_plan_status",
              Reading(world_status=H, plan_from="status", score="state"),
              "plan_status and score_state together"),
    Candidate("plan_each_final", Reading(world_status=H, plan_objective="each_step_and_final"),
              "each plan also values its last observation: paper − α g(b_h); scored Σ ρ",
              episodes=20),
    Candidate("plan_final", Reading(world_status=H, plan_objective="final"),
              "each plan optimises the final belief only: Σ R − α g(b_h); scored Σ ρ"),
    Candidate("plan_final_score_state",
              Reading(world_status=H, plan_objective="final", score="state"),
              "plan_final and score_state together"),
    Candidate("penalty_any_sensor", Reading(world_status=H),
              "the hostile penalty is for being near a hostile target, whatever the sensor",
              transform=penalty_for_any_sensor),
    Candidate("penalty_from_1", Reading(world_status=H),
              "penalty distances counted from 1 (MAV i 'at distance i' of its nearest "
              "location): −0.1 next to the MAV, never −1",
              mission_edit=("hostile_penalty = [1.0, 0.1]", "hostile_penalty = [0.1]")),
)
BY_NAME = {c.name: c for c in CANDIDATES}


def source_of(c: Candidate, mission: Path, tmp: Path) -> ExperimentSource:
    if c.mission_edit is not None:
        text = mission.read_text()
        old, new = c.mission_edit
        if old not in text:
            raise SystemExit(f"the default mission has no line {old!r} to edit")
        path = tmp / f"{c.name}.toml"
        path.write_text(text.replace(old, new))
        return ExperimentSource(str(path))
    return ExperimentSource(str(mission), transform=c.transform)  # type: ignore[arg-type]


def distances(result: Table2Result) -> dict[str, dict[str, float]]:
    """Per row: mean, ci95, n, paper mean/ci, d = mean − paper, and whether within the CIs."""
    out: dict[str, dict[str, float]] = {}
    for row in SEVEN_ROWS:
        if row not in result.rows():
            continue
        s = result.summary(row)
        pm, pc = PAPER_TABLE_II[row]
        d = s.mean - pm
        out[row] = {"mean": s.mean, "ci95": s.ci95, "n": s.n, "std": s.std, "paper": pm,
                    "paper_ci95": pc, "d": d,
                    "within": float(abs(d) <= math.hypot(s.ci95, pc))}
    return out


def fit(dist: dict[str, dict[str, float]]) -> dict[str, float]:
    ds = np.array([v["d"] for v in dist.values()])
    return {"rms": float(np.sqrt(np.mean(ds**2))), "max_abs": float(np.max(np.abs(ds))),
            "within": int(sum(v["within"] for v in dist.values())), "rows": len(ds)}


def format_candidate(c: Candidate, episodes: int, dist: dict[str, dict[str, float]],
                     wall: float) -> str:
    f = fit(dist)
    lines = [f"=== {c.name}: {c.why}", f"    {c.command(episodes)}   ({wall:.0f} s)",
             f"    {'row':<10}{'paper':>16}{'ours':>16}{'d':>8}  within CIs"]
    for row, v in dist.items():
        lines.append(f"    {SHORT[row]:<10}{v['paper']:>9.1f} ± {v['paper_ci95']:<4.1f}"
                     f"{v['mean']:>9.1f} ± {v['ci95']:<4.1f}{v['d']:>+8.1f}  "
                     f"{'yes' if v['within'] else 'no'}")
    lines.append(f"    rms d = {f['rms']:.2f}, max |d| = {f['max_abs']:.1f}, "
                 f"{f['within']}/{f['rows']} rows within the CIs")
    return "\n".join(lines)


def markdown_summary(runs: list[tuple[Candidate, int, dict[str, dict[str, float]]]]) -> str:
    head = ("| candidate | n | " + " | ".join(SHORT[r] for r in SEVEN_ROWS)
            + " | rms d | max abs d | rows within CIs |")
    lines = [head, "|" + "---|" * (len(SEVEN_ROWS) + 5)]
    paper = " | ".join(f"{PAPER_TABLE_II[r][0]:.1f} ± {PAPER_TABLE_II[r][1]:.1f}"
                       for r in SEVEN_ROWS)
    lines.append(f"| paper | 50 | {paper} | | | |")
    for c, n, dist in runs:
        f = fit(dist)
        cells = " | ".join(
            f"{dist[r]['mean']:.1f} ± {dist[r]['ci95']:.1f} ({dist[r]['d']:+.1f})"
            if r in dist else "" for r in SEVEN_ROWS)
        lines.append(f"| `{c.name}` | {n} | {cells} | {f['rms']:.2f} | {f['max_abs']:.1f} | "
                     f"{f['within']}/{f['rows']} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--steps", type=int, default=51)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--candidates", default="all",
                    help="comma list of: " + ",".join(BY_NAME) + " (default: all)")
    ap.add_argument("--json", default=None, help="write every candidate's rows here")
    ap.add_argument("--markdown", default=None, help="write the summary table here")
    ap.add_argument("--from-json", nargs="+", default=None, metavar="FILE",
                    help="no runs: print the summary of saved --json files (later files win)")
    args = ap.parse_args()
    if args.from_json:
        saved: dict[str, dict] = {}
        for f in args.from_json:
            saved.update(json.loads(Path(f).read_text()))
        order = [n for n in BY_NAME if n in saved]
        table = markdown_summary([(BY_NAME[n], saved[n]["episodes"], saved[n]["rows"])
                                  for n in order])
        print(table)
        if args.markdown:
            Path(args.markdown).write_text(table + "\n")
        return
    names = list(BY_NAME) if args.candidates == "all" else args.candidates.split(",")
    unknown = [n for n in names if n not in BY_NAME]
    if unknown:
        raise SystemExit(f"unknown candidates {unknown} (known: {', '.join(BY_NAME)})")
    mission = resolve_mission_path(None)
    runs: list[tuple[Candidate, int, dict[str, dict[str, float]]]] = []
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp_dir:
        for name in names:
            c = BY_NAME[name]
            n = min(args.episodes, c.episodes or args.episodes)
            t0 = time.perf_counter()
            r = run_table2(source_of(c, mission, Path(tmp_dir)), episodes=n, steps=args.steps,
                           seed=args.seed, workers=args.workers, reading=c.reading,
                           periods=c.periods)
            wall = time.perf_counter() - t0
            dist = distances(r)
            print(format_candidate(c, n, dist, wall), flush=True)
            runs.append((c, n, dist))
            out[name] = {"why": c.why, "command": c.command(n), "episodes": n,
                         "reading": asdict(c.reading), "wall_seconds": wall, "rows": dist,
                         "fit": fit(dist)}
            if args.json:  # after every candidate, so an interrupted run keeps what it has
                Path(args.json).write_text(json.dumps(out, indent=1))
    best = min(runs, key=lambda x: fit(x[2])["rms"])
    print(f"\nbest fit (smallest rms d): {best[0].name}")
    print(markdown_summary(runs))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    if args.markdown:
        Path(args.markdown).write_text(markdown_summary(runs) + "\n")


if __name__ == "__main__":
    main()

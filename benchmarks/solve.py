"""Planner benchmark: every row of optimal_values.tsv plus the MAV domain.

Prints a table: problem, discount, horizon, value found, published value, match (1e-6),
nodes expanded, median seconds over repeated runs, and the speed-up of MAA* over BruteForce
measured in the same run where BruteForce finishes. Each point runs in a child process with
a time limit (default 60 s); points over it are reported as such.

    python benchmarks/solve.py [--limit 60] [--repeat 5] [--quick] [--heuristic mpomdp]
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROBLEMS = REPO.parent / "shared" / "problems"
sys.path.insert(0, str(REPO))

MAV_POINTS = [("mav_ring", 1, 3, -7.159871), ("mav_line", 1, 3, -7.087850),
              ("mav_ring", 1, 2, -5.267424), ("mav_ring", 1, 4, None)]


def load(problem: str, discount: float):  # noqa: ANN201
    if problem.startswith("mav_"):
        from rhodec_mav.domains.mav_tracking import mav_tracking_model

        return mav_tracking_model(topology=problem.split("_")[1])
    from rhodec_mav.domains.dpomdp import read_dpomdp

    return read_dpomdp(PROBLEMS / f"{problem}.dpomdp", discount=discount)


def run_point(problem: str, discount: float, horizon: int, planner: str, heuristic: str,
              repeat: int, budget: float, out: mp.Queue) -> None:
    from rhodec_mav.planners import BruteForce, MAAStar, solve

    from rhodec_mav.planners.base import PlannerError

    model = load(problem, discount)
    times, sol = [], None
    start = time.perf_counter()
    for _ in range(repeat):
        p = MAAStar(heuristic) if planner == "maa" else BruteForce()
        t = time.perf_counter()
        try:
            sol = solve(p, model, horizon)
        except PlannerError as exc:
            out.put(str(exc))
            return
        times.append(time.perf_counter() - t)
        if time.perf_counter() - start > budget:
            break
    assert sol is not None
    out.put((sol.value, int(sol.stats.get("expanded", sol.stats.get("joint_policies", 0))),
             statistics.median(times), len(times)))


def timed(problem: str, discount: float, horizon: int, planner: str, heuristic: str,
          repeat: int, limit: float) -> tuple[float, int, float, int] | str:
    q: mp.Queue = mp.Queue()
    proc = mp.Process(target=run_point,
                      args=(problem, discount, horizon, planner, heuristic, repeat, limit / 4, q))
    proc.start()
    proc.join(limit)
    if proc.is_alive():
        proc.kill()
        proc.join()
        return "timeout"
    if proc.exitcode != 0 or q.empty():
        return f"failed (exit {proc.exitcode})"
    res = q.get()
    return f"refused: {res}" if isinstance(res, str) else res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--limit", type=float, default=60.0, help="seconds per point (default 60)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per point for the median (default 5)")
    ap.add_argument("--heuristic", default="mpomdp", choices=("mpomdp", "mdp"))
    ap.add_argument("--quick", action="store_true", help="only points with horizon ≤ 4")
    ap.add_argument("--brute-force-limit", type=float, default=20.0,
                    help="seconds allowed to BruteForce per point (default 20)")
    args = ap.parse_args()

    with open(PROBLEMS / "optimal_values.tsv", newline="") as fh:
        lines = [ln for ln in fh if ln.strip() and not ln.startswith("#")]
    points = [(r["problem"], float(r["discount"]), int(r["horizon"]), float(r["value"]))
              for r in csv.DictReader(lines, delimiter="\t")]
    points += MAV_POINTS
    if args.quick:
        points = [p for p in points if p[2] <= 4]
    header = (f"{'problem':18} {'disc':>4} {'h':>2} {'value':>14} {'published':>14} {'ok':>3} "
              f"{'nodes':>8} {'median s':>10} {'runs':>4} {'vs brute force':>16}")
    print(f"heuristic: {args.heuristic}; limit {args.limit:g} s per point")
    print(header)
    print("-" * len(header))
    skip_after: set[tuple[str, float]] = set()
    for problem, disc, h, published in points:
        if (problem, disc) in skip_after:
            print(f"{problem:18} {disc:>4g} {h:>2} {'(skipped: a shorter horizon timed out)':>50}")
            continue
        res = timed(problem, disc, h, "maa", args.heuristic, args.repeat, args.limit)
        if isinstance(res, str):
            print(f"{problem:18} {disc:>4g} {h:>2} {res[:90]}")
            skip_after.add((problem, disc))
            continue
        value, nodes, med, runs = res
        ok = "-" if published is None else ("yes" if abs(value - published) <= 1e-6 else "NO")
        pub = "" if published is None else f"{published:.9g}"
        bf = timed(problem, disc, h, "bf", args.heuristic, 1, args.brute_force_limit)
        if isinstance(bf, str):
            ratio = "(bf too large)" if bf.startswith("refused") else f"(bf {bf})"
        else:
            ratio = f"{bf[2] / med:.1f}x faster" if med > 0 else "-"
        print(f"{problem:18} {disc:>4g} {h:>2} {value:>14.9f} {pub:>14} {ok:>3} {nodes:>8} "
              f"{med:>10.4f} {runs:>4} {ratio:>16}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

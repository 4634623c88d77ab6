"""Seconds per exact best response (JESP's step) on the MAV domain, min of ``--runs``.

Agent 1's best response to the ``cameras_only`` heuristic, for the points of issue #18 whose
optimum is known and where the best response was the bottleneck. ``--repo PATH`` times the
``rhodec_mav`` of another checkout instead (e.g. a worktree of an older commit), so a
before/after comparison is two runs of this script at the same load:

    OPENBLAS_NUM_THREADS=1 python benchmarks/best_response.py
    OPENBLAS_NUM_THREADS=1 python benchmarks/best_response.py --repo /path/to/old/checkout
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

POINTS = [(2, 4, "paper", 5), (3, 4, "paper", 4), (3, 4, "final", 3), (2, 4, "final", 5),
          (4, 4, "paper", 3)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repo", default=str(Path(__file__).resolve().parents[1]),
                    help="checkout whose rhodec_mav is timed (default: this one)")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)
    sys.path.insert(0, args.repo)
    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions
    from rhodec_mav.planners.baselines import heuristic_policy
    from rhodec_mav.planners.best_response import best_response

    print(f"repo {args.repo}; load average {os.getloadavg()[0]:.2f}")
    print("| n | L | obj | h | best response s (min) | value |")
    print("|---|---|---|---|---|---|")
    for n, L, obj, h in POINTS:
        m = mav_tracking_model(mav_positions=spread_positions(n, L), n_locations=L,
                               objective=obj)
        pi = heuristic_policy(m, "cameras_only", h)
        best, value = float("inf"), float("nan")
        for _ in range(max(1, args.runs)):
            t = time.perf_counter()
            res = best_response(m, pi, 0, m.b0)
            best = min(best, time.perf_counter() - t)
            value = float("nan") if res is None else res[1]
        print(f"| {n} | {L} | {obj} | {h} | {best:.3f} | {value:.9f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

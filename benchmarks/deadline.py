"""Deadline margin of MAA*: how far past ``deadline`` the anytime answer comes back.

For each problem, horizon and deadline it runs ``solve(MAAStar(), model, h, deadline=d)``
several times in this process (the first run of each problem warms imports and caches and is
not counted) and prints the median and largest wall time, the largest overrun past the
deadline, and what the answer was (optimal, anytime incumbent, or fallback) with its gap.

    python benchmarks/deadline.py [--repeat 5] [--deadlines 0.05,0.5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.solve import load  # noqa: E402

POINTS = [
    ("dectiger", 6),
    ("GridSmall", 6),
    ("mav_ring", 5),
    ("mav_ring_final", 4),
    ("mav_ring_final", 5),
    ("mav_ring_3mav", 4),
    ("mav_ring_4mav_final", 3),
]


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per point (default 5)")
    ap.add_argument(
        "--deadlines", default="0.05,0.5", help="comma-separated deadlines in seconds"
    )
    args = ap.parse_args()
    deadlines = [float(x) for x in args.deadlines.split(",") if x.strip()]

    from rhodec_mav.planners import MAAStar, solve

    header = (
        f"{'problem':16} {'h':>2} {'deadline s':>10} {'median s':>9} {'max s':>7} "
        f"{'max overrun ms':>14}  answer"
    )
    print(header)
    print("-" * (len(header) + 20))
    for problem, h in POINTS:
        model = load(problem, 1.0)
        solve(MAAStar(), model, min(h, 2))  # warm-up, not counted
        for d in deadlines:
            times, sol = [], None
            for _ in range(args.repeat):
                t = time.perf_counter()
                sol = solve(MAAStar(), model, h, deadline=d)
                times.append(time.perf_counter() - t)
            assert sol is not None
            kind = (
                "optimal"
                if sol.stats["stopped"] == "optimal"
                else ("fallback" if "fallback" in sol.stats else "incumbent")
            )
            over = max(0.0, max(times) - d) * 1e3
            print(
                f"{problem:16} {h:>2} {d:>10g} {statistics.median(times):>9.3f} "
                f"{max(times):>7.3f} {over:>14.1f}  {kind}, gap {sol.gap:.4g}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The class-reveal bound in a thread beside the policy-graph search: GIL contention (branch
gapshare, issue #18).

For n MAVs on L locations, h = 3: one policy-graph ``improve`` from the best start
(``cameras_only``, widened to 3 nodes; no deadline: until two idle sweeps) and one
``class_reveal_bound`` at level (G, |Z_G|) — first one after the other, then the bound in a
``threading.Thread`` while the search runs in the main thread — with the seconds of each.
A thread would pay where the two overlap on two free cores; the numbers say how much of that
the GIL leaves. No process is forked.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bound_contention.py --n 8 --L 8 \\
        --objective final --G 9 --group 512
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from rhodec_mav.graph_mc import graph_of  # noqa: E402
from rhodec_mav.planners import PolicyGraphSearch  # noqa: E402
from rhodec_mav.planners.jesp import start_policies  # noqa: E402
from rhodec_mav.planners.policy_graph import widen  # noqa: E402
from rhodec_mav.planners.reveal_bound import class_reveal_bound  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--L", type=int, default=8)
    ap.add_argument("--objective", default="final")
    ap.add_argument("--G", type=int, default=9)
    ap.add_argument("--group", type=int, default=512)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    m = mav_tracking_model(mav_positions=spread_positions(args.n, args.L), n_locations=args.L,
                           objective=args.objective)
    h, pg = 3, PolicyGraphSearch()
    start = start_policies(m, h, m.b0)[0][1]
    graphs = [widen(g, 3, na) for g, na in zip(graph_of(start), m.n_actions, strict=True)]

    def search() -> float:
        t = time.perf_counter()
        pg.improve(m, h, m.b0, graphs, 1, None, {})
        return time.perf_counter() - t

    def bound(out: list[float]) -> None:
        t = time.perf_counter()
        class_reveal_bound(m, m.b0, h, grid_points=args.G, group_observations=args.group,
                           class_group_observations=args.group)
        out.append(time.perf_counter() - t)

    print(f"{args.n} MAVs L{args.L} h3 {args.objective}, bound G={args.G} |Z_G|={args.group}")
    print("| run | search alone s | bound alone s | sum s | search beside the thread s "
          "| bound in the thread s | wall s |")
    print("|---|---|---|---|---|---|---|")
    for r in range(args.repeat):
        s_alone, b_alone = search(), []
        bound(b_alone)
        b_thr: list[float] = []
        th = threading.Thread(target=bound, args=(b_thr,))
        t = time.perf_counter()
        th.start()
        s_thr = search()
        th.join()
        wall = time.perf_counter() - t
        print(f"| {r + 1} | {s_alone:.2f} | {b_alone[0]:.2f} | {s_alone + b_alone[0]:.2f} | "
              f"{s_thr:.2f} | {b_thr[0]:.2f} | {wall:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

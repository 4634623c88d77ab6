"""One-MAV radar deviations from ``cameras_only`` on the MAV domain, 8 MAVs on 8 locations,
h = 3: the paired difference V(deviation) − V(cameras_only) ± 95 % half-width on one common
batched Monte-Carlo sample (docs/approximate.md: is there anything to find for the policy-graph
search at the final objective?).

MAV 1 (at location 0) uses its radar at stage t always, or at stage t only after observing the
target at distance d (a policy graph: the observation's edge goes to a radar node).

    OPENBLAS_NUM_THREADS=1 python benchmarks/radar_deviations.py --objective final
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from rhodec_mav.graph_mc import EpisodeSampler, graph_of  # noqa: E402
from rhodec_mav.planners.baselines import heuristic_policy  # noqa: E402
from rhodec_mav.planners.policy_graph import widen  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objective", default="final")
    ap.add_argument("--episodes", type=int, default=40_000)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args(argv)
    n = L = 8
    h = 3
    m = mav_tracking_model(mav_positions=spread_positions(n, L), n_locations=L,
                           objective=args.objective)
    sampler = EpisodeSampler(m, h, args.episodes, args.seed)
    base = [widen(g, 3, 2) for g in graph_of(heuristic_policy(m, "cameras_only", h))]
    r0 = sampler.run(base)
    print(f"cameras_only: {r0.mean():.4f} ({args.episodes} episodes, seed {args.seed}, "
          f"objective {args.objective})")
    print("| deviation of MAV 1 | Δ value | ± 95 % |")
    print("|---|---|---|")

    def row(graphs, label: str) -> None:
        d = sampler.run(graphs) - r0
        print(f"| {label} | {d.mean():+.4f} | {1.96 * d.std(ddof=1) / math.sqrt(len(d)):.4f} |",
              flush=True)

    for t in range(h):
        g = [x.copy() for x in base]
        g[0].actions[t][0] = 1  # radar
        row(g, f"radar at stage {t}")
    # node 1 of every stage plays radar (widen: action (0 + 1) mod 2) with node 0's edges
    for zs, label in [([0], "0"), ([1, 7], "1"), ([0, 1, 7], "≤ 1"), ([2, 6], "2"),
                      ([3, 5], "3"), ([4], "4"), ([2, 3, 4, 5, 6], "≥ 2")]:
        for stage in (1, 2):
            g = [x.copy() for x in base]
            g[0].edges[stage - 1][0, zs] = 1
            row(g, f"radar at stage {stage} if the target was seen at distance {label}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

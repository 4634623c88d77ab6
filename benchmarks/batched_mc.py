"""Monte-Carlo speed: ``policy.simulate`` (one episode at a time, per-(seed, step, agent)
streams) vs ``graph_mc.simulate_batch`` (all episodes at once, common random numbers), the
``turn_taking_cr`` heuristic on the MAV domain, milliseconds per episode (docs/approximate.md).

    OPENBLAS_NUM_THREADS=1 python benchmarks/batched_mc.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from rhodec_mav.graph_mc import simulate_batch  # noqa: E402
from rhodec_mav.planners.baselines import heuristic_policy  # noqa: E402
from rhodec_mav.policy import simulate  # noqa: E402


def main() -> int:
    print("| n | L | h | obj | policy.simulate ms/episode (200) "
          "| simulate_batch ms/episode (2000) | ratio |")
    print("|---|---|---|---|---|---|---|")
    for n, L, h in [(2, 4, 6), (4, 4, 4), (8, 8, 3)]:
        for obj in ("paper", "final"):
            m = mav_tracking_model(mav_positions=spread_positions(n, L), n_locations=L,
                                   objective=obj)
            p = heuristic_policy(m, "turn_taking_cr", h)
            t = time.perf_counter()
            simulate(m, p, 200, seed=1)
            a = (time.perf_counter() - t) / 200
            t = time.perf_counter()
            simulate_batch(m, p, 2000, seed=1)
            b = (time.perf_counter() - t) / 2000
            print(f"| {n} | {L} | {h} | {obj} | {a * 1e3:.3f} | {b * 1e3:.4f} | {a / b:.0f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

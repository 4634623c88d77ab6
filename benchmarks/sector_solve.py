"""Solve time per planning step of the sector-tracking ρDec-POMDP (25 states, 5×5 actions,
2×2 observations, h = 3) on the KF estimates a real episode produces.

Runs the ρDec-POMDP policy for ``--seeds`` episodes of ``--steps`` steps (re-planning every
c = 3 steps) and reports, per objective, the model-build and MAA* solve times per planning
step: median, p95, max, against the 1 s step period. The machine's load average is printed
because the timings scale with it.

    .venv/bin/python benchmarks/sector_solve.py [--seeds 3] [--steps 60]
"""

from __future__ import annotations

import argparse
import os
import platform
from dataclasses import replace

import numpy as np

from rhodec_mav.domains.sector_tracking import SectorTrackingParams
from rhodec_mav.experiments.sectors import (
    RhoController,
    make_world,
    run_all_data,
    run_episode,
    timing_summary,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--objectives", default="each_step_and_final,paper")
    args = ap.parse_args()
    params = SectorTrackingParams()
    print(f"python {platform.python_version()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f} at start")
    for obj in args.objectives.split(","):
        solve, build, gaps = [], [], []
        for seed in range(args.seeds):
            world = make_world(params, seed, args.steps)
            ref = run_all_data(params, world, seed)
            ctrl = RhoController(replace(params, objective=obj), obj, "rho")
            run_episode(params, world, ctrl, seed, ref)
            solve += ctrl.solve_seconds
            build += ctrl.build_seconds
            gaps += ctrl.gaps
        s, b = timing_summary(np.array(solve)), timing_summary(np.array(build))
        total = timing_summary(np.array(solve) + np.array(build))
        print(f"objective {obj}: {s['n']} planning steps, h = {params.horizon}")
        for name, t in (("solve", s), ("build", b), ("build+solve", total)):
            print(f"  {name:<12} median {t['median'] * 1e3:7.1f} ms   p95 {t['p95'] * 1e3:7.1f} ms"
                  f"   max {t['max'] * 1e3:7.1f} ms   (step period {params.dt:g} s)")
        print(f"  max optimality gap {max(gaps):.3g} (0 = every solve optimal)")
    print(f"load average {os.getloadavg()[0]:.2f} at end")


if __name__ == "__main__":
    main()

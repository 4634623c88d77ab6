"""Solve time per planning step of the sector-tracking ρDec-POMDP (25 states, 5×5 actions,
2×2 observations, h = 3) on the KF estimates a real episode produces: the planner before and
after issue #14's fast path, in one run on the same models.

Runs the ρDec-POMDP policy for ``--seeds`` episodes of ``--steps`` steps (re-planning every
c = 3 steps) with the fast planner and keeps every planning step's model; then each planner
variant solves all of them (a fresh planner per solve), one variant after the other:

* ``fast``: ``MAAStar()`` as it is now — the exact successor-entropy shortcut for the bound's
  last two levels (``structured=True``, :mod:`rhodec_mav.planners.structured`) and the BLAS
  pool limited to one thread during the solve (``blas_threads=1``);
* ``old``: ``MAAStar(structured=False, blas_threads=None)`` — the generic bound and the BLAS
  pool as it is, i.e. the planner before the change;
* ``old, 1 BLAS thread``: ``MAAStar(structured=False)`` — separates the two effects.

Reports per objective and variant the wall-clock solve time (median, p95, max) and CPU time
(``time.process_time``; with a multi-threaded BLAS it counts every thread), the model-build
time, and the largest difference between the variants' optimal values (0 up to rounding:
every variant is exact). The machine's load average is printed because the timings scale
with it.

    .venv/bin/python benchmarks/sector_solve.py [--seeds 3] [--steps 60]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import replace
from typing import Any

import numpy as np

from rhodec_mav.domains.sector_tracking import SectorTrackingParams
from rhodec_mav.experiments.sectors import (
    RhoController,
    make_world,
    run_all_data,
    run_episode,
    timing_summary,
)
from rhodec_mav.planners import MAAStar, solve

VARIANTS: dict[str, dict[str, Any]] = {
    "fast": {},
    "old, 1 BLAS thread": {"structured": False},
    "old": {"structured": False, "blas_threads": None},
}


class Recorder:
    """A planner that solves with ``MAAStar()`` and keeps every (model, b0) it was given."""

    name = "record"

    def __init__(self, models: list[tuple[Any, int, np.ndarray]]) -> None:
        self.models = models

    def solve(self, model: Any, horizon: int, b0: np.ndarray, deadline: float | None = None
              ) -> Any:
        self.models.append((model, horizon, b0))
        return solve(MAAStar(), model, horizon, b0)


def time_variant(kwargs: dict[str, Any], models: list[tuple[Any, int, np.ndarray]]
                 ) -> dict[str, list[float]]:
    """Wall / CPU seconds, values and gaps of a fresh ``MAAStar(**kwargs)`` per model."""
    rec: dict[str, list[float]] = {"wall": [], "cpu": [], "value": [], "gap": []}
    solve(MAAStar(**kwargs), *models[0])  # warm-up (lazy imports), not timed
    for model, horizon, b0 in models:
        w0, c0 = time.perf_counter(), time.process_time()
        sol = solve(MAAStar(**kwargs), model, horizon, b0)
        rec["wall"].append(time.perf_counter() - w0)
        rec["cpu"].append(time.process_time() - c0)
        rec["value"].append(sol.value)
        rec["gap"].append(sol.gap)
    return rec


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
        models: list[tuple[Any, int, np.ndarray]] = []
        build: list[float] = []
        for seed in range(args.seeds):
            world = make_world(params, seed, args.steps)
            ref = run_all_data(params, world, seed)
            planner = Recorder(models)
            ctrl = RhoController(replace(params, objective=obj), obj, "rho",
                                 planner_factory=lambda p=planner: p)
            run_episode(params, world, ctrl, seed, ref)
            build += ctrl.build_seconds
        # every variant over all the models in turn (the default BLAS pool's threads may spin
        # on after a solve: the variant that keeps it runs last)
        log = {name: time_variant(kw, models) for name, kw in VARIANTS.items()}
        n = len(build)
        print(f"objective {obj}: {n} planning steps (same models for every variant), "
              f"h = {params.horizon}, step period {params.dt:g} s")
        print(f"  {'planner':<20} {'solve wall: median':>18} {'p95':>9} {'max':>9}"
              f"   {'CPU: median':>11} {'p95':>9} {'max':>9}   max gap")
        for name, rec in log.items():
            w, c = timing_summary(np.array(rec["wall"])), timing_summary(np.array(rec["cpu"]))
            print(f"  {name:<20} {w['median'] * 1e3:15.1f} ms {w['p95'] * 1e3:6.1f} ms "
                  f"{w['max'] * 1e3:6.1f} ms   {c['median'] * 1e3:8.1f} ms "
                  f"{c['p95'] * 1e3:6.1f} ms {c['max'] * 1e3:6.1f} ms   {max(rec['gap']):.3g}")
        b = timing_summary(np.array(build))
        print(f"  model build: median {b['median'] * 1e3:.1f} ms, p95 {b['p95'] * 1e3:.1f} ms, "
              f"max {b['max'] * 1e3:.1f} ms")
        values = np.array([rec["value"] for rec in log.values()])
        diff = float(np.max(np.abs(values - values[0])))
        ref_fast, ref_old = np.median(log["fast"]["wall"]), np.median(log["old"]["wall"])
        print(f"  max |optimal value difference| between the variants {diff:.2g}; "
              f"median speed-up old → fast {ref_old / ref_fast:.1f}×")
    print(f"load average {os.getloadavg()[0]:.2f} at end")


if __name__ == "__main__":
    main()

"""How much one 51-step run's reward varies with the observation draws alone (issue #13's
loss table): the paper's mission on world seed 0's target path (the loss table's), loss-free,
in-process, with the observation streams re-seeded ``--draws`` times (draw 0 is the real
seed-0 run, the loss table's loss-free reference) — for the planned policy (periodic MAA*,
c = 3, h = 3) and the cameras-only fallback. The target's path does not depend on the actions,
so a lossy run flies the same path; what its different actions and timing change is which
observations it draws. Prints the reward of draw 0, and mean, sample standard deviation,
minimum and maximum over the draws::

    .venv/bin/python benchmarks/observation_noise.py [--draws 20]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rhodec_mav import sampling  # noqa: E402
from rhodec_mav.experiments import simulate as sim  # noqa: E402
from rhodec_mav.mission import load_mission  # noqa: E402
from tests.runtime_harness import MISSION  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--draws", type=int, default=20)
    p.add_argument("--steps", type=int, default=51)
    args = p.parse_args(argv)
    m = load_mission(MISSION)
    real = sampling.observations
    out: dict[str, list[float]] = {"planned (MAA*, c = 3, h = 3)": [], "cameras_only": []}
    try:
        for r in range(args.draws):
            def reseeded(model, s, a, seed, step, r=r):  # noqa: ANN001, ANN202
                return real(model, s, a, seed + 7919 * r, step)

            sim.sampling.observations = reseeded  # type: ignore[assignment]
            out["planned (MAA*, c = 3, h = 3)"].append(sim.simulate_episode(
                m.model, sim.PeriodicPlanner(m.planner, m.horizon, 3), 0, args.steps).total())
            out["cameras_only"].append(sim.simulate_episode(
                m.model, sim.heuristic_controller("cameras_only", m.model), 0,
                args.steps).total())
    finally:
        sim.sampling.observations = real  # type: ignore[assignment]
    print(f"world seed 0's target path, {args.steps} steps, loss-free, {args.draws} observation "
          f"draws (draw 0 = the real run):")
    for name, vals in out.items():
        v = np.array(vals)
        print(f"  {name}: draw 0 {v[0]:.3f}; mean {v.mean():.3f}, sd {v.std(ddof=1):.3f}, "
              f"min {v.min():.3f}, max {v.max():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Full Table II timing and the reproduction checks of docs/reproduction.md.

    .venv/bin/python benchmarks/table2.py                 # the full Table II, timed
    .venv/bin/python benchmarks/table2.py --variants all  # plus every model variant checked

Variants (each the full 50 × 51 experiment on the same seeds):

* ``paper``        the mission as shipped: ring, point-density sensor, objective ``paper``;
* ``line``         ``topology = "line"`` (a blocked move stays in place);
* ``cells``        sensor discretised by integrating the Gaussian over unit cells
                   [z − ½, z + ½] (end cells open) instead of sampling the density at z;
* ``final``        planned and scored with objective ``final``;
* ``each_final``   planned and scored with objective ``each_step_and_final``;
* ``no_penalty``   no hostile-proximity radar penalty (the authors' later ``mav.dpomdp``).

Planning under ``final`` / ``each_step_and_final`` is far slower (about 1.7 s / 0.5 s per
h = 3 solve against 3 ms: the uncertainty term is only exact at the leaves, so the bounds are
loose); run those with ``--periods 3`` and fewer episodes.

For the objective variants the table also gives Σ_t ρ(b_t, a_t) (the paper's score) so rows
stay comparable with the ``paper`` run.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from rhodec_mav.domains.mav_tracking import CAMERA, MAVTrackingParams
from rhodec_mav.experiments.common import ExperimentSource, resolve_mission_path
from rhodec_mav.experiments.stats import summarize
from rhodec_mav.experiments.table2 import PAPER_TABLE_II, format_table2, run_table2
from rhodec_mav.model import RhoDecPOMDP


def _cell_probabilities(L: int, loc: int, sigma: float) -> np.ndarray:
    """P(z) = Φ((z + ½ − l)/σ) − Φ((z − ½ − l)/σ), the end cells extended to ±∞."""
    def cdf(x: float) -> float:
        return 0.5 * (1.0 + math.erf(x / (sigma * math.sqrt(2.0))))

    edges = [-math.inf, *[z + 0.5 - loc for z in range(L - 1)], math.inf]
    return np.array([
        (1.0 if hi == math.inf else cdf(hi)) - (0.0 if lo == -math.inf else cdf(lo))
        for lo, hi in zip(edges[:-1], edges[1:], strict=True)
    ])


def cell_integrated(model: RhoDecPOMDP) -> RhoDecPOMDP:
    """The MAV model with its sensor discretised by cell integration (same σ_j(d))."""
    params = MAVTrackingParams()
    L = model.n_states // 2
    pos = params.positions()
    n = model.n_agents
    O = np.zeros_like(model.O)  # noqa: E741
    for a in range(model.n_joint_actions):
        acts = model.individual_actions(a)
        n_radar = sum(1 for x in acts if x != CAMERA)
        for s in range(model.n_states):
            status, loc = divmod(s, L)
            joint = np.ones(())
            for i, act in enumerate(acts):
                mode = "camera" if act == CAMERA else (
                    "radar_interference" if n_radar >= 2 else "radar")
                d0, s0 = params.sensor[mode][status]
                sigma = s0 * 2.0 ** (abs(loc - pos[i]) / d0)
                joint = np.multiply.outer(joint, _cell_probabilities(L, loc, sigma))
            O[a, s] = joint.reshape(-1)
    assert n == 2
    return model.replace(O=O, name=model.name + " (cell-integrated sensor)")


def _mission_variant(text: str, old: str, new: str, tmp: Path, name: str) -> str:
    if old not in text:
        raise SystemExit(f"the default mission has no line {old!r} to vary")
    path = tmp / f"{name}.toml"
    path.write_text(text.replace(old, new))
    return str(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--steps", type=int, default=51)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--variants", default="paper",
                    help="comma list of: paper,line,cells,final,each_final,no_penalty, or all")
    ap.add_argument("--periods", default="1,2,3", help="communication periods of the optimal rows")
    ap.add_argument("--json", default=None, help="write every variant's summary here")
    args = ap.parse_args()
    names = ["paper", "line", "cells", "final", "each_final", "no_penalty"]
    chosen = names if args.variants == "all" else args.variants.split(",")
    mission = resolve_mission_path(None)
    text = mission.read_text()
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        sources = {
            "paper": ExperimentSource(str(mission)),
            "line": ExperimentSource(_mission_variant(
                text, 'topology = "ring"', 'topology = "line"', tmp, "line")),
            "cells": ExperimentSource(str(mission), transform=cell_integrated),
            "final": ExperimentSource(str(mission), "final"),
            "each_final": ExperimentSource(str(mission), "each_step_and_final"),
            "no_penalty": ExperimentSource(_mission_variant(
                text, "hostile_penalty = [1.0, 0.1]", "hostile_penalty = [0.0, 0.0]", tmp,
                "no_penalty")),
        }
        for name in chosen:
            t0 = time.perf_counter()
            r = run_table2(sources[name], episodes=args.episodes, steps=args.steps,
                           seed=args.seed, workers=args.workers, progress=True,
                           periods=tuple(int(c) for c in args.periods.split(",")))
            print(f"\n=== variant {name} ({time.perf_counter() - t0:.1f} s) ===")
            print(format_table2(r))
            summary: dict[str, object] = {}
            print(f"{'row':<16} {'score Σρ':>16} {'hostile':>14} {'neutral':>14} {'radar/ep':>9}")
            for row in r.rows():
                eps = [e for rr in ([row] if row in r.episodes_by_row else
                                    [x for x in r.episodes_by_row if x.startswith(row)])
                       for e in r.episodes_by_row[rr]]
                rho = np.array([e.expected_reward_sum - e.uncertainty_sum for e in eps])
                st = np.array([e.status for e in eps])
                parts = {k: summarize(rho[st == k]) for k in ("hostile", "neutral")}
                radar = float(np.mean([e.radar_uses for e in eps]))
                s = summarize(rho)
                print(f"{row:<16} {s.format():>16} {parts['hostile'].format():>14} "
                      f"{parts['neutral'].format():>14} {radar:>9.1f}")
                summary[row] = {"score_rho": s.mean, "ci95": s.ci95,
                                "hostile": parts["hostile"].mean, "neutral": parts["neutral"].mean,
                                "radar_per_episode": radar, "paper": PAPER_TABLE_II.get(row)}
            out[name] = {"wall_seconds": r.wall_seconds, "objective": r.objective,
                         "workers": r.workers, "rows": summary}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

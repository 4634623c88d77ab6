"""The simulated target and sensors of the sector-tracking domain (paper Sec. VI; design.md §4):
one seed's target trajectory and per-step sensor draws, and an observer's report from them.
The in-process experiment (``rhodec_mav.experiments.sectors``) and the SITL mock
(``sitl_mock.sector``) both draw from here, so for one seed they face the same target and noise.

Target (x_t, v_t ∈ R²): x_0 = ``target_start``, heading of v_0 uniform, |v| = ``target_speed``;
a step is v' = v + a·Δt with a ~ N(0, σ_a² I), rescaled to |v'| = ``target_speed``,
x' = x + ½(v + v')Δt, reflected at the box walls (the velocity component flips).

Sensor of observer k about x_{t+1}, f_k the overlapped fraction of its sector: with probability
f_k the data are *corrupted* (detected with probability ½ at a point uniform in the sector);
otherwise, if x_{t+1} is in the sector, detected with 1 − p_fn at x_{t+1} + N(0, σ_fix² I),
else a false positive with p_fp at a point uniform in the sector.

Random numbers: ``numpy.random.Generator(SeedSequence([seed, step, purpose, TAG]))`` with one
purpose for the target and one per observer's sensor; each sensor draws (u_corrupt, u_detect,
n_x, n_y, u_r, u_θ) at every step, used or not (common random numbers).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rhodec_mav.domains.sector_tracking import Sector, SectorTrackingParams, uniform_in_sector

_TAG = 0x53454354  # "SECT": separates these streams from rhodec_mav.sampling's
TARGET = 0
SENSOR = (1, 2)


def stream(seed: int, step: int, purpose: int) -> np.random.Generator:
    """The generator of (seed, step, purpose)."""
    return np.random.default_rng(
        np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(step), int(purpose), _TAG])
    )


@dataclass(frozen=True)
class SectorTrajectory:
    """One seed's target trajectory and sensor draws.

    ``positions[t]`` = x_t (t = 0..steps), ``draws[t, k]`` = (u_corrupt, u_detect, n_x, n_y,
    u_r, u_θ) of observer k's report about x_t (row 0 unused).
    """

    positions: np.ndarray
    velocities: np.ndarray
    draws: np.ndarray


def _reflect(x: np.ndarray, v: np.ndarray, box: Sequence[float]) -> None:
    for axis, (lo, hi) in enumerate(((box[0], box[1]), (box[2], box[3]))):
        for _ in range(4):
            if x[axis] < lo:
                x[axis] = 2 * lo - x[axis]
                v[axis] = abs(v[axis])
            elif x[axis] > hi:
                x[axis] = 2 * hi - x[axis]
                v[axis] = -abs(v[axis])
            else:
                break


def make_world(params: SectorTrackingParams, seed: int, steps: int | None = None
               ) -> SectorTrajectory:
    """Target trajectory and sensor draws of ``seed`` (module docstring)."""
    n = params.steps if steps is None else steps
    pos = np.zeros((n + 1, 2))
    vel = np.zeros((n + 1, 2))
    heading = stream(seed, 0, TARGET).uniform(-math.pi, math.pi)
    pos[0] = params.target_start
    vel[0] = params.target_speed * np.array([math.cos(heading), math.sin(heading)])
    for t in range(1, n + 1):
        a = stream(seed, t, TARGET).normal(0.0, params.accel_sigma, 2)
        v = vel[t - 1] + a * params.dt
        v *= params.target_speed / max(float(np.hypot(*v)), 1e-12)
        x = pos[t - 1] + 0.5 * (vel[t - 1] + v) * params.dt
        _reflect(x, v, params.box)
        pos[t], vel[t] = x, v
    draws = np.zeros((n + 1, 2, 6))
    for t in range(1, n + 1):
        for k in range(2):
            g = stream(seed, t, SENSOR[k])
            draws[t, k] = [g.random(), g.random(), g.normal(), g.normal(), g.random(), g.random()]
    return SectorTrajectory(pos, vel, draws)


@dataclass(frozen=True)
class Report:
    """One observer's sensor outcome at one step."""

    corrupted: bool
    detected: bool
    point: np.ndarray | None
    fed: bool


def sense(params: SectorTrackingParams, sector: Sector, target: np.ndarray, fraction: float,
          draws: np.ndarray) -> Report:
    """Observer report for the true position ``target`` (module docstring, item 3)."""
    u_c, u_d, nx, ny, u_r, u_th = draws
    corrupted = bool(u_c < fraction)
    if corrupted:
        detected = bool(u_d < 0.5)
        point = uniform_in_sector(sector, u_r, u_th) if detected else None
    elif bool(sector.contains(target)):
        detected = bool(u_d < 1.0 - params.p_false_negative)
        point = target + params.fix_sigma * np.array([nx, ny]) if detected else None
    else:
        detected = bool(u_d < params.p_false_positive)
        point = uniform_in_sector(sector, u_r, u_th) if detected else None
    fed = point is not None and bool(sector.contains(point))
    return Report(corrupted, detected, point, fed)

"""The sector-tracking domain's estimator (design.md §4): a filterpy Kalman filter with the
constant-velocity model, state (x, y, vx, vy), F and Q of :func:`.sector_tracking.cv_matrices`,
H = [I 0], R = σ_fix² I; the χ² validation gate, the projection onto the known arena and the
differential entropy of the position estimate. The experiment, the ground station's model
provider and the tests use these functions, so every filter runs the same maths.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from rhodec_mav.domains.sector_tracking import SectorTrackingParams, cv_matrices, initial_estimate

if TYPE_CHECKING:  # filterpy is the optional 'gcs' extra, imported when a KF is made
    from filterpy.kalman import KalmanFilter


def make_kf(params: SectorTrackingParams) -> KalmanFilter:
    """filterpy KF: state (x, y, vx, vy), F and Q of ``cv_matrices``, H = [I 0], R = σ_fix² I."""
    est = initial_estimate(params)
    from rhodec_mav.extras import require_extra

    kalman = require_extra("gcs", "filterpy.kalman", "the sector-tracking Kalman filter")
    kf = kalman.KalmanFilter(dim_x=4, dim_z=2)
    kf.F, kf.Q = cv_matrices(params.dt, params.accel_sigma)
    kf.H = np.hstack([np.eye(2), np.zeros((2, 2))])
    kf.R = params.fix_sigma**2 * np.eye(2)
    kf.x = est.mean.reshape(4, 1).copy()
    kf.P = est.cov.copy()
    return kf


def gated(kf: KalmanFilter, point: np.ndarray | None, gate: float) -> bool:
    """True if ``point`` passes the validation gate: innovation ν = z − H x̂ with
    ν' S⁻¹ ν ≤ ``gate`` (S = H P H' + R); ``gate = 0`` accepts everything."""
    if point is None:
        return False
    if gate <= 0.0:
        return True
    nu = np.asarray(point, dtype=float).reshape(2) - (kf.H @ kf.x)[:, 0]
    S = kf.H @ kf.P @ kf.H.T + kf.R
    return float(nu @ np.linalg.solve(S, nu)) <= gate


def project_to_box(kf: KalmanFilter, box: Sequence[float]) -> None:
    """Estimate projection onto the known arena: a mean position outside the box is clamped onto
    it and the velocity component pointing out of the box is set to 0 (the covariance is kept).
    Without it a KF that has lost the target extrapolates its velocity out of the arena."""
    for axis, (lo, hi) in enumerate(((box[0], box[1]), (box[2], box[3]))):
        if kf.x[axis, 0] < lo:
            kf.x[axis, 0] = lo
            kf.x[axis + 2, 0] = max(0.0, kf.x[axis + 2, 0])
        elif kf.x[axis, 0] > hi:
            kf.x[axis, 0] = hi
            kf.x[axis + 2, 0] = min(0.0, kf.x[axis + 2, 0])


def position_entropy(P: np.ndarray) -> float:
    """Differential entropy (nats) of the position marginal: ½ ln((2πe)² det P[:2, :2])."""
    det = float(np.linalg.det(np.asarray(P)[:2, :2]))
    return 0.5 * math.log((2.0 * math.pi * math.e) ** 2 * det)

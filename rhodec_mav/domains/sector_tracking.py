"""The sector-tracking domain (Lauri et al., ICRA 2017, Section VI; design.md §4).

Two observers at fixed planar positions o_k each choose one of five detection sectors; a Kalman
filter (KF) estimate N(μ, Σ) of the target's position (and a velocity estimate v̂) is mapped, at
every planning step, to a finite ρDec-POMDP that is solved with h = 3 and applied for c = 3 steps.

Geometry (angles in radians, counter-clockwise from +x):

* Sector a_j of observer k, j = 1..5 (action index j − 1): the wedge with apex o_k, centre
  direction θ_kj = atan2(μ − o_k) + (j − 3)·w, width w = 15°, range r_k (2.5 m and 3 m).
  So a_3 points at the estimate mean and a_1 / a_5 are the most clockwise / counter-clockwise.
  A point p is in the sector iff |p − o_k| ≤ r_k and |wrap(atan2(p − o_k) − θ_kj)| ≤ w/2.
* Sector area A_kj = ½ r_k² w (exact). The overlap area A_∩ of two chosen sectors is the area of
  the intersection of two convex wedges, computed exactly for the polygons that replace each
  arc by ``ARC_SEGMENTS`` = 64 chords (the chord polygon of a 15° wedge has relative area
  error 1 − sin(w/64)/(w/64) < 3e-6).

Finite model (every tensor in the package's index order, design.md §2):

* State s = grid cell, 25 states. The grid is 5×5, axis-aligned, centred at μ, with cell sides
  (Δx, Δy) = (6σ_x/5, 6σ_y/5), σ_x² = Σ_xx, σ_y² = Σ_yy of the *grid covariance* (below), so the
  grid spans exactly μ ± 3σ on each axis. s = ix·5 + iy, ix the column from low x, iy the row
  from low y (state names ``x{ix}y{iy}``).
* b0[s] = P(target in cell s) under N(μ, Σ) (rectangle probabilities, exact for diagonal Σ),
  renormalised over the 25 cells: the mass outside ±3σ is dropped (conditioning on the grid).
* Actions: 5 per observer (a1..a5); joint a = a^1·5 + a^2 (last agent fastest).
* Transition T[a, s, s'] (independent of a): the target in cell s, at the cell centre c_s, moves
  by d ~ N(v̂·Δt, Σ_d); T[a, s, s'] = P(c_s + d ∈ cell s'), integrated over the cell rectangle,
  then each row renormalised: mass that leaves the grid is dropped (the model conditions on
  the target staying on the grid). A row whose mass is all off the grid (< 1e-12) is sent to
  the cell nearest to c_s + v̂Δt. Σ_d (``transition_covariance``):
  ``"speed"`` (default, the paper's "covariance matching the expected velocity of the
  target"): Σ_d = (σ_v Δt)² I with σ_v = ``target_speed``; ``"kf"``: Σ_d = Δt² Σ_v + Q_pos, the
  KF's velocity covariance plus the process noise's position block.
* Observations: z^k ∈ {0 not detected, 1 detected} per observer; joint z = z^1·2 + z^2.
  Cell s' is in observer k's sector iff its *centre* is in the wedge (membership above).
  P(z^k = 1 | s', a) = 1 − p_fn,k(a) if s' in sector a^k of observer k, else p_fp,k(a), the
  observers independent given (s', a), with the interference raise
      f_k(a)    = A_∩(a^1, a^2) / A_k,a^k        ∈ [0, 1] (the overlapped fraction of k's sector)
      p_fn,k(a) = p_fn + f_k(a)·(0.5 − p_fn),    p_fp,k(a) = p_fp + f_k(a)·(0.5 − p_fp).
  "In proportion to the overlap area up to 0.5" means exactly this: linear in the overlap area,
  reaching 0.5 (a detection carries no information) when k's sector is covered completely.
  It is the marginal of the simulator's generative story: with probability f_k(a) observer k's
  data are corrupted and its detection is a fair coin; otherwise it is nominal.
* R = 0, α = 1, g = Shannon entropy (bits by default); objective ``each_step_and_final``.

Grid covariance (``grid_covariance``): ``"current"`` is the KF posterior position covariance
itself; ``"horizon"`` (default) is the KF's h-step prediction of it without updates, i.e. the
±3σ range the target can reach within the planning horizon. With the design.md §4 numbers the
posterior σ is ≈ 0.03–0.05 m, so a ``"current"`` grid (≈ ±0.12 m) lies wholly inside the middle
sector (half-width ≈ 0.25 m at 1.9 m range) and every joint action has the same value (see
docs/sector_tracking.md); ``"horizon"`` keeps the paper's ±3σ rule for the estimate the plan is
about and makes the sectors cut the grid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields

import numpy as np

from rhodec_mav.model import (
    ModelError,
    Objective,
    RhoDecPOMDP,
    Uncertainty,
    shannon_entropy,
    uncertainty_by_name,
)

#: Chords per arc when a wedge is turned into a polygon for the overlap area.
ARC_SEGMENTS = 64
N_SECTORS = 5
GRID_SIDE = 5
NOT_DETECTED, DETECTED = 0, 1
OBSERVATION_NAMES = ("none", "detected")


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SectorTrackingParams:
    """Every parameter of the sector-tracking domain and simulation (design.md §4 defaults).

    Lengths in metres, angles in degrees, times in seconds. ``observers[k]`` is observer k's
    position, ``ranges[k]`` its sector range. ``box`` = (x_min, x_max, y_min, y_max) of the
    target's reflecting arena. ``target_start`` is also the KF's initial mean; the KF's initial
    position σ is ``fix_sigma`` and velocity σ is ``target_speed``.
    """

    observers: tuple[tuple[float, float], ...] = ((-1.5, 0.0), (1.5, 0.0))
    ranges: tuple[float, ...] = (2.5, 3.0)
    sector_width_deg: float = 15.0
    n_sectors: int = N_SECTORS
    grid_side: int = GRID_SIDE
    grid_sigmas: float = 3.0
    grid_covariance: str = "horizon"
    transition_covariance: str = "speed"
    p_false_negative: float = 0.15
    p_false_positive: float = 0.05
    p_max: float = 0.5
    dt: float = 1.0
    target_start: tuple[float, float] = (0.0, 1.2)
    box: tuple[float, float, float, float] = (-1.2, 1.2, 0.2, 2.4)
    target_speed: float = 0.15
    accel_sigma: float = 0.05
    fix_sigma: float = 0.05
    steps: int = 100
    fan_anchor: str = "plan"
    gate: float = 9.21
    project_to_box: bool = True
    alpha: float = 1.0
    uncertainty: str = "entropy"
    entropy_base: float = 2.0
    objective: str = "each_step_and_final"
    horizon: int = 3

    def __post_init__(self) -> None:
        _check_finite_fields(self)
        if len(self.observers) != 2 or len(self.ranges) != 2:
            raise ModelError("sector tracking needs exactly two observers and two ranges")
        if not 0.0 < self.sector_width_deg < 180.0:
            raise ModelError(f"sector_width_deg must be in (0, 180), got {self.sector_width_deg}")
        if self.n_sectors < 1 or self.grid_side < 1:
            raise ModelError("n_sectors and grid_side must be ≥ 1")
        for name in ("p_false_negative", "p_false_positive"):
            p = float(getattr(self, name))
            if not 0.0 <= p <= self.p_max <= 1.0:
                raise ModelError(f"{name} = {p} must satisfy 0 ≤ p ≤ p_max = {self.p_max} ≤ 1")
        if self.grid_covariance not in ("current", "horizon"):
            raise ModelError("grid_covariance must be 'current' or 'horizon'")
        if self.transition_covariance not in ("speed", "kf"):
            raise ModelError("transition_covariance must be 'speed' or 'kf'")
        if self.fan_anchor not in ("plan", "step"):
            raise ModelError("fan_anchor must be 'plan' or 'step'")
        if self.gate < 0.0:
            raise ModelError("gate must be ≥ 0 (0 disables gating)")
        positive = ("dt", "fix_sigma", "grid_sigmas", "target_speed", "accel_sigma")
        for name in positive:
            if not float(getattr(self, name)) > 0.0:
                raise ModelError(f"{name} must be > 0")
        if any(r <= 0 for r in self.ranges):
            raise ModelError("ranges must be > 0")
        x0, x1, y0, y1 = self.box
        if not (x0 < x1 and y0 < y1):
            raise ModelError("box must be (x_min, x_max, y_min, y_max) with min < max")
        Objective.parse(self.objective)

    @property
    def width(self) -> float:
        """Sector width w in radians."""
        return math.radians(self.sector_width_deg)

    @classmethod
    def from_mapping(
        cls, values: Mapping[str, object], where: str = "domain"
    ) -> SectorTrackingParams:
        """Build from a mission-file table; unknown keys and wrong types name the key."""
        known = {f.name: f for f in fields(cls)}
        kwargs: dict[str, object] = {}
        for key, value in values.items():
            if key not in known:
                raise ModelError(
                    f"{where}.{key}: unknown parameter of the sector-tracking domain "
                    f"(known: {', '.join(sorted(known))})"
                )
            kwargs[key] = _coerce(key, value, where)
        return cls(**kwargs)  # type: ignore[arg-type]


_INT_KEYS = ("n_sectors", "grid_side", "steps", "horizon")
_STR_KEYS = ("grid_covariance", "transition_covariance", "fan_anchor", "uncertainty", "objective")


def _check_finite_fields(params: object) -> None:
    """ModelError naming the first field of a parameter dataclass holding NaN or ±inf
    (numbers nested in tuples, lists and dicts included)."""
    import dataclasses

    for f in dataclasses.fields(params):  # type: ignore[arg-type]
        stack = [getattr(params, f.name)]
        while stack:
            v = stack.pop()
            if isinstance(v, float) and not math.isfinite(v):
                raise ModelError(f"{f.name}: {v} is not a finite number")
            if isinstance(v, dict):
                stack.extend(v.values())
            elif isinstance(v, list | tuple):
                stack.extend(v)


def _coerce(key: str, value: object, where: str) -> object:
    def num(x: object) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ModelError(f"{where}.{key}: expected a number, got {x!r}")
        if not math.isfinite(x):
            raise ModelError(f"{where}.{key}: expected a finite number, got {x!r}")
        return float(x)

    if key in _INT_KEYS:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ModelError(f"{where}.{key}: expected an integer, got {value!r}")
        return value
    if key == "project_to_box":
        if not isinstance(value, bool):
            raise ModelError(f"{where}.{key}: expected true or false, got {value!r}")
        return value
    if key in _STR_KEYS:
        if not isinstance(value, str):
            raise ModelError(f"{where}.{key}: expected a string, got {value!r}")
        return value
    if key == "observers":
        if not isinstance(value, list | tuple) or not all(
            isinstance(p, list | tuple) and len(p) == 2 for p in value
        ):
            raise ModelError(f"{where}.{key}: expected [[x, y], [x, y]]")
        return tuple((num(p[0]), num(p[1])) for p in value)  # type: ignore[index]
    if key in ("ranges", "target_start", "box"):
        if not isinstance(value, list | tuple):
            raise ModelError(f"{where}.{key}: expected a list of numbers, got {value!r}")
        out = tuple(num(x) for x in value)
        want = {"target_start": 2, "box": 4}.get(key)
        if want is not None and len(out) != want:
            raise ModelError(f"{where}.{key}: expected {want} numbers, got {len(out)}")
        return out
    return num(value)


# ---------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------
def wrap_angle(x: np.ndarray | float) -> np.ndarray:
    """Angle(s) wrapped to [−π, π)."""
    return (np.asarray(x, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Sector:
    """A wedge: apex ``origin`` (x, y), centre ``direction`` (rad, CCW from +x), full ``width``
    (rad, < π) and ``range`` (m)."""

    origin: tuple[float, float]
    direction: float
    width: float
    range: float

    @property
    def area(self) -> float:
        """½ r² w."""
        return 0.5 * self.range**2 * self.width

    def contains(self, points: np.ndarray) -> np.ndarray:
        """``points[..., 2]`` → bool[...]: |p − o| ≤ r and |wrap(∠(p − o) − θ)| ≤ w/2 (the apex
        itself counts as inside)."""
        p = np.asarray(points, dtype=float)
        d = p - np.asarray(self.origin)
        dist = np.hypot(d[..., 0], d[..., 1])
        ang = np.arctan2(d[..., 1], d[..., 0])
        inside_angle = np.abs(wrap_angle(ang - self.direction)) <= 0.5 * self.width + 1e-12
        return (dist <= self.range) & (inside_angle | (dist == 0.0))

    def polygon(self, segments: int = ARC_SEGMENTS) -> np.ndarray:
        """Vertices (CCW) of the wedge with its arc replaced by ``segments`` chords: apex first."""
        ang = self.direction + np.linspace(-0.5 * self.width, 0.5 * self.width, segments + 1)
        arc = np.stack([np.cos(ang), np.sin(ang)], axis=1) * self.range + np.asarray(self.origin)
        return np.vstack([np.asarray(self.origin, dtype=float)[None, :], arc])

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """A point uniform in the wedge (radius √u·r, angle uniform)."""
        u, v = rng.random(), rng.random()
        return uniform_in_sector(self, u, v)


def uniform_in_sector(sector: Sector, u: float, v: float) -> np.ndarray:
    """The point of ``sector`` at uniforms (u, v) ∈ [0,1)²: radius r√u, angle θ + (v − ½)w —
    uniform in area. Used with pre-drawn uniforms so all policies share the random numbers."""
    rad = sector.range * math.sqrt(u)
    ang = sector.direction + (v - 0.5) * sector.width
    return np.asarray(sector.origin, dtype=float) + rad * np.array([math.cos(ang), math.sin(ang)])


def polygon_area(poly: np.ndarray) -> float:
    """Shoelace area of a simple polygon ``poly[m, 2]`` (positive for CCW order)."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland–Hodgman: ``subject`` ∩ ``clip``, both convex polygons in CCW order.

    Each clip edge is applied to all vertices at once: for the vertex pair (prev, cur) the
    output is [crossing point if the pair straddles the edge] + [cur if cur is inside].
    """
    poly = np.asarray(subject, dtype=float)
    clip = np.asarray(clip, dtype=float)
    for a, b in zip(clip, np.roll(clip, -1, axis=0), strict=True):
        if len(poly) == 0:
            break
        e = b - a
        if not e.any():
            continue
        side = e[0] * (poly[:, 1] - a[1]) - e[1] * (poly[:, 0] - a[0])
        inside = side >= 0.0
        if inside.all():
            continue
        if not inside.any():
            return np.zeros((0, 2))
        prev, sp, inp = np.roll(poly, 1, axis=0), np.roll(side, 1), np.roll(inside, 1)
        cross = inside != inp
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(cross, sp / (sp - side), 0.0)
        xpt = prev + t[:, None] * (poly - prev)
        pts = np.stack([xpt, poly], axis=1).reshape(-1, 2)
        keep = np.stack([cross, inside], axis=1).reshape(-1)
        poly = pts[keep]
    return poly


def overlap_area(s1: Sector, s2: Sector, segments: int = ARC_SEGMENTS) -> float:
    """Area of s1 ∩ s2 (both wedges narrower than π, hence convex)."""
    if math.dist(s1.origin, s2.origin) > s1.range + s2.range:
        return 0.0
    return max(0.0, polygon_area(clip_convex(s1.polygon(segments), s2.polygon(segments))))


def sector_fan(
    params: SectorTrackingParams, observer: int, anchor: Sequence[float]
) -> list[Sector]:
    """Observer ``observer``'s five sectors a_1..a_5: directions ∠(anchor − o_k) + (j − 3)·w."""
    o = params.observers[observer]
    base = math.atan2(anchor[1] - o[1], anchor[0] - o[0])
    mid = (params.n_sectors - 1) / 2.0
    return [
        Sector((float(o[0]), float(o[1])), base + (j - mid) * params.width, params.width,
               float(params.ranges[observer]))
        for j in range(params.n_sectors)
    ]


def overlap_fractions(fans: Sequence[Sequence[Sector]]) -> np.ndarray:
    """F[k, a1, a2] = A_∩(sector a1 of observer 1, sector a2 of observer 2) / A_k,a^k."""
    n1, n2 = len(fans[0]), len(fans[1])
    F = np.zeros((2, n1, n2))
    for i in range(n1):
        for j in range(n2):
            inter = overlap_area(fans[0][i], fans[1][j])
            F[0, i, j] = min(1.0, inter / fans[0][i].area)
            F[1, i, j] = min(1.0, inter / fans[1][j].area)
    return F


def raised(p: float | np.ndarray, fraction: float | np.ndarray, p_max: float = 0.5) -> np.ndarray:
    """p + f·(p_max − p): the interference-raised error probability for overlap fraction f."""
    f = np.clip(np.asarray(fraction, dtype=float), 0.0, 1.0)
    return np.asarray(p, dtype=float) + f * (p_max - np.asarray(p, dtype=float))


# ---------------------------------------------------------------------------------------------
# Gaussian rectangle probabilities
# ---------------------------------------------------------------------------------------------
_erf = np.frompyfunc(math.erf, 1, 1)


def _phi(x: np.ndarray) -> np.ndarray:
    """Standard normal CDF, elementwise."""
    return 0.5 * (1.0 + _erf(np.asarray(x, dtype=float) / math.sqrt(2.0)).astype(float))


_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(24)


def rectangle_probabilities(
    mean: np.ndarray, cov: np.ndarray, x_edges: np.ndarray, y_edges: np.ndarray
) -> np.ndarray:
    """P[..., ix, iy] = P(X ∈ [x_ix, x_ix+1] × [y_iy, y_iy+1]) for X ~ N(mean[..., 2], cov).

    Diagonal ``cov``: exact products of normal CDF differences. Correlated: exact in y given x
    (conditional normal), 24-point Gauss–Legendre in x over each column.
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    sx, sy = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    mx, my = mean[..., 0, None], mean[..., 1, None]
    if abs(cov[0, 1]) <= 1e-15 * sx * sy:
        px = np.diff(_phi((x_edges - mx) / sx), axis=-1)  # [..., nx]
        py = np.diff(_phi((y_edges - my) / sy), axis=-1)  # [..., ny]
        return px[..., :, None] * py[..., None, :]
    slope = cov[0, 1] / cov[0, 0]
    s_cond = math.sqrt(max(cov[1, 1] - slope * cov[0, 1], 1e-300))
    lo, hi = x_edges[:-1], x_edges[1:]
    half = 0.5 * (hi - lo)
    xs = 0.5 * (lo + hi)[:, None] + half[:, None] * _GL_NODES[None, :]  # [nx, q]
    w = half[:, None] * _GL_WEIGHTS[None, :]
    dens = np.exp(-0.5 * ((xs - mx[..., None]) / sx) ** 2) / (sx * math.sqrt(2 * math.pi))
    m_cond = my[..., None] + slope * (xs - mx[..., None])  # [..., nx, q]
    cdf = _phi((y_edges[None, None, :] - m_cond[..., None]) / s_cond)  # [..., nx, q, ny+1]
    band = np.diff(cdf, axis=-1)  # [..., nx, q, ny]
    return np.einsum("...xq,xq,...xqy->...xy", dens, w, band)


# ---------------------------------------------------------------------------------------------
# The KF estimate and the grid
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Estimate:
    """A KF estimate in the constant-velocity state order (x, y, vx, vy): mean[4], cov[4, 4]."""

    mean: np.ndarray
    cov: np.ndarray

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.mean[:2], dtype=float)

    @property
    def velocity(self) -> np.ndarray:
        return np.asarray(self.mean[2:4], dtype=float)

    @property
    def position_cov(self) -> np.ndarray:
        return np.asarray(self.cov[:2, :2], dtype=float)

    @property
    def velocity_cov(self) -> np.ndarray:
        return np.asarray(self.cov[2:4, 2:4], dtype=float)


def cv_matrices(dt: float, accel_sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity F and white-acceleration Q for the state (x, y, vx, vy):
    F = [[I, dt I], [0, I]], Q = σ_a² [[dt⁴/4 I, dt³/2 I], [dt³/2 I, dt² I]]."""
    eye = np.eye(2)
    F = np.block([[eye, dt * eye], [np.zeros((2, 2)), eye]])
    q = accel_sigma**2
    Q = q * np.block([[dt**4 / 4 * eye, dt**3 / 2 * eye], [dt**3 / 2 * eye, dt**2 * eye]])
    return F, Q


def initial_estimate(params: SectorTrackingParams) -> Estimate:
    """The KF's start: mean (target_start, 0, 0), cov diag(σ_fix², σ_fix², v², v²)."""
    mean = np.array([*params.target_start, 0.0, 0.0])
    cov = np.diag([params.fix_sigma**2] * 2 + [params.target_speed**2] * 2)
    return Estimate(mean, cov)


def grid_covariance(params: SectorTrackingParams, est: Estimate) -> np.ndarray:
    """The position covariance the grid spans ±3σ of (``params.grid_covariance``)."""
    if params.grid_covariance == "current":
        return est.position_cov
    F, Q = cv_matrices(params.dt, params.accel_sigma)
    P = np.asarray(est.cov, dtype=float)
    for _ in range(params.horizon):
        P = F @ P @ F.T + Q
    return P[:2, :2]


@dataclass(frozen=True)
class Grid:
    """An axis-aligned n×n grid: ``x_edges[n+1]``, ``y_edges[n+1]``; s = ix·n + iy."""

    x_edges: np.ndarray
    y_edges: np.ndarray

    @property
    def n(self) -> int:
        return len(self.x_edges) - 1

    @property
    def centres(self) -> np.ndarray:
        """C[s, 2], s = ix·n + iy."""
        cx = 0.5 * (self.x_edges[:-1] + self.x_edges[1:])
        cy = 0.5 * (self.y_edges[:-1] + self.y_edges[1:])
        X, Y = np.meshgrid(cx, cy, indexing="ij")
        return np.stack([X.ravel(), Y.ravel()], axis=1)

    @property
    def cell_size(self) -> tuple[float, float]:
        return (float(self.x_edges[1] - self.x_edges[0]), float(self.y_edges[1] - self.y_edges[0]))

    def cell_of(self, point: Sequence[float]) -> int:
        """Index of the cell nearest to ``point`` (clamped onto the grid)."""
        n = self.n
        ix = int(np.clip(np.searchsorted(self.x_edges, point[0]) - 1, 0, n - 1))
        iy = int(np.clip(np.searchsorted(self.y_edges, point[1]) - 1, 0, n - 1))
        return ix * n + iy


def make_grid(
    mean: np.ndarray, cov: np.ndarray, side: int = GRID_SIDE, sigmas: float = 3.0
) -> Grid:
    """side×side grid centred at ``mean`` spanning mean ± sigmas·σ per axis (cells of side
    2·sigmas·σ/side)."""
    sx, sy = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    t = np.linspace(-1.0, 1.0, side + 1) * sigmas
    return Grid(mean[0] + sx * t, mean[1] + sy * t)


def grid_belief(grid: Grid, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """b[s] ∝ P(cell s) under N(mean, cov), normalised over the grid."""
    P = rectangle_probabilities(mean, cov, grid.x_edges, grid.y_edges).reshape(-1)
    return P / P.sum()


def displacement_covariance(params: SectorTrackingParams, est: Estimate) -> np.ndarray:
    """Σ_d of the one-step displacement (``params.transition_covariance``)."""
    dt = params.dt
    if params.transition_covariance == "speed":
        return (params.target_speed * dt) ** 2 * np.eye(2)
    _, Q = cv_matrices(dt, params.accel_sigma)
    return dt**2 * est.velocity_cov + Q[:2, :2]


def grid_transition(grid: Grid, velocity: np.ndarray, cov_d: np.ndarray, dt: float) -> np.ndarray:
    """M[s, s'] = P(c_s + d ∈ cell s' | on the grid), d ~ N(v̂ dt, Σ_d) (module docstring)."""
    C = grid.centres
    means = C + np.asarray(velocity, dtype=float) * dt  # [S, 2]
    M = rectangle_probabilities(means, cov_d, grid.x_edges, grid.y_edges).reshape(len(C), -1)
    mass = M.sum(axis=1)
    out = np.zeros_like(M)
    ok = mass > 1e-12
    out[ok] = M[ok] / mass[ok, None]
    for s in np.flatnonzero(~ok):
        out[s, grid.cell_of(means[s])] = 1.0
    return out


# ---------------------------------------------------------------------------------------------
# The finite ρDec-POMDP
# ---------------------------------------------------------------------------------------------
def fast_entropy(base: float = 2.0) -> Uncertainty:
    """H(b) = −Σ_s b(s) log_base b(s) (0 log 0 = 0): the same function as
    :func:`rhodec_mav.model.shannon_entropy` (and the same name), with one masked log and one
    contraction instead of two full-size ``where`` copies — the planner's MPOMDP bound evaluates
    it on ~10⁶ beliefs per solve."""
    ref = shannon_entropy(base)
    inv_log = 1.0 / math.log(base)

    def entropy(beliefs: np.ndarray) -> np.ndarray:
        L = np.zeros_like(beliefs)
        np.log(beliefs, out=L, where=beliefs > 0.0)
        return -np.einsum("...s,...s->...", beliefs, L) * inv_log

    return Uncertainty(ref.name, entropy, entropy_base=float(base))


def _uncertainty(name: str, base: float) -> Uncertainty:
    return fast_entropy(base) if name == "entropy" else uncertainty_by_name(name, base)


@dataclass(frozen=True, eq=False)
class SectorModel:
    """The finite model for one planning step with the geometry it was built from.

    ``inside[k, j, s]``: cell s's centre is in sector j of observer k. ``fractions[k, a1, a2]``:
    f_k. ``detect[k, a1, a2, s]`` = P(z^k = detected | s, a).
    """

    model: RhoDecPOMDP
    grid: Grid
    fans: tuple[tuple[Sector, ...], ...]
    inside: np.ndarray
    fractions: np.ndarray
    detect: np.ndarray
    anchor: np.ndarray = field(default_factory=lambda: np.zeros(2))


def detection_probabilities(params: SectorTrackingParams, inside: np.ndarray,
                            fractions: np.ndarray) -> np.ndarray:
    """D[k, a1, a2, s] = 1 − p_fn,k(a) if inside[k, a^k, s] else p_fp,k(a)."""
    n = params.n_sectors
    S = inside.shape[-1]
    D = np.zeros((2, n, n, S))
    pfn = raised(params.p_false_negative, fractions, params.p_max)  # [k, a1, a2]
    pfp = raised(params.p_false_positive, fractions, params.p_max)
    for k in range(2):
        ins = inside[k][:, None, :] if k == 0 else inside[k][None, :, :]  # broadcast over other
        D[k] = np.where(ins, 1.0 - pfn[k][..., None], pfp[k][..., None])
    return D


def sector_tracking_model(
    params: SectorTrackingParams | None = None,
    estimate: Estimate | None = None,
    anchor: Sequence[float] | None = None,
) -> SectorModel:
    """The finite ρDec-POMDP for the KF ``estimate`` (default: the KF's initial estimate).

    ``anchor`` is the point the middle sectors point at (default: the estimate mean).
    """
    params = params or SectorTrackingParams()
    est = estimate or initial_estimate(params)
    mu = est.position
    anchor_pt = np.asarray(mu if anchor is None else anchor, dtype=float)
    grid = make_grid(mu, grid_covariance(params, est), params.grid_side, params.grid_sigmas)
    b0 = grid_belief(grid, mu, est.position_cov)
    M = grid_transition(grid, est.velocity, displacement_covariance(params, est), params.dt)
    fans = tuple(tuple(sector_fan(params, k, anchor_pt)) for k in range(2))
    C = grid.centres
    inside = np.array([[sec.contains(C) for sec in fans[k]] for k in range(2)])  # [k, j, s]
    F = overlap_fractions(fans)
    D = detection_probabilities(params, inside, F)  # [k, a1, a2, s]
    n, S = params.n_sectors, grid.n**2
    A = n * n
    # O[a, s', z] = O1[a, s', z1]·O2[a, s', z2] with a = a1·n + a2, z = z1·2 + z2: stored
    # as the two factors (the observers detect independently given s' and a)
    p1 = D[0].reshape(A, S)
    p2 = D[1].reshape(A, S)
    O1 = np.stack([1.0 - p1, p1], axis=-1)  # [a, s', z1]
    O2 = np.stack([1.0 - p2, p2], axis=-1)
    T = np.broadcast_to(M, (A, S, S))
    names = tuple(f"x{ix}y{iy}" for ix in range(grid.n) for iy in range(grid.n))
    model = RhoDecPOMDP(
        T=T, O=None, O_factors=(O1, O2), R=np.zeros((S, A)), b0=b0, n_actions=(n, n),
        n_observations=(2, 2),
        alpha=params.alpha,
        uncertainty=_uncertainty(params.uncertainty, params.entropy_base),
        objective=Objective.parse(params.objective), name="sector_tracking",
        state_names=names,
        action_names=tuple(tuple(f"a{j + 1}" for j in range(n)) for _ in range(2)),
        observation_names=(OBSERVATION_NAMES, OBSERVATION_NAMES),
    )
    return SectorModel(model, grid, fans, inside, F, D, anchor_pt)


def build_from_mission(params: Mapping[str, object], base: object = None,
                       where: str = "domain") -> RhoDecPOMDP:
    """The mission-file builder (``mission.DOMAIN_BUILDERS["sector_tracking"]``): the model for
    the KF's initial estimate. ``base`` (the mission's directory) is unused."""
    return sector_tracking_model(SectorTrackingParams.from_mapping(params, where)).model

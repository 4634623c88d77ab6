"""The paper's cooperative MAV target-tracking domain (Section V-A; design.md §3).

State s = status · L + l: target location l ∈ {0..L−1} (the paper's l_1..l_L) and status
∈ {0 neutral, 1 hostile}; the status never changes. Each MAV i has actions {0 camera, 1 radar}
and observes a perceived location z_i ∈ {0..L−1}.

* Motion: stay with p_status, else each neighbour with (1 − p)/2. ``ring``: l_0 and l_{L−1} are
  neighbours (the authors' published encoding); ``line``: a blocked move stays in place.
* Sensor of MAV i with mode j at distance d = |l − x_i|: N(l, σ_j(d)²),
  σ_j(d) = σ_{j,0}·2^(d/d_{j,0}), (d_{j,0}, σ_{j,0}) from Table I per status; when two or
  more MAVs use radar, every radar uses the interference row. The density is evaluated at
  the L integer positions and normalised; the MAVs' observations are independent given s'
  and the joint action, so the model stores them per MAV, O_i[a, s', z_i] (``O_factors``;
  the joint O = Π_i O_i is never built unless asked for).
* R(s, a) = Σ_i [a_i = radar]·(−radar_cost − [hostile]·penalty(d_i)), penalty(0) = 1,
  penalty(1) = 0.1, else 0. ρ = R·b − α g(b), α = 1, g = entropy (bits).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np

from rhodec_mav.model import ModelError, Objective, RhoDecPOMDP, uncertainty_by_name

CAMERA, RADAR = 0, 1
ACTION_NAMES = ("camera", "radar")
STATUS_NAMES = ("neutral", "hostile")
#: Largest T plus O (entries) a mission may ask for: bounds memory and build time.
MAX_TENSOR_ENTRIES = 1 << 25

#: Table I: mode → status → (d_{j,0}, σ_{j,0}).
TABLE_I: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "camera": ((0.6, 0.3), (0.7, 0.75)),
    "radar": ((1.0, 0.2), (1.0, 0.45)),
    "radar_interference": ((2.0, 1.0), (1.5, 1.2)),
}


@dataclass(frozen=True)
class MAVTrackingParams:
    """Every parameter of the MAV tracking domain (defaults: the paper's, ring topology).

    ``mav_positions[i]`` is the location index MAV i sits at (distance d = |l − x_i|);
    default: MAV 1 at l_1 and MAV 2 at l_L. ``sensor`` maps mode → (neutral, hostile) rows of
    (d_{j,0}, σ_{j,0}). ``hostile_penalty[d]`` is the extra cost of radar at distance d from a
    hostile target.
    """

    n_locations: int = 4
    p_stay: tuple[float, float] = (0.85, 0.6)
    topology: str = "ring"
    mav_positions: tuple[float, ...] | None = None
    sensor: Mapping[str, tuple[tuple[float, float], tuple[float, float]]] = field(
        default_factory=lambda: dict(TABLE_I)
    )
    radar_cost: float = 0.1
    hostile_penalty: tuple[float, ...] = (1.0, 0.1)
    alpha: float = 1.0
    uncertainty: str = "entropy"
    entropy_base: float = 2.0
    objective: str = "paper"
    p_neutral: float = 0.5
    discount: float = 1.0

    def __post_init__(self) -> None:
        """NaN or ±inf in any parameter (a sensor row included) is a ModelError."""
        for name in ("p_stay", "mav_positions", "sensor", "radar_cost", "hostile_penalty",
                     "alpha", "entropy_base", "p_neutral", "discount"):
            stack = [getattr(self, name)]
            while stack:
                v = stack.pop()
                if isinstance(v, int | float) and not isinstance(v, bool) \
                        and not math.isfinite(v):
                    raise ModelError(f"{name}: {v} is not a finite number")
                if isinstance(v, Mapping):
                    stack.extend(v.values())
                elif isinstance(v, list | tuple):
                    stack.extend(v)

    def positions(self) -> tuple[float, ...]:
        if self.mav_positions is None:
            return (0.0, float(self.n_locations - 1))
        return tuple(float(x) for x in self.mav_positions)

    @classmethod
    def from_mapping(cls, values: Mapping[str, object], where: str = "domain") -> MAVTrackingParams:
        """Build from a mission-file table; unknown keys and wrong types name the key."""
        known = {f.name for f in fields(cls)}
        kwargs: dict[str, object] = {}
        for key, value in values.items():
            if key not in known:
                raise ModelError(
                    f"{where}.{key}: unknown parameter of the MAV tracking domain "
                    f"(known: {', '.join(sorted(known))})"
                )
            kwargs[key] = _coerce(key, value, where)
        return cls(**kwargs)  # type: ignore[arg-type]


def _coerce(key: str, value: object, where: str) -> object:
    def num(x: object) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ModelError(f"{where}.{key}: expected a number, got {x!r}")
        if not math.isfinite(x):
            raise ModelError(f"{where}.{key}: expected a finite number, got {x!r}")
        return float(x)

    if key in ("n_locations",):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ModelError(f"{where}.{key}: expected an integer, got {value!r}")
        return value
    if key in ("topology", "uncertainty", "objective"):
        if not isinstance(value, str):
            raise ModelError(f"{where}.{key}: expected a string, got {value!r}")
        return value
    if key in ("p_stay", "mav_positions", "hostile_penalty"):
        if not isinstance(value, list | tuple):
            raise ModelError(f"{where}.{key}: expected a list of numbers, got {value!r}")
        return tuple(num(x) for x in value)
    if key == "sensor":
        if not isinstance(value, Mapping):
            raise ModelError(f"{where}.{key}: expected a table mode = [[d0, sigma0], [d0, sigma0]]")
        table: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {}
        for mode, rows in value.items():
            try:
                (d0n, s0n), (d0h, s0h) = rows  # type: ignore[misc]
                table[str(mode)] = ((num(d0n), num(s0n)), (num(d0h), num(s0h)))
            except (TypeError, ValueError):
                raise ModelError(
                    f"{where}.{key}.{mode}: expected [[d0, sigma0] neutral, [d0, sigma0] hostile]"
                ) from None
        return table
    return num(value)


def transition_matrix(n_locations: int, p_stay: float, topology: str) -> np.ndarray:
    """M[l, l'] = P(l' | l) for one status: stay p, each neighbour (1 − p)/2."""
    L = n_locations
    M = np.zeros((L, L))
    move = (1.0 - p_stay) / 2.0
    for l in range(L):  # noqa: E741
        M[l, l] += p_stay
        for nb in (l - 1, l + 1):
            if topology == "ring":
                M[l, nb % L] += move
            elif 0 <= nb < L:
                M[l, nb] += move
            else:
                M[l, l] += move
    return M


def sensor_distribution(n_locations: int, location: int, sigma: float) -> np.ndarray:
    """P(z | target at ``location``): N(location, σ²) density at 0..L−1, normalised."""
    z = np.arange(n_locations, dtype=float)
    if not math.isfinite(sigma):  # σ overflowed (huge d / d0): no information
        return np.full(n_locations, 1.0 / n_locations)
    # in log space, shifted by the maximum, so that a tiny σ cannot underflow every entry
    with np.errstate(over="ignore"):
        logd = -0.5 * ((z - location) / sigma) ** 2
    dens = np.exp(logd - logd.max())
    return dens / dens.sum()


def sensor_sigma(sigma0: float, d: float, d0: float) -> float:
    """σ(d) = σ₀·2^(d/d₀) (design.md §3); ``inf`` when it overflows."""
    try:
        return sigma0 * math.pow(2.0, d / d0)
    except OverflowError:
        return math.inf


def mav_tracking_model(params: MAVTrackingParams | None = None, **overrides: object) -> RhoDecPOMDP:
    """The ρDec-POMDP of the MAV domain for ``params`` (keyword overrides allowed)."""
    if params is None:
        params = MAVTrackingParams(**overrides)  # type: ignore[arg-type]
    elif overrides:
        params = MAVTrackingParams(**{**params.__dict__, **overrides})  # type: ignore[arg-type]
    L = params.n_locations
    if L < 2:
        raise ModelError(f"n_locations must be ≥ 2, got {L}")
    if params.topology not in ("ring", "line"):
        raise ModelError(f"topology must be 'ring' or 'line', got {params.topology!r}")
    if len(params.p_stay) != 2 or not all(0.0 <= p <= 1.0 for p in params.p_stay):
        raise ModelError(f"p_stay must be [p_neutral, p_hostile] in [0, 1], got {params.p_stay}")
    for mode in ("camera", "radar", "radar_interference"):
        if mode not in params.sensor:
            raise ModelError(f"sensor table lacks the {mode!r} row")
        for status, (d0, s0) in enumerate(params.sensor[mode]):
            if d0 <= 0 or s0 <= 0:
                raise ModelError(
                    f"sensor.{mode} ({STATUS_NAMES[status]}): d0 and sigma0 must be > 0, "
                    f"got {d0}, {s0}"
                )
    if not 0.0 <= params.p_neutral <= 1.0:
        raise ModelError(f"p_neutral must be in [0, 1], got {params.p_neutral}")
    positions = params.positions()
    n = len(positions)
    if n < 1:
        raise ModelError("mav_positions must name at least one MAV")
    for i, x in enumerate(positions):
        if x != int(x) or not 0 <= x <= L - 1:
            raise ModelError(
                f"mav_positions[{i}] = {x:g}: expected the index of a location, 0..{L - 1}"
            )
    S = 2 * L
    n_actions = (2,) * n
    n_obs = (L,) * n
    A = 2**n
    # the observations are stored per MAV (O_i[a, s', z_i]), the joint O never: T plus the
    # factors are what the limit bounds (the joint model needed A·S·(S + Z))
    if A * S * (S + n * L) > MAX_TENSOR_ENTRIES:
        raise ModelError(f"{n} MAVs and {L} locations need |A|·|S|·(|S| + Σ_i |Z_i|) = "
                         f"{A * S * (S + n * L):.3g} probabilities, more than "
                         f"{MAX_TENSOR_ENTRIES}")

    T1 = np.zeros((S, S))
    for status in (0, 1):
        blk = slice(status * L, (status + 1) * L)
        T1[blk, blk] = transition_matrix(L, params.p_stay[status], params.topology)
    T = np.broadcast_to(T1, (A, S, S)).copy()

    factors = [np.zeros((A, S, L)) for _ in range(n)]
    R = np.zeros((S, A))
    cache: dict[tuple[str, int, int, int], np.ndarray] = {}
    for a in range(A):
        acts = np.unravel_index(a, n_actions)
        n_radar = int(sum(1 for x in acts if x == RADAR))
        for s in range(S):
            status, loc = divmod(s, L)
            for i, act in enumerate(acts):
                mode = (
                    "camera"
                    if act == CAMERA
                    else ("radar_interference" if n_radar >= 2 else "radar")
                )
                key = (mode, status, loc, i)
                d = abs(loc - positions[i])
                if key not in cache:
                    d0, s0 = params.sensor[mode][status]
                    cache[key] = sensor_distribution(L, loc, sensor_sigma(s0, d, d0))
                factors[i][a, s] = cache[key]
                if act == RADAR:
                    R[s, a] -= params.radar_cost
                    if status == 1:
                        di = int(round(d))
                        if abs(d - di) < 1e-9 and di < len(params.hostile_penalty):
                            R[s, a] -= params.hostile_penalty[di]
    b0 = uniform_location_belief(L, params.p_neutral)
    locs = [f"l{k + 1}" for k in range(L)]
    return RhoDecPOMDP(
        T=T,
        O=None,
        O_factors=tuple(factors),
        R=R,
        b0=b0,
        n_actions=n_actions,
        n_observations=n_obs,
        discount=params.discount,
        alpha=params.alpha,
        uncertainty=uncertainty_by_name(params.uncertainty, params.entropy_base),
        objective=Objective.parse(params.objective),
        name=f"mav_tracking({n} MAVs, {L} locations, {params.topology})",
        state_names=tuple(f"{loc}-{st}" for st in STATUS_NAMES for loc in locs),
        action_names=(ACTION_NAMES,) * n,
        observation_names=(tuple(locs),) * n,
    )


def spread_positions(n_mavs: int, n_locations: int = 4) -> tuple[float, ...]:
    """MAVs spread evenly along the line of locations, each at the nearest location
    (3 MAVs on 4 locations: l1, l3, l4; 4 MAVs: l1..l4) — for the 3- and 4-MAV variants."""
    if n_mavs == 1:
        return (0.0,)
    return tuple(float(math.floor(i * (n_locations - 1) / (n_mavs - 1) + 0.5))
                 for i in range(n_mavs))


def uniform_location_belief(n_locations: int, p_neutral: float) -> np.ndarray:
    """b0 uniform over location with P(neutral) = p_neutral (the paper's Fig. 2 sweep)."""
    L = n_locations
    return np.concatenate([np.full(L, p_neutral / L), np.full(L, (1.0 - p_neutral) / L)])

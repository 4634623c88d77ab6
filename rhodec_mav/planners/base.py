"""The planner interface: ``solve(planner, model, horizon, b0) -> Solution``.

A planner is any object with ``name`` and ``solve(model, horizon, b0) -> Solution``; the
solution carries the joint policy, its exact value V(π) under ``model.objective``, an upper
bound on the optimal value (equal to the value when the planner is exact and finished) and
statistics.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rhodec_mav.model import ModelError, RhoDecPOMDP, belief_from
from rhodec_mav.policy import JointPolicy


class PlannerError(RuntimeError):
    """A planner cannot answer (problem too large for it, bad settings)."""


@dataclass(frozen=True)
class Solution:
    """A planner's answer. ``upper_bound − value`` is the optimality gap (0 when optimal)."""

    policy: JointPolicy
    value: float
    upper_bound: float
    stats: dict[str, float | int | str] = field(default_factory=dict)
    objective: str = "paper"
    planner: str = ""
    horizon: int = 0

    @property
    def gap(self) -> float:
        return self.upper_bound - self.value

    @property
    def optimal(self) -> bool:
        return self.gap <= 1e-9 * max(1.0, abs(self.value))

    def to_dict(self, model: RhoDecPOMDP | None = None) -> dict[str, object]:
        return {
            "value": self.value,
            "upper_bound": self.upper_bound,
            "gap": self.gap,
            "optimal": self.optimal,
            "objective": self.objective,
            "planner": self.planner,
            "horizon": self.horizon,
            "stats": dict(self.stats),
            "policy": self.policy.to_dict(model),
        }


class Planner(Protocol):
    name: str

    def solve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, deadline: float | None = None
    ) -> Solution: ...


def check_horizon(horizon: int) -> int:
    if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
        raise PlannerError(f"horizon must be an integer ≥ 1, got {horizon!r}")
    return int(horizon)


#: Most decision-rule entries Σ_{t<h} |Z_i|^t one local policy may have (the runtime's policy
#: packets carry at most this many too).
MAX_POLICY_ENTRIES = 1 << 20
#: Most joint observation histories Π_i |Z_i|^(h−1) of the last stage (exact evaluation
#: enumerates them).
MAX_JOINT_HISTORIES = 1 << 24


def check_size(model: RhoDecPOMDP, horizon: int, joint: bool = True) -> None:
    """Refuse, at once and in one line, a horizon whose policies cannot be represented
    (and, with ``joint``, whose joint histories exact evaluation cannot enumerate).

    Works in logarithms first, so that a horizon of 10⁹ costs no more than one of 10."""
    for i, z in enumerate(model.n_observations):
        # Σ_{t<h} z^t ≥ z^(h−1); for z = 1 it is h
        log_entries = math.log2(horizon) if z == 1 else (horizon - 1) * math.log2(z)
        if log_entries > math.log2(MAX_POLICY_ENTRIES) + 1:
            raise PlannerError(
                f"horizon {horizon} is too large for this model: agent {i + 1}'s local policy "
                f"would have about 2^{log_entries:.0f} decision-rule entries (|Z| = {z}); at "
                f"most {MAX_POLICY_ENTRIES} are supported")
        entries = horizon if z == 1 else (z**horizon - 1) // (z - 1)
        if entries > MAX_POLICY_ENTRIES:
            raise PlannerError(
                f"horizon {horizon} is too large for this model: agent {i + 1}'s local policy "
                f"would have {entries} decision-rule entries (|Z| = {z}); at most "
                f"{MAX_POLICY_ENTRIES} are supported")
    log_joint = (horizon - 1) * sum(math.log2(z) for z in model.n_observations)
    if joint and log_joint > math.log2(MAX_JOINT_HISTORIES) + 1e-9:
        raise PlannerError(
            f"horizon {horizon} is too large for this model: about 2^{log_joint:.0f} joint "
            f"observation histories at the last stage, at most {MAX_JOINT_HISTORIES} are "
            f"supported")


def solve(
    planner: Planner,
    model: RhoDecPOMDP,
    horizon: int,
    b0: np.ndarray | None = None,
    deadline: float | None = None,
) -> Solution:
    """Plan for ``horizon`` steps from ``b0`` (the model's own b0 by default).

    With ``deadline`` (seconds) an anytime planner returns by then with the best policy found,
    its exact value and an upper bound on the optimum (``Solution.gap`` tells how far off).
    """
    if deadline is not None and not deadline > 0:
        raise PlannerError(f"deadline must be a positive number of seconds, got {deadline!r}")
    horizon = check_horizon(horizon)
    # a planner that never enumerates joint histories (``enumerates_joint_histories =
    # False``: it values big problems by Monte Carlo) is not held to their limit
    check_size(model, horizon, getattr(planner, "enumerates_joint_histories", True))
    if b0 is None:
        b = model.b0
    else:
        try:
            b = belief_from(b0, model.n_states, "initial belief")
        except ModelError as exc:
            raise PlannerError(str(exc)) from None
    start = time.perf_counter()
    sol = planner.solve(model, horizon, b, deadline=deadline)
    sol.stats.setdefault("seconds", time.perf_counter() - start)
    return sol

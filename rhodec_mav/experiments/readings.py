"""Readings of the paper's Table II protocol (issue #19): what the world draws, what the planner
plans from, and what the episode is scored with.

The paper states its experiment in one paragraph; the parts it leaves open are made explicit
here as the fields of :class:`Reading`, each an option of ``rhodec-gcs experiment table2``.
The default reading (every field at its default) is the protocol of docs/reproduction.md.

* ``world_status`` — the target status of the world per episode, independent of the
  planner's b0 (which stays the mission's, P(neutral) = ½):

  - ``sampled``: s_0 ~ b0 (about half the episodes hostile);
  - ``hostile`` / ``neutral``: s_0 ~ b0(· | status), i.e. b0 restricted to that status and
    renormalised (location still uniform).

* ``plan_from`` — the belief each re-plan at a communication step t starts from
  (the MAV layout s = status·L + l, b_t(σ, l) the shared joint belief):

  - ``shared``:   b_t itself (the paper's "policy computed from the joint belief");
  - ``b0``:       b0, every period (a planner that never uses the shared data);
  - ``location``: b0(σ) · Σ_σ' b_t(σ', l) — the location marginal with the status prior
    (a planner that tracks the location only);
  - ``status``:   P_t(σ) · b0(l | σ) — the status posterior with the prior location.

* ``plan_objective`` — the objective of each h-step solve (default: the model's, which is
  also the score's): ``paper`` Σ_{t<h} ρ(b_t, a_t), ``final`` Σ_{t<h} R − α g(b_h),
  ``each_step_and_final`` ``paper`` − α g(b_h).
* ``horizon_mode`` — ``constant``: every solve has horizon h; ``shrinking``: the solve at
  step t has horizon min(h, T − t), so no plan looks past the episode's last decision.
* ``score`` — the episode total's reward term: ``belief`` Σ_t Σ_s R(s, a_t) b_t(s) (the
  ρ-POMDP reward of the belief), ``state`` Σ_t R(s_t, a_t) of the true state; the
  uncertainty term −α Σ_t g(b_t) (and the final term of the objective) is the same.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rhodec_mav.experiments.simulate import PeriodicPlanner, PlanRecord
from rhodec_mav.model import ModelError, Objective, RhoDecPOMDP

WORLD_STATUSES = ("sampled", "hostile", "neutral")
PLAN_FROM = ("shared", "b0", "location", "status")
HORIZON_MODES = ("constant", "shrinking")
SCORES = ("belief", "state")


@dataclass(frozen=True)
class Reading:
    """One reading of the Table II protocol (module docstring). Parameters: ``world_status``,
    ``plan_from``, ``plan_objective`` (None: the model's), ``horizon_mode``, ``score``."""

    world_status: str = "sampled"
    plan_from: str = "shared"
    plan_objective: str | None = None
    horizon_mode: str = "constant"
    score: str = "belief"

    def __post_init__(self) -> None:
        for name, value, allowed in (
            ("world_status", self.world_status, WORLD_STATUSES),
            ("plan_from", self.plan_from, PLAN_FROM),
            ("horizon_mode", self.horizon_mode, HORIZON_MODES),
            ("score", self.score, SCORES),
        ):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")
        if self.plan_objective is not None:
            Objective.parse(self.plan_objective)

    @property
    def is_default_protocol(self) -> bool:
        """True if only ``world_status`` may differ from the default reading."""
        return (self.plan_from, self.plan_objective, self.horizon_mode, self.score) == (
            "shared", None, "constant", "belief")

    def label(self) -> str:
        """``world hostile, plan from b0, …`` — the fields that differ from the defaults."""
        parts = [f"world {self.world_status}"]
        if self.plan_from != "shared":
            parts.append(f"plan from {self.plan_from}")
        if self.plan_objective is not None:
            parts.append(f"plan objective {self.plan_objective}")
        if self.horizon_mode != "constant":
            parts.append(f"horizon {self.horizon_mode}")
        if self.score != "belief":
            parts.append("score R(s_t, a_t)")
        return ", ".join(parts)


def _layout(model: RhoDecPOMDP) -> int:
    """L of the MAV layout s = status·L + l (|S| = 2L), else a ModelError."""
    names = model.state_names or ()
    S = model.n_states
    if S % 2 or len(names) != S or not all(n.endswith(("-neutral", "-hostile")) for n in names):
        raise ModelError(f"{model.name}: this reading needs the MAV tracking states l-status")
    return S // 2


def world_initial_distribution(model: RhoDecPOMDP, world_status: str) -> np.ndarray | None:
    """The distribution of s_0 for ``world_status`` (None: b0 itself, ``sampled``)."""
    if world_status == "sampled":
        return None
    names = model.state_names or ()
    _layout(model)
    mask = np.array([n.endswith("-" + world_status) for n in names])
    w = np.where(mask, np.asarray(model.b0, dtype=float), 0.0)
    if w.sum() <= 0.0:
        raise ModelError(f"b0 gives the {world_status} status probability 0")
    return w / w.sum()


def planning_belief(model: RhoDecPOMDP, plan_from: str, belief: np.ndarray) -> np.ndarray:
    """The belief a re-plan starts from under ``plan_from`` (module docstring)."""
    if plan_from == "shared":
        return belief
    b0 = np.asarray(model.b0, dtype=float)
    if plan_from == "b0":
        return b0.copy()
    L = _layout(model)
    B, P = np.asarray(belief, dtype=float).reshape(2, L), b0.reshape(2, L)
    prior_status = P.sum(axis=1)
    if plan_from == "location":
        out = np.outer(prior_status, B.sum(axis=0))
    else:  # status
        cond = P / np.where(prior_status[:, None] > 0, prior_status[:, None], 1.0)
        out = B.sum(axis=1)[:, None] * cond
    return (out / out.sum()).reshape(-1)


class ReadingPlanner(PeriodicPlanner):
    """:class:`PeriodicPlanner` under a :class:`Reading`: each solve starts from
    :func:`planning_belief`, with ``plan_objective`` and the horizon min(h, T − t) if
    ``horizon_mode`` is ``shrinking``. With the default reading it is PeriodicPlanner."""

    def __init__(
        self,
        planner_factory: Callable[[], Any],
        horizon: int,
        period: int,
        reading: Reading,
        steps: int,
        name: str | None = None,
    ) -> None:
        super().__init__(planner_factory, horizon, period, name)
        self.reading = reading
        self.steps = int(steps)
        self._scoring_model: RhoDecPOMDP | None = None

    def start(self, model: RhoDecPOMDP, seed: int) -> None:
        super().start(model, seed)
        self._scoring_model = model
        if self.reading.plan_objective is not None:
            self._model = model.replace(objective=Objective.parse(self.reading.plan_objective))

    def communicate(self, step: int, belief: np.ndarray) -> PlanRecord:
        assert self._model is not None, "start() first"
        h = self.horizon
        if self.reading.horizon_mode == "shrinking":
            h = max(1, min(h, self.steps - step))
        b = planning_belief(self._model, self.reading.plan_from, belief)
        return self._plan(step, h, b, {"horizon": h})

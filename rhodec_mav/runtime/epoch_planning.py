"""Planning one epoch at the ground station: the solve from the period's belief, the mission's
fallback policy when the planner fails, and the policy packets that carry it (design.md §5).

Epoch e is the joint policy that starts at step e·c. It is solved with the mission's planner
and horizon h on the provider's model M_e from the planning belief b_{e·c}, under the solve
deadline (none for epoch 0, which is planned before any agent waits for it). If the planner
raises, the epoch's policy is the mission's ``fallback`` rule over h steps (``first_action``:
every agent's camera; else the named heuristic from step e·c), valued exactly from b_{e·c}.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rhodec_mav.planners.base import Solution
from rhodec_mav.policy import JointPolicy
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.model_provider import ModelProvider
from rhodec_mav.runtime.settings import RuntimeSettings, camera_actions


@dataclass(frozen=True)
class PlannedEpoch:
    """An epoch solved but not yet published: its planning belief, the solution and the figures
    of its ``policy`` record (start step, value, bound, solve seconds, reason, missing agents,
    planner stats, ``ready_at`` = when its period's histories were in)."""

    epoch: int
    belief: np.ndarray
    solution: Solution
    record: dict[str, Any]


def solve_epoch(settings: RuntimeSettings, provider: ModelProvider, epoch: int,
                belief: np.ndarray) -> tuple[Solution, Exception | None]:
    """(solution, None), or (the fallback solution, the planner's exception) if it failed.

    Parameters
    ----------
    settings : the run's settings (planner, horizon, fallback, solve deadline, c)
    provider : gives M_epoch
    epoch : e
    belief : b_{e·c} over M_e's states
    """
    from rhodec_mav.planners import solve

    deadline = None if epoch == 0 else settings.solve_deadline
    try:
        return solve(settings.mission.planner(), provider.model(epoch), settings.mission.horizon,
                     belief, deadline=deadline), None
    except Exception as exc:  # noqa: BLE001 - the service must go on: plan the fallback
        return fallback_solution(settings, epoch, belief, exc), exc


def fallback_solution(settings: RuntimeSettings, epoch: int, belief: np.ndarray,
                      exc: Exception) -> Solution:
    """The mission's fallback rule as epoch ``epoch``'s policy (module docstring)."""
    from rhodec_mav.planners.baselines import heuristic_policy
    from rhodec_mav.policy import constant_policy, evaluate

    model = settings.model
    h = settings.mission.horizon
    name = settings.mission.fallback
    if name == "first_action":
        pol = constant_policy(model, h, camera_actions(model))
    else:
        pol = heuristic_policy(model, name, h, epoch * settings.c)
    value = float(evaluate(model, pol, belief))
    return Solution(pol, value, float("inf"), {"error": str(exc), "fallback": name},
                    model.objective.value, "fallback", h)


def policy_packets(settings: RuntimeSettings, provider: ModelProvider, epoch: int,
                   start_step: int, policy: JointPolicy, value: float,
                   next_seq: Callable[[], int]) -> dict[int, bytes]:
    """Agent id → the encoded :class:`.messages.PolicyPacket` of its local policy in ``policy``
    (epoch, start step, decision rules, value, the provider's extra fields), with sequence
    numbers from ``next_seq``."""
    out: dict[int, bytes] = {}
    for i, lp in enumerate(policy.local):
        pkt = msg.PolicyPacket(
            settings.name, i + 1, next_seq(), epoch, start_step, lp.n_observations,
            tuple(tuple(int(x) for x in r) for r in lp.rules), float(value), time.time(),
            **provider.policy_fields(epoch, i + 1))
        out[i + 1] = msg.encode(pkt)
    return out

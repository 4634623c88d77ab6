"""Planning one epoch at the ground station: the solve from the period's belief, the mission's
fallback policy when the planner fails, and the policy packets that carry it (design.md §5).

Epoch e is the joint policy that starts at step e·c. It is solved with the mission's planner
and horizon h on the provider's model M_e from the planning belief b_{e·c}, under the solve
deadline (none for epoch 0, which is planned before any agent waits for it). If the planner
raises, the epoch's policy is the mission's ``fallback`` rule (``first_action``: every agent's
camera; else the named heuristic from step e·c), valued exactly from b_{e·c}.

**Continuation stages** (``runtime.continue_policy``, default on; docs/runtime.md "Late
policy"). The policy is published with H = :func:`planned_horizon` ≥ h stages so that an agent
whose next policy is late keeps acting on this one. Stages 0..h−1 are the solve above
(unchanged: with no packet lost only stages 0..c−1 are ever used, so the run equals the
in-process simulator). Stages h..H−1 are planned in blocks of at most h stages: block m+1
is the mission's planner, horizon min(h, H − h_m), solved from the *predicted* belief

    b̄_{m+1}(s) = Σ_{θ} p(θ, s)       (every history of block m summed out,
                                      :func:`.joint_belief.period_belief` with all missing)

and its rule at stage j maps the last j observations (those since the block started):
δ_{h_m + j}(z_{1:h_m+j}) = δ'_j(z_{h_m+1:h_m+j}). That is the policy the ground station
would send for that step if it heard nothing in between — what the agent may assume when it
hears nothing. A block is planned only while the solve deadline leaves time; otherwise the
policy keeps the stages it has (≥ h).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import Solution
from rhodec_mav.policy import JointPolicy, LocalPolicy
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


#: Largest decision-rule table per agent (Σ_j |Z_i|^j) of a policy with continuation stages;
#: :func:`planned_horizon` shortens H until it fits.
MAX_CONTINUATION_ENTRIES = 1 << 14
#: Largest number of joint observation histories summed over for a predicted belief.
MAX_PREDICTION_HISTORIES = 1 << 16


def planned_horizon(settings: RuntimeSettings) -> int:
    """H, the stages of every published policy (module docstring).

    ``runtime.continue_policy`` false: H = h (each policy covers exactly its horizon).
    Else ``runtime.plan_horizon`` if > 0, otherwise max(h, 2c) — one lost update covered —
    shortened (not below h) until every agent's rules have at most
    :data:`MAX_CONTINUATION_ENTRIES` entries.
    """
    h, c = settings.mission.horizon, settings.c
    rt = settings.mission.runtime
    if not rt.get("continue_policy", True):
        return h
    want = int(rt.get("plan_horizon", 0)) or max(h, 2 * c)  # type: ignore[call-overload]
    n_obs = max(settings.model.n_observations)
    H = max(h, want)
    while H > h and sum(n_obs**j for j in range(H)) > MAX_CONTINUATION_ENTRIES:
        H -= 1
    return H


def continue_policy(model: RhoDecPOMDP, first: JointPolicy, belief: np.ndarray,
                    horizon: int, block: Callable[[np.ndarray, int], JointPolicy]
                    ) -> JointPolicy:
    """``first`` (solved from ``belief``) extended to ``horizon`` stages with continuation
    blocks (module docstring). ``block(b, k)`` plans k stages from b; it may raise
    :class:`TimeoutError` (no time left), and then the policy keeps the stages it has.

    Parameters
    ----------
    model : the epoch's model
    first : stages 0..h_0−1
    belief : the belief ``first`` is planned from
    horizon : H ≥ first.horizon
    block : the planner of one block
    """
    rules = [list(lp.rules) for lp in first.local]
    last, b = first, np.asarray(belief, dtype=float)
    done = first.horizon
    while done < horizon:
        L = last.horizon
        if int(np.prod([float(z)**L for z in model.n_observations])) > MAX_PREDICTION_HISTORIES:
            break
        try:
            b = predicted_belief(model, b, last)
            nxt = block(b, min(first.horizon, horizon - done))
        except TimeoutError:
            break
        for i, lp in enumerate(nxt.local):
            z = model.n_observations[i]
            rules[i] += [np.tile(r, z**done) for r in lp.rules]
        done += nxt.horizon
        last = nxt
    return JointPolicy(tuple(LocalPolicy(tuple(r), model.n_observations[i])
                             for i, r in enumerate(rules)))


def predicted_belief(model: RhoDecPOMDP, belief: np.ndarray, policy: JointPolicy) -> np.ndarray:
    """b̄_L(s) = Σ_θ p(θ, s): the state distribution after the L = ``policy.horizon`` stages of
    ``policy`` from ``belief``, every joint observation history summed out (the
    :func:`.joint_belief.period_belief` of a period with every history missing, vectorised
    over the histories).

    p_0[s] = b(s); p_{j+1}[θ, z, s'] = Σ_s p_j[θ, s] TO[a_j(θ), s, z, s'] with a_j(θ) the joint
    action of the rules at stage j; the history axes of stage L − 1 are summed at the end.
    """
    n, S = model.n_agents, model.n_states
    Zs = tuple(model.n_observations)
    kernel = model.TO.reshape(model.n_joint_actions, S, *Zs, S)
    p = np.asarray(belief, dtype=float).reshape((1,) * n + (S,))
    for j in range(policy.horizon):
        acts = [lp.rules[j].reshape([-1 if k == i else 1 for k in range(n)])
                for i, lp in enumerate(policy.local)]
        joint = np.zeros(p.shape[:n], dtype=np.int64)
        for i, a in enumerate(acts):  # the model's joint-action index: agent 0 most significant
            joint = joint * model.n_actions[i] + a
        # q[θ, z_1..z_n, s'] = Σ_s p[θ, s] K[a(θ), s, z, s']
        zs = "abcdefghijklmnopqr"[:n]
        q = np.einsum(f"...s,...s{zs}t->...{zs}t", p, kernel[joint])
        if j == policy.horizon - 1:
            return q.reshape(-1, S).sum(axis=0) / q.sum()
        # interleave (θ_1, z_1, …, θ_n, z_n, s') and merge each pair into θ_i·|Z_i| + z_i
        order = [ax for i in range(n) for ax in (i, n + i)] + [2 * n]
        p = q.transpose(order).reshape(*(p.shape[i] * Zs[i] for i in range(n)), S)
    return np.asarray(belief, dtype=float)


def solve_epoch(settings: RuntimeSettings, provider: ModelProvider, epoch: int,
                belief: np.ndarray) -> tuple[Solution, Exception | None]:
    """(solution, None), or (the fallback solution, the planner's exception) if it failed.
    The solution's policy has :func:`planned_horizon` stages when the deadline allows (module
    docstring); its value and bound are those of the first h stages.

    Parameters
    ----------
    settings : the run's settings (planner, horizon, fallback, solve deadline, c)
    provider : gives M_epoch
    epoch : e
    belief : b_{e·c} over M_e's states
    """
    from rhodec_mav.planners import solve

    deadline = None if epoch == 0 else settings.solve_deadline
    model = provider.model(epoch)
    t0 = time.monotonic()
    try:
        sol = solve(settings.mission.planner(), model, settings.mission.horizon, belief,
                    deadline=deadline)
    except Exception as exc:  # noqa: BLE001 - the service must go on: plan the fallback
        return fallback_solution(settings, epoch, belief, exc), exc
    H = planned_horizon(settings)
    if H <= sol.policy.horizon or not sol.optimal and deadline is not None:
        return sol, None

    def block(b: np.ndarray, k: int) -> JointPolicy:
        left = None if deadline is None else deadline - (time.monotonic() - t0)
        if left is not None and left <= 0.1 * deadline:
            raise TimeoutError
        part = solve(settings.mission.planner(), model, k, b, deadline=left)
        if left is not None and not part.optimal:
            raise TimeoutError  # cut by the deadline: keep the stages we have
        return part.policy

    try:
        pol = continue_policy(model, sol.policy, belief, H, block)
    except Exception:  # noqa: BLE001 - a continuation is optional: keep the solved stages
        return sol, None
    return dataclasses.replace(sol, policy=pol, stats={**sol.stats, "continuation_stages":
                                                       pol.horizon - sol.policy.horizon}), None


def fallback_solution(settings: RuntimeSettings, epoch: int, belief: np.ndarray,
                      exc: Exception) -> Solution:
    """The mission's fallback rule as epoch ``epoch``'s policy over H stages (module
    docstring), valued over them."""
    from rhodec_mav.planners.baselines import heuristic_policy
    from rhodec_mav.policy import constant_policy, evaluate

    model = settings.model
    h = planned_horizon(settings)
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

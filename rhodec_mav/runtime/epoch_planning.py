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
in-process simulator). Stages h..H−1 (the *tail*) are planned in blocks of at most h stages:
each block is the mission's planner, horizon min(h, stages left), solved from the *predicted*
belief

    b̄_{m+1}(s) = Σ_{θ} p(θ, s)       (every history of block m summed out,
                                      :func:`.joint_belief.period_belief` with all missing)

of the stages before it (the first block: after the solved stages), and its rule at stage j
maps the last j observations (those since the block started): δ_{h_m + j}(z_{1:h_m+j}) =
δ'_j(z_{h_m+1:h_m+j}). That is the policy the ground station would send for those steps if it
heard nothing in between — what the agent may assume when it hears nothing. So that the tail
costs nothing on the history-in → policy-out path, epoch e+1's tail is planned right after
epoch e is published (:func:`next_tail`), from the belief predicted at step (e+1)c + h with
epoch e's policy from b_{e·c} (one period more in the dark than the ideal b_{(e+1)c}, which is
not known yet), within half the time to the next epoch (c/2 step periods, or half the time
between the last two epochs if that was longer) — when that is not enough (a loaded machine,
or step period 0) epoch e+1 reuses epoch e's tail
(:func:`tail_of`). Epoch 0, and an epoch with neither (a restart), plan the tail from their own
solve. A block is planned only while the solve deadline leaves time; otherwise the policy
keeps the stages it has (≥ h).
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
from rhodec_mav.runtime.class_belief import PredictionTooLarge, class_mass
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
#: Monte-Carlo episodes of a fallback policy's value where exact valuation does not fit.
FALLBACK_EPISODES = 64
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


def plan_tail(model: RhoDecPOMDP, belief: np.ndarray, length: int, h: int,
              block: Callable[[np.ndarray, int], JointPolicy]) -> JointPolicy | None:
    """``length`` continuation stages from ``belief``, in blocks of at most h (module
    docstring), as one joint policy whose rules are indexed by the observations since the tail
    began; None if not even one block could be planned. ``block(b, k)`` plans k stages from
    b; it may raise :class:`TimeoutError` (no time left), and the tail keeps the blocks it has.
    """
    out: JointPolicy | None = None
    b = np.asarray(belief, dtype=float)
    last: JointPolicy | None = None
    while (out.horizon if out is not None else 0) < length:
        done = out.horizon if out is not None else 0
        try:
            if last is not None:
                L = last.horizon
                if model.joint_kernel_pays and np.prod(
                        [float(z)**L for z in model.n_observations]) > MAX_PREDICTION_HISTORIES:
                    break
                b = predicted_belief(model, b, last)
            nxt = block(b, min(h, length - done))
        except (TimeoutError, PredictionTooLarge):
            break
        out = nxt if out is None else append_tail(out, nxt)
        last = nxt
    return out


def append_tail(first: JointPolicy, tail: JointPolicy) -> JointPolicy:
    """``first`` followed by ``tail``: stage first.horizon + j is tail's rule j on the last j
    observations, rules[H₀ + j][h] = tail.rules[j][h mod |Z|^j] = tile(tail.rules[j],
    |Z|^{H₀})."""
    H0 = first.horizon
    return JointPolicy(tuple(
        LocalPolicy((*f.rules, *(np.tile(r, f.n_observations**H0) for r in t.rules)),
                    f.n_observations)
        for f, t in zip(first.local, tail.local, strict=True)))


def continue_policy(model: RhoDecPOMDP, first: JointPolicy, belief: np.ndarray,
                    horizon: int, block: Callable[[np.ndarray, int], JointPolicy]
                    ) -> JointPolicy:
    """``first`` (solved from ``belief``) extended to ``horizon`` stages: the tail
    (:func:`plan_tail`, blocks of ``first.horizon``) planned from the predicted belief after
    ``first`` (module docstring); ``first`` itself when no block could be planned."""
    if first.horizon >= horizon:
        return first
    b = predicted_belief(model, belief, first)
    tail = plan_tail(model, b, horizon - first.horizon, first.horizon, block)
    return first if tail is None else append_tail(first, tail)


def tail_of(policy: JointPolicy, h: int) -> JointPolicy | None:
    """The tail (stages h..H−1, rules on the observations since stage h) of a policy built by
    :func:`append_tail`; None if it has no stage past h."""
    if policy.horizon <= h:
        return None
    return JointPolicy(tuple(
        LocalPolicy(tuple(np.asarray(lp.rules[h + j])[:lp.n_observations**j]
                          for j in range(policy.horizon - h)), lp.n_observations)
        for lp in policy.local))


def next_tail(settings: RuntimeSettings, model: RhoDecPOMDP, policy: JointPolicy,
              belief: np.ndarray, budget: float | None = None) -> JointPolicy | None:
    """Epoch e+1's continuation stages, planned right after epoch e is published (off the
    history-in → policy-out path; module docstring): the tail of H − h stages from the
    predicted belief at step (e+1)c + h — epoch e's ``policy`` from ``belief`` = b_{e·c},
    c + h stages, every history summed out (block by block: each block's rules depend only on
    its own observations, so the prediction of one block starts from the last one's). None
    when H = h, when epoch e's policy is shorter than c + h, when the planner fails or when
    ``budget`` (seconds, besides the solve deadline) is not enough for every block."""
    h, c = settings.mission.horizon, settings.c
    H = planned_horizon(settings)
    if H <= h or policy.horizon < c + h:
        return None
    deadline = settings.solve_deadline
    if budget is not None:
        if not budget > 0:
            return None
        deadline = budget if deadline is None else min(deadline, budget)
    t0 = time.monotonic()

    def block(b: np.ndarray, k: int) -> JointPolicy:
        return _block(settings, model, b, k, deadline, t0)

    try:
        b = np.asarray(belief, dtype=float)
        for start in range(0, c + h, h):  # the blocks of epoch e's policy, each on its own
            n = min(h, c + h - start)     # observations (the tail's are tiled)
            seg = JointPolicy(tuple(
                LocalPolicy(tuple(np.asarray(lp.rules[start + j])[:lp.n_observations**j]
                                  for j in range(n)), lp.n_observations)
                for lp in policy.local))
            if model.joint_kernel_pays and np.prod(
                    [float(z)**n for z in model.n_observations]) > MAX_PREDICTION_HISTORIES:
                return None
            b = predicted_belief(model, b, seg)
        return plan_tail(model, b, H - h, h, block)
    except Exception:  # noqa: BLE001 - a continuation is optional
        return None


def tail_ahead(settings: RuntimeSettings, model: RhoDecPOMDP, epoch: int, policy: JointPolicy,
               belief: np.ndarray, *, slowest: int, interval: float
               ) -> tuple[int, JointPolicy] | None:
    """(epoch + 1, its continuation stages), planned right after epoch ``epoch`` is published
    (:func:`next_tail` within half the time to the next epoch: c step periods, or
    ``interval``, the time since the last publication, if longer), else epoch ``epoch``'s own
    tail (:func:`tail_of`); None when there is nothing to continue or when every agent is past
    epoch + 1's start (``slowest``, the lowest step an agent reported: catching up after a
    restart, the interval then grows with each epoch).

    Parameters
    ----------
    settings, model:
        The run and epoch ``epoch``'s model.
    epoch, policy, belief:
        The epoch just published, its joint policy and the belief it was planned from.
    slowest, interval:
        The slowest agent's last step; seconds since the previous publication.
    """
    cfg = settings
    if slowest >= (epoch + 1) * cfg.c or (epoch + 1) * cfg.c >= cfg.steps \
            or policy.horizon <= cfg.mission.horizon:
        return None
    tail = next_tail(cfg, model, policy, belief,
                     budget=0.5 * max(cfg.c * cfg.step_period, interval))
    tail = tail or tail_of(policy, cfg.mission.horizon)
    return None if tail is None else (epoch + 1, tail)


def _block(settings: RuntimeSettings, model: RhoDecPOMDP, b: np.ndarray, k: int,
           deadline: float | None, t0: float) -> JointPolicy:
    """One continuation block of k stages from b, within what is left of ``deadline`` since
    ``t0`` (TimeoutError when too little is left or the solve was cut)."""
    from rhodec_mav.planners import solve

    left = None if deadline is None else deadline - (time.monotonic() - t0)
    if left is not None and deadline is not None and left <= 0.1 * deadline:
        raise TimeoutError
    part = solve(settings.mission.planner(), model, k, b, deadline=left)
    if left is not None and not part.optimal:
        raise TimeoutError  # cut by the deadline: keep the stages we have
    return part.policy


def predicted_belief(model: RhoDecPOMDP, belief: np.ndarray, policy: JointPolicy) -> np.ndarray:
    """b̄_L(s) = Σ_θ p(θ, s): the state distribution after the L = ``policy.horizon`` stages of
    ``policy`` from ``belief``, every joint observation history summed out (the
    :func:`.joint_belief.period_belief` of a period with every history missing, vectorised
    over the histories).

    p_0[s] = b(s); p_{j+1}[θ, z, s'] = Σ_s p_j[θ, s] TO[a_j(θ), s, z, s'] with a_j(θ) the joint
    action of the rules at stage j; the history axes of stage L − 1 are summed at the end.
    A model without the joint kernel (``not model.joint_kernel_pays``: a big factored one)
    sums the histories by classes instead (:func:`.class_belief.class_mass`, equal to
    rounding; :class:`.class_belief.PredictionTooLarge` when they do not collapse).
    """
    n, S = model.n_agents, model.n_states
    if not model.joint_kernel_pays:  # a big factored model: by history classes, no kernel
        mass = class_mass(model, belief, policy.local, [None] * n, policy.horizon)
        return mass / mass.sum()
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
                belief: np.ndarray, tail: JointPolicy | None = None,
                previous: JointPolicy | None = None) -> tuple[Solution, Exception | None]:
    """(solution, None), or (the fallback solution, the planner's exception) if it failed.
    The solution's policy has :func:`planned_horizon` stages when the deadline allows (module
    docstring): the first h solved here, then ``tail`` (planned ahead by :func:`next_tail`)
    or, without one, a tail planned now from the predicted belief. Its value and bound are
    those of the first h stages. A solve cut by the deadline keeps the search's best policy so
    far with its bound — or ``previous`` (the last epoch's first h stages, valued exactly on
    M_e from b_{e·c}) when that is better (:func:`best_so_far`): a search stopped before
    any complete policy otherwise answers a constant joint action (not tried where exact
    evaluation does not fit: a big team) — followed by ``tail`` when one was planned ahead
    (no tail is planned now: the deadline is spent).

    Parameters
    ----------
    settings : the run's settings (planner, horizon, fallback, solve deadline, c)
    provider : gives M_epoch
    epoch : e
    belief : b_{e·c} over M_e's states
    tail : epoch e's continuation stages planned ahead, or None
    previous : epoch e − 1's policy, or None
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
    if not sol.optimal and deadline is not None:
        sol = best_so_far(model, sol, previous, belief)
        if tail is None or H <= sol.policy.horizon or tail.horizon != H - sol.policy.horizon:
            return sol, None
        # the tail planned ahead costs nothing now: a cut solve keeps its continuation too
        return dataclasses.replace(sol, policy=append_tail(sol.policy, tail), stats={
            **sol.stats, "continuation_stages": tail.horizon,
            "continuation": "planned ahead"}), None
    if H <= sol.policy.horizon:
        return sol, None
    try:
        if tail is not None and tail.horizon == H - sol.policy.horizon:
            pol = append_tail(sol.policy, tail)
        else:
            pol = continue_policy(model, sol.policy, belief, H,
                                  lambda b, k: _block(settings, model, b, k, deadline, t0))
    except Exception:  # noqa: BLE001 - a continuation is optional: keep the solved stages
        return sol, None
    return dataclasses.replace(sol, policy=pol, stats={
        **sol.stats, "continuation_stages": pol.horizon - sol.policy.horizon,
        "continuation": "planned ahead" if tail is not None and pol.horizon == H
        else "planned now"}), None


def best_so_far(model: RhoDecPOMDP, sol: Solution, previous: JointPolicy | None,
                belief: np.ndarray) -> Solution:
    """``sol`` (a solve stopped by the deadline), or — when its exact value is higher — the
    first ``sol.horizon`` stages of ``previous`` valued exactly on ``model`` from ``belief``,
    with ``sol``'s upper bound (a bound on the optimum, whatever the policy). Consecutive
    epochs' models differ little, so the last epoch's policy is a better answer than the
    constant joint action of a search that had no complete policy yet; a policy that does
    not fit the model keeps ``sol``."""
    from rhodec_mav.planners.jesp import exact_evaluation_fits
    from rhodec_mav.policy import evaluate

    h = sol.horizon or sol.policy.horizon
    if previous is None or previous.horizon < h or not exact_evaluation_fits(model, h):
        return sol  # (a big team: no exact value to compare — it took 11 s at 8 MAVs, L = 8)
    try:
        head = JointPolicy(tuple(lp.truncated(h) for lp in previous.local))
        value = float(evaluate(model, head, belief))
    except Exception:  # noqa: BLE001 - a policy of another shape: keep the search's answer
        return sol
    if not value > sol.value:
        return sol
    return dataclasses.replace(sol, policy=head, value=value,
                               upper_bound=max(sol.upper_bound, value), stats={
                                   **sol.stats, "anytime": "previous epoch's policy",
                                   "search_value": sol.value})


def fallback_solution(settings: RuntimeSettings, epoch: int, belief: np.ndarray,
                      exc: Exception) -> Solution:
    """The mission's fallback rule as epoch ``epoch``'s policy over H stages (module
    docstring), valued over its first h stages from ``belief`` — the horizon a solved epoch's
    value covers (valuing all H stages exactly costs seconds for H = 2c, on the path of a late
    epoch, and for every epoch a restarted ground station passes while it catches up); where
    exact valuation does not fit (a big team), the seeded Monte-Carlo mean of
    :data:`FALLBACK_EPISODES` episodes."""
    from rhodec_mav.planners.baselines import heuristic_policy
    from rhodec_mav.planners.jesp import exact_evaluation_fits, value_of
    from rhodec_mav.policy import constant_policy, evaluate

    model = settings.model
    h = planned_horizon(settings)
    name = settings.mission.fallback
    if name == "first_action":
        pol = constant_policy(model, h, camera_actions(model))
    else:
        pol = heuristic_policy(model, name, h, epoch * settings.c)
    h_mission = min(h, settings.mission.horizon)
    valued = JointPolicy(tuple(lp.truncated(h_mission) for lp in pol.local))
    stats: dict[str, Any] = {"error": str(exc), "fallback": name}
    if exact_evaluation_fits(model, h_mission):
        value = float(evaluate(model, valued, belief))
    else:  # a big team: exact valuation took 11 s at 8 MAVs, L = 8 (seeded, deterministic)
        value, how = value_of(model, valued, belief, FALLBACK_EPISODES)
        stats.update(how)
    return Solution(pol, value, float("inf"), stats, model.objective.value, "fallback", h)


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
            tuple(tuple(np.asarray(r, dtype=np.int64).tolist()) for r in lp.rules), float(value),
            time.time(),
            **provider.policy_fields(epoch, i + 1))
        out[i + 1] = msg.encode(pkt)
    return out

"""Exact best response of one agent to the others' fixed policy trees (belief-dependent reward).

Fix the local policies π^{−i} of every agent but i. Agent i's problem is a POMDP over the
extended state (θ^{−i}, s) — the others' observation histories (their policy nodes) and the
world state — whose reward depends on the joint belief. Its sufficient statistic at its own
action-observation history ψ^i_t = (a^i_0, z^i_1, …, a^i_{t−1}, z^i_t) is the joint mass

    M_ψ[θ^{−i}, s] = P(ψ^i, θ^{−i}_t, s_t | π^{−i}, b0),

exactly the rows P(θ, ·) of the joint histories θ = (θ^i, θ^{−i}) that pass through ψ. Its
stage reward with action a^i is (γ^t omitted)

    r(M_ψ, a^i) = Σ_{θ^{−i}} Σ_s M_ψ[θ^{−i}, s] R(s, (a^i, π^{−i}(θ^{−i})))
                  − α·[per-step] Σ_{θ^{−i}} G(M_ψ[θ^{−i}, ·]),     G(m) = |m|·g(m/|m|),

so the expected belief-dependent reward is exact (ρ enters through the joint beliefs b_θ, not
through agent i's own belief). The best response is the tree dynamic programme over ψ

    V_h(ψ)  = −α·[terminal] Σ_{θ^{−i}} G(M_ψ[θ^{−i}, ·]),
    V_t(ψ)  = max_{a^i} [ r(M_ψ, a^i) + γ Σ_{z^i} V_{t+1}(ψ a^i z^i) ],

and V_0(ψ_0) is the value of the best joint policy (δ^i, π^{−i}) over every local policy δ^i
of agent i. The node count at stage t is (|A_i|·|Z_i|)^t, each with Π_{j≠i} |Z_j|^t rows of
|S| masses: :func:`best_response_floats` gives the size, and :func:`best_response` refuses
(returns None) past ``max_floats``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from rhodec_mav.belief import successor_mass
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.errors import DeadlineReached
from rhodec_mav.planners.successor_costs import SuccessorCosts, observation_table
from rhodec_mav.policy import JointPolicy, LocalPolicy

#: Default most floats held by one best response (masses of one stage and its children).
BR_MAX_FLOATS = 1 << 24
def best_response_floats(model: RhoDecPOMDP, agent: int, horizon: int) -> int:
    """Floats of the largest stage of agent ``agent``'s best response: the children of stage
    h − 2 (stage h − 1's masses), (|A_i|·|Z|)^(h−1)·|S| with |Z| the joint observations —
    one stage further when a terminal term is charged (computed in chunks, so counted once)."""
    per_stage = model.n_actions[agent] * model.n_joint_observations
    return per_stage ** max(0, horizon - 1) * model.n_states


def _others_actions(model: RhoDecPOMDP, policy: JointPolicy, agent: int, t: int) -> np.ndarray:
    """Σ_{j≠i} a^j(θ^j)·stride_j over the others' joint history rows (others in agent order,
    last fastest): the joint action index less agent i's part."""
    strides = [math.prod(model.n_actions[j + 1 :]) for j in range(model.n_agents)]
    base = np.zeros(1, dtype=np.int64)
    for j in range(model.n_agents):
        if j == agent:
            continue
        rule = policy.local[j].rules[t] * strides[j]
        base = (base[:, None] + rule[None, :]).reshape(-1)
    return base


def _children(model: RhoDecPOMDP, M: np.ndarray, joint: np.ndarray, agent: int,
              t: int, stop_at: float | None = None) -> np.ndarray:
    """Successor masses of nodes ``M[N, R, S]`` under joint actions ``joint[R]`` (one a^i):
    returns ``[N, Z_i, R', S]`` with R' the others' histories at t + 1 (h·|Z_j| + z_j)."""
    n = model.n_agents
    N, R, S = M.shape
    Z = model.n_joint_observations
    acts = np.unique(joint, return_index=True)[0]  # (plain unique loads numpy.ma)
    if len(acts) == 1:  # one joint action for every row (e.g. open-loop others): no copies
        if stop_at is not None and time.perf_counter() > stop_at:
            raise DeadlineReached
        out = successor_mass(model, M, int(acts[0])).reshape(N, R, Z * S)
    else:
        out = np.empty((N, R, Z * S))
    for a in acts if len(acts) > 1 else ():
        if stop_at is not None and time.perf_counter() > stop_at:
            raise DeadlineReached
        rows = np.flatnonzero(joint == a)
        out[:, rows] = successor_mass(model, M[:, rows], int(a))
    others = [j for j in range(n) if j != agent]
    hist = [model.n_observations[j] ** t for j in others]
    out = out.reshape(N, *hist, *model.n_observations, S)
    # axes: 0 node, 1..k others' histories, k+1..k+n joint observation parts, last state
    k = len(others)
    order = [0, 1 + k + agent]
    for pos, j in enumerate(others):
        order += [1 + pos, 1 + k + j]
    order.append(1 + k + n)
    out = out.transpose(order)
    r_next = math.prod(h * model.n_observations[j] for h, j in zip(hist, others, strict=True))
    return out.reshape(N, model.n_observations[agent], r_next, S)


def _last_stage_linear(model: RhoDecPOMDP, policy: JointPolicy, M: np.ndarray, agent: int,
                       t: int) -> np.ndarray:
    """The linear reward at stage t + 1 = h − 1 of the children of nodes ``M[N, R, S]`` of
    stage t, from M itself (module docstring): ``[N, A_i, Z_i, A_i]`` (node, a^i, z^i, a'^i)."""
    n = model.n_agents
    N, R, S = M.shape
    Ai, Zi = model.n_actions[agent], model.n_observations[agent]
    stride_i = math.prod(model.n_actions[agent + 1 :])
    others = [j for j in range(n) if j != agent]
    z_others = [model.n_observations[j] for j in others]
    Zo = math.prod(z_others)
    # the others' actions at t + 1 by (θ^{−i}_t, z^{−i}): their rows are Π_j (h_j·Z_j + z_j)
    nxt = _others_actions(model, policy, agent, t + 1)
    hist = [model.n_observations[j] ** t for j in others]
    inter = [d for pair in zip(hist, z_others, strict=True) for d in pair]
    k = len(others)
    nxt = nxt.reshape(inter).transpose([2 * q for q in range(k)] + [2 * q + 1 for q in range(k)])
    nxt = nxt.reshape(R, Zo)
    base = _others_actions(model, policy, agent, t)
    RT = model.R.T  # [A, S]
    mine = np.arange(Ai) * stride_i
    flat = M.reshape(N, R * S)
    out = np.empty((N, Ai, Zi, Ai))
    for ai in range(Ai):
        joint = base + ai * stride_i
        U = np.empty((R, S, Zi, Ai))
        for a in np.unique(joint):
            rows = np.flatnonzero(joint == a)
            O3 = observation_table(model, int(a)).reshape(S, *model.n_observations)  # noqa: N806
            O3 = np.moveaxis(O3, 1 + agent, 1).reshape(S, Zi, Zo)  # noqa: N806
            Rg = RT[nxt[rows][:, :, None] + mine[None, None, :]]  # [k, Zo, A_i, S']
            W = np.einsum("szq,rqks->rszk", O3, Rg)  # [k, S', Z_i, A_i]
            U[rows] = np.einsum("st,rtzk->rszk", model.T[int(a)], W)
        out[:, ai] = (flat @ U.reshape(R * S, Zi * Ai)).reshape(N, Zi, Ai)
    return out


def best_response(
    model: RhoDecPOMDP,
    policy: JointPolicy,
    agent: int,
    b0: np.ndarray,
    *,
    max_floats: int = BR_MAX_FLOATS,
    stop_at: float | None = None,
) -> tuple[LocalPolicy, float] | None:
    """Agent ``agent``'s best local policy against ``policy``'s others, and the joint value.

    Parameters
    ----------
    model, policy, b0 : the problem, the joint policy whose other agents are kept, b0
    agent : i (0-based)
    max_floats : refuse (return None) when :func:`best_response_floats` exceeds it
    stop_at : ``time.perf_counter()`` after which :class:`DeadlineReached` is raised

    Returns ``(δ^i, V(δ^i, π^{−i}))`` (module docstring) or None when too large. Among equal
    values the lower action index is kept, so the answer is deterministic.
    """
    h = policy.horizon
    if best_response_floats(model, agent, h) > max_floats:
        return None
    gamma, alpha = model.discount, model.alpha
    per_step = bool(alpha) and model.objective.per_step
    terminal = bool(alpha) and model.objective.terminal
    Ai, Zi = model.n_actions[agent], model.n_observations[agent]
    stride_i = math.prod(model.n_actions[agent + 1 :])
    M = np.asarray(b0, dtype=float).reshape(1, 1, -1)
    fast = SuccessorCosts.of(model) if (per_step or terminal) else None
    lins: list[np.ndarray] = []  # [N_t, A_i]: linear reward of each action
    costs: list[np.ndarray] = []  # [N_t]: α Σ G at the node (per-step objective)
    term = None  # [N_{h−1}, A_i]: Σ_{z^i} terminal costs of the children
    next_costs: np.ndarray | None = None  # stage t's costs, from stage t − 1 (fast path)
    # the last stage's linear reward from stage h − 2 (its masses never formed)
    skip_last = (h >= 2 and not terminal and (not per_step or fast is not None)
                 and model.T_sparse is None)
    last_lin = np.empty((0, Ai))
    for t in range(h):
        if stop_at is not None and time.perf_counter() > stop_at:
            raise DeadlineReached
        if skip_last and t == h - 1:
            lins.append(last_lin)
            costs.append(next_costs if next_costs is not None else np.zeros(len(last_lin)))
            break
        base = _others_actions(model, policy, agent, t)
        N, R, S = M.shape
        MR = M.reshape(N * R, S) @ model.R  # [N·R, A]
        lin = np.empty((N, Ai))
        for ai in range(Ai):
            joint = base + ai * stride_i
            lin[:, ai] = MR.reshape(N, R, -1)[:, np.arange(R), joint].sum(axis=1)
        lins.append(lin)
        if not per_step:
            costs.append(np.zeros(N))
        elif next_costs is not None:
            costs.append(next_costs)
        else:
            costs.append(model.belief_cost(M).sum(axis=1))
        if skip_last and t + 1 == h - 1:
            last_lin = _last_stage_linear(model, policy, M, agent, t).reshape(-1, Ai)
            next_costs = None
            if per_step:
                assert fast is not None
                next_costs = np.stack([fast.by_own_observation(M, base + ai * stride_i, agent,
                                                               stop_at)
                                       for ai in range(Ai)], axis=1).reshape(-1)
            continue
        if t + 1 < h:
            nxt = None
            kid_costs = np.empty((N, Ai, Zi)) if fast is not None and per_step else None
            for ai in range(Ai):
                # [N, Z_i, R', S]
                kid = _children(model, M, base + ai * stride_i, agent, t, stop_at)
                if nxt is None:
                    nxt = np.empty((N, Ai, *kid.shape[1:]))
                nxt[:, ai] = kid
                del kid
                if kid_costs is not None:
                    assert fast is not None
                    kid_costs[:, ai] = fast.by_own_observation(M, base + ai * stride_i, agent,
                                                               stop_at)
            assert nxt is not None
            M = nxt.reshape(N * Ai * Zi, nxt.shape[3], S)
            next_costs = None if kid_costs is None else kid_costs.reshape(-1)
        elif terminal:
            term = np.zeros((N, Ai))
            if fast is not None:
                for ai in range(Ai):
                    term[:, ai] = fast.by_observation(M, base + ai * stride_i, stop_at).sum(1)
                continue
            step = max(1, max_floats // max(1, 2 * R * model.n_joint_observations * S))
            for c in range(0, N, step):
                if stop_at is not None and time.perf_counter() > stop_at:
                    raise DeadlineReached
                for ai in range(Ai):
                    kid = _children(model, M[c : c + step], base + ai * stride_i, agent, t,
                                    stop_at)
                    term[c : c + step, ai] = model.belief_cost(kid).sum(axis=(1, 2))
    # backward pass: V_t[node]; best[t][node] = argmax action
    V = np.zeros(lins[-1].shape[0])
    best: list[np.ndarray] = [np.empty(0, dtype=np.int64)] * h
    for t in range(h - 1, -1, -1):
        q = lins[t].copy()
        if t == h - 1:
            if term is not None:
                q -= gamma * term
        else:
            q += gamma * V.reshape(-1, Ai, Zi).sum(axis=2)
        best[t] = np.argmax(q, axis=1)
        V = q[np.arange(q.shape[0]), best[t]] - costs[t]
    value = float(V[0])
    # forward pass: the rule at each own observation history follows the chosen actions
    rules = []
    node = np.zeros(1, dtype=np.int64)
    for t in range(h):
        act = best[t][node]
        rules.append(act.copy())
        node = ((node * Ai + act)[:, None] * Zi + np.arange(Zi)[None, :]).reshape(-1)
    return LocalPolicy(tuple(rules), Zi), value

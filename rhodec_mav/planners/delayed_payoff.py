"""Tighter admissible stage payoffs for re-scored MAA* nodes: two-step-delayed sharing.

:func:`delayed_payoff` lets the team share the joint history θ (as the bound's Q̂ does) but
plays the next *two* stages decentralised before sharing again; three stages from the end,
:func:`lagrangian_delayed_payoff` tightens it further with Lagrange multipliers on the
consistency that relaxation drops. Both are upper bounds on every child's best completion,
so a node re-scored by them keeps the search exact.
"""

from __future__ import annotations

import math
import time

import numpy as np

from rhodec_mav.belief import predict_all
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.bayesian_game import alternating_maximisation, solve_bayesian_game
from rhodec_mav.planners.bounds import Bound
from rhodec_mav.planners.errors import DeadlineReached
from rhodec_mav.planners.search_nodes import search_margin
from rhodec_mav.planners.two_stage import TwoStageRows, two_stage_payoff, two_stage_size
from rhodec_mav.policy import propagate

#: Entries of the inner two-stage games :func:`delayed_payoff` builds at once, at most.
DELAYED_CHUNK = 1 << 21
#: Subgradient steps of :func:`lagrangian_delayed_payoff`, at most (each solves the node's
#: joint histories × joint actions inner games once).
LAGRANGE_STEPS = 60
#: Polyak step factor of that descent, in (0, 2).
LAGRANGE_STEP = 1.8
#: The descent stops once the bound's excess over the target is this fraction of the first.
LAGRANGE_GAP = 0.02


def delayed_payoff(
    model: RhoDecPOMDP,
    bound: Bound,
    p: np.ndarray,
    k: int,
    cache: TwoStageRows | None = None,
    warm: dict[tuple[int, ...], np.ndarray] | None = None,
) -> np.ndarray:
    """A tighter stage payoff for a node with k ≥ 3 steps to go: two-step-delayed sharing.

    ``p[N, s]`` is the mass of the node's N joint histories θ. As the bound's Q̂ does, the
    relaxation lets the team share θ; but where Q_BG shares each new joint observation one
    step later, here the next *two* stages are played decentralised — each agent acts on its
    own new observations z^i, z'^i only — and only then is the joint history shared:

        u[θ, a] = r(θ, a) + γ · max_{β^i: (z^i) ↦ a'^i, (z^i, z'^i) ↦ a''^i}
                  Σ_{z, z'} [stage t+1 and t+2 payoffs of J_{θ,a,z}, J_{θ,a,z,z'}],

    the inner max being the two-stage Bayesian game :func:`two_stage_payoff` (with ``k − 1``
    steps to go) of the successor mass J_{θ,a}[z^1, …, z^n, s'] = P(θ, z, s' | a), solved
    exactly. Admissible — sharing θ can only help the team, and the stages after t + 2 use
    the bound — and never looser than Q_BG or the MPOMDP value with the same bound after
    t + 2, which share z before stage t + 2. Returns ``u[N, A]``. ``cache``: see
    :class:`TwoStageRows` (the inner rows with k − 1 = 2 are those of the completions).
    ``warm``: multipliers carried from game to game (see :func:`solve_bayesian_game`).
    """
    n, S = model.n_agents, model.n_states
    N, A = p.shape[0], model.n_joint_actions
    r = model.stage_reward(p, belief_term=bound.per_step)  # [N, A]
    Zs = model.n_observations
    per_game = two_stage_size(model, math.prod(Zs))
    step = max(1, DELAYED_CHUNK // (A * per_game))  # joint histories per chunk
    values = np.zeros((N, A))
    for c in range(0, N, step):
        if bound.stop_at is not None and time.perf_counter() > bound.stop_at:
            raise DeadlineReached
        J = predict_all(model, p[c : c + step])  # [n, A, Z, S']
        games = J.shape[0] * A
        inner = two_stage_payoff(
            model, bound, J.reshape(games * Zs[0], *Zs[1:], S), k - 1, cache
        )
        inner = inner.reshape(games, *Zs, *inner.shape[n:])
        flat = values[c : c + step].reshape(-1)
        for j in range(games):
            if not inner[j].any():
                continue  # a joint history of probability zero
            res = solve_bayesian_game(inner[j], stop_at=bound.stop_at, warm=warm)
            assert res is not None
            flat[j] = res[0]
        values[c : c + step] = flat.reshape(-1, A)
    return r + model.discount * values


def lagrangian_delayed_payoff(
    model: RhoDecPOMDP,
    bound: Bound,
    p: np.ndarray,
    target: float,
    cache: TwoStageRows | None = None,
    warm: dict[tuple[int, ...], np.ndarray] | None = None,
    stop_at: float | None = None,
    steps: int | None = None,
) -> tuple[np.ndarray, dict[str, float]]:
    """The two-step-delayed payoff of a two-agent node three stages from the end, tightened
    by Lagrange multipliers on the consistency :func:`delayed_payoff` relaxes.

    ``p[θ^1, θ^2, s]`` is the node's mass. :func:`delayed_payoff` lets agent 1 choose its
    two-stage macro m^1 = (a'^1, β^1) per new observation z^1 *and per θ^2* (it shares θ).
    With multipliers λ^1[θ^1, θ^2, a^1, z^1, m^1], Σ_{θ^2} λ^1 = 0 over the θ^2 of positive
    mass for every (θ^1, a^1, z^1, m^1), and λ^2[θ^1, θ^2, a^2, z^2, m^2] likewise over θ^1,

        u_λ[θ, a] = r(θ, a) + γ · max_{β} Σ_{z} ( G_{θ,a}[z, β(z)]
                    + λ^1[θ, a^1, z^1, β^1(z^1)] / |Z_2| + λ^2[θ, a^2, z^2, β^2(z^2)] / |Z_1| ),

    G_{θ,a} the inner two-stage game. Every child δ and consistent completion β (agent i's
    macro a function of (θ^i, z^i) only) gets the λ terms Σ_{θ^i, z^i} Σ_{θ^{−i}} λ^i = 0, so
    Σ_θ u_λ[θ, δ(θ)] ≥ the value of δ's best completion for *any* such λ: u_λ is as
    admissible as u_0 = :func:`delayed_payoff`. λ is chosen by projected subgradient descent
    (Polyak steps towards ``target``, the incumbent's value in payoff units: every child
    worth less is pruned) on max_δ Σ_θ u_λ[θ, δ(θ)], the bound on the node's best child.

    Without an incumbent (``target`` = −∞) the target is the value of one completion: the
    best child of u_0 completed by its two-stage game's alternating maximisation. Stops when
    the bound's excess over the target is ``LAGRANGE_GAP`` of what it was, after ``steps``
    (default ``LAGRANGE_STEPS``), or at ``stop_at`` (checked per joint history; before the
    first table is complete it raises DeadlineReached). Returns (u_λ[N, A] of the best λ found,
    stats ``{"steps", "start", "bound", "target"}``) — table units, before V(φ) and γ^t.
    """
    H1, H2, S = p.shape
    A1, A2 = model.n_actions
    Z1, Z2 = model.n_observations
    gamma = model.discount
    P = p.reshape(-1, S)
    N, A = P.shape[0], model.n_joint_actions
    live = np.flatnonzero(P.sum(axis=1) > 0.0)
    r = model.stage_reward(P, belief_term=bound.per_step)  # [N, A]
    J = predict_all(model, P[live])  # [L, A, Z, S']
    inner = two_stage_payoff(model, bound, J.reshape(-1, Z2, S), 2, cache)
    M1, M2 = inner.shape[-2:]
    inner = inner.reshape(live.size, A, Z1, Z2, M1, M2)
    t1s, t2s = np.divmod(live, H2)
    lam1 = np.zeros((H1, H2, A1, Z1, M1))
    lam2 = np.zeros((H1, H2, A2, Z2, M2))
    mask = np.zeros((H1, H2, 1, 1, 1))
    mask.reshape(-1)[live] = 1.0
    per_t1 = np.maximum(mask.sum(axis=1, keepdims=True), 1.0)
    per_t2 = np.maximum(mask.sum(axis=0, keepdims=True), 1.0)
    z1, z2 = np.arange(Z1), np.arange(Z2)

    best_u: np.ndarray | None = None
    best = start = math.inf
    n_steps = LAGRANGE_STEPS if steps is None else steps
    done = 0
    for done in range(n_steps + 1):
        ig = np.zeros((N, A))
        pol1 = np.zeros((live.size, A, Z1), dtype=np.int64)
        pol2 = np.zeros((live.size, A, Z2), dtype=np.int64)
        for j, (t1, t2) in enumerate(zip(t1s, t2s, strict=True)):
            if stop_at is not None and time.perf_counter() > stop_at:
                if best_u is None:
                    raise DeadlineReached
                # the best table so far is admissible: return it
                return best_u, {"steps": done, "start": start, "bound": best, "target": target}
            for a in range(A):
                a1, a2 = divmod(a, A2)
                g = (
                    inner[j, a]
                    + lam1[t1, t2, a1][:, None, :, None] / Z2
                    + lam2[t1, t2, a2][None, :, None, :] / Z1
                )
                res = solve_bayesian_game(g, warm=warm)
                assert res is not None
                ig[live[j], a] = res[0]
                pol1[j, a], pol2[j, a] = res[1]
        u = r + gamma * ig
        res = solve_bayesian_game(u.reshape(H1, H2, A1, A2))
        assert res is not None
        ub, (d1, d2) = res
        if done == 0:
            start = ub
            if not math.isfinite(target):
                target = _completion_value(model, bound, p, r, d1, d2, cache)
        if ub < best:
            best, best_u = ub, u
        if (
            best <= target + search_margin(target)  # no child can beat the target: all are pruned
            or best - target <= LAGRANGE_GAP * (start - target)
            or done == n_steps
            or (stop_at is not None and time.perf_counter() > stop_at)
        ):
            break
        # subgradient of the bound at λ: the multipliers the chosen child and inner policies use
        a1s, a2s = d1[t1s], d2[t2s]
        a_star = a1s * A2 + a2s
        rows = np.arange(live.size)
        g1 = np.zeros_like(lam1)
        g2 = np.zeros_like(lam2)
        g1[t1s[:, None], t2s[:, None], a1s[:, None], z1[None, :], pol1[rows, a_star]] = gamma
        g2[t1s[:, None], t2s[:, None], a2s[:, None], z2[None, :], pol2[rows, a_star]] = gamma
        g1 = (g1 - (g1 * mask).sum(axis=1, keepdims=True) / per_t1) * mask  # Σ_θ2 g1 = 0
        g2 = (g2 - (g2 * mask).sum(axis=0, keepdims=True) / per_t2) * mask  # Σ_θ1 g2 = 0
        norm = float((g1**2).sum() + (g2**2).sum())
        if norm <= 0.0:
            break  # the relaxed choice is consistent: the bound is exact for this node
        step = LAGRANGE_STEP * (ub - target) / norm
        lam1 -= step * g1
        lam2 -= step * g2
    assert best_u is not None
    return best_u, {"steps": done, "start": start, "bound": best, "target": target}


def _completion_value(
    model: RhoDecPOMDP,
    bound: Bound,
    p: np.ndarray,
    r: np.ndarray,
    d1: np.ndarray,
    d2: np.ndarray,
    cache: TwoStageRows | None,
) -> float:
    """Value (payoff units) of one complete continuation of the node ``p``: the rules
    (d1, d2) now, then the alternating-maximisation policy of the child's two-stage game."""
    acts = d1[:, None] * model.n_actions[1] + d2[None, :]
    now = float(r[np.arange(r.shape[0]), acts.reshape(-1)].sum())
    p1 = propagate(model, p[None], acts[None])[0]
    later, _ = alternating_maximisation(two_stage_payoff(model, bound, p1, 2, cache))
    return now + model.discount * later

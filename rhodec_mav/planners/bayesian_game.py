"""Exact solution of collaborative Bayesian games by branch and bound.

A collaborative Bayesian game of n agents has payoffs ``u[θ^1, …, θ^n, a^1, …, a^n]`` (type
axes first, then action axes; probabilities already folded into u). A joint BG policy
β = (β^1, …, β^n) maps each agent's type to an action and is worth

    V(β) = Σ_θ u[θ, β^1(θ^1), …, β^n(θ^n)].

The solver assigns agent 1's types one at a time (most significant first) and bounds a partial
assignment by letting the *other* agents act centrally on the joint type θ^{−1}:

    UB = Σ_{θ^{−1}} max_{a^{−1}} ( Σ_{assigned θ^1} u[θ^1, θ^{−1}, β^1(θ^1), a^{−1}]
                                  + Σ_{unassigned θ^1} max_{a^1} u[θ^1, θ^{−1}, a^1, a^{−1}] ).

A complete assignment of agent 1 leaves an (n−1)-agent game, solved recursively (with one agent
left, the bound is exact: each type takes its best action). Types whose payoffs are all zero
(probability-zero histories) take action 0 without branching. Ties are broken towards the lower
action index, so the answer is deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Relative tolerance: a bound within it of the incumbent cannot improve on it.
TOLERANCE = 1e-12
#: Partial assignments expanded together (vectorised) in the depth-first search.
BATCH = 512


@dataclass
class BGStats:
    nodes: int = 0
    leaves: int = 0


def _tol(x: float) -> float:
    return TOLERANCE * max(1.0, abs(x)) if math.isfinite(x) else 0.0


def policy_value(u: np.ndarray, policy: tuple[np.ndarray, ...]) -> float:
    """V(β) = Σ_θ u[θ, β(θ)] for ``u`` with n type axes then n action axes."""
    n = len(policy)
    x = u
    for i in range(n - 1, -1, -1):
        # select agent i's action (axis n + i) by its type (axis i)
        shape = [1] * x.ndim
        shape[i] = policy[i].size
        idx = policy[i].reshape(shape)
        x = np.take_along_axis(x, idx, axis=n + i).squeeze(axis=n + i)
    return float(x.sum())


def best_response(u: np.ndarray, policy: list[np.ndarray], agent: int) -> np.ndarray:
    """Agent's best response to the others' fixed rules: argmax_a Σ_{θ^{−i}} u."""
    n = len(policy)
    x = u
    # fix the others' actions, highest axes first so the indices stay valid
    for j in range(n - 1, -1, -1):
        if j == agent:
            continue
        shape = [1] * x.ndim
        shape[j] = policy[j].size
        x = np.take_along_axis(x, policy[j].reshape(shape), axis=n + j).squeeze(axis=n + j)
    # x now has axes [θ^1..θ^n, a^agent]
    other_types = tuple(j for j in range(n) if j != agent)
    payoff = x.sum(axis=other_types) if other_types else x  # [θ^agent, a^agent]
    return np.argmax(payoff, axis=-1).astype(np.int64)


def alternating_maximisation(u: np.ndarray, rounds: int = 20) -> tuple[float, tuple[np.ndarray, ...]]:
    """A good feasible joint policy by best responses from the 'centralised' start (a lower
    bound for the branch and bound)."""
    n = u.ndim // 2
    policy: list[np.ndarray] = []
    for i in range(n):
        # start: per own type, the action of the best centralised joint action summed over others
        others_t = tuple(j for j in range(n) if j != i)
        others_a = tuple(n + j for j in range(n) if j != i)
        x = u.max(axis=others_a) if others_a else u
        x = x.sum(axis=others_t) if others_t else x
        policy.append(np.argmax(x, axis=-1).astype(np.int64))
    best = policy_value(u, tuple(policy))
    for _ in range(rounds):
        improved = False
        for i in range(n):
            cand = list(policy)
            cand[i] = best_response(u, policy, i)
            v = policy_value(u, tuple(cand))
            if v > best + _tol(best):
                best, policy, improved = v, cand, True
        if not improved:
            break
    return best, tuple(policy)


def solve_bayesian_game(
    u: np.ndarray,
    lower_bound: float = -math.inf,
    stats: BGStats | None = None,
) -> tuple[float, tuple[np.ndarray, ...]] | None:
    """Optimal joint BG policy of ``u`` (n type axes, then n action axes).

    Returns (value, (β^1, …, β^n)) with β^i an int array over agent i's types, or None if no
    joint policy is worth more than ``lower_bound``.
    """
    if u.ndim % 2:
        raise ValueError("payoff tensor needs n type axes followed by n action axes")
    stats = stats if stats is not None else BGStats()
    n = u.ndim // 2
    if n == 1:
        beta = np.argmax(u, axis=1).astype(np.int64)
        v = float(u.max(axis=1).sum())
        stats.leaves += 1
        return (v, (beta,)) if v > lower_bound + _tol(lower_bound) else None
    am_value, am_policy = alternating_maximisation(u)
    best: tuple[float, tuple[np.ndarray, ...]] | None = None
    lb = lower_bound
    if am_value > lb + _tol(lb):
        best, lb = (am_value, am_policy), am_value

    H0, A0 = u.shape[0], u.shape[n]
    rest_types = u.shape[1:n]
    rest_actions = u.shape[n + 1:]
    RT, RA = math.prod(rest_types), math.prod(rest_actions)
    # U[h0, a0, rt, ra]
    U = np.moveaxis(u, n, 1).reshape(H0, A0, RT, RA)
    active = np.flatnonzero(np.abs(U).reshape(H0, -1).max(axis=1) > 0.0)
    # branch on the types with the widest spread between their actions first
    spread = (U[active].max(axis=1) - U[active].min(axis=1)).reshape(len(active), RT * RA)
    active = active[np.argsort(-spread.sum(axis=1), kind="stable")]
    m = len(active)
    Wmax = U.max(axis=1)  # [h0, rt, ra]
    suffix = np.zeros((m + 1, RT, RA))
    for d in range(m - 1, -1, -1):
        suffix[d] = suffix[d + 1] + Wmax[active[d]]

    # depth-first over batches: (depth, C[B, RT, RA], assignment[B, depth])
    stack: list[tuple[int, np.ndarray, np.ndarray]] = [
        (0, np.zeros((1, RT, RA)), np.zeros((1, 0), dtype=np.int64))
    ]
    while stack:
        d, C, assign = stack.pop()
        if d < m:
            h = active[d]
            Cn = (C[:, None, :, :] + U[h][None, :, :, :]).reshape(-1, RT, RA)
            an = np.concatenate(
                [np.repeat(assign, A0, axis=0), np.tile(np.arange(A0), C.shape[0])[:, None]], axis=1
            )
            ub = (Cn + suffix[d + 1]).max(axis=2).sum(axis=1)
            stats.nodes += ub.size
            keep = ub > lb + _tol(lb)
            if not keep.any():
                continue
            Cn, an, ub = Cn[keep], an[keep], ub[keep]
            order = np.argsort(-ub, kind="stable")
            Cn, an = Cn[order], an[order]
            if d + 1 < m:
                chunks = range(0, len(order), BATCH)
                for start in reversed(chunks):  # best chunk on top of the stack
                    stack.append((d + 1, Cn[start:start + BATCH], an[start:start + BATCH]))
                continue
            C, assign = Cn, an
        # leaves: agent 1 fully assigned; the rest is an (n−1)-agent game
        for j in range(C.shape[0]):
            stats.leaves += 1
            sub = C[j].reshape(*rest_types, *rest_actions)
            if n == 2:
                v = float(sub.max(axis=1).sum())
                if v <= lb + _tol(lb):
                    continue
                rest_policy: tuple[np.ndarray, ...] = (np.argmax(sub, axis=1).astype(np.int64),)
            else:
                res = solve_bayesian_game(sub, lb, stats)
                if res is None:
                    continue
                v, rest_policy = res
            beta0 = np.zeros(H0, dtype=np.int64)
            beta0[active] = assign[j]
            best, lb = (v, (beta0, *rest_policy)), v
    return best

"""The two-stage completion: the last two stages of a node as one Bayesian game.

A node φ_{h−2} two stages before the end is completed in one step: each agent's actions are
macro-actions (a^i, β^i) — an action now and a rule β^i: Z_i → A_i for the last stage — and
:func:`two_stage_payoff` is the exact two-step payoff of every joint macro-action per joint
type, so the best completion is the solution of that game (no last-stage nodes are opened).
With more steps to go the same game with the bound's payoff after the second stage is an
admissible payoff (used by :mod:`rhodec_mav.planners.delayed_payoff`). :class:`TwoStageRows`
memoises its rows by joint belief across a search.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np

from rhodec_mav.belief import predict_all
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.bounds import BeliefMemo, Bound

#: Floats of two-stage payoff rows a search memoises (:class:`TwoStageRows`; 256 MB).
TWO_STAGE_ROWS_FLOATS = 1 << 25


def last_rule_tables(model: RhoDecPOMDP) -> list[np.ndarray]:
    """Per agent i every map β^i: Z_i → A_i of its last observation, as rows ``[B_i, Z_i]``
    (B_i = |A_i|^|Z_i|, the first observation most significant)."""
    return [
        np.array(list(itertools.product(range(A), repeat=Z)), dtype=np.int64).reshape(-1, Z)
        for A, Z in zip(model.n_actions, model.n_observations, strict=True)
    ]


def two_stage_size(model: RhoDecPOMDP, n_joint_types: int) -> int:
    """Entries of the largest tensor :func:`two_stage_payoff` builds for this many types."""
    A, Z, S = model.n_joint_actions, model.n_joint_observations, model.n_states
    macros = math.prod(a * a**z for a, z in zip(model.n_actions, model.n_observations, strict=True))
    return n_joint_types * max(A * Z * max(S, A), macros)


def two_stage_payoff(
    model: RhoDecPOMDP,
    bound: Bound,
    p: np.ndarray,
    k: int = 2,
    cache: TwoStageRows | None = None,
) -> np.ndarray:
    """The Bayesian game of the last two stages from a node two stages before the end.

    ``p[θ^1, …, θ^n, s]`` is the node's joint mass over (clustered) histories at stage
    t = h − 2. Agent i's macro-action m^i = a^i·B_i + b^i chooses its action a^i at stage t and
    the rule β^i = ``last_rule_tables(model)[i][b^i]`` of its last observation z^i for stage
    t + 1; every completion of the node is one joint macro-action per joint type, worth

        u[θ, m] = r(θ, a) + γ Σ_z Q₁(J_{θ,a,z}, β^1(z^1), …, β^n(z^n)),
        r(θ, a) = Σ_s p(θ,s) R(s,a) − α[per-step] G(p_θ),
        Q₁(J, a') = Σ_s J(s) R(s,a') − α[per-step] G(J) + γ·[terminal]·(−α Σ_{z'} G(J'_{a',z'})),

    J_{θ,a,z}[s'] = P(θ, z, s' | a) the unnormalised successor mass (G(J) = η g(J/η) is
    1-homogeneous, so every term is mass-weighted) and Q₁ the exact one-step-to-go payoff
    (:meth:`Bound.stage_payoff` with k = 1 is exact for every bound). Hence
    V(φ_t) + γ^t Σ_θ u[θ, m(θ)] is the exact value of the completed policy and the best
    completion is the solution of this game. Returns ``u[θ^1..θ^n, m^1..m^n]``.

    With ``k`` > 2 steps to go at stage t, Q₁ is replaced by the bound's payoff Q̂_{k−1} of
    stage t + 1 (:meth:`Bound.stage_payoff`), and u is an upper bound instead of exact.
    ``cache``: rows memoised by joint belief (:class:`TwoStageRows`), same values.
    """
    hist = p.shape[:-1]
    P = p.reshape(-1, model.n_states)
    macros = [a * a**z for a, z in zip(model.n_actions, model.n_observations, strict=True)]
    if cache is None:
        u = _two_stage_rows(model, bound, P, k)
    else:
        width = math.prod(macros)
        u = cache.rows(P, k, width, lambda beliefs: _two_stage_rows(model, bound, beliefs, k))
    return u.reshape(*hist, *macros)


def _two_stage_rows(model: RhoDecPOMDP, bound: Bound, P: np.ndarray, k: int) -> np.ndarray:
    """:func:`two_stage_payoff` for masses ``P[N, s]`` → ``u[N, M]`` (flat joint macros)."""
    n, S = model.n_agents, model.n_states
    N, A = P.shape[0], model.n_joint_actions
    r = model.stage_reward(P, belief_term=bound.per_step)  # [N, A]
    J = predict_all(model, P)  # [N, A, Z, S']
    q1 = bound.stage_payoff(J.reshape(-1, S), k - 1)  # [N·A·Z, A'] (exact for k = 2)
    # x axes: [N, a, b^1..b^{i-1}, z^i..z^n, a'^i..a'^n]; contract (z^i, a'^i) with β^i
    x = q1.reshape(N, A, *model.n_observations, *model.n_actions)
    tables = last_rule_tables(model)
    for i in range(n):
        B, Zi = tables[i].shape
        X = np.zeros((B, Zi, model.n_actions[i]))
        X[np.arange(B)[:, None], np.arange(Zi)[None, :], tables[i]] = 1.0
        x = np.tensordot(x, X, axes=([2 + i, 2 + n], [1, 2]))
        x = np.moveaxis(x, -1, 2 + i)
    u = r.reshape(N, A, *([1] * n)) + model.discount * x  # [N, a, b^1..b^n]
    u = u.reshape(N, *model.n_actions, *[t.shape[0] for t in tables])
    u = u.transpose(0, *itertools.chain.from_iterable((1 + i, 1 + n + i) for i in range(n)))
    return u.reshape(N, -1)


class TwoStageRows:
    """A memo of two-stage payoff rows by joint belief, shared by the completions of a search.

    u[θ, ·] of :func:`two_stage_payoff` is 1-homogeneous in the mass p(θ, ·) — every term is
    linear in it or mass-weighted — so u[θ, ·] = P(θ)·w(b_θ), w the row of the normalised
    belief. Sibling nodes two stages from the end differ only in some histories' actions,
    so most of their joint beliefs recur; rows w are kept per (belief, steps to go) up to
    ``max_floats`` floats in all (then the memo starts afresh).
    """

    def __init__(self, n_states: int, max_floats: int) -> None:
        self.n_states = n_states
        self.max_floats = max_floats
        self._memo: dict[int, BeliefMemo] = {}
        self.hits = self.misses = 0

    def rows(
        self, P: np.ndarray, k: int, width: int, compute: Callable[[np.ndarray], np.ndarray]
    ) -> np.ndarray:
        """``P[N, s]`` → u[N, width] = P(θ)·w(b_θ), the missing w computed by ``compute``."""
        mass = P.sum(axis=1)
        live = np.flatnonzero(mass > 0.0)
        beliefs = P[live] / mass[live][:, None]
        memo = self._memo.setdefault(k, BeliefMemo(self.n_states))
        keys = memo.keys(beliefs)
        w, found = memo.lookup(keys, width)
        miss = np.flatnonzero(~found)
        self.hits += live.size - miss.size
        self.misses += miss.size
        if miss.size:
            uk, first, inverse = np.unique(keys[miss], return_index=True, return_inverse=True)
            fresh = compute(beliefs[miss[first]])
            w[miss] = fresh[inverse.reshape(-1)]
            if sum(m.size for m in self._memo.values()) * width > self.max_floats:
                for m in self._memo.values():
                    m.clear()
            memo.insert(uk, fresh)
        u = np.zeros((P.shape[0], width))
        u[live] = mass[live][:, None] * w
        return u


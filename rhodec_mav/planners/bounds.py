"""Admissible upper bounds on the optimal value-to-go, for MAA* (design.md §2).

With k steps to go from a joint belief b at stage h − k, the centralized (MPOMDP) value is

    V_0(b) = −α·[terminal]·g(b)
    V_k(b) = max_a { Σ_s R(s,a) b(s) − α·[per-step]·g(b) + γ Σ_z η(z|b,a) V_{k−1}(τ(b,a,z)) }

It bounds every decentralized policy from b because the centralized team sees the joint history.
The MDP bound replaces g by its value at point beliefs, U_0(s) = −α·[terminal]·g(e_s),

    U_k(s) = max_a { R(s,a) − α·[per-step]·g(e_s) + γ Σ_{s'} T[a,s,s'] U_{k−1}(s') },

and Σ_s b(s) U_k(s) ≥ V_k(b) since g concave ⇒ g(b) ≥ Σ_s b(s) g(e_s).

MAA* needs, for a node at stage t with joint mass p[θ, s] = P(θ, s) and k = h − t steps to go,
the Bayesian-game payoff  u[θ, a] = P(θ)·Q_k(b_θ, a)  (the Q of V_k with V̂_{k−1} from the bound
in place of V_{k−1}); :meth:`Bound.stage_payoff` computes it from p directly.

The hybrid bound is exact (MPOMDP) for the last K steps and cheap before them:

    Y_0(s) = V_K(e_s),
    Y_j(s) = max_a { R(s,a) − α[per-step] g(e_s) + γ Σ_{s'} T[a,s,s'] Y_{j−1}(s') },
    V̂_k(b) = V_k(b) for k ≤ K,    V̂_k(b) = Σ_s b(s) Y_{k−K}(s) for k > K.

It is admissible because V_k is convex in b (ρ is convex: g concave), so revealing the state
can only raise the value (Jensen), step by step for the first k − K steps; the MDP bound is
the case K = 0.

Every stage term Σ_s R(s,a) β(s) − α·m·g(β/m) of a (possibly unnormalised) belief β is the
model's :meth:`~rhodec_mav.model.RhoDecPOMDP.stage_reward`, every terminal term its
:meth:`~rhodec_mav.model.RhoDecPOMDP.belief_cost`. :data:`BOUNDS` maps the names the planner's
``heuristic`` option takes to the classes; :func:`make_bound` builds one.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np

from rhodec_mav.belief import predict_all
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.belief_count import (  # noqa: F401 - re-exported
    CHUNK_FLOATS,
    BeliefMemo,
    count_backups,
)
from rhodec_mav.planners.errors import DeadlineReached, check_floats
from rhodec_mav.planners.qbg_games import bg_max

#: Memo values (beliefs × joint actions) kept per bound; past it the levels nearest the end
#: are evicted first (bounds memory in long runs: ≈ 10 bytes per value with the keys).
MEMO_LIMIT = 16_000_000


def history_masses(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For joint mass ``p[N, s]``: (P(θ)[N], b_θ[N, s]) with zero-mass rows left all-zero."""
    mass = p.sum(axis=-1)
    safe = np.where(mass > 0, mass, 1.0)
    return mass, p / safe[:, None]


class Bound:
    """Base class: immediate-stage parts shared by all bounds."""

    name = "bound"

    #: perf_counter() time after which a long bound computation raises DeadlineReached.
    stop_at: float | None = None

    def __init__(self, model: RhoDecPOMDP) -> None:
        self.model = model
        obj = model.objective
        self.per_step = bool(model.alpha) and obj.per_step
        self.terminal = bool(model.alpha) and obj.terminal

    def terminal_value(self, beliefs: np.ndarray) -> np.ndarray:
        """V_0(b) = −α [terminal] g(b) for beliefs ``B[N, s]``."""
        if not self.terminal:
            return np.zeros(beliefs.shape[0])
        return -self.model.belief_cost(beliefs, normalised=True)

    def future_mass(self, p: np.ndarray, k: int) -> np.ndarray:
        """Σ_z P(θ, z | a) V̂_k(τ(b_θ, a, z)) for every joint action: ``p[N, s]`` → ``[N, A]``."""
        raise NotImplementedError

    def value(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        """V̂_k(b) ≥ V_k(b) for beliefs ``B[N, s]``."""
        raise NotImplementedError

    def stage_payoff(self, p: np.ndarray, k: int) -> np.ndarray:
        """u[θ, a] = Σ_s p(θ,s) R(s,a) − α[per-step] P(θ) g(b_θ) + γ Σ_z P(θ,z|a) V̂_{k−1}(b').

        ``p[N, s]`` is the joint mass of N joint histories at a stage with k ≥ 1 steps to go;
        with k = 1 the future part is the exact terminal term. Returns ``u[N, A]``.
        """
        m = self.model
        u = m.stage_reward(p, belief_term=self.per_step)  # [N, A]
        if k - 1 > 0 or self.terminal:
            u = u + m.discount * self.future_mass(p, k - 1)
        return u

    def last_step_future(self, p: np.ndarray) -> np.ndarray:
        """Σ_z P(θ,z|a) V_1(τ(b_θ,a,z)) exactly, without normalising, when V_1 needs no
        expansion (no terminal term): V_1(b') = max_a' Σ R b' − α[per-step] g(b'), so

            Σ_z η V_1(b'_z) = Σ_z max_a' (J_z · R_a') − α Σ_z G(J_z),  G(J) = η g(J/η).

        ``p[N, s]`` → ``[N, A]``.
        """
        m = self.model
        J = predict_all(m, p)  # [N, A, Z, S']
        return m.stage_reward(J, belief_term=self.per_step).max(axis=-1).sum(axis=-1)


class MDPBound(Bound):
    """The MDP bound U_k(s) with g at point beliefs (cheap, loose)."""

    name = "mdp"

    def __init__(self, model: RhoDecPOMDP, start: np.ndarray | None = None) -> None:
        super().__init__(model)
        S = model.n_states
        eye = np.eye(S)
        #: r(e_s, a)[a, s]: the stage reward at point beliefs (g(e_s) instead of g(b)).
        self._point_reward = model.stage_reward(eye, belief_term=self.per_step, normalised=True).T
        if start is None:
            start = -model.belief_cost(eye, normalised=True) if self.terminal else np.zeros(S)
        self._U: list[np.ndarray] = [np.asarray(start, dtype=float)]

    def U(self, k: int) -> np.ndarray:  # noqa: N802 - paper notation
        """U_k(s), shape [S]."""
        m = self.model
        while len(self._U) <= k:
            prev = self._U[-1]
            q = self._point_reward + m.discount * m.expected_next(prev, by_action=True)  # [A, S]
            self._U.append(q.max(axis=0))
        return self._U[k]

    def future_mass(self, p: np.ndarray, k: int) -> np.ndarray:
        # Σ_z Σ_s' P(θ, s', z | a) U(s') = Σ_s p(θ, s) Σ_s' T[a, s, s'] U(s')
        if k == 0:
            if not self.terminal:
                return np.zeros((p.shape[0], self.model.n_joint_actions))
            # exact terminal term: needs the posterior beliefs
            return _exact_terminal_future(self, p)
        return p @ self.model.expected_next(self.U(k))

    def value(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        return beliefs @ self.U(k)


def _exact_terminal_future(bound: Bound, p: np.ndarray) -> np.ndarray:
    """Σ_z P(θ,z|a)·(−α g(τ(b_θ,a,z))) for ``p[N, s]`` → ``[N, A]``."""
    J = predict_all(bound.model, p)  # [N, A, Z, S']
    return -bound.model.belief_cost(J).sum(axis=-1)


class MPOMDPBound(Bound):
    """The centralized MPOMDP value by exact belief-tree backups, memoised per distinct joint
    belief (many joint histories share one). The memo holds, per steps-to-go k and belief b,
    the vector over joint actions

        W_k(b)[a] = Σ_z η(z | b, a) V_k(τ(b, a, z)),

    from which V_{k+1}(b) = max_a [Σ_s R(s,a) b(s) − α[per-step] g(b) + γ W_k(b)[a]] and a
    node's future payoff P(θ)·W_k(b_θ) follow without recomputation."""

    name = "mpomdp"

    def __init__(self, model: RhoDecPOMDP) -> None:
        super().__init__(model)
        self._memo: dict[int, BeliefMemo] = {}
        self.backups = 0

    def value(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        if k == 0:
            return self.terminal_value(beliefs)
        m = self.model
        q = m.stage_reward(beliefs, belief_term=self.per_step, normalised=True)
        if k - 1 > 0 or self.terminal:
            q = q + m.discount * self.future(beliefs, k - 1)
        return q.max(axis=1)

    def future(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        """W_k(b)[a] for normalised beliefs ``B[N, s]`` → ``[N, A]`` (memoised)."""
        A = self.model.n_joint_actions
        N = beliefs.shape[0]
        if k == 0 and not self.terminal:
            return np.zeros((N, A))
        memo = self._memo.get(k)
        if memo is None:
            memo = self._memo[k] = BeliefMemo(self.model.n_states)
        total = sum(x.size for x in self._memo.values()) * A
        if total > MEMO_LIMIT:
            # evict the levels with the fewest steps to go first: they are the largest and
            # the cheapest to recompute, the shallow ones are what the search reuses
            for kk in sorted(self._memo):
                total -= self._memo[kk].size * A
                self._memo[kk].clear()
                if total <= MEMO_LIMIT // 2:
                    break
        keys = memo.keys(beliefs)
        out, found = memo.lookup(keys, A)
        if not found.all():
            miss = np.flatnonzero(~found)
            uk, first, inverse = np.unique(keys[miss], return_index=True, return_inverse=True)
            rows = miss[first]
            vals = np.empty((rows.size, A))
            m = self.model
            step = max(1, CHUNK_FLOATS // (A * m.n_joint_observations * m.n_states))
            for c in range(0, rows.size, step):
                if self.stop_at is not None and time.perf_counter() > self.stop_at:
                    raise DeadlineReached
                vals[c : c + step] = self._future_direct(beliefs[rows[c : c + step]], k)
            self.backups += rows.size
            memo.insert(uk, vals)
            out[miss] = vals[inverse.reshape(-1)]
        return out

    def _future_direct(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        m = self.model
        if k == 1 and not self.terminal:
            return self.last_step_future(beliefs)
        J = predict_all(m, beliefs)  # [n, A, Z, S']
        if k == 0:  # terminal term only
            return -m.belief_cost(J).sum(axis=-1)
        eta = J.sum(axis=-1)
        ok = eta > 1e-300
        vals = np.zeros_like(eta)
        vals[ok] = eta[ok] * self.value(J[ok] / eta[ok][:, None], k)
        return vals.sum(axis=-1)

    def future_mass(self, p: np.ndarray, k: int) -> np.ndarray:
        mass, b = history_masses(p)
        return mass[:, None] * self.future(b, k)


def _rule_table(model: RhoDecPOMDP) -> np.ndarray:
    """One-hot X[r, z_f, a_f] over the joint rules of all agents but the last: each agent
    i < n maps its last observation z_i to an action β_i(z_i); z_f, a_f are the flat joint
    observation and action of agents 1..n−1 (last agent fastest; r enumerates the agents'
    rules in the same order, each rule's first observation most significant)."""
    n = model.n_agents
    tables = [
        np.array(list(itertools.product(range(model.n_actions[i]), repeat=model.n_observations[i])))
        .reshape(-1, model.n_observations[i])
        for i in range(n - 1)
    ]
    B = [len(t) for t in tables]
    Zs = list(model.n_observations[: n - 1])
    grids = np.meshgrid(*[np.arange(b) for b in B], *[np.arange(z) for z in Zs], indexing="ij")
    acts = [tables[i][grids[i], grids[n - 1 + i]] for i in range(n - 1)]
    af = np.ravel_multi_index(acts, model.n_actions[: n - 1]).reshape(math.prod(B), -1)
    Af = math.prod(model.n_actions[: n - 1])
    X = np.zeros(af.shape + (Af,))
    np.put_along_axis(X, af[..., None], 1.0, axis=-1)
    return X


class QBGBound(MPOMDPBound):
    """Q_BG: the value under one-step-delayed communication (Oliehoek et al. 2008) with
    belief-dependent rewards. The team knows the joint history up to t − 1 and each agent its
    own last observation, so the centralized max over next actions becomes a Bayesian game:

        W_k(b)[a] = max_{β = (β_1..β_n), β_i: Z_i → A_i} Σ_z η(z|b,a) Q_k(τ(b,a,z), β(z)),
        Q_k(b', a') = Σ_s R(s,a') b'(s) − α[per-step] g(b') + γ W_{k−1}(b')[a'].

    It is admissible (agents with more information can only do better) and at least as tight
    as the MPOMDP bound. Each game is solved exactly by enumerating the rules of agents
    1..n−1 (vectorised over all beliefs) with the last agent best-responding.
    """

    name = "qbg"

    def __init__(self, model: RhoDecPOMDP) -> None:
        super().__init__(model)
        self._table: np.ndarray | None = None

    @property
    def _X(self) -> np.ndarray | None:
        """The rule table of :func:`_rule_table`, built on first use (its size is checked
        against the search's memory budget: |A_1|^|Z_1|·… rules can be huge)."""
        m = self.model
        if m.n_agents == 1:
            return None
        if self._table is None:
            pairs = zip(m.n_actions[:-1], m.n_observations[:-1], strict=True)
            rules = math.prod(a**z for a, z in pairs)
            zf, af = math.prod(m.n_observations[:-1]), math.prod(m.n_actions[:-1])
            check_floats(float(rules) * zf * af, "the Q_BG rule table")
            self._table = _rule_table(m)
        return self._table

    def _bg_max(self, Q: np.ndarray) -> np.ndarray:
        """``Q[..., z, a']`` (joint z, a') → the decentralised max over β, shape ``[...]``
        (:func:`~rhodec_mav.planners.qbg_games.bg_max`: chunked within the memory budget,
        stopping at the deadline)."""
        m, X = self.model, self._X
        if X is None:
            return Q.max(axis=-1).sum(axis=-1)
        return bg_max(X, Q, m.n_observations[-1], m.n_actions[-1], self.stop_at)

    def _future_direct(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        m = self.model
        J = predict_all(m, beliefs)  # [n, A, Z, S']
        if k == 0:
            return -m.belief_cost(J).sum(axis=-1)
        if k == 1 and not self.terminal:
            return self._bg_max(m.stage_reward(J, belief_term=self.per_step))  # η·Q_1
        eta = J.sum(axis=-1)
        ok = eta > 1e-300
        Q = np.zeros(eta.shape + (m.n_joint_actions,))
        posts = J[ok] / eta[ok][:, None]
        q = m.stage_reward(posts, belief_term=self.per_step, normalised=True)
        q = q + m.discount * self.future(posts, k - 1)
        Q[ok] = eta[ok][:, None] * q
        return self._bg_max(Q)


class _WithExactPart(Bound):
    """A bound that is exact near the end through ``self.exact`` (an MPOMDPBound); the
    planner's deadline is the exact part's."""

    exact: MPOMDPBound

    @property
    def stop_at(self) -> float | None:  # type: ignore[override]
        return self.exact.stop_at

    @stop_at.setter
    def stop_at(self, value: float | None) -> None:
        self.exact.stop_at = value


class HybridBound(_WithExactPart):
    """Exact MPOMDP for the last ``depth`` steps, MDP backups of V_depth(e_s) before them."""

    name = "hybrid"

    def __init__(self, model: RhoDecPOMDP, depth: int = 2) -> None:
        super().__init__(model)
        self.depth = depth
        self.exact = MPOMDPBound(model)
        self._far: MDPBound | None = None

    def _far_bound(self) -> MDPBound:
        if self._far is None:
            start = self.exact.value(np.eye(self.model.n_states), self.depth)
            self._far = MDPBound(self.model, start=start)
        return self._far

    def value(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        if k <= self.depth:
            return self.exact.value(beliefs, k)
        return self._far_bound().value(beliefs, k - self.depth)

    def future_mass(self, p: np.ndarray, k: int) -> np.ndarray:
        if k <= self.depth:
            return self.exact.future_mass(p, k)
        return p @ self.model.expected_next(self._far_bound().U(k - self.depth))


#: Interpolations at most per backed-up level of :class:`GridBound` (M·|A|·|Z| for M
#: vertices): sets the grid resolution.
GRID_POINTS_PER_LEVEL = 1 << 19
#: Largest grid resolution :class:`GridBound` picks.
GRID_MAX_RESOLUTION = 64


def grid_vertices(n_states: int, resolution: int) -> np.ndarray:
    """Every belief whose entries are multiples of 1/r: ``[M, S]``, M = C(r+S−1, S−1)."""
    S, r = n_states, resolution
    rows = []
    for bars in itertools.combinations(range(r + S - 1), S - 1):
        edges = (-1, *bars, r + S - 1)
        rows.append([edges[i + 1] - edges[i] - 1 for i in range(S)])
    return np.array(rows, dtype=float).reshape(-1, S) / r


def grid_resolution(n_states: int, max_vertices: int) -> int:
    """The finest resolution r ≤ GRID_MAX_RESOLUTION with at most ``max_vertices`` vertices
    (at least 1: the corners, which gives the state-revealing bound)."""
    r = 1
    while r < GRID_MAX_RESOLUTION and math.comb(r + n_states, n_states - 1) <= max_vertices:
        r += 1
    return r


class FreudenthalGrid:
    """Piecewise-linear interpolation on Freudenthal's triangulation of the belief simplex
    (Lovejoy 1991) at resolution r.

    A belief b[S] maps to x_i = r Σ_{j≥i} b_j (x_0 = r, non-increasing); with v = ⌊x⌋,
    d = x − v and p the order of d descending (index 0 last), the simplex containing x has
    the vertices v^1 = v, v^{k+1} = v^k + e_{p_k} and barycentric weights
    λ_{k+1} = d_{p_k} − d_{p_{k+1}}, λ_1 = 1 − Σ_{k>1} λ_k, so x = Σ_k λ_k v^k. Vertices are
    grid beliefs (entries multiples of 1/r). For a convex V and values V̄(v) ≥ V(v) at the
    vertices, Σ_k λ_k V̄(v^k) ≥ V(b) (Jensen), which is what :class:`GridBound` needs.
    """

    def __init__(self, n_states: int, resolution: int) -> None:
        self.S, self.r = n_states, resolution
        self.beliefs = grid_vertices(n_states, resolution)  # [M, S]
        x = self._x(self.beliefs)
        v = np.rint(x).astype(np.int64)
        rng = np.random.default_rng(0xF2E0)
        self._mult = rng.integers(1, 2**62, size=n_states, dtype=np.int64) | 1
        codes = self._code(v)
        order = np.argsort(codes)
        self._codes, self._index = codes[order], order
        if np.unique(codes).size != codes.size:  # pragma: no cover - 2^-64 per pair
            raise RuntimeError("grid vertex hash collision")

    @property
    def size(self) -> int:
        return self.beliefs.shape[0]

    def _x(self, beliefs: np.ndarray) -> np.ndarray:
        x = self.r * np.cumsum(beliefs[:, ::-1], axis=1)[:, ::-1]
        x[:, 0] = self.r
        return x

    def _code(self, v: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore"):
            return (v * self._mult).sum(axis=-1)

    def weights(self, beliefs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(vertex indices ``[N, S]``, weights ``[N, S]``) with b = Σ_k w_k · vertex_k."""
        N, S = beliefs.shape
        x = np.minimum(self._x(beliefs), self.r)
        v = np.floor(x)
        d = x - v
        key = d.copy()
        key[:, 0] = -1.0  # x_0 = r is a vertex coordinate: never stepped
        p = np.argsort(-key, axis=1, kind="stable")
        ds = np.take_along_axis(d, p, axis=1)
        ds[:, -1] = 0.0
        lam = np.empty((N, S))
        lam[:, 1:] = ds[:, :-1] - ds[:, 1:]
        lam[:, 0] = 1.0 - lam[:, 1:].sum(axis=1)
        # vertex k = v + Σ_{j<k} e_{p_j}: code (linear, mod 2^64) code(v) + Σ_{j<k} mult[p_j]
        vi = v.astype(np.int64)
        codes = np.zeros((N, S), dtype=np.int64)
        codes[:, 0] = self._code(vi)
        with np.errstate(over="ignore"):
            codes[:, 1:] = self._mult[p[:, :-1]]
            np.cumsum(codes, axis=1, out=codes)
        pos = np.searchsorted(self._codes, codes)
        pos[pos == self._codes.size] = 0
        idx = self._index[pos].reshape(N, S)
        # zero-weight steps may leave the grid (e.g. past x_0); their weight is 0 anyway
        bad = self._codes[pos].reshape(N, S) != codes.reshape(N, S)
        if np.any(bad & (lam > 1e-12)):  # pragma: no cover - guarded by construction
            raise RuntimeError("belief outside the grid simplex")
        idx[bad] = 0
        lam[bad] = 0.0
        return idx, lam

    def interpolate(self, values: np.ndarray, beliefs: np.ndarray) -> np.ndarray:
        """Σ_k λ_k values[vertex_k] for beliefs ``B[N, S]`` (values ``[M]``) → ``[N]``."""
        idx, lam = self.weights(beliefs)
        return (values[idx] * lam).sum(axis=1)


class GridBound(_WithExactPart):
    """Exact (``exact``: mpomdp or qbg) for the last ``depth`` steps; before them the
    grid-interpolated centralized value (Lovejoy's upper bound), tighter than revealing the
    state because beliefs are kept at resolution 1/r:

        V̄_k(v) = V_k(v) (exact)                                     for k ≤ depth,
        V̄_k(v) = max_a [ Σ_s v(s) R(s,a) − α[per-step] g(v)
                          + γ Σ_z η(z|v,a) I[V̄_{k−1}](τ(v,a,z)) ]      for k > depth,
        V̂_k(b) = V_k(b) for k ≤ depth,     V̂_k(b) = I[V̄_k](b) for k > depth,

    at the grid vertices v, I[·] the interpolation of :class:`FreudenthalGrid`. Admissible:
    V_k is convex (ρ convex), so by induction V̄_k(v) ≥ V_k(v) and I[V̄_k](b) ≥ V_k(b).
    Cost per level: M·|A|·|Z| interpolations (M vertices), whatever the horizon.
    """

    name = "grid"

    def __init__(
        self,
        model: RhoDecPOMDP,
        depth: int = 1,
        exact: str = "mpomdp",
        resolution: int | None = None,
    ) -> None:
        super().__init__(model)
        self.depth = depth
        self.exact: MPOMDPBound = QBGBound(model) if exact == "qbg" else MPOMDPBound(model)
        self.resolution = resolution or grid_resolution(
            model.n_states,
            GRID_POINTS_PER_LEVEL // (model.n_joint_actions * model.n_joint_observations),
        )
        self._grid: FreudenthalGrid | None = None
        self._V: list[np.ndarray] = []  # V̄_k at the vertices, k = 0, 1, …

    def grid(self) -> FreudenthalGrid:
        if self._grid is None:
            self._grid = FreudenthalGrid(self.model.n_states, self.resolution)
        return self._grid

    def vertex_values(self, k: int) -> np.ndarray:
        """V̄_k at the grid vertices, ``[M]``."""
        grid = self.grid()
        while len(self._V) <= k:
            j = len(self._V)
            if j <= self.depth:
                self._V.append(self.exact.value(grid.beliefs, j))
                continue
            if self.stop_at is not None and time.perf_counter() > self.stop_at:
                raise DeadlineReached
            m = self.model
            q = m.stage_reward(grid.beliefs, belief_term=self.per_step, normalised=True)
            q = q + m.discount * self._interp_future(grid.beliefs, j - 1)
            self._V.append(q.max(axis=1))
        return self._V[k]

    def _interp_future(self, p: np.ndarray, k: int) -> np.ndarray:
        """Σ_z P(z, ·|a) I[V̄_k](τ) for mass ``p[N, s]`` → ``[N, A]``."""
        values = self.vertex_values(k)
        m = self.model
        out = np.empty((p.shape[0], m.n_joint_actions))
        AZ = m.n_joint_actions * m.n_joint_observations  # (J: ≤ 2^22 floats per chunk)
        step = max(1, min((1 << 14) // AZ, (1 << 22) // (AZ * m.n_states)))
        for c in range(0, p.shape[0], step):
            if self.stop_at is not None and time.perf_counter() > self.stop_at:
                raise DeadlineReached
            J = predict_all(m, p[c : c + step])  # [n, A, Z, S']
            eta = J.sum(axis=-1)
            ok = eta > 1e-300
            vals = np.zeros_like(eta)
            vals[ok] = eta[ok] * self.grid().interpolate(values, J[ok] / eta[ok][:, None])
            out[c : c + step] = vals.sum(axis=-1)
        return out

    def value(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        if k <= self.depth:
            return self.exact.value(beliefs, k)
        return self.grid().interpolate(self.vertex_values(k), beliefs)

    def future_mass(self, p: np.ndarray, k: int) -> np.ndarray:
        if k <= self.depth:
            return self.exact.future_mass(p, k)
        return self._interp_future(p, k)


#: The bounds by the name the planner's ``heuristic`` option (CLI ``--heuristic``, mission
#: key ``planner.heuristic``) takes.
BOUNDS: dict[str, type[Bound]] = {
    "mpomdp": MPOMDPBound,
    "qbg": QBGBound,
    "mdp": MDPBound,
    "hybrid": HybridBound,
    "grid": GridBound,
}


def make_bound(name: str, model: RhoDecPOMDP) -> Bound:
    """The bound ``name`` (a key of :data:`BOUNDS`) of ``model``, with its default options;
    an unknown name raises ValueError listing the known ones."""
    try:
        return BOUNDS[name](model)
    except KeyError:
        raise ValueError(f"heuristic {name!r} is not one of: {', '.join(BOUNDS)}") from None

"""Multi-agent A* (Szer et al. 2005) for ρDec-POMDPs, in the generalized, incrementally
expanded form of Oliehoek et al. (GMAA*-ICE): best-first search over partial joint policies
φ_t = (δ_0, …, δ_{t−1}).

A node φ_t carries its joint mass p_t[θ^1, …, θ^n, s] = P(θ_t, s_t | φ_t, b0) over (clustered)
individual histories and its exact value V(φ_t) of stages 0..t−1. Its children
φ_{t+1} = (φ_t, δ_t) are the joint policies of the stage-t Bayesian game with payoff
u[θ, a] = P(θ)·Q̂_{h−t}(b_θ, a) (heuristics.py), so that

    F(φ_{t+1}) = V(φ_t) + γ^t Σ_θ u[θ, δ_t(θ)]   ≥   the value of every completion of φ_{t+1}

(admissible because Q̂ uses an upper bound for the stages after t). At the last stage the
payoff is exact and the best completion of φ_{h−1} is found by solving its Bayesian game
exactly (bayesian_game.py). A node φ_{h−2} whose two-stage game is small is completed the same
way in one step: its agents' actions are macro-actions (a^i, β^i) — an action now and a rule
β^i: Z_i → A_i for the last stage — with the exact two-step payoff (:func:`two_stage_payoff`),
so the search never opens the (many, nearly equal) last-stage nodes below it. The search
stops when no open F beats the best complete policy.

Incremental expansion: a node's children are produced lazily in descending F, either from a
sorted full enumeration (few children) or from a best-first branch and bound over the stage
game (:class:`~rhodec_mav.planners.bayesian_game.BGPolicyStream`); a node waits in the open
list under the F of its next child, so no node ever materialises all its children.

Re-scoring: a node that keeps giving children that beat the incumbent sits on a plateau of
nearly equal F. After ``UPGRADE_AFTER`` children its remaining children are re-scored by a
tighter admissible payoff — the two-step-delayed payoff (:func:`delayed_payoff`: the joint
history is shared, then two stages are played decentralised), and three stages from the end
that payoff with Lagrange multipliers on the consistency it relaxes
(:func:`lagrangian_delayed_payoff`) — and the children already taken are skipped
(:class:`_UnseenChildren`). Every child's F is still an upper bound, so the search stays exact.

Lossless clustering: two histories θ^i, θ'^i of agent i are merged when
P(s, θ^{−i} | θ^i) = P(s, θ^{−i} | θ'^i) for all (s, θ^{−i}). Then for every θ^{−i} the joint
beliefs b(θ^i, θ^{−i}) and b(θ'^i, θ^{−i}) are equal and the conditional distributions of
everything that follows are equal under any continuation, so both histories have the same
value under the same continuation — including the belief terms −α g(b), which depend on the
history only through the joint belief. Giving them one continuation loses nothing; histories
of probability zero form one cluster (their actions do not matter).

Belief-dependent rewards need nothing else: −α g(b_θ) of the current stage is exact in u and
the bounds treat it as part of the centralized value.

Anytime: with a deadline the search returns the best complete policy found so far with its
exact value and the current upper bound (the best open F), or — when none is complete yet — a
fallback (the best constant joint action, valued exactly) with the root's bound. A memory
limit stops the search the same way.

Tie-breaking (deterministic): larger F first; among equal F the deeper node (closer to a
complete policy); then the earlier generated. A node's children come in descending F; equal F
in enumeration order (sorted children) or generation order (branch and bound).
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rhodec_mav.belief import predict_all
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import PlannerError, Solution
from rhodec_mav.planners.bayesian_game import (
    BGPolicyStream,
    BGStats,
    alternating_maximisation,
    solve_bayesian_game,
)
from rhodec_mav.planners.heuristics import (
    BeliefMemo,
    Bound,
    DeadlineReached,
    SearchMemoryExceeded,
    count_backups,
    make_bound,
)
from rhodec_mav.policy import JointPolicy, LocalPolicy, evaluate_batch, joint_action_grid, propagate

#: Children per node up to which they are enumerated and sorted (vectorised) instead of
#: produced by branch and bound.
ENUMERATE_LIMIT = 4096
#: Default memory limit of the search (open nodes and their branch-and-bound frontiers).
DEFAULT_MEMORY_MB = 4096.0
#: ``heuristic="auto"`` uses the MPOMDP bound up to this horizon and Q_BG beyond.
AUTO_MPOMDP_UP_TO = 3
#: ``heuristic="auto"`` switches to the grid bound when the exact bound at the root would
#: need more belief backups than this (each costs |A|·|Z| belief updates), as counted by
#: :func:`~rhodec_mav.planners.heuristics.count_backups` before the search starts.
AUTO_EXACT_BACKUPS = 1 << 20
#: ... or this many for two agents without a deadline: a search that must prove optimality
#: is long anyway, and the exact bound makes it far shorter (MAV final h5: 2^24 backups,
#: 132 s at the root; optimal in 336 s with qbg, while grid's F was still 0.12 too high
#: after 240 s).
AUTO_EXACT_BACKUPS_UNTIMED = 1 << 25
#: The deadline fallback is valued exactly up to this many joint histories, else estimated.
FALLBACK_EXACT_HISTORIES = 1 << 16
FALLBACK_EPISODES = 128
#: Rounding used to detect probabilistically equivalent histories.
CLUSTER_DECIMALS = 12
#: A node two stages from the end is completed by one Bayesian game over two-stage
#: macro-actions (:func:`two_stage_payoff`) when its tensors have at most this many entries.
TWO_STAGE_LIMIT = 1 << 23
#: A node three or more stages from the end is re-scored by the two-step-delayed payoff
#: (tightened by Lagrange multipliers three stages from the end) once this many of its
#: children have been taken and it still has children that beat the incumbent.
UPGRADE_AFTER = 64
#: Entries of the inner two-stage games :func:`delayed_payoff` builds at once, at most.
DELAYED_CHUNK = 1 << 21
#: The two-step-delayed payoff is used for a node whose inner games have at most this many
#: entries in all (their number is the node's joint histories × joint actions).
DELAYED_LIMIT = 1 << 25
#: Subgradient steps of :func:`lagrangian_delayed_payoff`, at most (each solves the node's
#: joint histories × joint actions inner games once).
LAGRANGE_STEPS = 60
#: Polyak step factor of that descent (in (0, 2); 1.8 measured fastest on MAV final h5).
LAGRANGE_STEP = 1.8
#: The descent stops once the bound's excess over the target is this fraction of the first.
LAGRANGE_GAP = 0.02
#: The Lagrangian tightening is used for a node whose inner games have at most this many
#: entries in all (they are all kept at once).
LAGRANGE_LIMIT = 1 << 25
#: Floats of two-stage payoff rows memoised per search (:class:`TwoStageRows`; 256 MB).
TWO_STAGE_ROWS_FLOATS = 1 << 25
#: Without an incumbent yet, a node two stages from the end whose two-stage game is larger
#: (up to this many entries) still gives one: the game's alternating-maximisation policy.
FIRST_INCUMBENT_LIMIT = 1 << 24


def _tol(x: float) -> float:
    return 1e-9 * max(1.0, abs(x)) if math.isfinite(x) else 0.0


class _SortedChildren:
    """All children scored by one tensor contraction, sorted by F (for few children)."""

    def __init__(self, f: np.ndarray, choices: list[np.ndarray]) -> None:
        self.order = np.argsort(-f, kind="stable")
        self.f = f[self.order]
        self.choices = choices
        self.rank = 0

    def peek(self, threshold: float) -> float | None:
        if self.rank < self.f.size and self.f[self.rank] > threshold + _tol(threshold):
            return float(self.f[self.rank])
        self.rank = self.f.size
        return None

    def pop(self) -> tuple[float, tuple[np.ndarray, ...]]:
        cid = int(self.order[self.rank])
        v = float(self.f[self.rank])
        self.rank += 1
        picks = np.unravel_index(cid, [c.shape[0] for c in self.choices])
        return v, tuple(self.choices[i][picks[i]] for i in range(len(self.choices)))

    def floats(self) -> int:
        return self.f.size * 2


class _StreamChildren:
    """Children from the stage game's best-first branch and bound, in BG units."""

    def __init__(
        self,
        u: np.ndarray,
        offset: float,
        scale: float,
        stop_at: float | None = None,
        max_floats: float | None = None,
        best_value: float = -math.inf,
    ) -> None:
        self.stream = BGPolicyStream(u, stop_at, max_floats)
        self.offset, self.scale = offset, scale

    def peek(self, threshold: float) -> float | None:
        v = self.stream.peek((threshold - self.offset) / self.scale)
        return None if v is None else self.offset + self.scale * v

    def pop(self) -> tuple[float, tuple[np.ndarray, ...]]:
        v, rules = self.stream.pop()
        return self.offset + self.scale * v, rules

    def floats(self) -> int:
        return self.stream.floats()


@dataclass(eq=False)
class _Node:
    stage: int
    p: np.ndarray  # [C_1, ..., C_n, S] over clusters
    value: float  # V(φ_t), discounted, stages < t
    rules: tuple[tuple[np.ndarray, ...], ...]  # rules[i][t] over agent i's clusters at stage t
    maps: tuple[tuple[np.ndarray, ...], ...]  # maps[i][t-1]: (cluster_{t-1}·Z_i + z) → cluster_t
    children: _SortedChildren | _StreamChildren | _UnseenChildren | None = None
    floats: int = field(default=0)
    #: Children taken so far; keys of their rules (on active histories) when the node may
    #: be re-scored; whether it has been.
    taken: int = 0
    seen: set[bytes] | None = None
    rescored: bool = False


def _rules_key(rules: tuple[np.ndarray, ...], active: list[np.ndarray]) -> bytes:
    """A child's identity: its rules' actions at the node's histories of positive mass."""
    return b"|".join(
        np.asarray(r, dtype=np.int64)[a].tobytes() for r, a in zip(rules, active, strict=True)
    )


class _UnseenChildren:
    """A re-scored node's children (from a tighter table) less those already taken."""

    def __init__(
        self,
        inner: _SortedChildren | _StreamChildren,
        seen: set[bytes],
        active: list[np.ndarray],
    ) -> None:
        self.inner, self.seen, self.active = inner, seen, active
        self.pending: tuple[float, tuple[np.ndarray, ...]] | None = None

    def peek(self, threshold: float) -> float | None:
        while self.pending is None:
            if self.inner.peek(threshold) is None:
                return None
            f, rules = self.inner.pop()
            if _rules_key(rules, self.active) not in self.seen:
                self.pending = (f, rules)
        f = self.pending[0]
        return f if f > threshold + _tol(threshold) else None

    def pop(self) -> tuple[float, tuple[np.ndarray, ...]]:
        assert self.pending is not None, "pop() without a successful peek()"
        item, self.pending = self.pending, None
        return item

    def floats(self) -> int:
        # the keys (all of one length) and ≈ 64 bytes of set slot and object header each
        per_key = (len(next(iter(self.seen))) + 64) // 8 if self.seen else 0
        return self.inner.floats() + per_key * len(self.seen)


def _choice_table(n_actions: int, active: np.ndarray, n_hist: int) -> np.ndarray:
    """All decision rules of one agent over its histories: [R, H]; inactive histories → 0."""
    if len(active) == 0:
        return np.zeros((1, n_hist), dtype=np.int64)
    combos = np.array(list(itertools.product(range(n_actions), repeat=len(active))), dtype=np.int64)
    table = np.zeros((combos.shape[0], n_hist), dtype=np.int64)
    table[:, active] = combos
    return table


def cluster_histories(p: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Merge probabilistically equivalent histories of every agent (lossless clustering).

    ``p[H_1, …, H_n, s]`` → (clustered mass ``p'[C_1, …, C_n, s]``, per agent the map
    history → cluster). Agents are clustered in turn; zero-mass histories form one cluster.
    """
    n = p.ndim - 1
    maps = []
    for i in range(n):
        x = np.moveaxis(p, i, 0)
        H = x.shape[0]
        flat = x.reshape(H, -1)
        mass = flat.sum(axis=1)
        keys: dict[bytes, int] = {}
        cmap = np.empty(H, dtype=np.int64)
        zero_cluster = -1
        normed = np.round(flat / np.where(mass > 0, mass, 1.0)[:, None], CLUSTER_DECIMALS) + 0.0
        for h in range(H):
            if mass[h] <= 0.0:
                if zero_cluster < 0:
                    zero_cluster = len(keys)
                    keys[b"zero"] = zero_cluster
                cmap[h] = zero_cluster
                continue
            k = normed[h].tobytes()
            c = keys.get(k)
            if c is None:
                c = keys[k] = len(keys)
            cmap[h] = c
        nc = len(keys)
        if nc < H:
            merged = np.zeros((nc,) + x.shape[1:])
            np.add.at(merged, cmap, x)
            p = np.moveaxis(merged, 0, i)
        maps.append(cmap)
    return p, maps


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


def _stage_reward(model: RhoDecPOMDP, bound: Bound, P: np.ndarray) -> np.ndarray:
    """r[N, a] = Σ_s P[N, s] R(s, a) − α[per-step] G(P[N]): this stage's mass-weighted reward
    of unnormalised masses ``P[N, s]`` (G(J) = η g(J/η), 1-homogeneous)."""
    r = P @ model.R
    if bound.per_step:
        r = r - model.alpha * model.uncertainty.mass_weighted(P)[:, None]
    return r


def _two_stage_rows(model: RhoDecPOMDP, bound: Bound, P: np.ndarray, k: int) -> np.ndarray:
    """:func:`two_stage_payoff` for masses ``P[N, s]`` → ``u[N, M]`` (flat joint macros)."""
    n, S = model.n_agents, model.n_states
    N, A = P.shape[0], model.n_joint_actions
    r = _stage_reward(model, bound, P)  # [N, A]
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
    r = _stage_reward(model, bound, p)  # [N, A]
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
    r = _stage_reward(model, bound, P)  # [N, A]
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
            best <= target + _tol(target)  # no child can beat the target: all are pruned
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


class MAAStar:
    """Optimal planner: MAA* (GMAA*-ICE) with an admissible heuristic.

    ``heuristic``: ``auto`` (default: ``mpomdp`` up to horizon 3 and for more than two
    agents, ``qbg`` beyond — the cheaper one where it is fast enough, the tighter one where
    the search dominates — and ``grid`` when the exact bound at the root would need more than
    ``AUTO_EXACT_BACKUPS`` belief backups, ``AUTO_EXACT_BACKUPS_UNTIMED`` for two agents
    without a deadline), ``grid`` (exact last step, grid-interpolated
    centralized value before it),
    ``mpomdp`` (centralized value), ``qbg`` (one-step-delayed communication, tighter),
    ``hybrid`` (mpomdp for the last 2 steps, MDP backups beyond) or ``mdp`` (cheap, loose).
    ``clustering``: lossless history clustering (default on). ``incremental``: lazy children
    by branch and bound when a node has more than ``ENUMERATE_LIMIT`` (default on; off means
    every node's children are enumerated). ``two_stage``: a node two stages before the end
    is completed exactly by one Bayesian game over two-stage macro-actions
    (:func:`two_stage_payoff`) instead of by searching its children (default on; used when
    the game has at most ``TWO_STAGE_LIMIT`` entries). ``delayed``: with two
    agents, a node three or more stages before the end that has given ``UPGRADE_AFTER``
    children and still has better ones is re-scored by the two-step-delayed payoff
    (:func:`delayed_payoff`, tighter than the heuristic's own; default on, up to
    ``DELAYED_LIMIT`` inner-game entries) — ``lagrangian`` (default on): three stages
    before the end, tightened further by Lagrange multipliers towards the incumbent
    (:func:`lagrangian_delayed_payoff`). Nodes that are left quickly never pay for it.
    ``memory_mb``: stop (anytime answer) above it.
    """

    def __init__(
        self,
        heuristic: str = "auto",
        *,
        clustering: bool = True,
        incremental: bool = True,
        two_stage: bool = True,
        delayed: bool = True,
        lagrangian: bool = True,
        memory_mb: float = DEFAULT_MEMORY_MB,
        max_children: int = 1 << 22,
    ) -> None:
        self.heuristic = heuristic
        self.clustering = clustering
        self.incremental = incremental
        self.two_stage = two_stage
        self.delayed = delayed
        self.lagrangian = lagrangian
        self.memory_mb = memory_mb
        self.max_children = max_children
        flags = (
            [heuristic]
            + (["no-cluster"] if not clustering else [])
            + (["no-ice"] if not incremental else [])
            + (["one-stage"] if not two_stage else [])
            + (["no-delay"] if not delayed else [])
            + (["no-lagrange"] if delayed and not lagrangian else [])
        )
        self.name = f"maa*({','.join(flags)})"
        self._bounds: dict[tuple[int, str], tuple[RhoDecPOMDP, Bound]] = {}
        self._rows: TwoStageRows | None = None
        #: Multipliers of the last tightened game per shape (warm starts, per solve).
        self._duals: dict[tuple[int, ...], np.ndarray] = {}

    def heuristic_for(self, horizon: int, n_agents: int = 2) -> str:
        """The bound used: ``auto`` picks qbg for two agents beyond horizon 3 (its backups
        enumerate the joint rules of n − 1 agents, too costly for more), else mpomdp."""
        if self.heuristic != "auto":
            return self.heuristic
        return "qbg" if horizon > AUTO_MPOMDP_UP_TO and n_agents == 2 else "mpomdp"

    def bound_for(self, model: RhoDecPOMDP, horizon: int = 1, name: str | None = None) -> Bound:
        """The heuristic ``name`` (default: :meth:`heuristic_for`) of ``model``, kept between
        solves (its memo is belief-keyed)."""
        name = name or self.heuristic_for(horizon, model.n_agents)
        key = (id(model), name)
        entry = self._bounds.get(key)
        if entry is None or entry[0] is not model:
            if len(self._bounds) > 8:
                self._bounds.clear()
            entry = (model, make_bound(name, model))
            self._bounds[key] = entry
        return entry[1]

    # ---------------------------------------------------------------------------------
    def solve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, deadline: float | None = None
    ) -> Solution:
        start = time.perf_counter()
        stop_at = None if deadline is None else start + float(deadline)
        n, h, gamma = model.n_agents, horizon, model.discount
        bound_name = self.heuristic_for(h, n)
        bound = self.bound_for(model, h, bound_name)
        bound.stop_at = stop_at
        bg_stats = BGStats()
        self._rows = TwoStageRows(model.n_states, TWO_STAGE_ROWS_FLOATS)
        self._duals = {}
        counter = itertools.count()
        stats: dict[str, float | int | str] = {"expanded": 0, "generated": 0, "bg_solves": 0}
        mem_limit = self.memory_mb * 1e6 / 8.0  # floats
        mem = 0

        root = _Node(
            0,
            np.asarray(b0, dtype=float).reshape((1,) * n + (-1,)),
            0.0,
            tuple(() for _ in range(n)),
            tuple(() for _ in range(n)),
        )
        best_value = -math.inf
        best: _Node | None = None
        best_rules: tuple[tuple[np.ndarray, ...], ...] | None = None
        heap: list[tuple[float, int, int, _Node]] = []
        stopped = ""
        # F of the entry being processed: if the deadline interrupts its expansion, its
        # subtree is in neither the heap nor the incumbent, so the upper bound must include it
        in_flight = -math.inf
        root_bound = math.inf
        try:
            if self._completes(model, root, h):
                res = self._complete(model, bound, root, h, gamma, best_value, bg_stats)
                stats["bg_solves"] = 1
                assert res is not None
                best_value, best_rules = res
                best = root
                root_bound = best_value
            else:
                if self.heuristic == "auto":
                    limit = AUTO_EXACT_BACKUPS
                    if deadline is None and n == 2:
                        limit = AUTO_EXACT_BACKUPS_UNTIMED
                    n_backups = count_backups(model, b0, h, limit, stop_at)
                    if n_backups > limit:
                        bound.stop_at, bound_name = None, "grid"
                        bound = self.bound_for(model, h, bound_name)
                        bound.stop_at = stop_at
                self._expand(model, bound, root, h, gamma, stats, mem_limit, best_value)
                f0 = root.children.peek(-math.inf) if root.children else None
                root_bound = math.inf if f0 is None else f0
                self._push(heap, root, counter, best_value)
                mem += self._refresh_floats(root)
            while heap:
                if stop_at is not None and time.perf_counter() >= stop_at:
                    stopped = "deadline"
                    break
                if mem > mem_limit:
                    stopped = "memory"
                    break
                negf, _, _, node = heapq.heappop(heap)
                in_flight = -negf
                if -negf <= best_value + _tol(best_value):
                    heap.clear()
                    break  # no open node can beat the incumbent: it is optimal
                assert node.children is not None
                child = self._materialise(model, node, gamma)
                if node.seen is not None and not node.rescored and node.taken >= UPGRADE_AFTER:
                    self._rescore(model, bound, node, h, gamma, stats, mem_limit, best_value)
                self._push(heap, node, counter, best_value)  # its next child: the stream grows
                mem += self._refresh_floats(node)
                if self._completes(model, child, h):
                    res = self._complete(model, bound, child, h, gamma, best_value, bg_stats)
                    stats["bg_solves"] = int(stats["bg_solves"]) + 1
                    stats["expanded"] = int(stats["expanded"]) + 1
                    if res is not None:
                        best_value, best_rules = res
                        best = child
                    in_flight = -math.inf
                    continue
                if best_rules is None and child.stage == h - 2:
                    first = self._first_incumbent(model, bound, child, gamma)
                    if first is not None:
                        best_value, best_rules = first
                        best = child
                        stats["first_incumbent"] = best_value
                self._expand(model, bound, child, h, gamma, stats, mem_limit, best_value)
                self._push(heap, child, counter, best_value)
                mem += self._refresh_floats(child)
                in_flight = -math.inf
        except DeadlineReached as exc:
            stopped = "deadline"
            if exc.incumbent is not None:  # the interrupted completion's best policy so far
                best_value, best_rules, best = exc.incumbent  # type: ignore[misc]
        except SearchMemoryExceeded:  # one node's lazy children outgrew the limit
            stopped = "memory"
        finally:
            bound.stop_at = None

        open_bound = -heap[0][0] if heap else -math.inf
        if stopped:
            upper = (
                max(best_value, open_bound, in_flight) if math.isfinite(root_bound) else math.inf
            )
            upper = min(upper, root_bound)
            if best_rules is None:
                upper = min(upper, self._cheap_root_bound(model, h, b0))
        else:
            upper = best_value
        if best_rules is None or best is None:
            policy, value = self._fallback(model, h, b0, stats)
            stats["fallback"] = "constant joint action"
        else:
            policy = self._policy(model, best, best_rules)
            value = best_value
        stats.update(
            bg_nodes=bg_stats.nodes,
            bg_leaves=bg_stats.leaves,
            bg_tightened=bg_stats.tightened,
            two_stage_row_hits=self._rows.hits,
            two_stage_row_misses=self._rows.misses,
            root_bound=root_bound,
            heuristic=bound_name,
            stopped=stopped or "optimal",
            seconds=time.perf_counter() - start,
        )
        return Solution(
            policy, value, max(upper, value), stats, model.objective.value, self.name, h
        )

    # ---------------------------------------------------------------------------------
    @staticmethod
    def _push(
        heap: list[tuple[float, int, int, _Node]],
        node: _Node,
        counter: itertools.count,
        best_value: float,
    ) -> None:
        """Queue ``node`` under the F of its next child, if that can still beat the incumbent."""
        if node.children is None:
            return
        nf = node.children.peek(best_value)
        if nf is not None:
            heapq.heappush(heap, (-nf, -node.stage - 1, next(counter), node))
        else:
            node.children = None

    def _payoff(
        self,
        model: RhoDecPOMDP,
        bound: Bound,
        node: _Node,
        h: int,
        best_value: float = -math.inf,
        stats: dict[str, float | int | str] | None = None,
    ) -> np.ndarray:
        """u[θ^1..θ^n, a^1..a^n] of the node's stage Bayesian game: the bound's, or — for a
        re-scored node (:meth:`_rescore`) — the two-step-delayed payoff
        (:func:`delayed_payoff`), tightened by Lagrange multipliers
        (:func:`lagrangian_delayed_payoff`, towards the incumbent ``best_value``) three
        stages from the end."""
        hist_shape = node.p.shape[:-1]
        k = h - node.stage
        P = node.p.reshape(-1, model.n_states)
        if node.rescored and k == 3 and self._use_lagrangian(model, P.shape[0]):
            scale = model.discount**node.stage
            target = (best_value - node.value) / scale if math.isfinite(best_value) else -math.inf
            u, info = lagrangian_delayed_payoff(
                model, bound, node.p, target, self._rows, self._duals, bound.stop_at
            )
            if stats is not None:
                stats["lagrange_nodes"] = int(stats.get("lagrange_nodes", 0)) + 1
                stats["lagrange_steps"] = int(stats.get("lagrange_steps", 0)) + info["steps"]
        elif node.rescored:
            u = delayed_payoff(model, bound, P, k, self._rows, self._duals)
        else:
            u = bound.stage_payoff(P, k)  # [N, A]
        return u.reshape(*hist_shape, *model.n_actions)

    def _rescorable(self, model: RhoDecPOMDP, node: _Node, h: int) -> bool:
        """Can the node be re-scored by the delayed payoff (two agents, k ≥ 3, affordable)?"""
        return self._use_delayed(model, math.prod(node.p.shape[:-1]), h - node.stage)

    def _rescore(
        self,
        model: RhoDecPOMDP,
        bound: Bound,
        node: _Node,
        h: int,
        gamma: float,
        stats: dict[str, float | int | str],
        max_floats: float | None,
        best_value: float,
    ) -> None:
        """Replace the node's remaining children by those of the tighter payoff, less the
        ones already taken (both tables are admissible, so every child's F stays a bound)."""
        assert node.seen is not None
        node.rescored = True
        stats["rescored"] = int(stats.get("rescored", 0)) + 1
        self._expand(model, bound, node, h, gamma, stats, max_floats, best_value)
        assert node.children is not None
        node.children = _UnseenChildren(node.children, node.seen, self._active_histories(node.p))

    def _use_lagrangian(self, model: RhoDecPOMDP, n_joint_types: int) -> bool:
        """Two agents, the delayed payoff on, and at most ``LAGRANGE_LIMIT`` inner-game
        entries (held at once)."""
        if not (self.lagrangian and self._use_delayed(model, n_joint_types, 3)):
            return False
        per_game = two_stage_size(model, math.prod(model.n_observations))
        return n_joint_types * model.n_joint_actions * per_game <= LAGRANGE_LIMIT

    def _use_delayed(self, model: RhoDecPOMDP, n_joint_types: int, k: int) -> bool:
        """Two agents, k ≥ 3 steps to go, and at most ``DELAYED_LIMIT`` inner-game entries."""
        if not self.delayed or model.n_agents != 2 or k < 3:
            return False
        per_game = two_stage_size(model, math.prod(model.n_observations))
        return n_joint_types * model.n_joint_actions * per_game <= DELAYED_LIMIT

    @staticmethod
    def _active_histories(p: np.ndarray) -> list[np.ndarray]:
        n = p.ndim - 1
        return [
            np.flatnonzero(p.sum(axis=tuple(j for j in range(n + 1) if j != i)) > 0.0)
            for i in range(n)
        ]

    @staticmethod
    def _refresh_floats(node: _Node) -> int:
        """Re-measure the floats ``node`` holds (its mass and its lazy children's frontier);
        returns the change."""
        now = node.p.size + (node.children.floats() if node.children is not None else 0)
        delta, node.floats = now - node.floats, now
        return delta

    def _expand(
        self,
        model: RhoDecPOMDP,
        bound: Bound,
        node: _Node,
        h: int,
        gamma: float,
        stats: dict[str, float | int | str],
        max_floats: float | None = None,
        best_value: float = -math.inf,
    ) -> None:
        """Set up the lazy children of ``node`` (stage t < h − 1); a branch-and-bound frontier
        larger than ``max_floats`` raises SearchMemoryExceeded."""
        n = model.n_agents
        u = self._payoff(model, bound, node, h, best_value, stats)
        if node.seen is None and self._rescorable(model, node, h):
            node.seen = set()  # its children are remembered: it may be re-scored later
        active = self._active_histories(node.p)
        hist = node.p.shape[:-1]
        sizes = [model.n_actions[i] ** len(active[i]) for i in range(n)]
        total = math.prod(sizes)
        stats["expanded"] = int(stats["expanded"]) + 1
        scale = gamma**node.stage
        if self.incremental and total > ENUMERATE_LIMIT:
            node.children = _StreamChildren(u, node.value, scale, bound.stop_at, max_floats)
            return
        if total > self.max_children:
            raise PlannerError(
                f"stage {node.stage} has {total} joint decision rules per node "
                f"(> {self.max_children}); enable incremental expansion"
            )
        choices = [_choice_table(model.n_actions[i], active[i], hist[i]) for i in range(n)]
        x = u
        for i in range(n):
            X = np.zeros((sizes[i], hist[i], model.n_actions[i]))
            X[np.arange(sizes[i])[:, None], np.arange(hist[i])[None, :], choices[i]] = 1.0
            # x axes: [R_1..R_i, θ^{i+1}..θ^n, a^{i+1}..a^n]; contract θ^{i+1} and a^{i+1}
            x = np.moveaxis(x, n, i + 1)
            sh = x.shape
            x = x.reshape(*sh[:i], sh[i] * sh[i + 1], *sh[i + 2 :])
            x = np.moveaxis(np.tensordot(X.reshape(sizes[i], -1), x, axes=([1], [i])), 0, i)
        f = node.value + scale * x.reshape(-1)
        stats["generated"] = int(stats["generated"]) + f.size
        node.children = _SortedChildren(f, choices)

    def _materialise(self, model: RhoDecPOMDP, node: _Node, gamma: float) -> _Node:
        """Build the node's next child φ_{t+1} = (φ_t, δ_t) with its exact value."""
        assert node.children is not None
        _, rules = node.children.pop()
        rules = tuple(np.asarray(r, dtype=np.int64) for r in rules)
        node.taken += 1
        if node.seen is not None:
            node.seen.add(_rules_key(rules, self._active_histories(node.p)))
        acts = joint_action_grid(model, [r[None, :] for r in rules])[0]
        p = node.p
        S = model.n_states
        stage_r = float((p * model.R.T[acts]).sum())
        if model.alpha and model.objective.per_step:
            stage_r -= model.alpha * float(model.uncertainty.mass_weighted(p.reshape(-1, S)).sum())
        value = node.value + gamma**node.stage * stage_r
        p1 = propagate(model, p[None], acts[None])[0]
        n = model.n_agents
        if self.clustering:
            p1, cmaps = cluster_histories(p1)
        else:
            cmaps = [np.arange(p1.shape[i]) for i in range(n)]
        return _Node(
            node.stage + 1,
            p1,
            value,
            tuple(node.rules[i] + (rules[i],) for i in range(n)),
            tuple(node.maps[i] + (cmaps[i],) for i in range(n)),
        )

    def _completes(self, model: RhoDecPOMDP, node: _Node, h: int) -> bool:
        """Is ``node`` completed by one exact Bayesian game (last stage, or two-stage)?"""
        if node.stage == h - 1:
            return True
        return (
            self.two_stage
            and node.stage == h - 2
            and two_stage_size(model, math.prod(node.p.shape[:-1])) <= TWO_STAGE_LIMIT
        )

    def _complete(
        self,
        model: RhoDecPOMDP,
        bound: Bound,
        node: _Node,
        h: int,
        gamma: float,
        best_value: float,
        bg_stats: BGStats,
    ) -> tuple[float, tuple[tuple[np.ndarray, ...], ...]] | None:
        """Best completion of ``node`` by an exact Bayesian-game solve, if better than best.

        At stage h − 1 the game is the last stage's (payoff exact with k = 1); at stage h − 2
        it is the two-stage game of :func:`two_stage_payoff`, whose macro-actions are split
        into the stage-(h−2) rule and a stage-(h−1) rule over the children c·|Z_i| + z_i of
        the node's clusters c.
        """
        last = node.stage == h - 1
        u = (
            self._payoff(model, bound, node, h)
            if last
            else two_stage_payoff(model, bound, node.p, cache=self._rows)
        )
        scale = gamma**node.stage
        need = (best_value - node.value) / scale if math.isfinite(best_value) else -math.inf
        try:
            res = solve_bayesian_game(u, need, bg_stats, bound.stop_at, warm=self._duals)
        except DeadlineReached as exc:
            if bg_stats.incumbent is not None:
                value = node.value + scale * bg_stats.incumbent[0]
                if value > best_value + _tol(best_value):
                    rules = self._completion_rules(model, node, bg_stats.incumbent[1], last)
                    exc.incumbent = (value, rules, node)
            raise
        if res is None:
            return None
        v, betas = res
        value = node.value + scale * v
        if value <= best_value + _tol(best_value):
            return None
        return value, self._completion_rules(model, node, betas, last)

    def _first_incumbent(
        self, model: RhoDecPOMDP, bound: Bound, node: _Node, gamma: float
    ) -> tuple[float, tuple[tuple[np.ndarray, ...], ...]] | None:
        """A complete policy for a search that has none yet: the alternating-maximisation
        solution of ``node``'s two-stage game (exactly valued; not necessarily optimal), when
        that game has at most ``FIRST_INCUMBENT_LIMIT`` entries."""
        if (
            not self.two_stage
            or two_stage_size(model, math.prod(node.p.shape[:-1])) > FIRST_INCUMBENT_LIMIT
        ):
            return None
        u = two_stage_payoff(model, bound, node.p, cache=self._rows)
        v, betas = alternating_maximisation(u)
        value = node.value + gamma**node.stage * v
        return value, self._completion_rules(model, node, betas, last=False)

    @staticmethod
    def _completion_rules(
        model: RhoDecPOMDP, node: _Node, betas: tuple[np.ndarray, ...], last: bool
    ) -> tuple[tuple[np.ndarray, ...], ...]:
        """The node's rules completed by a BG policy of its last (or last two) stage(s)."""
        if last:
            return tuple(node.rules[i] + (betas[i],) for i in range(model.n_agents))
        rules = []
        for i, table in enumerate(last_rule_tables(model)):
            act, rule = np.divmod(betas[i], table.shape[0])
            rules.append(node.rules[i] + (act, table[rule].reshape(-1)))
        return tuple(rules)

    @staticmethod
    def _policy(
        model: RhoDecPOMDP, node: _Node, rules: tuple[tuple[np.ndarray, ...], ...]
    ) -> JointPolicy:
        """Expand cluster-indexed rules to full own-observation-history trees."""
        local = []
        for i, no in enumerate(model.n_observations):
            full = [np.asarray(rules[i][0], dtype=np.int64).reshape(1)]
            cl = np.zeros(1, dtype=np.int64)  # cluster of each original history at stage t
            for t in range(1, len(rules[i])):
                child = (cl[:, None] * no + np.arange(no)[None, :]).reshape(-1)
                # a two-stage completion's last rule is over unclustered children (no map)
                cl = node.maps[i][t - 1][child] if t - 1 < len(node.maps[i]) else child
                full.append(np.asarray(rules[i][t], dtype=np.int64)[cl])
            local.append(LocalPolicy(tuple(full), no))
        return JointPolicy(tuple(local))

    @staticmethod
    def _fallback(
        model: RhoDecPOMDP, h: int, b0: np.ndarray, stats: dict[str, float | int | str]
    ) -> tuple[JointPolicy, float]:
        """A constant joint action, the best by the MDP Q-value at b0.

        Valued exactly when its joint histories are few (≤ ``FALLBACK_EXACT_HISTORIES`` at the
        deepest stage the evaluation reaches: h − 1, or h with a terminal term); otherwise by
        a seeded Monte-Carlo estimate, so that a deadline is not
        overrun by the evaluation itself (``stats["fallback_value"]`` says which).
        """
        from rhodec_mav.planners.heuristics import MDPBound
        from rhodec_mav.policy import constant_policy, simulate

        U = MDPBound(model).U(h - 1)
        q = np.asarray(b0) @ (model.R + model.discount * np.einsum("ast,t->sa", model.T, U))
        a = int(np.argmax(q))
        policy = constant_policy(model, h, model.individual_actions(a))
        # evaluation propagates to the last stage, or one further for a terminal term
        depth = h if model.alpha and model.objective.terminal else h - 1
        if math.prod(model.n_observations) ** depth <= FALLBACK_EXACT_HISTORIES:
            stats["fallback_value"] = "exact"
            return policy, evaluate_batch(model, [policy], b0)[0].value
        returns = simulate(model, policy, FALLBACK_EPISODES, seed=0, b0=b0)
        stats["fallback_value"] = f"monte-carlo estimate ({FALLBACK_EPISODES} episodes)"
        return policy, float(returns.mean())

    @staticmethod
    def _cheap_root_bound(model: RhoDecPOMDP, h: int, b0: np.ndarray) -> float:
        """An admissible bound at b0 that is quick whatever h and model size: the hybrid bound
        with one exact step (the exact last step from every point belief, MDP backups before)
        — never above the MDP bound, and S·|A|·|Z| belief updates only (depth 2 cost 0.1 s on
        the 25-state sector model, past a 50 ms deadline)."""
        from rhodec_mav.planners.heuristics import HybridBound

        return float(HybridBound(model, depth=1).value(np.asarray(b0)[None], h)[0])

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

Two agents: before branching, the payoffs are *reparametrised* (:func:`tighten_two_agent`),
u'[θ^1, θ^2, a^1, a^2] = u[θ^1, θ^2, a^1, a^2] + μ[θ^1, θ^2, a^1] with Σ_{θ^2} μ[θ^1, θ^2, a^1] = 0
for every (θ^1, a^1). Every joint policy keeps its value (its μ terms sum to zero over θ^2), so
the game is the same, but the bound above — with u' in place of u — can be much tighter: at the
root it is the dual of the game's LP relaxation in which agent 1's rule is copied once per θ^2,
and μ is chosen by exact block-coordinate descent on that dual. On the MAV tracking model's
two-stage games (64 × 64 types, 32 × 32 macro-actions) the reparametrised root bound meets the
alternating-maximisation value, so those games are solved without branching.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rhodec_mav.planners.errors import DeadlineReached, SearchMemoryExceeded

#: Relative tolerance of the game solver: a bound within it of the incumbent cannot improve
#: on it (:func:`_bg_margin`; the search's own is ``search_nodes.SEARCH_TOLERANCE``).
TOLERANCE = 1e-12
#: Partial assignments expanded together (vectorised) in the depth-first search, at most;
#: fewer when a partial's table is large, so that one expansion stays near BATCH_FLOATS.
BATCH = 512
BATCH_FLOATS = 1 << 18


@dataclass
class BGStats:
    nodes: int = 0
    leaves: int = 0
    #: Games whose payoffs were reparametrised by :func:`tighten_two_agent`.
    tightened: int = 0
    #: The best joint policy the last :func:`solve_bayesian_game` call found so far, as
    #: (value, policy) — still useful when that call was cut off by its deadline.
    incumbent: tuple[float, tuple[np.ndarray, ...]] | None = None


def _bg_margin(x: float) -> float:
    """How much a game bound or policy value must exceed ``x`` (the incumbent, a lower bound
    or a target) to count as better: ``TOLERANCE``·max(1, |x|), 0 when x is not finite."""
    return TOLERANCE * max(1.0, abs(x)) if math.isfinite(x) else 0.0


def policy_value(u: np.ndarray, policy: tuple[np.ndarray, ...]) -> float:
    """V(β) = Σ_θ u[θ, β(θ)] for ``u`` with n type axes then n action axes."""
    n = len(policy)
    if n == 2:
        b1, b2 = policy
        return float(
            u[
                np.arange(b1.size)[:, None], np.arange(b2.size)[None, :], b1[:, None], b2[None, :]
            ].sum()
        )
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


def alternating_maximisation(
    u: np.ndarray, rounds: int = 20
) -> tuple[float, tuple[np.ndarray, ...]]:
    """A good feasible joint policy by best responses from the 'centralised' start (a lower
    bound for the branch and bound)."""
    n = u.ndim // 2
    if n == 2:
        return _alternating_two(u, rounds)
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
            if v > best + _bg_margin(best):
                best, policy, improved = v, cand, True
        if not improved:
            break
    return best, tuple(policy)


def _alternating_two(u: np.ndarray, rounds: int) -> tuple[float, tuple[np.ndarray, ...]]:
    """Alternating best responses for two agents, ``u[θ1, θ2, a1, a2]``."""
    H1, H2 = u.shape[0], u.shape[1]
    r1, r2 = np.arange(H1), np.arange(H2)
    b1 = np.argmax(u.max(axis=3).sum(axis=1), axis=1)
    b2 = np.argmax(u[r1, :, b1, :].sum(axis=0), axis=1)
    best = float(u[r1[:, None], r2[None, :], b1[:, None], b2[None, :]].sum())
    for _ in range(rounds):
        n1 = np.argmax(u[:, r2, :, b2].sum(axis=0), axis=1)  # u[:, r2, :, b2] -> [H2, H1, A1]
        n2 = np.argmax(u[r1, :, n1, :].sum(axis=0), axis=1)
        v = float(u[r1[:, None], r2[None, :], n1[:, None], n2[None, :]].sum())
        if v <= best + _bg_margin(best):
            break
        best, b1, b2 = v, n1, n2
    return best, (b1.astype(np.int64), b2.astype(np.int64))


#: Sweeps of block-coordinate descent in :func:`tighten_two_agent`, at most.
TIGHTEN_SWEEPS = 64
#: A sweep that lowers the bound by less than this fraction of the remaining gap ends it.
TIGHTEN_MIN_GAIN = 1e-3


def one_sided_bound(u: np.ndarray) -> float:
    """The branch-and-bound root bound of ``u[θ1, θ2, a1, a2]`` branching on agent 1:
    Σ_{θ2} max_{a2} Σ_{θ1} max_{a1} u — agent 1 may pick a different action per θ2."""
    return float(u.max(axis=2).sum(axis=0).max(axis=1).sum())


def tighten_two_agent(
    u: np.ndarray,
    target: float = -math.inf,
    stop_at: float | None = None,
    sweeps: int = TIGHTEN_SWEEPS,
    mu: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Reparametrise a two-agent game ``u[θ1, θ2, a1, a2]`` for a tighter one-sided bound.

    Returns (u', D) with u' = u + μ[θ1, θ2, a1, None], Σ_{θ2} μ[θ1, θ2, a1] = 0, so
    V_{u'}(β) = V_u(β) for every joint policy β, and D = :func:`one_sided_bound` (u') ≥ max_β V(β).
    D(μ) is the Lagrangian dual of the game in which agent 1 chooses an action per (θ1, θ2)
    with the copies of one type tied together; it is convex in μ, and a block θ1 is minimised
    exactly: with rest[θ2, a2] = Σ_{θ1' ≠ θ1} max_{a1} u'[θ1', θ2, a1, a2] and
    w[θ2, a1] = max_{a2} (rest[θ2, a2] + u[θ1, θ2, a1, a2]), the block's minimum is
    max_{a1} Σ_{θ2} w[θ2, a1], reached at μ[θ1, θ2, a1] = mean_{θ2'} w[θ2', a1] − w[θ2, a1].
    Sweeps over θ1 never raise D; they stop when D ≤ ``target`` (nothing can beat it), when a
    sweep gains under ``TIGHTEN_MIN_GAIN`` of D − ``target`` (or of |D| without a target),
    after ``sweeps`` sweeps, or at ``stop_at`` (perf_counter; then u' is still valid).

    ``mu[θ1, θ2, a1]``: multipliers to start from — any array of that shape is projected onto
    Σ_{θ2} μ = 0, so a similar game's final μ is a valid warm start (used when its bound is
    below the cold one) — and updated in place to the final μ.
    """
    T1 = u.shape[0]
    rowmax = u.max(axis=2)  # [θ1, θ2, a2]: max_{a1} u'
    D = float(rowmax.sum(axis=0).max(axis=1).sum())
    if mu is None:
        mu = np.zeros(u.shape[:3])
    else:
        mu -= mu.mean(axis=1, keepdims=True)
        warm = (u + mu[:, :, :, None]).max(axis=2)
        warm_D = float(warm.sum(axis=0).max(axis=1).sum())
        if warm_D < D:
            rowmax, D = warm, warm_D
        else:
            mu[...] = 0.0
    for _ in range(sweeps):
        if D <= target + _bg_margin(target):
            break
        before = D
        S = rowmax.sum(axis=0)  # afresh each sweep: no drift from the updates below
        for t1 in range(T1):
            rest = S - rowmax[t1]
            w = (rest[:, None, :] + u[t1]).max(axis=2)  # [θ2, a1]
            mu[t1] = w.mean(axis=0, keepdims=True) - w
            rowmax[t1] = (u[t1] + mu[t1][:, :, None]).max(axis=1)
            S = rest + rowmax[t1]
        D = float(rowmax.sum(axis=0).max(axis=1).sum())
        scale = D - target if math.isfinite(target) else max(abs(D), 1e-300)
        if D <= target + _bg_margin(target) or before - D < TIGHTEN_MIN_GAIN * scale:
            break
        if stop_at is not None and time.perf_counter() > stop_at:
            break
    return u + mu[:, :, :, None], D


def solve_bayesian_game(
    u: np.ndarray,
    lower_bound: float = -math.inf,
    stats: BGStats | None = None,
    stop_at: float | None = None,
    tighten: bool = True,
    warm: dict[tuple[int, ...], np.ndarray] | None = None,
) -> tuple[float, tuple[np.ndarray, ...]] | None:
    """Optimal joint BG policy of ``u`` (n type axes, then n action axes).

    Returns (value, (β^1, …, β^n)) with β^i an int array over agent i's types, or None if no
    joint policy is worth more than ``lower_bound``. Raises DeadlineReached once
    ``time.perf_counter()`` passes ``stop_at`` (checked between batches of the search).
    ``tighten``: with two agents, branch on the reparametrised payoffs of
    :func:`tighten_two_agent` (the same game, a tighter bound). ``warm``: the multipliers μ
    of earlier games by (oriented) shape, the warm start of the next game of that shape —
    a sequence of similar games (sibling nodes of a search) mostly starts near its
    optimum; updated in place.
    """
    if u.ndim % 2:
        raise ValueError("payoff tensor needs n type axes followed by n action axes")
    stats = stats if stats is not None else BGStats()
    stats.incumbent = None
    n = u.ndim // 2

    def record(value: float, policy: tuple[np.ndarray, ...]) -> None:
        stats.incumbent = (value, policy)

    centralised = float(u.reshape(math.prod(u.shape[:n]), -1).max(axis=1).sum())
    if centralised <= lower_bound + _bg_margin(lower_bound):
        return None  # not even a centralized team beats the incumbent
    if n == 2:
        # the root bounds of branching on agent 1 (agent 2 best-responds per type) and on
        # agent 2: exit if either cannot beat the incumbent, else branch on the tighter side
        ub1 = one_sided_bound(u)
        ub2 = one_sided_bound(u.transpose(1, 0, 3, 2))
        if min(ub1, ub2) <= lower_bound + _bg_margin(lower_bound):
            return None
        swapped = ub2 < ub1

        def unswap(policy: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
            return (policy[1], policy[0]) if swapped else policy

        def record_oriented(value: float, policy: tuple[np.ndarray, ...]) -> None:
            stats.incumbent = (value, unswap(policy))

        w = u.transpose(1, 0, 3, 2) if swapped else u
        start = alternating_maximisation(w)
        target = max(lower_bound, start[0])
        if tighten and min(ub1, ub2) > target + _bg_margin(target):
            mu = None
            if warm is not None:  # keyed by orientation too: the two sides differ
                key = (int(swapped), *w.shape[:3])
                mu = warm.get(key)
                if mu is None:
                    mu = warm[key] = np.zeros(w.shape[:3])
            w, dual = tighten_two_agent(w, target, stop_at, mu=mu)
            stats.tightened += 1
            if dual <= target + _bg_margin(target):  # the reparametrised bound closes the game
                if start[0] <= lower_bound + _bg_margin(lower_bound):
                    return None
                record_oriented(*start)
                return start[0], unswap(start[1])
        res = _solve_bayesian_game(w, lower_bound, stats, stop_at, record_oriented, start)
        if res is None:
            return None
        policy = unswap(res[1])
        return policy_value(u, policy), policy
    return _solve_bayesian_game(u, lower_bound, stats, stop_at, record)


def _solve_bayesian_game(
    u: np.ndarray,
    lower_bound: float,
    stats: BGStats,
    stop_at: float | None = None,
    on_best: Callable[[float, tuple[np.ndarray, ...]], None] | None = None,
    start: tuple[float, tuple[np.ndarray, ...]] | None = None,
) -> tuple[float, tuple[np.ndarray, ...]] | None:
    """Branch and bound on agent 1's types; ``on_best`` hears every improvement; ``start``
    is a feasible policy with its value (default: alternating maximisation)."""
    n = u.ndim // 2
    if n == 1:
        beta = np.argmax(u, axis=1).astype(np.int64)
        v = float(u.max(axis=1).sum())
        stats.leaves += 1
        return (v, (beta,)) if v > lower_bound + _bg_margin(lower_bound) else None
    am_value, am_policy = start if start is not None else alternating_maximisation(u)
    best: tuple[float, tuple[np.ndarray, ...]] | None = None
    lb = lower_bound
    if am_value > lb + _bg_margin(lb):
        best, lb = (am_value, am_policy), am_value
        if on_best is not None:
            on_best(am_value, am_policy)

    H0, A0 = u.shape[0], u.shape[n]
    rest_types = u.shape[1:n]
    rest_actions = u.shape[n + 1 :]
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

    batch = max(1, min(BATCH, BATCH_FLOATS // (A0 * RT * RA)))
    # depth-first over batches: (depth, C[B, RT, RA], assignment[B, depth])
    stack: list[tuple[int, np.ndarray, np.ndarray]] = [
        (0, np.zeros((1, RT, RA)), np.zeros((1, 0), dtype=np.int64))
    ]
    spins = 0
    while stack:
        spins += 1
        if stop_at is not None and spins % 16 == 1 and time.perf_counter() > stop_at:
            raise DeadlineReached
        d, C, assign = stack.pop()
        if d < m:
            h = active[d]
            Cn = (C[:, None, :, :] + U[h][None, :, :, :]).reshape(-1, RT, RA)
            an = np.concatenate(
                [np.repeat(assign, A0, axis=0), np.tile(np.arange(A0), C.shape[0])[:, None]], axis=1
            )
            ub = (Cn + suffix[d + 1]).max(axis=2).sum(axis=1)
            stats.nodes += ub.size
            keep = ub > lb + _bg_margin(lb)
            if not keep.any():
                continue
            Cn, an, ub = Cn[keep], an[keep], ub[keep]
            order = np.argsort(-ub, kind="stable")
            Cn, an = Cn[order], an[order]
            if d + 1 < m:
                chunks = range(0, len(order), batch)
                for start in reversed(chunks):  # best chunk on top of the stack
                    stack.append((d + 1, Cn[start : start + batch], an[start : start + batch]))
                continue
            C, assign = Cn, an
        # leaves: agent 1 fully assigned; the rest is an (n−1)-agent game
        for j in range(C.shape[0]):
            stats.leaves += 1
            sub = C[j].reshape(*rest_types, *rest_actions)
            if n == 2:
                v = float(sub.max(axis=1).sum())
                if v <= lb + _bg_margin(lb):
                    continue
                rest_policy: tuple[np.ndarray, ...] = (np.argmax(sub, axis=1).astype(np.int64),)
            else:
                sub_stats = BGStats()
                res = solve_bayesian_game(sub, lb, sub_stats, stop_at)
                stats.nodes += sub_stats.nodes
                stats.leaves += sub_stats.leaves
                if res is None:
                    continue
                v, rest_policy = res
            beta0 = np.zeros(H0, dtype=np.int64)
            beta0[active] = assign[j]
            best, lb = (v, (beta0, *rest_policy)), v
            if on_best is not None:
                on_best(*best)
    return best


class _Level:
    """Search data for assigning one agent's types, given the agents before it fixed.

    ``U[h, a, rt, ra]``: payoff of this agent's type h and action a against the joint type rt
    and joint action ra of the agents after it (summed over the fixed agents before it).
    """

    def __init__(self, u: np.ndarray) -> None:
        n = u.ndim // 2
        self.n = n
        self.rest_types = u.shape[1:n]
        self.rest_actions = u.shape[n + 1 :]
        H, A = u.shape[0], u.shape[n]
        self.H, self.A = H, A
        RT, RA = math.prod(self.rest_types), math.prod(self.rest_actions)
        self.U = np.moveaxis(u, n, 1).reshape(H, A, RT, RA)
        active = np.flatnonzero(np.abs(self.U).reshape(H, -1).max(axis=1) > 0.0)
        spread = (self.U[active].max(axis=1) - self.U[active].min(axis=1)).reshape(
            len(active), RT * RA
        )
        self.order = active[np.argsort(-spread.sum(axis=1), kind="stable")]
        m = len(self.order)
        W = self.U.max(axis=1)
        self.suffix = np.zeros((m + 1, RT, RA))
        for d in range(m - 1, -1, -1):
            self.suffix[d] = self.suffix[d + 1] + W[self.order[d]]

    @property
    def depth(self) -> int:
        return len(self.order)


class BGPolicyStream:
    """Joint BG policies of ``u`` one at a time in descending value — the lazy children of a
    GMAA*-ICE node. Best-first branch and bound over every agent's types in turn (agent-major)
    with the bound of :func:`solve_bayesian_game`; an element is complete when every agent's
    every type with non-zero payoff is assigned, and then its bound is its exact value. All
    joint policies are produced (not only best responses: a child that is worse at this stage
    may still be the best at the end). Types with all-zero payoff take action 0. Ties: first
    generated first.
    """

    def __init__(
        self, u: np.ndarray, stop_at: float | None = None, max_floats: float | None = None
    ) -> None:
        if u.ndim % 2:
            raise ValueError("payoff tensor needs n type axes followed by n action axes")
        self.n = u.ndim // 2
        #: perf_counter() time after which :meth:`peek` raises DeadlineReached.
        self.stop_at = stop_at
        #: :meth:`peek` raises SearchMemoryExceeded when :meth:`floats` passes it.
        self.max_floats = max_floats
        self._seq = itertools.count()
        self.nodes = 0
        # heap of (-ub, seq, element); element = (level, depth, C, assigned, partial)
        self._heap: list[tuple[float, int, tuple]] = []
        lvl = _Level(u)
        #: Memory of one open element, in floats: its table C plus ≈ 32 for the tuples.
        self.element_floats = int(np.prod(lvl.suffix.shape[1:])) + 32
        C = np.zeros(lvl.suffix.shape[1:])
        ub = float((C + lvl.suffix[0]).max(axis=1).sum())
        self._push(ub, (lvl, 0, C, (), None))

    def __len__(self) -> int:
        return len(self._heap)

    def floats(self) -> int:
        """Memory of the open elements, in floats (an estimate: tables plus tuples)."""
        return len(self._heap) * self.element_floats

    def _push(self, ub: float, element: tuple) -> None:
        heapq.heappush(self._heap, (-ub, next(self._seq), element))

    def peek(self, threshold: float = -math.inf) -> float | None:
        """Value of the next policy, or None when none is worth more than ``threshold``."""
        heap = self._heap
        spins = 0
        while heap:
            spins += 1
            if spins % 64 == 0:
                if self.stop_at is not None and time.perf_counter() > self.stop_at:
                    raise DeadlineReached
                if self.max_floats is not None and self.floats() > self.max_floats:
                    raise SearchMemoryExceeded
            negub, _, el = heap[0]
            if -negub <= threshold + _bg_margin(threshold):
                heap.clear()
                return None
            if el[0] == "done":
                return -negub
            heapq.heappop(heap)
            self._expand(el, threshold)
        return None

    def pop(self) -> tuple[float, tuple[np.ndarray, ...]]:
        """The next policy (call :meth:`peek` first)."""
        negub, _, el = heapq.heappop(self._heap)
        assert el[0] == "done", "pop() without a successful peek()"
        return -negub, el[1]

    def _expand(self, el: tuple, threshold: float) -> None:
        """Expand ``el`` depth-first along its best child while that child stays at least as
        good as the best open element; the other children go to the heap."""
        heap = self._heap
        while True:
            lvl, d, C, assigned, partial = el
            if d >= lvl.depth:
                self._finish(lvl, C, assigned, partial, threshold)
                return
            h = lvl.order[d]
            Cn = C[None] + lvl.U[h]  # [A, RT, RA]
            ubs = (Cn + lvl.suffix[d + 1][None]).max(axis=2).sum(axis=1)
            self.nodes += lvl.A
            best_a = int(np.argmax(ubs))
            best_ub = float(ubs[best_a])
            cut = threshold + _bg_margin(threshold)
            for a in range(lvl.A):
                ub = float(ubs[a])
                if a != best_a and ub > cut:
                    self._push(ub, (lvl, d + 1, Cn[a], assigned, (a, partial)))
            if best_ub <= cut:
                return
            child = (lvl, d + 1, Cn[best_a], assigned, (best_a, partial))
            if heap and -heap[0][0] > best_ub:
                self._push(best_ub, child)
                return
            el = child

    def _finish(
        self, lvl: _Level, C: np.ndarray, assigned: tuple, partial: tuple | None, threshold: float
    ) -> None:
        """This agent is fully assigned: complete, or start the next agent's level."""
        acts = []
        while partial:
            a, partial = partial
            acts.append(a)
        beta = np.zeros(lvl.H, dtype=np.int64)
        beta[lvl.order] = acts[::-1]
        if lvl.n == 1:
            self._push(float(C.sum()), ("done", (*assigned, beta)))
            return
        nxt = _Level(C.reshape(*lvl.rest_types, *lvl.rest_actions))
        C0 = np.zeros(nxt.suffix.shape[1:])
        ub = float((C0 + nxt.suffix[0]).max(axis=1).sum())
        if ub > threshold + _bg_margin(threshold):
            self._push(ub, (nxt, 0, C0, (*assigned, beta), None))

"""Multi-agent A* (Szer et al. 2005) for ρDec-POMDPs, in the generalized, incrementally
expanded form of Oliehoek et al. (GMAA*-ICE): best-first search over partial joint policies
φ_t = (δ_0, …, δ_{t−1}).

A node φ_t carries its joint mass p_t[θ^1, …, θ^n, s] = P(θ_t, s_t | φ_t, b0) over (clustered)
individual histories and its exact value V(φ_t) of stages 0..t−1. Its children
φ_{t+1} = (φ_t, δ_t) are the joint policies of the stage-t Bayesian game with payoff
u[θ, a] = P(θ)·Q̂_{h−t}(b_θ, a) (:mod:`~rhodec_mav.planners.bounds`), so that

    F(φ_{t+1}) = V(φ_t) + γ^t Σ_θ u[θ, δ_t(θ)]   ≥   the value of every completion of φ_{t+1}

(admissible because Q̂ uses an upper bound for the stages after t). At the last stage the
payoff is exact and the best completion of φ_{h−1} is found by solving its Bayesian game
exactly (:mod:`~rhodec_mav.planners.bayesian_game`). A node φ_{h−2} whose two-stage game is
small is completed the same way in one step: its agents' actions are macro-actions
(a^i, β^i) — an action now and a rule β^i: Z_i → A_i for the last stage — with the exact
two-step payoff (:func:`~rhodec_mav.planners.two_stage.two_stage_payoff`), so the search
never opens the (many, nearly equal) last-stage nodes below it. The search stops when no open
F beats the best complete policy.

Incremental expansion: a node's children are produced lazily in descending F, either from a
sorted full enumeration (few children) or from a best-first branch and bound over the stage
game (:mod:`~rhodec_mav.planners.search_nodes`); a node waits in the open
list under the F of its next child, so no node ever materialises all its children.

Re-scoring: a node that keeps giving children that beat the incumbent sits on a plateau of
nearly equal F. After ``UPGRADE_AFTER`` children its remaining children are re-scored by a
tighter admissible payoff (:mod:`~rhodec_mav.planners.delayed_payoff`) — the two-step-delayed
payoff (the joint history is shared, then two stages are played decentralised), and three
stages from the end that payoff with Lagrange multipliers on the consistency it relaxes — and
the children already taken are skipped
(:class:`~rhodec_mav.planners.search_nodes.UnseenChildren`). Every child's F is still an
upper bound, so the search stays exact.

Lossless clustering (:mod:`~rhodec_mav.planners.clustering`): histories of an agent with the
same conditional distribution over (s, θ^{−i}) are merged after every stage, which loses
nothing (they have the same value under the same continuation).

Belief-dependent rewards need nothing else: −α g(b_θ) of the current stage is exact in u
(:meth:`~rhodec_mav.model.RhoDecPOMDP.stage_reward`) and the bounds treat it as part of the
centralized value.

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

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import PlannerError, Solution
from rhodec_mav.planners.bayesian_game import (
    BGStats,
    alternating_maximisation,
    solve_bayesian_game,
)
from rhodec_mav.planners.bound_choice import solve_auto
from rhodec_mav.planners.bounds import Bound, count_backups, make_bound
from rhodec_mav.planners.clustering import cluster_histories
from rhodec_mav.planners.delayed_payoff import delayed_payoff, lagrangian_delayed_payoff
from rhodec_mav.planners.errors import DeadlineReached, SearchMemoryExceeded, memory_budget
from rhodec_mav.planners.search_nodes import (
    SearchNode,
    SortedChildren,
    StreamChildren,
    UnseenChildren,
    choice_table,
    rules_key,
    search_margin,
)
from rhodec_mav.planners.threads import blas_threads as limit_blas
from rhodec_mav.planners.two_stage import (
    TWO_STAGE_ROWS_FLOATS,
    TwoStageRows,
    last_rule_tables,
    two_stage_payoff,
    two_stage_size,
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
#: :func:`~rhodec_mav.planners.bounds.count_backups` before the search starts.
AUTO_EXACT_BACKUPS = 1 << 20
#: ... or this many for two agents without a deadline (a search that must prove optimality,
#: where the exact bound's tighter F shortens the search more than its backups cost).
AUTO_EXACT_BACKUPS_UNTIMED = 1 << 25
#: The deadline fallback is valued exactly up to this many joint histories, else estimated.
FALLBACK_EXACT_HISTORIES = 1 << 16
FALLBACK_EPISODES = 128
#: A node two stages from the end is completed by one Bayesian game over two-stage
#: macro-actions (:func:`~rhodec_mav.planners.two_stage.two_stage_payoff`) when its tensors
#: have at most this many entries.
TWO_STAGE_LIMIT = 1 << 23
#: A node three or more stages from the end is re-scored by the two-step-delayed payoff
#: (tightened by Lagrange multipliers three stages from the end) once this many of its
#: children have been taken and it still has children that beat the incumbent.
UPGRADE_AFTER = 64
#: The two-step-delayed payoff is used for a node whose inner games have at most this many
#: entries in all (their number is the node's joint histories × joint actions).
DELAYED_LIMIT = 1 << 25
#: The Lagrangian tightening is used for a node whose inner games have at most this many
#: entries in all (they are all kept at once).
LAGRANGE_LIMIT = 1 << 25
#: Without an incumbent yet, a node two stages from the end whose two-stage game is larger
#: (up to this many entries) still gives one: the game's alternating-maximisation policy.
FIRST_INCUMBENT_LIMIT = 1 << 24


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
    ``memory_mb``: stop (anytime answer) above it. ``structured`` (default on): the exact
    bounds' terminal level from the predictions, without forming the successors
    (:mod:`~rhodec_mav.planners.structured`; same values, used when g is the Shannon
    entropy); off: the generic computation. ``blas_threads``: the BLAS pool during the solve
    (default 1, :mod:`~rhodec_mav.planners.threads`; None leaves it as it is).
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
        structured: bool = True,
        blas_threads: int | None = 1,
    ) -> None:
        self.heuristic = heuristic
        self.clustering = clustering
        self.incremental = incremental
        self.two_stage = two_stage
        self.delayed = delayed
        self.lagrangian = lagrangian
        self.memory_mb = memory_mb
        self.max_children, self.structured = max_children, structured
        self.blas_threads = blas_threads
        flags = (
            [heuristic]
            + (["no-cluster"] if not clustering else [])
            + (["no-ice"] if not incremental else [])
            + (["one-stage"] if not two_stage else [])
            + (["no-delay"] if not delayed else [])
            + (["no-lagrange"] if delayed and not lagrangian else [])
            + (["no-struct"] if not structured else [])
        )
        self.name = f"maa*({','.join(flags)})"
        self._bounds: dict[tuple[int, str], tuple[RhoDecPOMDP, Bound]] = {}
        self._rows: TwoStageRows | None = None
        #: Multipliers of the last tightened game per shape (warm starts, per solve).
        self._duals: dict[tuple[int, ...], np.ndarray] = {}
        self.backups_hint: tuple[int, int, int] | None = None
        self.auto_bound: str | None = None  # auto's bound for this solve (bound_choice.py)

    def heuristic_for(self, horizon: int, n_agents: int = 2) -> str:
        """The bound used: ``auto`` picks qbg for two agents beyond horizon 3 (its backups
        enumerate the joint rules of n − 1 agents, too costly for more), else mpomdp —
        unless :func:`solve_auto` chose for this solve by predicted cost (``auto_bound``)."""
        if self.heuristic != "auto":
            return self.heuristic
        qbg = horizon > AUTO_MPOMDP_UP_TO and n_agents == 2
        return self.auto_bound or ("qbg" if qbg else "mpomdp")

    def bound_for(self, model: RhoDecPOMDP, horizon: int = 1, name: str | None = None) -> Bound:
        """The heuristic ``name`` (default: :meth:`heuristic_for`) of ``model``, kept between
        solves (its memo is belief-keyed)."""
        name = name or self.heuristic_for(horizon, model.n_agents)
        key = (id(model), name)
        entry = self._bounds.get(key)
        if entry is None or entry[0] is not model:
            if len(self._bounds) > 8:
                self._bounds.clear()
            entry = (model, self._make_bound(name, model))
            self._bounds[key] = entry
        return entry[1]

    def _make_bound(self, name: str, model: RhoDecPOMDP) -> Bound:
        """The bound ``name``; with ``structured``, its exact class shortcut
        (:mod:`~rhodec_mav.planners.structured`) when the model has the structure."""
        if self.structured:
            from rhodec_mav.planners.structured import STRUCTURED_BOUNDS, SuccessorEntropy

            if name in STRUCTURED_BOUNDS:
                shortcut = SuccessorEntropy.of(model)
                if shortcut is not None:
                    return STRUCTURED_BOUNDS[name](model, shortcut)
        return make_bound(name, model)

    # ---------------------------------------------------------------------------------
    def solve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, deadline: float | None = None,
        incumbent: tuple[JointPolicy, float] | None = None,
    ) -> Solution:
        """``incumbent``: a complete joint policy and its exact value (e.g. an approximate
        planner's answer) that the search starts from as its best so far: it prunes with
        it and returns it when it finds nothing better (``stats["incumbent"]``)."""
        with memory_budget(self.memory_mb), limit_blas(self.blas_threads):
            if self.heuristic == "auto":  # the bound by predicted cost (bound_choice.py)
                limit = AUTO_EXACT_BACKUPS_UNTIMED if deadline is None and model.n_agents == 2 \
                    else AUTO_EXACT_BACKUPS
                return solve_auto(self, model, horizon, b0, deadline, incumbent, limit)
            return self._solve(model, horizon, b0, deadline, incumbent)

    def _solve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, deadline: float | None,
        incumbent: tuple[JointPolicy, float] | None = None,
    ) -> Solution:
        start = time.perf_counter()
        stop_at = None if deadline is None else start + float(deadline)
        n, h, gamma = model.n_agents, horizon, model.discount
        bound_name = self.heuristic_for(h, n)
        bound = self.bound_for(model, h, bound_name)
        bound.stop_at = stop_at
        bg_stats = BGStats()
        self._rows, self._duals = TwoStageRows(model.n_states, TWO_STAGE_ROWS_FLOATS), {}
        counter = itertools.count()
        stats: dict[str, float | int | str] = {"expanded": 0, "generated": 0, "bg_solves": 0}
        mem_limit, mem = self.memory_mb * 1e6 / 8.0, 0  # floats

        root = SearchNode(
            0,
            np.asarray(b0, dtype=float).reshape((1,) * n + (-1,)),
            0.0,
            tuple(() for _ in range(n)),
            tuple(() for _ in range(n)),
        )
        best_value = -math.inf if incumbent is None else float(incumbent[1])
        best: SearchNode | None = None
        best_rules: tuple[tuple[np.ndarray, ...], ...] | None = None
        heap: list[tuple[float, int, int, SearchNode]] = []
        stopped = ""
        # F of the entry being processed: if the deadline interrupts its expansion, its
        # subtree is in neither the heap nor the incumbent, so the upper bound must include it
        in_flight = -math.inf
        root_bound = math.inf
        try:
            if self._completes(model, root, h):
                res = self._complete(model, bound, root, h, gamma, best_value, bg_stats)
                stats["bg_solves"] = 1
                if res is not None:
                    best_value, best_rules = res
                    best = root
                root_bound = best_value
            else:
                if self.heuristic == "auto":
                    limit = AUTO_EXACT_BACKUPS
                    if deadline is None and n == 2:
                        limit = AUTO_EXACT_BACKUPS_UNTIMED
                    hint = self.backups_hint  # counted by solve_auto for this solve
                    n_backups = (hint[2] if hint is not None and hint[:2] == (id(model), h)
                                 else count_backups(model, b0, h, limit, stop_at))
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
                if -negf <= best_value + search_margin(best_value):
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
                    if first is not None and first[0] > best_value:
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
        if (best_rules is None or best is None) and incumbent is not None:
            policy, value = incumbent[0], best_value
            stats["incumbent"] = "kept"
        elif best_rules is None or best is None:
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
        heap: list[tuple[float, int, int, SearchNode]],
        node: SearchNode,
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
        node: SearchNode,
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

    def _rescorable(self, model: RhoDecPOMDP, node: SearchNode, h: int) -> bool:
        """Can the node be re-scored by the delayed payoff (two agents, k ≥ 3, affordable)?"""
        return self._use_delayed(model, math.prod(node.p.shape[:-1]), h - node.stage)

    def _rescore(
        self,
        model: RhoDecPOMDP,
        bound: Bound,
        node: SearchNode,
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
        node.children = UnseenChildren(node.children, node.seen, self._active_histories(node.p))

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
    def _refresh_floats(node: SearchNode) -> int:
        """Re-measure the floats ``node`` holds (its mass and its lazy children's frontier);
        returns the change."""
        now = node.p.size + (node.children.floats() if node.children is not None else 0)
        delta, node.floats = now - node.floats, now
        return delta

    def _expand(
        self,
        model: RhoDecPOMDP,
        bound: Bound,
        node: SearchNode,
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
            node.children = StreamChildren(u, node.value, scale, bound.stop_at, max_floats)
            return
        if total > self.max_children:
            raise PlannerError(
                f"stage {node.stage} has {total} joint decision rules per node "
                f"(> {self.max_children}); enable incremental expansion"
            )
        choices = [choice_table(model.n_actions[i], active[i], hist[i]) for i in range(n)]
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
        node.children = SortedChildren(f, choices)

    def _materialise(self, model: RhoDecPOMDP, node: SearchNode, gamma: float) -> SearchNode:
        """Build the node's next child φ_{t+1} = (φ_t, δ_t) with its exact value."""
        assert node.children is not None
        _, rules = node.children.pop()
        rules = tuple(np.asarray(r, dtype=np.int64) for r in rules)
        node.taken += 1
        if node.seen is not None:
            node.seen.add(rules_key(rules, self._active_histories(node.p)))
        acts = joint_action_grid(model, [r[None, :] for r in rules])[0]
        p = node.p
        stage_r = float(model.stage_reward(p, acts).sum())  # Σ_θ P(θ)·ρ(b_θ, δ_t(θ))
        value = node.value + gamma**node.stage * stage_r
        p1 = propagate(model, p[None], acts[None])[0]
        n = model.n_agents
        if self.clustering:
            p1, cmaps = cluster_histories(p1)
        else:
            cmaps = [np.arange(p1.shape[i]) for i in range(n)]
        return SearchNode(
            node.stage + 1,
            p1,
            value,
            tuple(node.rules[i] + (rules[i],) for i in range(n)),
            tuple(node.maps[i] + (cmaps[i],) for i in range(n)),
        )

    def _completes(self, model: RhoDecPOMDP, node: SearchNode, h: int) -> bool:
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
        node: SearchNode,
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
                if value > best_value + search_margin(best_value):
                    rules = self._completion_rules(model, node, bg_stats.incumbent[1], last)
                    exc.incumbent = (value, rules, node)
            raise
        if res is None:
            return None
        v, betas = res
        value = node.value + scale * v
        if value <= best_value + search_margin(best_value):
            return None
        return value, self._completion_rules(model, node, betas, last)

    def _first_incumbent(
        self, model: RhoDecPOMDP, bound: Bound, node: SearchNode, gamma: float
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
        model: RhoDecPOMDP, node: SearchNode, betas: tuple[np.ndarray, ...], last: bool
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
        model: RhoDecPOMDP, node: SearchNode, rules: tuple[tuple[np.ndarray, ...], ...]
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
        from rhodec_mav.planners.bounds import MDPBound
        from rhodec_mav.policy import constant_policy, simulate

        U = MDPBound(model).U(h - 1)
        q = np.asarray(b0) @ (model.R + model.discount * model.expected_next(U))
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
        from rhodec_mav.planners.bounds import HybridBound

        return float(HybridBound(model, depth=1).value(np.asarray(b0)[None], h)[0])

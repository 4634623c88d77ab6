"""Multi-agent A* (Szer et al. 2005) for ρDec-POMDPs, in the generalized form of Oliehoek et al.
(GMAA*): best-first search over partial joint policies φ_t = (δ_0, …, δ_{t−1}).

A node φ_t carries its joint mass p_t[θ^1, …, θ^n, s] = P(θ_t, s_t | φ_t, b0) and its exact
value V(φ_t) of stages 0..t−1. The children φ_{t+1} = (φ_t, δ_t) are the joint policies of the
stage-t Bayesian game with payoff u[θ, a] = P(θ)·Q̂_{h−t}(b_θ, a) (heuristics.py), so that

    F(φ_{t+1}) = V(φ_t) + γ^t Σ_θ u[θ, δ_t(θ)]   ≥   value of every completion of φ_{t+1}

(admissible because Q̂ uses an upper bound V̂ for stages > t). At the last stage t = h − 1 the
payoff is exact and the best completion of φ_{h−1} is found by solving that Bayesian game exactly
(bayesian_game.py) instead of enumerating its children. The search stops when the best open
F is no better than the best complete policy: that policy is optimal.

Belief-dependent rewards need nothing special: −α g(b_θ) for the current stage is exact in u
and the bounds treat it as part of the centralized value.

Lazy children: a node's children are all scored at once (a tensor contraction of u with the
agents' decision-rule choices), sorted, and only materialised when popped; a node waits in
the open list with the F of its next-best child. Histories of probability zero are not
branched on (their action is fixed to 0), which loses nothing.

Tie-breaking (deterministic): larger F first; among equal F, the deeper node first (closer to
a complete policy); then the earlier generated; a node's children in descending F, equal F in
increasing lexicographic order of the agents' decision-rule choices.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import PlannerError, Solution
from rhodec_mav.planners.bayesian_game import BGStats, solve_bayesian_game
from rhodec_mav.planners.heuristics import Bound, make_bound
from rhodec_mav.policy import JointPolicy, LocalPolicy, joint_action_grid, propagate

#: Children scored per node at most (the full child tensor is materialised).
MAX_CHILDREN = 1 << 22


def _tol(x: float) -> float:
    return 1e-9 * max(1.0, abs(x)) if math.isfinite(x) else 0.0


@dataclass(eq=False)
class _Node:
    stage: int
    p: np.ndarray  # [H_1, ..., H_n, S]
    value: float  # V(φ_t), discounted, stages < t
    rules: tuple[tuple[np.ndarray, ...], ...]  # rules[i][t] over stages < t
    # children (filled on expansion)
    child_f: np.ndarray | None = None
    child_index: np.ndarray | None = None  # flat child ids in search order
    choices: list[np.ndarray] = field(default_factory=list)  # per agent [C_i, H_i]
    next_rank: int = 0


def _choice_table(n_actions: int, active: np.ndarray, n_hist: int) -> np.ndarray:
    """All decision rules of one agent over its histories: [C, H]; inactive histories → 0."""
    k = len(active)
    if k == 0:
        return np.zeros((1, n_hist), dtype=np.int64)
    combos = np.array(list(itertools.product(range(n_actions), repeat=k)), dtype=np.int64)
    table = np.zeros((combos.shape[0], n_hist), dtype=np.int64)
    table[:, active] = combos
    return table


class MAAStar:
    """Optimal planner: MAA* with an admissible heuristic (``mpomdp`` default, or ``mdp``)."""

    def __init__(self, heuristic: str = "mpomdp", max_children: int = MAX_CHILDREN) -> None:
        self.heuristic = heuristic
        self.max_children = max_children
        self.name = f"maa*({heuristic})"
        self._bounds: dict[int, tuple[RhoDecPOMDP, Bound]] = {}

    def bound_for(self, model: RhoDecPOMDP) -> Bound:
        """The heuristic of ``model``, kept between solves (its memo is belief-keyed)."""
        entry = self._bounds.get(id(model))
        if entry is None or entry[0] is not model:
            if len(self._bounds) > 8:
                self._bounds.clear()
            entry = (model, make_bound(self.heuristic, model))
            self._bounds[id(model)] = entry
        return entry[1]

    # ---------------------------------------------------------------------------------
    def solve(self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray) -> Solution:
        start = time.perf_counter()
        bound = self.bound_for(model)
        n, h, gamma = model.n_agents, horizon, model.discount
        bg_stats = BGStats()
        counter = itertools.count()
        stats = {"expanded": 0, "generated": 0, "bg_solves": 0}

        root = _Node(0, np.asarray(b0, dtype=float).reshape((1,) * n + (-1,)), 0.0,
                     tuple(() for _ in range(n)))
        best_value = -math.inf
        best_rules: tuple[tuple[np.ndarray, ...], ...] | None = None
        # heap entries: (-F, -stage of the child, seq, parent): pops the parent's next child
        heap: list[tuple[float, int, int, _Node]] = []
        if h == 1:
            res = self._solve_last_stage(model, bound, root, h, gamma, best_value, bg_stats)
            stats["bg_solves"] += 1
            if res is not None:
                best_value, best_rules = res
            root_bound = best_value
        else:
            root_bound = self._expand(model, bound, root, h, gamma, best_value, stats)
            self._push(heap, root, counter, best_value)
        while heap:
            negf, _, _, node = heapq.heappop(heap)
            if -negf <= best_value + _tol(best_value):
                break  # no open node can beat the incumbent: it is optimal
            child = self._materialise(model, node, gamma)
            self._push(heap, node, counter, best_value)
            if child.stage == h - 1:
                res = self._solve_last_stage(model, bound, child, h, gamma, best_value, bg_stats)
                stats["bg_solves"] += 1
                stats["expanded"] += 1
                if res is not None:
                    best_value, best_rules = res
                continue
            self._expand(model, bound, child, h, gamma, best_value, stats)
            self._push(heap, child, counter, best_value)
        if best_rules is None:
            raise PlannerError("MAA* found no policy (numerical failure of the bound?)")
        policy = JointPolicy(tuple(
            LocalPolicy(best_rules[i], model.n_observations[i]) for i in range(n)
        ))
        stats.update(
            bg_nodes=bg_stats.nodes,
            bg_leaves=bg_stats.leaves,
            root_bound=root_bound,
            heuristic=self.heuristic,
            seconds=time.perf_counter() - start,
        )
        return Solution(policy, best_value, best_value, stats, model.objective.value, self.name, h)

    @staticmethod
    def _push(heap: list[tuple[float, int, int, _Node]], node: _Node, counter: itertools.count,
              best_value: float) -> None:
        """Queue ``node`` under the F of its next unmaterialised child, if that can still win."""
        if node.child_f is not None and node.next_rank < node.child_f.size:
            nf = float(node.child_f[node.next_rank])
            if nf > best_value + _tol(best_value):
                heapq.heappush(heap, (-nf, -node.stage - 1, next(counter), node))

    # ---------------------------------------------------------------------------------
    def _payoff(self, model: RhoDecPOMDP, bound: Bound, node: _Node, h: int) -> np.ndarray:
        """u[θ^1..θ^n, a^1..a^n] of the node's stage Bayesian game."""
        S = model.n_states
        hist_shape = node.p.shape[:-1]
        u = bound.stage_payoff(node.p.reshape(-1, S), h - node.stage)  # [N, A]
        return u.reshape(*hist_shape, *model.n_actions)

    def _active_histories(self, node: _Node) -> list[np.ndarray]:
        n = node.p.ndim - 1
        out = []
        for i in range(n):
            axes = tuple(j for j in range(n + 1) if j != i)
            out.append(np.flatnonzero(node.p.sum(axis=axes) > 0.0))
        return out

    def _expand(
        self,
        model: RhoDecPOMDP,
        bound: Bound,
        node: _Node,
        h: int,
        gamma: float,
        best_value: float,
        stats: dict[str, int],
    ) -> float:
        """Score all children of ``node`` (stage t < h − 1, or the root when h = 1)."""
        n = model.n_agents
        u = self._payoff(model, bound, node, h)
        active = self._active_histories(node)
        hist = node.p.shape[:-1]
        sizes = [model.n_actions[i] ** len(active[i]) for i in range(n)]
        total = math.prod(sizes)
        if total > self.max_children:
            raise PlannerError(
                f"stage {node.stage} has {total} joint decision rules per node "
                f"(> {self.max_children}); this problem and horizon are too large for MAA* "
                "without incremental expansion"
            )
        node.choices = [_choice_table(model.n_actions[i], active[i], hist[i]) for i in range(n)]
        # contract agent by agent: x[C_1..C_i, θ^{i+1}.., a^{i+1}..]
        x = u
        for i in range(n):
            X = np.zeros((sizes[i], hist[i], model.n_actions[i]))
            X[np.arange(sizes[i])[:, None], np.arange(hist[i])[None, :], node.choices[i]] = 1.0
            # x axes: [C_1..C_{i}, θ^{i+1}..θ^n, a^{i+1}..a^n]; contract θ^{i+1}, a^{i+1}
            lead = i
            rest_n = n - i
            x = np.moveaxis(x, lead + rest_n, lead + 1)  # bring a^{i+1} next to θ^{i+1}
            sh = x.shape
            x = x.reshape(*sh[:lead], sh[lead] * sh[lead + 1], *sh[lead + 2:])
            x = np.tensordot(X.reshape(sizes[i], -1), x, axes=([1], [lead]))
            x = np.moveaxis(x, 0, lead)
        f = node.value + gamma**node.stage * x.reshape(-1)
        stats["expanded"] += 1
        stats["generated"] += f.size
        root_bound = float(f.max())
        keep = np.flatnonzero(f > best_value + _tol(best_value))
        order = keep[np.argsort(-f[keep], kind="stable")]
        node.child_index = order
        node.child_f = f[order]
        node.next_rank = 0
        return root_bound

    def _materialise(self, model: RhoDecPOMDP, node: _Node, gamma: float) -> _Node:
        """Build the node's next-best child φ_{t+1} = (φ_t, δ_t) with its exact value."""
        assert node.child_index is not None
        cid = int(node.child_index[node.next_rank])
        node.next_rank += 1
        sizes = [c.shape[0] for c in node.choices]
        picks = np.unravel_index(cid, sizes)
        rules = [node.choices[i][picks[i]] for i in range(model.n_agents)]
        acts = joint_action_grid(model, [r[None, :] for r in rules])[0]
        p = node.p
        S = model.n_states
        stage_r = float((p * model.R.T[acts]).sum())
        if model.alpha and model.objective.per_step:
            flat = p.reshape(-1, S)
            mass = flat.sum(axis=1)
            ok = mass > 0
            stage_r -= model.alpha * float(
                (mass[ok] * model.g(flat[ok] / mass[ok][:, None])).sum()
            )
        value = node.value + gamma**node.stage * stage_r
        t1 = node.stage + 1
        p1 = propagate(model, p[None], acts[None])[0]
        new_rules = tuple(node.rules[i] + (rules[i],) for i in range(model.n_agents))
        child = _Node(t1, p1, value, new_rules)
        return child

    def _solve_last_stage(
        self,
        model: RhoDecPOMDP,
        bound: Bound,
        node: _Node,
        h: int,
        gamma: float,
        best_value: float,
        bg_stats: BGStats,
    ) -> tuple[float, tuple[tuple[np.ndarray, ...], ...]] | None:
        """Best completion of φ_{h−1} by an exact Bayesian-game solve, if better than best."""
        u = self._payoff(model, bound, node, h)
        scale = gamma ** node.stage
        need = (best_value - node.value) / scale if math.isfinite(best_value) else -math.inf
        res = solve_bayesian_game(u, need, bg_stats)
        if res is None:
            return None
        v, betas = res
        value = node.value + scale * v
        if value <= best_value + _tol(best_value):
            return None
        rules = tuple(node.rules[i] + (betas[i],) for i in range(model.n_agents))
        return value, rules

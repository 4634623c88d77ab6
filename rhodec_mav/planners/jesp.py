"""JESP: an anytime approximate planner by alternating exact best responses, with a certified gap.

Joint Equilibrium-based Search for Policies (Nair et al., IJCAI 2003), for belief-dependent
rewards: from a start joint policy π, agent i's local policy is replaced by its exact best
response to the others' fixed trees (:func:`~rhodec_mav.planners.best_response.best_response`,
which charges −α g(b_θ) at the joint beliefs exactly), agent after agent, until a full round
improves no agent by more than ``tol``; V never decreases, so this ends at a Nash
equilibrium of the team (a local optimum). Starts, in order: the **horizon ladder**'s
(:mod:`~rhodec_mav.planners.horizon_ladder`: this search run at horizon h − 1, recursively,
within ``ladder_share`` of the time, its answer restarted one step later — which equilibrium
JESP ends in depends on the start, and the shorter horizon's answer is the best predictor
found), then, by their value, the paper's heuristic
policies (:mod:`~rhodec_mav.planners.baselines`, when the agents have ``camera`` and
``radar`` actions), a greedy one (every agent keeps the joint action that is best by the MDP
Q-value at b0) and seeded random joint policies; with a deadline more random restarts run
until it, without one ``restarts`` of them (at the top rung only). Equal starts are searched
once. The best policy over all starts is kept.

Its answer is a :class:`~rhodec_mav.planners.base.Solution` whose

* ``value`` is the exact V(π) — the value of the tree DP of the best response that returned
  π, or :func:`~rhodec_mav.policy.evaluate_batch` (the entropy terms from the stage
  before's masses) when the joint
  histories of the evaluation are at most ``EXACT_EVAL_HISTORIES`` — else the mean of
  ``episodes`` seeded Monte-Carlo returns (:func:`~rhodec_mav.policy.simulate`, exact joint
  beliefs for ρ), ``stats["value_method"]`` and ``stats["value_ci95"]`` say which;
* ``upper_bound`` is an admissible bound at b0 (:func:`certified_bound`): the exact MPOMDP
  bound of :mod:`~rhodec_mav.planners.bounds` when its belief tree is small enough
  (:func:`~rhodec_mav.planners.bounds.count_backups`), else exact backups near the root and
  the hybrid bound at the leaves (:func:`tree_bound`); ``stats["bound"]`` names it.
  ``gap`` = bound − value.

Where a best response is too large (:func:`best_response_floats` above ``max_floats``) the
agent keeps its start policy: the answer is then the best start.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import PlannerError, Solution
from rhodec_mav.planners.best_response import BR_MAX_FLOATS, best_response, best_response_floats
from rhodec_mav.planners.errors import DeadlineReached
from rhodec_mav.planners.horizon_ladder import prepend_stage
from rhodec_mav.policy import (
    JointPolicy,
    LocalPolicy,
    constant_policy,
    evaluate_batch,
    simulate,
    simulate_episodes,
)

if TYPE_CHECKING:
    from rhodec_mav.planners.reveal_bound import Level

#: Exact evaluation up to this many joint histories at the deepest stage it reaches.
EXACT_EVAL_HISTORIES = 1 << 18
#: ... and, for a terminal entropy term taken from stage h − 1, up to this many successors
#: (stage-(h − 1) histories × |Z|): each costs |S| floats of work although none is stored.
EXACT_EVAL_SUCCESSORS = 1 << 22
#: Seconds per unit of exact valuation work (:func:`exact_evaluation_seconds`), about the
#: slowest seen on this machine's kind (2 MAVs on 8 locations, paper, h4: 6 policies 3.0 s).
EXACT_EVAL_SECONDS_PER_UNIT = 1.2e-7
#: Monte-Carlo episodes when the value cannot be computed exactly.
MC_EPISODES = 500
#: Monte-Carlo episodes when starts are compared (the answer gets ``episodes``).
SELECT_EPISODES = 100
#: Floats the upper bound's belief backups may touch (sets the exact part's size).
BOUND_FLOATS = 1 << 24
#: Share of a deadline by which the upper bound stops before it (its cut granularity).
BOUND_MARGIN = 0.05
#: Successor floats (beliefs × |A|·|Z|·|S|) per piece of a tree-bound level between clock checks.
TREE_CHUNK_FLOATS = 1 << 20
#: Rounds of best responses per start at most (each round: one best response per agent).
MAX_ROUNDS = 50


def _eval_depth(model: RhoDecPOMDP, horizon: int) -> int:
    # a terminal entropy term is taken from stage h − 1 (policy.terminal_uncertainty)
    terminal = bool(model.alpha) and model.objective.terminal
    return horizon if terminal and model.uncertainty.entropy_base is None else horizon - 1


def exact_evaluation_fits(model: RhoDecPOMDP, horizon: int) -> bool:
    """Whether :func:`~rhodec_mav.policy.evaluate_batch` enumerates at most
    ``EXACT_EVAL_HISTORIES`` joint histories for this horizon, and a terminal entropy term
    from stage h − 1 costs at most ``EXACT_EVAL_SUCCESSORS`` successors (8 MAVs on 4
    locations at h = 2: 2^16 histories, but 2^32 successors)."""
    lz = math.log2(model.n_joint_observations)
    if _eval_depth(model, horizon) * lz > math.log2(EXACT_EVAL_HISTORIES) + 1e-9:
        return False
    terminal = bool(model.alpha) and model.objective.terminal
    if terminal and model.uncertainty.entropy_base is not None:
        return horizon * lz <= math.log2(EXACT_EVAL_SUCCESSORS) + 1e-9
    return True


def exact_evaluation_seconds(model: RhoDecPOMDP, horizon: int, n_policies: int = 1) -> float:
    """Predicted seconds of :func:`~rhodec_mav.policy.evaluate_batch` for
    ``n_policies`` policies: P·|S|·|Z|^(h−1) units (the stage-(h − 1) mass), times
    1 + |Z|/16 for a terminal term (its successors' costs), at
    ``EXACT_EVAL_SECONDS_PER_UNIT``. Under a deadline, a valuation predicted past it is
    made by Monte Carlo instead (which stops on the clock)."""
    Z, S = model.n_joint_observations, model.n_states
    units = n_policies * S * float(Z) ** max(0, horizon - 1)
    if model.alpha and model.objective.terminal:
        units *= 1 + Z / 16
    return units * EXACT_EVAL_SECONDS_PER_UNIT


def _exact_in_time(model: RhoDecPOMDP, horizon: int, n: int, stop_at: float | None) -> bool:
    """Exact valuation fits (:func:`exact_evaluation_fits`) and, with a deadline, its
    predicted time (:func:`exact_evaluation_seconds`) ends before ``stop_at``."""
    if not exact_evaluation_fits(model, horizon):
        return False
    return stop_at is None or (
        time.perf_counter() + exact_evaluation_seconds(model, horizon, n) <= stop_at)


def value_of(
    model: RhoDecPOMDP, policy: JointPolicy, b0: np.ndarray, episodes: int = MC_EPISODES,
    seed: int = 0, stop_at: float | None = None, exact_by: float | None = None,
) -> tuple[float, dict[str, float | int | str]]:
    """V(π) exactly where it fits, else a seeded Monte-Carlo mean with a 95 % interval.

    ``stop_at`` (a ``time.perf_counter()`` instant): the Monte-Carlo mean stops there, after
    at least 2 episodes — the first k of the ``episodes`` seeded episodes, the same estimator
    with fewer samples (the reported count and interval say how many); and the value is
    exact only where its predicted time ends before ``exact_by`` (default ``stop_at``;
    :func:`_exact_in_time`)."""
    if _exact_in_time(model, policy.horizon, 1, stop_at if exact_by is None else exact_by):
        return evaluate_batch(model, [policy], b0)[0].value, {"value_method": "exact"}
    if stop_at is None:
        returns = simulate(model, policy, episodes, seed=seed, b0=b0)
    else:
        got: list[float] = []
        for ep in simulate_episodes(model, policy, episodes, seed, b0):
            got.append(ep.total)
            if len(got) >= 2 and time.perf_counter() > stop_at:
                break
        returns = np.array(got)
    episodes = len(returns)
    half = 1.96 * float(returns.std(ddof=1)) / math.sqrt(len(returns)) if len(returns) > 1 else 0
    return float(returns.mean()), {
        "value_method": f"monte-carlo ({episodes} episodes, seed {seed})",
        "value_ci95": half,
    }


def certified_bound(
    model: RhoDecPOMDP, horizon: int, b0: np.ndarray, stop_at: float | None = None,
    max_floats: int = BOUND_FLOATS, reveal_levels: Sequence[Level] | None = None,
) -> tuple[float, str]:
    """An admissible upper bound on the optimal value at b0 and its name.

    The exact centralized (MPOMDP) bound of :mod:`~rhodec_mav.planners.bounds` when its
    belief tree needs at most ``max_floats`` / (|A|·|Z|·|S|) backups
    (:func:`~rhodec_mav.planners.bounds.count_backups`) and finishes before ``stop_at``;
    otherwise :func:`tree_bound`: the exact backups for the first D levels of the belief tree
    and the hybrid bound of depth K (exact for the last K steps from point beliefs, MDP
    backups before) at its leaves, D and K the largest that fit ``max_floats``. The cheapest
    of these (one exact backup at b0, MDP values at its leaves) is always computed first, then
    the mutual-information closed form; where the MPOMDP bound does not fit, the class-reveal
    bound (:func:`~rhodec_mav.planners.reveal_bound.reveal_bound_in_time`, at the finest
    level predicted to end before ``stop_at``) before the tree bound; the smallest bound
    that finished is returned.

    Parameters
    ----------
    model : the ρDec-POMDP
    horizon : steps to go h ≥ 1
    b0 : the belief ``b0[s]``
    stop_at : a ``time.perf_counter()`` instant past which no bound is started or continued
        (the closed forms always finish), or None
    max_floats : floats of belief backups the MPOMDP / tree bounds may touch
    reveal_levels : the class-reveal bound's levels tried, finest first (default
        ``REVEAL_LEVELS``; ``()``: none)
    """
    from rhodec_mav.planners.bounds import count_backups, make_bound
    from rhodec_mav.planners.closed_bounds import mutual_information_bound, root_backup_bound
    from rhodec_mav.planners.reveal_bound import reveal_bound_in_time

    b = np.asarray(b0, dtype=float)[None]
    per_backup = model.n_joint_actions * model.n_joint_observations * model.n_states
    # always, first: one exact backup at b0 over MDP leaves in its closed form (the sum over
    # z collapses on linear leaves: |A|·|S|² floats, never interrupted, = tree(depth=1) over
    # MDP leaves); then tighter ones while time is left, each cut at ``stop_at``; every one
    # is admissible, so the smallest that finished is kept (the best certified so far)
    best, name = root_backup_bound(model, b0, horizon), "tree(depth=1) + mdp"
    # terminal entropy on a factored model: hybrid(1) leaves of a mutual-information floor
    # (closed form too; never above the plain one, and applicable without any z)
    mi = mutual_information_bound(model, b0, horizon)
    if mi is not None and mi < best:
        best, name = mi, "tree(depth=1) + hybrid(1, mutual information)"

    def with_reveal(best: float, name: str) -> tuple[float, str]:
        # the class announced at the intermediate stages, member beliefs on a grid (no
        # joint z); a relaxation of the MPOMDP, so only where the exact MPOMDP does not fit
        rv = reveal_bound_in_time(model, b0, horizon, stop_at, reveal_levels)
        return (rv[0], f"class reveal (grid {rv[1]})") if rv is not None and rv[0] < best \
            else (best, name)

    if per_backup > max_floats:  # not even one explicit backup at b0 fits
        best, name = with_reveal(best, name)
        return best, f"{name}, closed form"
    max_backups = max(1, max_floats // per_backup)
    try:
        if count_backups(model, b0, horizon, max_backups, stop_at) <= max_backups:
            bound = make_bound("mpomdp", model)
            bound.stop_at = stop_at
            return min(best, float(bound.value(b, horizon)[0])), "mpomdp"
    except DeadlineReached:
        return best, name
    best, name = with_reveal(best, name)
    branching = model.n_joint_actions * model.n_joint_observations
    depth, leaf_depth = 0, 1
    while (depth + 1 + leaf_depth < horizon
           and branching ** depth * per_backup <= max_floats):
        depth += 1
    while (depth + leaf_depth + 1 < horizon
           and model.n_states * branching ** leaf_depth * per_backup <= max_floats):
        leaf_depth += 1
    try:
        value = tree_bound(model, b0, horizon, depth, leaf_depth, stop_at)
    except DeadlineReached:
        return best, name
    if value < best:
        best, name = value, f"tree(depth={depth}) + hybrid(depth={leaf_depth})"
    return best, name


def tree_bound(
    model: RhoDecPOMDP, b0: np.ndarray, horizon: int, depth: int, leaf_depth: int,
    stop_at: float | None = None,
) -> float:
    """V̂ at b0: exact centralized backups for ``depth`` levels,

        V̂_k(b, d) = max_a [ ρ(b, a) + γ Σ_z η(z|b,a) V̂_{k−1}(τ(b,a,z), d − 1) ],

    and the hybrid bound of depth ``leaf_depth`` at d = 0 (needs k > leaf_depth there). It is
    admissible because every leaf value bounds the centralized value V_k ≥ the decentralized
    one, and the exact backup of upper bounds is an upper bound. Equal beliefs of a level are
    backed up once."""
    from rhodec_mav.belief import predict_all
    from rhodec_mav.planners.bounds import HybridBound, MDPBound

    leaf = HybridBound(model, depth=leaf_depth) if leaf_depth else MDPBound(model)
    leaf.stop_at = stop_at  # the hybrid leaves' exact part is cut there too
    per_step = bool(model.alpha) and model.objective.per_step
    terminal = bool(model.alpha) and model.objective.terminal

    def V(B: np.ndarray, k: int, d: int) -> np.ndarray:  # noqa: N802
        if stop_at is not None and time.perf_counter() > stop_at:
            raise DeadlineReached
        if k == 0:
            return -model.belief_cost(B, normalised=True) if terminal else np.zeros(len(B))
        if d == 0:
            return leaf.value(B, k)
        keys, first, inverse = np.unique(np.round(B, 12), axis=0, return_index=True,
                                         return_inverse=True)
        U = B[first]
        q = np.array(model.stage_reward(U, belief_term=per_step, normalised=True), dtype=float)
        if k > 1 or terminal:
            # in chunks of TREE_CHUNK_FLOATS successor floats, the clock checked between them
            step = max(1, TREE_CHUNK_FLOATS // (model.n_joint_actions
                                                * model.n_joint_observations * model.n_states))
            for c in range(0, len(U), step):
                if stop_at is not None and time.perf_counter() > stop_at:
                    raise DeadlineReached
                J = predict_all(model, U[c : c + step])  # [N, A, Z, S]
                eta = J.sum(axis=-1)
                ok = eta > 1e-300
                vals = np.zeros_like(eta)
                vals[ok] = eta[ok] * V(J[ok] / eta[ok][:, None], k - 1, d - 1)
                q[c : c + step] += model.discount * vals.sum(axis=-1)
        return q.max(axis=1)[inverse.reshape(-1)]

    return float(V(np.asarray(b0, dtype=float)[None], horizon, depth)[0])


def greedy_policy(model: RhoDecPOMDP, horizon: int, b0: np.ndarray) -> JointPolicy:
    """Every agent keeps the joint action that maximises b0·(R + γ T U_{h−1}) (MDP Q)."""
    from rhodec_mav.planners.bounds import MDPBound

    U = MDPBound(model).U(horizon - 1)
    q = np.asarray(b0) @ (model.R + model.discount * model.expected_next(U))
    return constant_policy(model, horizon, model.individual_actions(int(np.argmax(q))))


def random_joint_policy(model: RhoDecPOMDP, horizon: int, rng: np.random.Generator) -> JointPolicy:
    """Uniformly random decision rules for every agent."""
    return JointPolicy(tuple(
        LocalPolicy(tuple(rng.integers(0, na, no**t) for t in range(horizon)), no)
        for na, no in zip(model.n_actions, model.n_observations, strict=True)
    ))


def start_policies(
    model: RhoDecPOMDP, horizon: int, b0: np.ndarray
) -> list[tuple[str, JointPolicy]]:
    """The deterministic starts: the heuristic policies (when defined) and the greedy one."""
    from rhodec_mav.planners.baselines import HEURISTIC_POLICIES, heuristic_policy

    out: list[tuple[str, JointPolicy]] = []
    names = model.action_names or ()
    if all("camera" in a and "radar" in a for a in names):
        out += [(name, heuristic_policy(model, name, horizon)) for name in HEURISTIC_POLICIES]
    out.append(("greedy", greedy_policy(model, horizon, b0)))
    return out


class JESP:
    """Alternating exact best responses from several starts (module docstring).

    Parameters
    ----------
    restarts : random starts after the deterministic ones when there is no deadline
        (with a deadline: as many as fit, at most ``max_starts`` in all)
    seed : seed of the random starts and of the Monte-Carlo evaluation
    max_floats : largest best response computed (floats; see :func:`best_response_floats`)
    tol : a best response must gain more than ``tol``·max(1, |V|) to count as improving
    episodes : Monte-Carlo episodes when exact evaluation does not fit
    bound_share : fraction of the deadline kept for the upper bound (computed last)
    max_starts : starts at most with a deadline
    patience : with a deadline, random restarts end after this many in a row that did not
        improve the best (the rest of the time goes to the bound)
    ladder : first solve horizon h − 1 the same way (recursively) and search its answer,
        restarted one step later (:mod:`~rhodec_mav.planners.horizon_ladder`), before the
        other starts (default on; used when a best response fits at h − 1)
    ladder_share : the rung h − 1's share of the search time left at horizon h
    """

    name = "jesp"
    #: values big problems by Monte Carlo: :func:`~rhodec_mav.planners.base.solve` does not
    #: hold it to the exact evaluation's joint-history limit
    enumerates_joint_histories = False

    def __init__(
        self, *, restarts: int = 4, seed: int = 0, max_floats: int = BR_MAX_FLOATS,
        tol: float = 1e-9, episodes: int = MC_EPISODES, bound_share: float = 0.25,
        max_starts: int = 200, patience: int = 6, ladder: bool = True,
        ladder_share: float = 0.4,
    ) -> None:
        if (restarts < 0 or max_starts < 1 or episodes < 2 or not 0 < bound_share < 1
                or not 0 < ladder_share < 1):
            raise PlannerError("jesp: restarts ≥ 0, max_starts ≥ 1, episodes ≥ 2, "
                               "0 < bound_share < 1, 0 < ladder_share < 1")
        self.restarts, self.seed, self.max_floats, self.tol = restarts, seed, max_floats, tol
        self.episodes, self.bound_share, self.max_starts = episodes, bound_share, max_starts
        self.patience, self.ladder, self.ladder_share = patience, ladder, ladder_share

    def improve(
        self, model: RhoDecPOMDP, policy: JointPolicy, b0: np.ndarray, stop_at: float | None,
        stats: dict[str, float | int | str],
    ) -> tuple[JointPolicy, float | None, bool]:
        """Best responses agent after agent until n in a row gain nothing; returns the policy,
        its exact value (None when no best response fitted) and whether the deadline cut
        it short (the policy is then the last improvement, still a valid answer)."""
        n = model.n_agents
        value: float | None = None
        since = 0  # agents in a row at their best response
        agent = 0
        for _ in range(MAX_ROUNDS * n):
            try:
                res = best_response(model, policy, agent, b0, max_floats=self.max_floats,
                                    stop_at=stop_at)
            except DeadlineReached:
                return policy, value, True
            stats["best_responses"] = int(stats.get("best_responses", 0)) + 1
            if res is not None and (
                value is None or res[1] > value + self.tol * max(1.0, abs(value))
            ):
                loc = list(policy.local)
                loc[agent] = res[0]
                policy, value, since = JointPolicy(tuple(loc)), res[1], 1
            else:
                since += 1
            if since >= n:
                break
            agent = (agent + 1) % n
        return policy, value, False

    def solve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, deadline: float | None = None
    ) -> Solution:
        start = time.perf_counter()
        stop_at = None if deadline is None else start + float(deadline)
        stats: dict[str, float | int | str] = {"starts": 0, "best_responses": 0}
        # the policy search first, the bound in the deadline's last ``bound_share``
        # ... less the predicted time of the answer's exact valuation (a quarter at most)
        reserve = 0.0 if deadline is None or not exact_evaluation_fits(model, horizon) else min(
            0.25 * float(deadline), exact_evaluation_seconds(model, horizon))
        search_stop = None if deadline is None else (
            start + (1.0 - self.bound_share) * float(deadline) - reserve)
        stats["best_response_agents"] = sum(self._fits(model, horizon))
        rng = np.random.default_rng(self.seed)
        found = self._search(model, horizon, b0, search_stop, deadline is not None, stats, rng,
                             top=True)
        if found.exact:
            # the best response's tree DP valued the policy exactly (= evaluate_batch, also
            # where that does not fit EXACT_EVAL_HISTORIES)
            value, how = float(found.value), {"value_method": "exact"}
        else:
            final_stop = None if stop_at is None or search_stop is None else max(
                search_stop, time.perf_counter() + 0.5 * (stop_at - time.perf_counter()))
            value, how = value_of(model, found.policy, b0, self.episodes, self.seed, final_stop,
                                  exact_by=stop_at)
        stats.update(how)
        # cut BOUND_MARGIN of the deadline early: a bound's pieces between clock checks
        # take up to ~0.1 s on a loaded machine (the closed form is always there)
        upper, bound_name = certified_bound(
            model, horizon, b0, None if stop_at is None or deadline is None
            else stop_at - BOUND_MARGIN * float(deadline))
        stats["bound"] = bound_name
        stats.update(best_start=found.label, stopped=found.stopped or "converged",
                     seconds=time.perf_counter() - start)
        if how["value_method"] == "exact":
            upper = max(upper, value)  # rounding: the bound is never below an exact value
        return Solution(found.policy, value, upper, stats, model.objective.value, self.name,
                        horizon)

    def _fits(self, model: RhoDecPOMDP, horizon: int) -> list[bool]:
        return [best_response_floats(model, i, horizon) <= self.max_floats
                for i in range(model.n_agents)]

    def _search(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, search_stop: float | None,
        timed: bool, stats: dict[str, float | int | str], rng: np.random.Generator,
        top: bool,
    ) -> _Found:
        """The best joint policy found at ``horizon`` before ``search_stop``. Below the top
        level (``top`` False: a rung of the horizon ladder) only the deterministic starts and
        the ladder's are searched, no random restarts.

        Without the ladder, or where no best response fits at ``horizon``, every start is
        valued first (cut or not, the answer is at least the best of them) and searched
        best-first (the ladder's first); by Monte Carlo with common seeds where exact
        evaluation does not fit. Otherwise the ladder's start is searched first and the
        others follow in the order of the values they reached on the rung below, each valued
        only when its search is cut before a best response finished (a best response values
        the policy it returns exactly) — the valuation of every start at the full horizon
        cost as much as the search (0.9 s of 1.25 s on 3 MAVs, h = 4)."""
        fits = self._fits(model, horizon)
        starts = start_policies(model, horizon, b0)
        seen: set[JointPolicy] = set()
        starts = [(lab, p) for lab, p in starts if not (p in seen or seen.add(p))]
        ladder = self.ladder and horizon >= 2 and any(self._fits(model, horizon - 1))
        best = _Found(starts[0][1], -math.inf, starts[0][0], "", False)
        reached: dict[str, float] = {}
        first = 0  # 1 when the ladder's start is starts[0]
        if ladder:
            # the rung below gets ``ladder_share`` of the time left
            now = time.perf_counter()
            sub_stop = None if search_stop is None else (
                now + self.ladder_share * max(0.0, search_stop - now))
            sub = self._search(model, horizon - 1, b0, sub_stop, timed, stats, rng, top=False)
            stats["ladder_seconds"] = float(stats.get("ladder_seconds", 0.0)) + (
                time.perf_counter() - now)
            rank = {lab: j for j, lab in enumerate(sorted(
                sub.reached, key=lambda lab: -sub.reached[lab]))}
            starts.sort(key=lambda e: rank.get(e[0], len(rank)))  # stable: ties keep order
            pi = prepend_stage(sub.policy)
            if pi not in seen:
                starts.insert(0, (f"ladder(h={horizon - 1}: {sub.label})", pi))
                first = 1
            best.policy, best.label = starts[0][1], starts[0][0]
        if not (ladder and any(fits)):
            if _exact_in_time(model, horizon, len(starts), search_stop):
                vals = [e.value for e in evaluate_batch(model, [p for _, p in starts], b0)]
                exact = True
            else:
                n_ep = min(self.episodes, SELECT_EPISODES)
                # with a deadline: each start's share of the first half of the search time
                now = time.perf_counter()
                shares = [None if search_stop is None else
                          now + (search_stop - now) * (j + 1) / (2 * len(starts))
                          for j in range(len(starts))]
                vals = [value_of(model, p, b0, n_ep, self.seed, stop)[0]
                        for (_, p), stop in zip(starts, shares, strict=True)]
                exact = False
            order = list(range(first)) + sorted(range(first, len(starts)),
                                                key=lambda j: -vals[j])
            starts = [starts[j] for j in order]
            vals = [vals[j] for j in order]
            reached = {lab: v for (lab, _), v in zip(starts, vals, strict=True)}
            j = int(np.argmax(vals))
            best = _Found(starts[j][1], vals[j], starts[j][0], "", exact)
        k, idle = 0, 0
        if not top:
            limit = len(starts)
        else:
            limit = self.max_starts if timed else len(starts) + self.restarts
        if not any(fits):  # no improvement possible: the starts, valued above, are the answer
            limit = 0
        while k < limit:
            if search_stop is not None and time.perf_counter() > search_stop and k > 0:
                best.stopped = "deadline"
                break
            label, pi = starts[k] if k < len(starts) else (
                f"random{k - len(starts)}", random_joint_policy(model, horizon, rng))
            k += 1
            if top:
                stats["starts"] = k
            pi, v, cut = self.improve(model, pi, b0, search_stop, stats)
            exact = v is not None
            if v is None and (not cut or not math.isfinite(best.value)):
                # no best response finished: the start itself, valued (it may be the answer)
                v, how = value_of(model, pi, b0, min(self.episodes, SELECT_EPISODES),
                                  self.seed, search_stop)
                exact = how["value_method"] == "exact"
            if v is not None:
                reached[label] = max(v, reached.get(label, -math.inf))
                if v > best.value + self.tol * max(
                        1.0, abs(best.value) if math.isfinite(best.value) else 1):
                    best, idle = _Found(pi, v, label, "", exact), 0
                else:
                    idle += 1
                    if k > len(starts) and idle >= self.patience:
                        break
            if cut:
                best.stopped = "deadline"
                break
        best.reached = reached
        return best


@dataclass
class _Found:
    """The best policy of a search: its value (exact when ``exact``, else a Monte-Carlo
    estimate used for ranking; −inf when not valued), the start it came from, "deadline" or
    "", and the best value reached from each start (``reached``, by label)."""

    policy: JointPolicy
    value: float
    label: str
    stopped: str
    exact: bool
    reached: dict[str, float] = field(default_factory=dict)

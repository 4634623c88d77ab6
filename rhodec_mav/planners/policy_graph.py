"""Policy-graph search: fixed-width per-agent policy graphs improved by sampled backups.

In the spirit of NPGI (Lauri, Pajarinen, Peters, AAMAS 2019: per-agent policy graphs of fixed
width improved by backups, convex belief-dependent rewards), for the problems where no exact
best response fits (:mod:`~rhodec_mav.planners.jesp`'s size check) and policies are valued
by Monte Carlo. Agent i's local policy is a layered graph (:class:`~rhodec_mav.graph_mc.
LocalGraph`): at stage t at most W nodes (W = ``width``, and at most |Z_i|^t), node q plays
a_t^i(q) and moves on its own observation z to node e_t^i(q, z) of stage t+1.

**Value estimate.** N episodes with common random numbers (:class:`~rhodec_mav.graph_mc.
EpisodeSampler`: all at once in numpy, states [N], per-agent observations from the factored
O_i, the exact joint belief b_t [N, S] filtered along each episode so the ρ term −α g(b_t)
is exact): V̂(π) = (1/N) Σ_e G_e(π), G_e the return of episode e.

**Sampled backup of node (i, t, q).** Let E be the episodes in which agent i is at node q at
stage t. Every other choice fixed, their returns from stage t on depend on agent i's action a
at (t, q) and, through z = z_{t+1}^i, on the edge e(q, z) only; the episodes of E split by z
(which, with the uniforms fixed, depends on a but not on the edge). So with
G_e(a, q') the return from t of episode e when agent i plays a at t and goes to q' at t+1
(all |A_i|·W_{t+1} candidates re-simulated from the recorded (s_t, b_t, nodes_t) of E, on
the same uniforms), the best backup is

    a* = argmax_a Σ_z max_{q'} Σ_{e ∈ E: z_e(a) = z} G_e(a, q'),   e*(z) = the inner argmax,

exact for the sampled returns (not a heuristic over the episodes). It is accepted when its
gain Σ_e d_e (d_e = G_e(a*, e*(z_e)) − G_e(current)) exceeds ``kappa``·√|E|·sd(d) (the
paired standard error, so noise is not chased). Backups sweep stage 0 first (the root: it
changes every episode, and under a tight deadline it is reached at once), then the stages
from last to second (agents and nodes in order); after every accepted backup the base run
is re-recorded. When a sweep accepts nothing the episodes are redrawn (a fresh seed: a
change must pay off on new episodes too); two sweeps in a row without an accepted backup end
the search from a start.

**Starts.** JESP's deterministic starts (:func:`~rhodec_mav.planners.jesp.start_policies`:
the paper's heuristics, greedy), each merged into its graph (an open-loop policy is one node
per stage) and widened: stage t gets nodes up to W, node k playing action (a_0 + k) mod |A_i|
with node 0's edges, so one backup can already route an observation to another action. The
best start (by the search episodes) is improved first; with a deadline the next starts follow
while time is left, and then the best result so far is widened by two nodes per stage and
searched on (fresh episodes), up to ``MAX_WIDTH``.

**Answer.** The results and the best start are compared exactly
(:func:`~rhodec_mav.policy.evaluate_batch`) when exact evaluation fits
(:func:`~rhodec_mav.planners.jesp.exact_evaluation_fits`) and there is no deadline, else on an
independent validation sample (under a deadline the winner is then valued exactly where that
fits, and the start is kept unless the winner is exactly better); the answer's ``value`` is
then exact, or the mean of ``episodes`` fresh, independent Monte-Carlo returns (seeded) with
its 95 % half-width (``stats["value_method"]``,
``stats["value_ci95"]``); ``stats["gain_vs_start"]`` / ``["gain_ci95"]`` is the paired
difference to the best start on those episodes. The upper bound is JESP's
:func:`~rhodec_mav.planners.jesp.certified_bound` (admissible), so every answer has a
certified gap. Under a deadline the first bound (:func:`deadline_bound`) runs before the
search and may take ``bound_share`` of the deadline: the closed forms and, where the MPOMDP
bound does not fit, the class-reveal bound at the finest level predicted to fit in that
share (``reveal_bound.reveal_level_within``: ``REVEAL_TIME_SAFETY`` times its stages plus
its anytime last-stage refinement; the search has whatever time it leaves); after the
search, with at least ``BOUND_MORE_SECONDS`` left, a bigger one, trying only the finer
reveal levels. The policy is a plain :class:`~rhodec_mav.policy.JointPolicy` (the graphs
unrolled into trees).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from rhodec_mav.graph_mc import (
    EpisodeSampler,
    LocalGraph,
    Trajectory,
    graph_of,
    policy_of,
    run_until,
)
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners import reveal_bound
from rhodec_mav.planners.base import PlannerError, Solution
from rhodec_mav.planners.reveal_bound import Level
from rhodec_mav.policy import JointPolicy, evaluate_batch

#: Episodes of the final Monte-Carlo value (when exact evaluation does not fit).
FINAL_EPISODES = 2000
#: Episodes the search judges backups on.
SEARCH_EPISODES = 1000
#: Episodes of the validation sample that picks the answer among the candidates.
SELECT_EPISODES = 1000
#: Share of the deadline the first bound may take by default (``bound_share``): the closed
#: forms, and the class-reveal bound at the finest level predicted to fit in it
#: (``reveal_bound.reveal_level_within``).
BOUND_SHARE = 0.8
#: The first bound may take at least this share of the deadline (``bound_share`` = 0.1
#: is the behaviour before it: the closed forms, the 2^20-float bounds, a cheap reveal level).
MIN_BOUND_SHARE = 0.1
#: Seconds that must be left for the second, bigger bound of :func:`deadline_bound`.
BOUND_MORE_SECONDS = 0.5
#: Widest graphs the anytime widening (a deadline with time left) grows to.
MAX_WIDTH = 15
#: Episodes the starts are ranked on (their order only; the search draws its own).
RANK_EPISODES = 300
#: Share of the deadline kept after the final valuation (it stops there, chunk by chunk).
FINAL_MARGIN = 0.03
#: Share of the deadline the starts' set-up (graphs, ranking) may take (at least one start).
SETUP_SHARE = 0.25
#: Episodes per piece of the ranking runs (the clock is checked between pieces).
RANK_CHUNK = 150
#: Sweeps over all nodes per start at most (each sweep: every visited node backed up once).
MAX_SWEEPS = 30


def widen(graph: LocalGraph, width: int, n_actions: int) -> LocalGraph:
    """Stage t gets min(width, |Z_i|^t) nodes at least; a new node k plays
    (a_0 + k) mod |A_i| (a_0 the stage's node-0 action) with node 0's edges."""
    g = graph.copy()
    Z = g.n_observations
    for t in range(1, g.horizon):
        cap = min(width, Z**t)
        have = len(g.actions[t])
        if have >= cap:
            continue
        k = np.arange(have, cap)
        g.actions[t] = np.concatenate([g.actions[t], (g.actions[t][0] + k) % n_actions])
        if t < g.horizon - 1:
            g.edges[t] = np.vstack([g.edges[t], np.repeat(g.edges[t][:1], len(k), axis=0)])
    return g


def deadline_bound(
    model: RhoDecPOMDP, horizon: int, b0: np.ndarray, stop_at: float | None,
    bigger: bool = True, reveal_levels: Sequence[Level] | None = None,
) -> tuple[float, str]:
    """:func:`~rhodec_mav.planners.jesp.certified_bound` (admissible) within a deadline:
    without one at its default size; with one at 2^20 floats of backups (a few ms on the MAV
    models), or with ``bigger`` at 2^22 (0.2–0.4 s there) — only when at least
    ``BOUND_MORE_SECONDS`` are left, else the 2^20 one. The size-2^24 bound is not tried
    under a deadline: parts of it cannot be interrupted and take half a second there.

    Parameters
    ----------
    model, horizon, b0 : the problem
    stop_at : a ``time.perf_counter()`` instant, or None (no deadline)
    bigger : 2^22 floats when ``BOUND_MORE_SECONDS`` are left
    reveal_levels : the class-reveal levels tried (default all; ``certified_bound``)
    """
    from rhodec_mav.planners.jesp import certified_bound

    if stop_at is None:
        return certified_bound(model, horizon, b0, reveal_levels=reveal_levels)
    floats = 1 << 22 if bigger and stop_at - time.perf_counter() > BOUND_MORE_SECONDS \
        else 1 << 20
    return certified_bound(model, horizon, b0, stop_at, max_floats=floats,
                           reveal_levels=reveal_levels)


class PolicyGraphSearch:
    """Fixed-width policy graphs improved by sampled backups (module docstring).

    Parameters
    ----------
    width : nodes per stage and agent at most (W)
    seed : seed of every Monte-Carlo sample (search, validation, final value)
    episodes : Monte-Carlo episodes of the final value (when exact evaluation does not fit)
    search_episodes : episodes the backups are judged on
    select_episodes : episodes of the validation sample that picks the answer
    kappa : a backup must gain more than ``kappa`` paired standard errors
    reserve : fraction of the deadline kept back beyond the predicted time of the final
        valuation (its prediction's error; the bound at 2^20 floats is computed first)
    bound_share : under a deadline, the share of it the first bound may take (before the
        search): the closed forms, and the class-reveal bound at the finest level predicted
        to fit in it (``reveal_bound.reveal_level_within``); the search has the rest, and
        what is left after it goes to the finer levels only. At least ``MIN_BOUND_SHARE``
        (0.1: the behaviour before this option)
    """

    name = "policy_graph"
    #: values big problems by Monte Carlo (no joint-history enumeration)
    enumerates_joint_histories = False

    def __init__(
        self, *, width: int = 3, seed: int = 0, episodes: int = FINAL_EPISODES,
        search_episodes: int = SEARCH_EPISODES, select_episodes: int = SELECT_EPISODES,
        kappa: float = 1.0, reserve: float = 0.1, bound_share: float = BOUND_SHARE,
    ) -> None:
        if width < 1 or episodes < 2 or search_episodes < 2 or select_episodes < 2 \
                or kappa < 0 or not 0 <= reserve < 1 or not 0 <= bound_share < 1:
            raise PlannerError("policy_graph: width ≥ 1, episodes ≥ 2, kappa ≥ 0, "
                               "0 ≤ reserve < 1, 0 ≤ bound_share < 1")
        self.bound_share = bound_share
        self.width, self.seed, self.episodes = width, seed, episodes
        self.search_episodes, self.select_episodes = search_episodes, select_episodes
        self.kappa, self.reserve = kappa, reserve

    # ---- one backup ---------------------------------------------------------------------
    def backup(
        self, sampler: EpisodeSampler, graphs: list[LocalGraph], traj: Trajectory,
        i: int, t: int, q: int,
    ) -> bool:
        """Back up node q of agent i at stage t in place; True when it changed (accepted)."""
        E = np.flatnonzero(traj.nodes[t][:, i] == q)
        if E.size == 0:
            return False
        g = graphs[i]
        h = g.horizon
        nA, Z = sampler.model.n_actions[i], g.n_observations
        Wn = len(g.actions[t + 1]) if t + 1 < h else 1
        M = E.size
        # stage t once per action a (rows a·M + e), then stage t+1 on once per next node q'
        ep = np.tile(E, nA)
        r0, s2, b2, z = sampler.step(
            graphs, t, ep, np.tile(traj.s[t][E], nA), np.tile(traj.b[t][E], (nA, 1)),
            np.tile(traj.nodes[t][E], (nA, 1)), agent=i, action=np.repeat(np.arange(nA), M))
        if s2 is None:  # last stage, nothing after it
            r = r0.reshape(nA, 1, M)
        elif t + 1 == h:  # last stage, terminal belief term after it
            r = (r0 - sampler.model.discount**h * sampler._cost(b2)).reshape(nA, 1, M)
        else:
            assert b2 is not None and z is not None
            nodes2 = sampler.advance(graphs, t, np.tile(traj.nodes[t][E], (nA, 1)), z)
            nodes2 = np.tile(nodes2, (Wn, 1))
            nodes2[:, i] = np.repeat(np.arange(Wn), nA * M)
            r1 = sampler.rollout(graphs, t + 1, np.tile(ep, Wn), np.tile(s2, Wn),
                                 np.tile(b2, (Wn, 1)), nodes2)
            # rows q'·(nA·M) + a·M + e  ->  [a, q', e]
            r = (r1.reshape(Wn, nA, M) + r0.reshape(1, nA, M)).transpose(1, 0, 2)
        z = None if z is None else z[i].reshape(nA, M)
        cur = traj.total[E] - traj.prefix[t][E]
        if t + 1 < h:
            assert z is not None
            zs = z  # z_{t+1}^i [a, e]: depends on a, not on the next node
            sums = np.zeros((nA, Wn, Z))
            for a in range(nA):
                for k in range(Wn):
                    sums[a, k] = np.bincount(zs[a], weights=r[a, k], minlength=Z)
            seen = np.stack([np.bincount(zs[a], minlength=Z) > 0 for a in range(nA)])
            best_q = sums.argmax(axis=1)  # [a, z]
            # an unseen observation keeps its edge; a tie keeps it too
            cur_q = g.edges[t][q]
            keep = ~seen | (sums[np.arange(nA)[:, None], cur_q[None, :], np.arange(Z)[None, :]]
                            >= sums.max(axis=1))
            best_q = np.where(keep, cur_q[None, :], best_q)
            value = np.take_along_axis(sums, best_q[:, None, :], axis=1)[:, 0, :].sum(axis=1)
        else:
            best_q = None
            value = r[:, 0, :].sum(axis=1)
        a_cur = int(g.actions[t][q])
        a_star = a_cur if value[a_cur] >= value.max() else int(value.argmax())
        if best_q is not None:
            new_r = r[a_star, best_q[a_star][zs[a_star]], np.arange(M)]
        else:
            new_r = r[a_star, 0]
        d = new_r - cur
        gain = float(d.sum())
        changed = a_star != a_cur or (best_q is not None
                                      and not np.array_equal(best_q[a_star], g.edges[t][q]))
        if not changed or gain <= 1e-12 * max(1.0, float(np.abs(cur).sum())):
            return False
        if M > 1 and gain <= self.kappa * math.sqrt(M) * float(d.std(ddof=1)):
            return False
        g.actions[t][q] = a_star
        if best_q is not None:
            g.edges[t][q] = best_q[a_star]
        return True

    # ---- the search from one start -------------------------------------------------------
    def improve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, graphs: list[LocalGraph],
        seed: int, stop_at: float | None, stats: dict[str, float | int | str],
    ) -> tuple[list[LocalGraph], bool]:
        """Sweeps of backups (module docstring) until two sweeps in a row (on redrawn
        episodes) accept nothing; returns the graphs and whether ``stop_at`` cut it."""
        graphs = [g.copy() for g in graphs]
        sampler = EpisodeSampler(model, horizon, self.search_episodes, seed, b0)
        traj = sampler.run(graphs, record=True)
        assert isinstance(traj, Trajectory)
        idle = 0
        for sweep in range(MAX_SWEEPS):
            accepted = 0
            for t in [0, *range(horizon - 1, 0, -1)]:  # the root first, then backwards
                for i in range(model.n_agents):
                    for q in range(len(graphs[i].actions[t])):
                        if stop_at is not None and time.perf_counter() > stop_at:
                            return graphs, True
                        stats["backups"] = int(stats.get("backups", 0)) + 1
                        if self.backup(sampler, graphs, traj, i, t, q):
                            accepted += 1
                            stats["accepted"] = int(stats.get("accepted", 0)) + 1
                            traj = sampler.run(graphs, record=True)
                            assert isinstance(traj, Trajectory)
            stats["sweeps"] = int(stats.get("sweeps", 0)) + 1
            idle = 0 if accepted else idle + 1
            if idle >= 2:
                break
            if not accepted:  # redraw the episodes: the changes must pay off on new ones
                sampler = EpisodeSampler(model, horizon, self.search_episodes,
                                         seed + 7919 * (sweep + 1), b0)
                traj = sampler.run(graphs, record=True)
                assert isinstance(traj, Trajectory)
        return graphs, False

    @staticmethod
    def _final_stop(stop_at: float, deadline: float | None) -> float:
        """When the final valuation stops (``FINAL_MARGIN`` of the deadline before it: the
        answer's assembly and, with more than ``BOUND_MORE_SECONDS`` left, a bigger bound
        that is itself cut at the deadline)."""
        return stop_at - FINAL_MARGIN * float(deadline or 0.0)

    # ---- solve -----------------------------------------------------------------------------
    def solve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, deadline: float | None = None
    ) -> Solution:
        from rhodec_mav.planners.jesp import BOUND_MARGIN, exact_evaluation_fits, start_policies

        start = time.perf_counter()
        stop_at = None if deadline is None else start + float(deadline)
        b0 = np.asarray(b0, dtype=float)
        exact = exact_evaluation_fits(model, horizon)
        stats: dict[str, float | int | str] = {"backups": 0, "accepted": 0, "sweeps": 0,
                                               "starts": 0, "width": self.width}
        quick = None
        finer: Sequence[Level] | None = None  # the reveal levels left for the end
        if stop_at is not None:  # a bound first: the answer has one whatever happens later
            t_bound = time.perf_counter()
            # the closed forms, and the class-reveal bound at the finest level predicted
            # (reveal_level_within) to end within bound_share of the deadline; the end
            # tries only the finer levels (the coarser ones are not tighter)
            first_stop = start + max(self.bound_share, MIN_BOUND_SHARE) * float(deadline)
            levels = reveal_bound.REVEAL_LEVELS
            k = reveal_bound.reveal_level_within(model, horizon, first_stop - t_bound, levels)
            quick = deadline_bound(model, horizon, b0, first_stop, bigger=False,
                                   reveal_levels=levels[k:])
            finer = levels[:k]
            stats["bound_seconds"] = time.perf_counter() - t_bound
            stats["first_bound"] = quick[1]
        starts = start_policies(model, horizon, b0)
        # the starts, ranked on a few episodes (the first k of one sample, chunk by chunk);
        # under a deadline built and ranked one after the other until SETUP_SHARE of the
        # time left after the first bound (at least the first): what is not reached by then
        # could not be searched anyway
        t_setup = time.perf_counter()
        setup_stop = None if stop_at is None else t_setup + SETUP_SHARE * (stop_at - t_setup)
        n_rank = min(self.search_episodes, RANK_EPISODES)
        rank_sampler = EpisodeSampler(model, horizon, n_rank, self.seed, b0)
        graphs0: list[list[LocalGraph]] = []
        vals = []
        for j, (_, p) in enumerate(starts):
            if j and setup_stop is not None and time.perf_counter() > setup_stop:
                starts = starts[:j]
                break
            graphs0.append([widen(g, self.width, na)
                            for g, na in zip(graph_of(p), model.n_actions, strict=True)])
            r = run_until(rank_sampler, [graphs0[-1]], setup_stop, chunk=RANK_CHUNK)[0]
            vals.append(float(np.mean(r)))
        stats["starts_ranked"] = len(starts)
        order = sorted(range(len(starts)), key=lambda j: -vals[j])
        base = EpisodeSampler(model, horizon, self.search_episodes, self.seed, b0)
        t_run = time.perf_counter()  # one run of the best start times an episode
        base.run(graphs0[order[0]])
        per_episode = (time.perf_counter() - t_run) / self.search_episodes
        # kept for the end: validation (3 candidates) and the final value (2 runs: the
        # answer and the start, paired), each 1.2 times an episode of the starts
        start_value = None
        if exact:  # the best start's exact value; the time of one exact evaluation
            t_ev = time.perf_counter()
            start_value = evaluate_batch(model, [starts[order[0]][1]], b0)[0].value
            finish = 1.5 * (time.perf_counter() - t_ev) + 1.2 * per_episode * (
                3 * self.select_episodes)
        else:
            finish = 1.2 * per_episode * (3 * self.select_episodes + 2 * self.episodes)
        search_stop = None if stop_at is None or deadline is None else (
            stop_at - self.reserve * float(deadline) - finish)
        candidates: list[tuple[str, list[LocalGraph]]] = [(starts[order[0]][0],
                                                           graphs0[order[0]])]
        stopped = "converged"
        for rank, j in enumerate(order):
            if search_stop is not None and time.perf_counter() > search_stop:
                stopped = "deadline"
                break
            if deadline is None and rank > 0:
                break  # without a deadline: the best start only (deterministic, bounded)
            stats["starts"] = rank + 1
            found, cut = self.improve(model, horizon, b0, graphs0[j], self.seed + 101 * (j + 1),
                                      search_stop, stats)
            candidates.append((f"{starts[j][0]}+graph", found))
            if cut:
                stopped = "deadline"
                break
        # time left after every start: the best result (on the first search sample) widened
        # by 2 nodes per stage and searched on, while the graphs can grow
        width, k = self.width, 0
        while deadline is not None and stopped != "deadline" and width < MAX_WIDTH:
            if search_stop is not None and time.perf_counter() > search_stop:
                stopped = "deadline"
                break
            label, graphs = max(candidates[1:], key=lambda c: float(np.mean(base.run(c[1]))))
            width += 2
            wider = [widen(g, width, na) for g, na in zip(graphs, model.n_actions, strict=True)]
            if all(w.widths == g.widths for w, g in zip(wider, graphs, strict=True)):
                break
            k += 1
            found, cut = self.improve(model, horizon, b0, wider, self.seed + 31337 * k,
                                      search_stop, stats)
            candidates.append((f"{label.split('+')[0]}+graph(width {width})", found))
            stats["width"] = width
            if cut:
                stopped = "deadline"
        stats["search_seconds"] = time.perf_counter() - start
        pols = [policy_of(g) for _, g in candidates]
        if exact and deadline is None:
            vals = [e.value for e in evaluate_batch(model, pols, b0)]
        else:  # validation sample; exactly valued then (where it fits) only the winner
            sel = EpisodeSampler(model, horizon, self.select_episodes, self.seed + 1_000_003, b0)
            # under a deadline cut (chunk by chunk, all candidates on the same episodes) at
            # half the time left before the final valuation's stop
            sel_stop = None if stop_at is None else (
                time.perf_counter() + 0.5 * max(0.0, self._final_stop(stop_at, deadline)
                                                - time.perf_counter()))
            rets = run_until(sel, [g for _, g in candidates], sel_stop)
            vals = [float(np.mean(r)) for r in rets]
            if deadline is not None and not exact:
                # a validation cut short is noisy: a candidate must beat the best start by
                # more than one paired standard error to be chosen over it
                for k in range(1, len(rets)):
                    d = rets[k] - rets[0]
                    if len(d) < 2 or d.mean() <= float(d.std(ddof=1)) / math.sqrt(len(d)):
                        vals[k] = -math.inf
        best = int(np.argmax(vals))
        if exact and deadline is not None:
            assert start_value is not None
            vals = [start_value] * len(candidates)
            if best:
                vals[best] = evaluate_batch(model, [pols[best]], b0)[0].value
                if vals[best] <= start_value:
                    best = 0
        policy: JointPolicy = pols[best]
        stats["answer_from"] = candidates[best][0]
        if exact:
            value = vals[best]
            stats["value_method"] = "exact"
            stats["gain_vs_start"] = value - vals[0]
        else:
            seed = self.seed + 2_000_003
            fin = EpisodeSampler(model, horizon, self.episodes, seed, b0)
            # paired, chunk by chunk; under a deadline the first k episodes of the sample
            ret, ret0 = run_until(fin, [candidates[best][1], candidates[0][1]],
                                  None if stop_at is None else self._final_stop(stop_at,
                                                                                deadline))
            value = float(ret.mean())
            half = 1.96 * float(ret.std(ddof=1)) / math.sqrt(len(ret))
            d = ret - ret0
            stats.update(value_method=f"monte-carlo ({len(ret)} episodes, batched, "
                                      f"seed {seed})",
                         value_ci95=half, gain_vs_start=float(d.mean()),
                         gain_ci95=1.96 * float(d.std(ddof=1)) / math.sqrt(len(d)))
        stats["best_start"] = candidates[0][0]
        t_bound = time.perf_counter()
        if quick is None:
            upper, bound_name = deadline_bound(model, horizon, b0, stop_at)
        else:
            upper, bound_name = quick
            if stop_at is not None and stop_at - t_bound > BOUND_MORE_SECONDS:
                other = deadline_bound(model, horizon, b0,
                                       stop_at - BOUND_MARGIN * float(deadline or 0.0),
                                       reveal_levels=finer)
                if other[0] < upper:
                    upper, bound_name = other
        if exact:
            upper = max(upper, value)
        stats.update(bound=bound_name, stopped=stopped, seconds=time.perf_counter() - start,
                     bound_seconds=float(stats.get("bound_seconds", 0.0))
                     + time.perf_counter() - t_bound)
        return Solution(policy, value, upper, stats, model.objective.value, self.name, horizon)

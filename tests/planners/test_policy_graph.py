"""The policy-graph search, its graphs and the batched Monte-Carlo sampler, on small models."""

import time
from functools import cache

import numpy as np
import pytest

from rhodec_mav.graph_mc import (
    EpisodeSampler,
    LocalGraph,
    graph_of,
    policy_of,
    run_until,
    simulate_batch,
)
from rhodec_mav.planners import AutoPlanner, BruteForce, PolicyGraphSearch, solve
from rhodec_mav.planners import auto as auto_module
from rhodec_mav.planners import policy_graph as pg_module
from rhodec_mav.planners.jesp import random_joint_policy
from rhodec_mav.policy import evaluate, open_loop_policy
from tests.conftest import random_model
from tests.test_factored import random_factored

CASES = [
    # seed, agents, states, observations, horizon, alpha, objective, discount, sparse
    (20, 2, 2, 3, 2, 1.0, "paper", 1.0, False),
    (21, 2, 3, 2, 3, 2.0, "final", 0.9, True),
    (22, 2, 3, 3, 2, 0.5, "each_step_and_final", 1.0, False),
    (23, 3, 2, 2, 2, 1.0, "paper", 1.0, True),
]


@cache
def optimum(k: int) -> float:
    return solve(BruteForce(), *make(CASES[k])).value


def make(case):
    seed, n, S, Z, h, alpha, obj, disc, sparse = case
    m = random_model(np.random.default_rng(seed), n_agents=n, n_states=S, n_obs=Z,
                     alpha=alpha, objective=obj, discount=disc, sparse=sparse)
    return m, h


@pytest.mark.parametrize("case", CASES)
def test_graphs_unroll_to_the_same_policy(case):
    m, h = make(case)
    pol = random_joint_policy(m, h, np.random.default_rng(case[0]))
    assert policy_of(graph_of(pol)) == pol
    widened = [pg_module.widen(g, 3, na) for g, na in zip(graph_of(pol), m.n_actions,
                                                             strict=True)]
    assert policy_of(widened) == pol  # the new nodes are not reached
    plan = [[t % 2] * m.n_agents for t in range(h)]
    assert all(g.widths == (1,) * h for g in graph_of(open_loop_policy(m, plan)))


@pytest.mark.parametrize("factored", [False, True])
def test_batched_monte_carlo_is_unbiased(factored):
    rng = np.random.default_rng(5)
    for obj in ("paper", "final", "each_step_and_final"):
        m = (random_factored(rng, objective=obj) if factored else
             random_model(rng, n_states=3, alpha=1.0, objective=obj, sparse=True))
        pol = random_joint_policy(m, 3, rng)
        r = simulate_batch(m, pol, 4000, seed=1)
        half = 1.96 * r.std(ddof=1) / np.sqrt(len(r))
        assert abs(r.mean() - evaluate(m, pol)) <= 2.5 * half
        assert np.array_equal(r, simulate_batch(m, pol, 4000, seed=1))  # seeded
        # a run cut into pieces (rows; run_until chunk by chunk) gives the same numbers,
        # and a clock already past stops it after its first chunk, for every graph alike
        smp = EpisodeSampler(m, 3, 4000, seed=1)
        g = graph_of(pol)
        assert np.array_equal(smp.run(g, rows=np.arange(1000, 1500)), r[1000:1500])
        full, again = run_until(smp, [g, g], None, chunk=700)
        assert np.array_equal(full, r) and np.array_equal(again, r)
        cut = run_until(smp, [g, graph_of(open_loop_policy(m, [[0] * m.n_agents] * 3))],
                        time.perf_counter() - 1.0, chunk=300)
        assert [len(x) for x in cut] == [300, 300] and np.array_equal(cut[0], r[:300])


@pytest.mark.parametrize("case", CASES[:3])
def test_rollouts_reproduce_the_recorded_run_and_backups_never_lose(case):
    m, h = make(case)
    pol = random_joint_policy(m, h, np.random.default_rng(case[0] + 1))
    graphs = [pg_module.widen(g, 3, na) for g, na in zip(graph_of(pol), m.n_actions,
                                                            strict=True)]
    sampler = EpisodeSampler(m, h, 300, seed=2)
    traj = sampler.run(graphs, record=True)
    ep = np.arange(300)
    for t in range(h):  # common random numbers: the suffix from any stage is the same
        suffix = sampler.rollout(graphs, t, ep, traj.s[t], traj.b[t], traj.nodes[t])
        assert np.allclose(suffix, traj.total - traj.prefix[t], atol=1e-12)
    search = PolicyGraphSearch(kappa=0.0)
    for t in range(h - 1, -1, -1):
        for i in range(m.n_agents):
            for q in range(len(graphs[i].actions[t])):
                before = float(traj.total.mean())
                if search.backup(sampler, graphs, traj, i, t, q):
                    traj = sampler.run(graphs, record=True)
                    assert traj.total.mean() > before  # on the search episodes
    assert isinstance(graphs[0], LocalGraph)


@pytest.mark.parametrize("k", range(len(CASES)))
def test_value_below_optimum_below_bound(k):
    m, h = make(CASES[k])
    sol = solve(PolicyGraphSearch(search_episodes=300, select_episodes=300), m, h)
    opt = optimum(k)
    assert sol.stats["value_method"] == "exact"
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-12)
    assert sol.value <= opt + 1e-9 <= sol.upper_bound + 2e-9
    assert sol.stats["gain_vs_start"] >= 0.0  # the start is a candidate


def test_monte_carlo_value_and_its_interval(monkeypatch):
    """Where exact evaluation does not fit: an independent seeded sample, its half-width and
    the paired gain over the start; the bound still certifies the optimum."""
    m, h = make(CASES[1])
    monkeypatch.setattr("rhodec_mav.planners.jesp.exact_evaluation_fits", lambda *_: False)
    sol = solve(PolicyGraphSearch(search_episodes=300, select_episodes=300, episodes=3000),
                m, h)
    assert sol.stats["value_method"].startswith("monte-carlo")
    half = float(sol.stats["value_ci95"])
    assert abs(sol.value - evaluate(m, sol.policy)) <= 2.5 * half
    assert "gain_ci95" in sol.stats
    assert optimum(1) <= sol.upper_bound + 1e-9


def test_beats_the_heuristics_on_the_mav_domain():
    from rhodec_mav.domains.mav_tracking import mav_tracking_model
    from rhodec_mav.planners.baselines import HEURISTIC_POLICIES, heuristic_policy

    m, h = mav_tracking_model(), 3
    sol = solve(PolicyGraphSearch(), m, h)
    best = max(evaluate(m, heuristic_policy(m, name, h)) for name in HEURISTIC_POLICIES)
    assert sol.value > best + 0.1
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-12)


def test_auto_runs_it_where_no_best_response_fits(monkeypatch):
    m, h = make(CASES[0])
    monkeypatch.setattr(auto_module, "BR_MAX_FLOATS", 0)
    sol = solve(AutoPlanner(approx_seconds=0.2), m, h, deadline=2.0)
    assert sol.planner.startswith("auto(policy_graph")
    assert optimum(0) <= sol.upper_bound + 1e-9
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-9)


def _fake_reveal_costs(seconds: dict[int, float]):
    """A prediction of the class-reveal bound's seconds by grid size (machine-independent):
    all in its stages, none in the refinement."""
    return lambda model, horizon, G, *_: (seconds[G], 0.0)  # noqa: ARG005


def test_the_first_bound_takes_its_share_and_the_end_only_finer_levels(monkeypatch):
    """Under a deadline d the first bound may take ``bound_share``·d: the class-reveal level
    whose 3× predicted seconds fit there runs before the search (it is the answer's bound
    unless a finer one finishes at the end), and the bound after the search tries only the
    finer levels; with ``bound_share`` 0.1 (the behaviour before it) the same prediction
    admits no level first. The bound stays ≥ the optimum (4 MAVs, final, h2: MAA*'s
    −1.408601)."""
    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions
    from rhodec_mav.planners import reveal_bound as rb

    m = mav_tracking_model(mav_positions=spread_positions(4, 4), objective="final")
    h, d = 2, 1.0
    # 3× predicted: G = 65: 0.9 d, 33: 0.6 d, 17: 0.3 d, 9: 0.15 d, 3: 0.12 d
    monkeypatch.setattr(rb, "reveal_costs", _fake_reveal_costs(
        {65: 0.3 * d, 33: 0.2 * d, 17: 0.1 * d, 9: 0.05 * d, 3: 0.04 * d}))
    calls: list[tuple[float, tuple]] = []
    real = pg_module.deadline_bound

    def spy(model, horizon, b0, stop_at, bigger=True, reveal_levels=None):  # noqa: ANN001, ANN202
        calls.append((stop_at - time.perf_counter(), tuple(reveal_levels)))
        return real(model, horizon, b0, stop_at, bigger, reveal_levels)

    monkeypatch.setattr(pg_module, "deadline_bound", spy)
    small = {"search_episodes": 200, "select_episodes": 200, "episodes": 400}
    sol = PolicyGraphSearch(bound_share=0.8, **small).solve(m, h, m.b0, deadline=d)
    assert calls[0][0] <= 0.8 * d and calls[0][1] == rb.REVEAL_LEVELS[1:]  # G = 33 first
    assert sol.stats["first_bound"] == "class reveal (grid 33)"
    assert all(c[1] == rb.REVEAL_LEVELS[:1] for c in calls[1:])  # then G = 65 only
    rv33 = rb.class_reveal_bound(m, m.b0, h, grid_points=33, group_observations=1 << 12,
                                 class_group_observations=1 << 15)
    assert rv33 is not None and -1.408601 <= sol.upper_bound <= rv33 + 1e-12
    assert sol.value <= -1.408601 + 1e-6
    calls.clear()
    old = PolicyGraphSearch(bound_share=0.1, **small).solve(m, h, m.b0, deadline=d)
    assert calls[0][1] == () and not str(old.stats["first_bound"]).startswith("class reveal")
    assert -1.408601 <= old.upper_bound


@pytest.mark.parametrize("seed", range(3))
def test_the_reveal_bound_first_stays_above_the_optimum(monkeypatch, seed):
    """Random factored models (4 states, so the class-reveal bound applies) with the MPOMDP
    bound made not to fit: under a deadline the first bound is the class-reveal one, and
    value ≤ optimum (brute force) ≤ reported bound."""
    from rhodec_mav.planners import bounds
    from rhodec_mav.planners import reveal_bound as rb

    rng = np.random.default_rng(60 + seed)
    objective = ("final", "each_step_and_final", "paper")[seed]
    m = random_factored(rng, n_agents=2, n_states=4, n_obs=(2, 3), alpha=1.0 + seed % 2,
                        objective=objective)
    monkeypatch.setattr(bounds, "count_backups", lambda *_a, **_k: 1 << 62)
    monkeypatch.setattr(rb, "reveal_costs", _fake_reveal_costs(
        {65: 1e-3, 33: 1e-3, 17: 1e-3, 9: 1e-3, 3: 1e-3}))
    opt = solve(BruteForce(), m, 2).value
    sol = PolicyGraphSearch(search_episodes=200, select_episodes=200).solve(
        m, 2, m.b0, deadline=0.5)
    assert sol.stats["first_bound"].startswith("class reveal (grid 65)")
    assert sol.value <= opt + 1e-9 <= sol.upper_bound + 2e-9
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-9)

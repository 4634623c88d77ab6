"""The grid (Lovejoy) bound, two-stage completions, the auto switch and BG anytime answers."""

import itertools

import numpy as np
import pytest

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.planners import BruteForce, MAAStar, solve
from rhodec_mav.planners import maa_star as maa_module
from rhodec_mav.planners.bayesian_game import BGStats, policy_value, solve_bayesian_game
from rhodec_mav.planners.heuristics import (
    DeadlineReached,
    FreudenthalGrid,
    GridBound,
    MDPBound,
    MPOMDPBound,
    count_backups,
    grid_vertices,
    make_bound,
)
from rhodec_mav.planners.maa_star import delayed_payoff, last_rule_tables, two_stage_payoff
from rhodec_mav.policy import JointPolicy, LocalPolicy, evaluate
from tests.conftest import random_model


@pytest.mark.parametrize("n_states, r", [(2, 5), (3, 4), (5, 3), (8, 2)])
def test_freudenthal_weights_reconstruct_the_belief(n_states, r):
    grid = FreudenthalGrid(n_states, r)
    assert grid.size == len(grid_vertices(n_states, r))
    rng = np.random.default_rng(n_states)
    b = rng.dirichlet(np.ones(n_states) * 0.5, size=200)
    b = np.vstack([b, grid.beliefs[:5], np.eye(n_states)])  # vertices and corners too
    idx, lam = grid.weights(b)
    assert np.all(lam >= -1e-12) and np.allclose(lam.sum(axis=1), 1.0)
    assert np.allclose((lam[..., None] * grid.beliefs[idx]).sum(axis=1), b, atol=1e-12)
    # every vertex has entries that are multiples of 1/r
    assert np.allclose(grid.beliefs * r, np.rint(grid.beliefs * r))
    # interpolation is exact on linear functions and above convex ones (Jensen)
    w = rng.normal(size=n_states)
    assert np.allclose(grid.interpolate(grid.beliefs @ w, b), b @ w)
    neg_entropy = lambda x: (x * np.log(np.where(x > 0, x, 1))).sum(axis=-1)  # noqa: E731
    assert np.all(grid.interpolate(neg_entropy(grid.beliefs), b) >= neg_entropy(b) - 1e-12)


def test_grid_bound_lies_between_the_mpomdp_and_mdp_bounds():
    """Admissible (≥ the centralized value) yet tighter than revealing the state."""
    for seed in range(6):
        m = random_model(
            np.random.default_rng(seed),
            n_states=3,
            alpha=1.0,
            objective=["paper", "final", "each_step_and_final"][seed % 3],
            discount=[1.0, 0.9][seed % 2],
        )
        b = np.vstack([m.b0, np.random.default_rng(seed).dirichlet(np.ones(3), size=20)])
        for k in (2, 3, 4):
            exact = MPOMDPBound(m).value(b, k)
            for depth in (0, 1):
                grid = GridBound(m, depth=depth, resolution=4).value(b, k)
                assert np.all(grid >= exact - 1e-9), (seed, k, depth)
                assert np.all(grid <= MDPBound(m).value(b, k) + 1e-9), (seed, k, depth)
        assert GridBound(m, depth=2).value(b, 2) == pytest.approx(MPOMDPBound(m).value(b, 2))


def test_finer_grids_tighten_the_mav_bound():
    m = mav_tracking_model(objective="final")
    b = m.b0[None]
    exact = MPOMDPBound(m).value(b, 3)[0]
    coarse, fine = (GridBound(m, depth=1, resolution=r).value(b, 3)[0] for r in (2, 6))
    assert exact - 1e-9 <= fine < coarse


def _macro_policy(m, macros):
    """The joint policy of horizon 2 whose agent i plays macro ``macros[i]`` at the root."""
    local = []
    for i, table in enumerate(last_rule_tables(m)):
        a, rule = divmod(int(macros[i]), table.shape[0])
        local.append(LocalPolicy((np.array([a]), table[rule].copy()), m.n_observations[i]))
    return JointPolicy(tuple(local))


@pytest.mark.parametrize("objective", ["paper", "final", "each_step_and_final"])
def test_two_stage_payoff_is_the_exact_value_of_every_two_step_policy(objective):
    m = random_model(
        np.random.default_rng(7), n_states=3, alpha=0.7, objective=objective, discount=0.9
    )
    planner = MAAStar("mpomdp")
    u = two_stage_payoff(m, planner.bound_for(m, 2), m.b0.reshape(1, 1, -1))
    assert u.shape == (1, 1, 2 * 4, 2 * 4)
    for m1, m2 in itertools.product(range(8), range(8)):
        assert u[0, 0, m1, m2] == pytest.approx(evaluate(m, _macro_policy(m, (m1, m2))), abs=1e-12)


def test_two_stage_and_one_stage_completion_agree_on_the_mav_domain():
    m = mav_tracking_model(objective="final")
    two = solve(MAAStar("mpomdp"), m, 3)
    one = solve(MAAStar("mpomdp", two_stage=False), m, 3)
    assert two.value == pytest.approx(one.value, abs=1e-9) == pytest.approx(-1.957951, abs=1e-6)
    assert evaluate(m, two.policy) == pytest.approx(two.value, abs=1e-9)
    assert two.stats["expanded"] < one.stats["expanded"]


def test_auto_switches_to_the_grid_bound_when_the_exact_bound_is_too_big(monkeypatch):
    m = random_model(np.random.default_rng(11), n_states=3, alpha=1.0, objective="final")
    optimum = solve(BruteForce(), m, 3).value
    monkeypatch.setattr(maa_module, "AUTO_EXACT_BACKUPS", 2)
    sol = solve(MAAStar(), m, 3, deadline=60)
    assert sol.stats["heuristic"] == "grid"
    assert sol.value == pytest.approx(optimum, abs=1e-9) and sol.optimal
    # without a deadline two agents keep the exact bound up to the larger budget
    assert solve(MAAStar(), m, 3).stats["heuristic"] == "mpomdp"
    monkeypatch.setattr(maa_module, "AUTO_EXACT_BACKUPS_UNTIMED", 2)
    assert solve(MAAStar(), m, 3).stats["heuristic"] == "grid"
    monkeypatch.setattr(maa_module, "AUTO_EXACT_BACKUPS", 1 << 20)
    assert solve(MAAStar(), m, 3, deadline=60).stats["heuristic"] == "mpomdp"


def test_interrupted_bayesian_game_keeps_its_best_policy_so_far():
    rng = np.random.default_rng(5)
    u = rng.normal(size=(6, 6, 3, 3))
    stats = BGStats()
    with pytest.raises(DeadlineReached):
        solve_bayesian_game(u, stats=stats, stop_at=0.0)
    value, policy = stats.incumbent
    assert policy_value(u, policy) == pytest.approx(value)
    assert value <= solve_bayesian_game(u)[0] + 1e-12


def test_deadline_inside_a_completion_returns_that_completion(monkeypatch):
    """A deadline that interrupts the last Bayesian game still yields a complete policy from
    it (not the constant-action fallback), with its exact value below the bound."""
    m = random_model(np.random.default_rng(3), n_states=3, n_obs=3, alpha=1.0, objective="final")
    optimum = solve(BruteForce(), m, 2).value
    real = maa_module.solve_bayesian_game

    def cut_off(u, need, stats, stop_at, **kw):  # noqa: ANN001, ANN003, ANN202
        return real(u, need, stats, 0.0, **kw)

    monkeypatch.setattr(maa_module, "solve_bayesian_game", cut_off)
    sol = solve(MAAStar("mpomdp"), m, 2)
    assert sol.stats["stopped"] == "deadline" and "fallback" not in sol.stats
    assert evaluate(m, sol.policy) == pytest.approx(sol.value, abs=1e-9)
    assert sol.value - 1e-9 <= optimum <= sol.upper_bound + 1e-9


def test_first_incumbent_from_a_large_two_stage_game_keeps_the_search_exact(monkeypatch):
    """With two-stage completion off by size, the first stage-(h−2) node still seeds an
    incumbent (its game's alternating maximisation); the search then proves the optimum."""
    m = random_model(np.random.default_rng(21), n_states=3, alpha=1.0, objective="final")
    optimum = solve(BruteForce(), m, 3).value
    monkeypatch.setattr(maa_module, "TWO_STAGE_LIMIT", 0)
    sol = solve(MAAStar("mpomdp"), m, 3)
    assert sol.optimal and sol.value == pytest.approx(optimum, abs=1e-9)
    assert sol.stats["first_incumbent"] <= optimum + 1e-9
    monkeypatch.setattr(maa_module, "FIRST_INCUMBENT_LIMIT", 0)
    assert "first_incumbent" not in solve(MAAStar("mpomdp"), m, 3).stats


@pytest.mark.parametrize("objective, horizon", [("paper", 4), ("final", 4), ("final", 3)])
def test_backup_count_predicts_the_exact_bounds_work(objective, horizon):
    """count_backups (auto's probe) says whether the mpomdp bound's root backups pass a limit,
    and gives their number when they do not — by the unmerged tree size when that fits, by
    counting distinct beliefs (merged as the memo merges them) otherwise."""
    from rhodec_mav.domains.benchmarks import benchmark_model

    for m in (
        mav_tracking_model(objective=objective),
        benchmark_model("dectiger"),
    ):
        bound = MPOMDPBound(m)
        bound.stage_payoff(m.b0[None], horizon)
        depth = horizon - 1 if m.alpha and m.objective.terminal else horizon - 2
        unmerged = sum((m.n_joint_actions * m.n_joint_observations) ** d for d in range(depth + 1))
        for limit in (3, 10, 100, 5000, 300_000):
            n = count_backups(m, m.b0, horizon, limit)
            assert (n > limit) == (bound.backups > limit), (limit, n, bound.backups)
            if bound.backups <= limit < unmerged:
                assert n == bound.backups


def test_a_growing_branch_and_bound_frontier_stops_at_the_memory_limit():
    """The lazy children of one node can grow without bound inside a single peek (a 12×12
    game has 2^24 joint policies): the stream measures itself and stops at its limit."""
    from rhodec_mav.planners.bayesian_game import BGPolicyStream
    from rhodec_mav.planners.heuristics import SearchMemoryExceeded

    u = np.random.default_rng(8).normal(size=(12, 12, 2, 2))
    stream = BGPolicyStream(u, max_floats=2000)
    with pytest.raises(SearchMemoryExceeded):
        for _ in range(10_000):
            assert stream.peek() is not None
            stream.pop()
    assert stream.floats() > 2000
    unlimited = BGPolicyStream(u)
    assert unlimited.peek() == pytest.approx(solve_bayesian_game(u)[0])


def test_memory_limit_inside_a_stream_gives_a_clear_anytime_answer():
    m = mav_tracking_model(objective="final")
    sol = solve(MAAStar("qbg", two_stage=False, memory_mb=1.0), m, 4)
    assert sol.stats["stopped"] == "memory"
    assert evaluate(m, sol.policy) == pytest.approx(sol.value, abs=1e-9)
    assert sol.value - 1e-9 <= -1.895471892 <= sol.upper_bound + 1e-9


@pytest.mark.parametrize("objective", ["paper", "final", "each_step_and_final"])
def test_delayed_payoff_is_exact_at_the_root_of_three_stages_and_tighter_than_qbg(objective):
    """At b0 with three stages to go nothing is shared before the two delayed stages, so
    max_a of the delayed payoff is the optimal value; elsewhere it lies between the best
    completion and Q_BG."""
    rng = np.random.default_rng(7)
    for seed in range(4):
        m = random_model(
            np.random.default_rng(seed), n_agents=2, n_states=3, n_actions=2, n_obs=2,
            alpha=1.0, objective=objective,
        )
        b0 = np.asarray(m.b0)
        qbg = make_bound("qbg", m)
        u = delayed_payoff(m, qbg, b0[None], 3)
        best = solve(BruteForce(), m, 3).value
        assert u.max() == pytest.approx(best, abs=1e-9)
        assert np.all(u <= qbg.stage_payoff(b0[None], 3) + 1e-12)
        # four stages to go, from a random mass over joint histories: still under Q_BG
        p = rng.dirichlet(np.ones(m.n_states), size=5) * rng.random((5, 1))
        assert np.all(delayed_payoff(m, qbg, p, 4) <= qbg.stage_payoff(p, 4) + 1e-12)

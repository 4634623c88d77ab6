"""Incremental expansion, lossless clustering, heuristics, deadlines and the memory limit."""

import time

import numpy as np
import pytest

from rhodec_mav.domains.benchmarks import benchmark_model
from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.planners import BruteForce, MAAStar, solve
from rhodec_mav.planners.bayesian_game import BGPolicyStream, policy_value
from rhodec_mav.planners.heuristics import HEURISTICS, MPOMDPBound, QBGBound, make_bound
from rhodec_mav.planners.maa_star import cluster_histories
from rhodec_mav.policy import evaluate
from tests.conftest import random_model

VARIANTS = [
    dict(heuristic="mpomdp"),
    dict(heuristic="qbg"),
    dict(heuristic="hybrid"),
    dict(heuristic="mdp"),
    dict(heuristic="qbg", clustering=False),
    dict(heuristic="mpomdp", incremental=False),
    dict(heuristic="auto"),
]


@pytest.mark.parametrize(
    "problem, discount, horizon, value",
    [
        ("dectiger", 1.0, 4, 4.802755156249994),
        ("broadcastChannel", 1.0, 4, 3.89),
        ("recycling", 0.9, 4, 11.72642),
        ("GridSmall", 1.0, 3, 1.550444),
    ],
)
@pytest.mark.parametrize(
    "variant", VARIANTS, ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items())
)
def test_every_variant_finds_the_published_value(
    problem, discount, horizon, value, variant
):
    model = benchmark_model(problem, discount=discount)
    sol = solve(MAAStar(**variant), model, horizon)
    assert sol.value == pytest.approx(value, abs=1e-6)
    assert evaluate(model, sol.policy) == pytest.approx(sol.value, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(
    "problem, horizon, value",
    [
        ("dectiger", 5, 7.026450983203114),
        ("dectiger", 6, 10.381625),
        ("broadcastChannel", 10, 9.29),
        ("recycling", 7, 22.63374),
        ("GridSmall", 5, 2.9704960768),
    ],
)
def test_longer_horizons_with_qbg(problem, horizon, value):
    model = benchmark_model(problem, discount=1.0)
    assert solve(MAAStar("qbg"), model, horizon).value == pytest.approx(value, abs=1e-6)


@pytest.mark.parametrize(
    "objective, horizon", [("paper", 4), ("final", 3), ("each_step_and_final", 3)]
)
def test_mav_all_variants_agree(objective, horizon):
    m = mav_tracking_model(objective=objective)
    values = {name: solve(MAAStar(name), m, horizon).value for name in ("mpomdp", "qbg", "hybrid")}
    values["no-cluster"] = solve(MAAStar("qbg", clustering=False), m, horizon).value
    assert max(values.values()) - min(values.values()) < 1e-9, values


def test_bounds_are_ordered_and_admissible():
    """exact ≤ Q_BG ≤ MPOMDP ≤ hybrid ≤ MDP at the root, on random models."""
    for seed in range(6):
        m = random_model(
            np.random.default_rng(seed),
            n_states=3,
            alpha=1.0,
            objective=["paper", "final", "each_step_and_final"][seed % 3],
        )
        opt = solve(BruteForce(), m, 3).value
        b = m.b0[None]
        v = {name: make_bound(name, m).value(b, 3)[0] for name in HEURISTICS}
        assert opt - 1e-9 <= v["qbg"] <= v["mpomdp"] + 1e-9
        assert v["mpomdp"] <= v["hybrid"] + 1e-9 <= v["mdp"] + 2e-9


def test_qbg_equals_mpomdp_for_a_single_agent():
    m = random_model(np.random.default_rng(1), n_agents=1, n_states=3, alpha=0.5)
    b = m.b0[None]
    assert QBGBound(m).value(b, 3)[0] == pytest.approx(MPOMDPBound(m).value(b, 3)[0])


def test_stream_yields_all_children_in_descending_order():
    rng = np.random.default_rng(2)
    u = rng.normal(size=(3, 2, 2, 3)).round(2)
    stream = BGPolicyStream(u)
    got = []
    while stream.peek() is not None:
        v, pol = stream.pop()
        assert policy_value(u, pol) == pytest.approx(v)
        got.append(v)
    assert len(got) == 2**3 * 3**2 and got == sorted(got, reverse=True)


def test_clustering_merges_only_equivalent_histories():
    rng = np.random.default_rng(3)
    base = rng.random((2, 3, 4))  # agent 1: 2 histories, agent 2: 3, 4 states
    # agent 1's history 2 is proportional to history 0; agent 2's history 3 has zero mass
    p = np.concatenate([base, 0.5 * base[:1]], axis=0)
    p = np.concatenate([p, np.zeros((3, 1, 4))], axis=1)
    p /= p.sum()
    q, maps = cluster_histories(p)
    assert list(maps[0]) == [0, 1, 0] and maps[1][3] != maps[1][0]
    assert q.shape == (2, 4, 4) and q.sum() == pytest.approx(1.0)
    assert np.allclose(q[0], p[0] + p[2])


def test_clustering_shrinks_the_search_of_broadcast_channel():
    model = benchmark_model("broadcastChannel")
    on = solve(MAAStar("mpomdp"), model, 5)
    off = solve(MAAStar("mpomdp", clustering=False), model, 5)
    assert on.value == pytest.approx(off.value, abs=1e-9) == pytest.approx(4.79)
    assert on.stats["seconds"] < off.stats["seconds"] * 2 + 1  # sanity, not a speed assertion
    assert on.policy.horizon == off.policy.horizon == 5


def test_deadline_answers_in_time_with_valid_policy_and_bound():
    model = mav_tracking_model()
    solve(MAAStar(), model, 2)  # warm up imports
    t = time.perf_counter()
    sol = solve(MAAStar("mpomdp"), model, 5, deadline=0.05)  # needs ~30 s to optimality
    elapsed = time.perf_counter() - t
    assert elapsed < 0.05 + 1.0  # generous margin for a loaded CI machine; measured in benchmarks
    assert sol.stats["stopped"] == "deadline"
    assert evaluate(model, sol.policy) == pytest.approx(sol.value, abs=1e-9)
    assert sol.upper_bound >= -10.599652643549305 - 1e-9 >= sol.value - 1e-9  # optimum inside
    assert sol.gap > 0 and not sol.optimal


def test_anytime_policy_found_before_deadline_is_reported_with_its_value():
    model = benchmark_model("dectiger")
    sol = solve(MAAStar("mpomdp"), model, 6, deadline=0.3)
    assert sol.stats["stopped"] in ("deadline", "optimal")
    assert evaluate(model, sol.policy) == pytest.approx(sol.value, abs=1e-9)
    assert sol.value - 1e-9 <= 10.381625 <= sol.upper_bound + 1e-9


def test_memory_limit_stops_with_a_clear_result():
    model = mav_tracking_model()
    # without the delayed payoff: with it, the search is too small to reach any limit
    sol = solve(MAAStar("mpomdp", memory_mb=0.01, delayed=False), model, 4)
    assert sol.stats["stopped"] == "memory"
    assert evaluate(model, sol.policy) == pytest.approx(sol.value, abs=1e-9)
    assert sol.upper_bound >= -8.922516928 - 1e-9


@pytest.mark.parametrize("deadline", [0.02, 0.1, 0.3])
@pytest.mark.parametrize("heuristic", ["mpomdp", "qbg"])
def test_anytime_bounds_bracket_the_optimum(deadline, heuristic):
    model = benchmark_model("GridSmall", discount=1.0)
    sol = solve(MAAStar(heuristic), model, 5, deadline=deadline)
    assert sol.value - 1e-9 <= 2.9704960768 <= sol.upper_bound + 1e-9
    assert evaluate(model, sol.policy) == pytest.approx(sol.value, abs=1e-9)


def test_deadline_fallback_on_a_long_horizon_is_not_overrun_by_its_evaluation():
    model = mav_tracking_model()
    t = time.perf_counter()
    sol = solve(MAAStar(), model, 7, deadline=0.3)
    assert time.perf_counter() - t < 0.3 + 3.0  # was ~12 s when the fallback was valued exactly
    assert sol.stats["stopped"] == "deadline"
    assert sol.stats["fallback_value"].startswith("monte-carlo")
    assert sol.upper_bound >= sol.value and sol.policy.horizon == 7

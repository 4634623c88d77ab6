"""MAA* anytime answers: deadlines, the memory limit and the fallback policy."""

import numpy as np
import pytest

from rhodec_mav.domains.benchmarks import benchmark_model
from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.planners import BruteForce, MAAStar, solve
from rhodec_mav.planners import maa_star as maa_module
from rhodec_mav.policy import evaluate
from tests.conftest import own_clock, random_model


def test_deadline_answers_in_time_with_valid_policy_and_bound():
    model = mav_tracking_model()
    solve(MAAStar(), model, 2)  # warm up imports
    clock = own_clock()  # a stall of the host is not the planner's time
    t = clock.now()
    sol = solve(MAAStar("mpomdp"), model, 5, deadline=0.05)  # needs ~30 s to optimality
    elapsed = clock.now() - t
    clock.stop()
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
    clock = own_clock()  # a stall of the host is not the planner's time
    t = clock.now()
    sol = solve(MAAStar(), model, 7, deadline=0.3)
    took = clock.now() - t
    clock.stop()
    assert took < 0.3 + 3.0  # was ~12 s when the fallback was valued exactly
    assert sol.stats["stopped"] == "deadline"
    assert sol.stats["fallback_value"].startswith("monte-carlo")
    assert sol.upper_bound >= sol.value and sol.policy.horizon == 7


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


def test_memory_limit_inside_a_stream_gives_a_clear_anytime_answer():
    m = mav_tracking_model(objective="final")
    sol = solve(MAAStar("qbg", two_stage=False, memory_mb=1.0), m, 4)
    assert sol.stats["stopped"] == "memory"
    assert evaluate(m, sol.policy) == pytest.approx(sol.value, abs=1e-9)
    assert sol.value - 1e-9 <= -1.895471892 <= sol.upper_bound + 1e-9

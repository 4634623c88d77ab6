"""The two-stage completion (planners/two_stage.py): exact payoff, completions built on it."""

import itertools

import numpy as np
import pytest

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.planners import BruteForce, MAAStar, solve
from rhodec_mav.planners import maa_star as maa_module
from rhodec_mav.planners.two_stage import last_rule_tables, two_stage_payoff
from rhodec_mav.policy import JointPolicy, LocalPolicy, evaluate
from tests.conftest import random_model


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

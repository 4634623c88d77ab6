"""MAA* against brute force on random models (property-based), input checks, tie-breaking."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rhodec_mav.planners import BruteForce, MAAStar, PlannerError, solve
from rhodec_mav.policy import evaluate
from tests.conftest import random_model

SETTINGS = dict(derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


model_params = st.fixed_dictionaries(
    {
        "seed": st.integers(0, 2**31 - 1),
        "alpha": st.sampled_from([0.0, 0.0, 0.5, 1.0, 2.0]),
        "uncertainty": st.sampled_from(["entropy", "1-max", "1-sum-squares", "entropy-e"]),
        "objective": st.sampled_from(["paper", "final", "each_step_and_final"]),
        "discount": st.sampled_from([1.0, 0.9]),
        "sparse": st.booleans(),
    }
)


def check_against_brute_force(params, n_agents, horizon, n_states, n_actions, n_obs):
    rng = np.random.default_rng(params["seed"])
    m = random_model(
        rng,
        n_agents=n_agents,
        n_states=n_states,
        n_actions=n_actions,
        n_obs=n_obs,
        alpha=params["alpha"],
        uncertainty=params["uncertainty"],
        objective=params["objective"],
        discount=params["discount"],
        sparse=params["sparse"],
    )
    bf = solve(BruteForce(), m, horizon)
    planners = [MAAStar(h) for h in ("mpomdp", "qbg", "mdp", "hybrid", "grid")]
    planners.append(MAAStar("qbg", two_stage=False))  # last stage by one-stage games only
    planners.append(MAAStar("qbg", delayed=False))  # children scored by Q_BG itself
    for planner in planners:
        heuristic = planner.name
        sol = solve(planner, m, horizon)
        assert sol.value == pytest.approx(bf.value, abs=1e-9), heuristic
        # the returned policy really has that value, and the root bound is admissible
        assert evaluate(m, sol.policy) == pytest.approx(sol.value, abs=1e-9)
        assert sol.stats["root_bound"] >= bf.value - 1e-9


@settings(max_examples=30, **SETTINGS)
@given(
    params=model_params,
    horizon=st.integers(1, 2),
    n_states=st.integers(2, 3),
    n_actions=st.integers(2, 3),
)
def test_maa_star_equals_brute_force_two_agents_short(params, horizon, n_states, n_actions):
    check_against_brute_force(params, 2, horizon, n_states, n_actions, 2)


@settings(max_examples=12, **SETTINGS)
@given(params=model_params)
def test_maa_star_equals_brute_force_two_agents_h3(params):
    check_against_brute_force(params, 2, 3, 2, 2, 2)


@settings(max_examples=12, **SETTINGS)
@given(params=model_params, horizon=st.integers(1, 2))
def test_maa_star_equals_brute_force_three_agents(params, horizon):
    check_against_brute_force(params, 3, horizon, 2, 2, 2)


def test_solve_validates_horizon_and_belief():
    m = random_model(np.random.default_rng(0))
    with pytest.raises(PlannerError, match="horizon"):
        solve(MAAStar(), m, 0)
    with pytest.raises(PlannerError, match="initial belief"):
        solve(MAAStar(), m, 2, b0=[0.3, 0.3])
    with pytest.raises(PlannerError, match="brute force would enumerate"):
        solve(BruteForce(max_policies=10), m, 3)


def test_tie_breaking_is_deterministic():
    m = random_model(np.random.default_rng(9), alpha=0.0)
    m = m.replace(R=np.zeros_like(m.R))  # every policy ties
    a = solve(MAAStar(), m, 3)
    b = solve(MAAStar(), m, 3)
    assert a.policy == b.policy and a.value == 0.0

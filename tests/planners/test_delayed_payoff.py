"""The two-step-delayed payoff (planners/delayed_payoff.py): exact at a 3-stage root, above Q_BG."""

import numpy as np
import pytest

from rhodec_mav.planners import BruteForce, solve
from rhodec_mav.planners.bounds import (
    make_bound,
)
from rhodec_mav.planners.delayed_payoff import delayed_payoff
from tests.conftest import random_model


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

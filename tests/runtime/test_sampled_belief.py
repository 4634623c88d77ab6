"""The particle estimate of the period belief (runtime/sampled_belief.py): unbiased against
the exact class sum on random factored models, deterministic in its seed, and what the ground
station's period close falls back on when the missing histories are too many to sum exactly
(8 MAVs on 8 locations, seven reactive MAVs missing — 8^7 classes at stage 1: before,
PredictionTooLarge escaped)."""

from __future__ import annotations

import numpy as np
import pytest

from rhodec_mav.runtime.class_belief import PredictionTooLarge, class_mass
from rhodec_mav.runtime.joint_belief import period_belief
from rhodec_mav.runtime.sampled_belief import sampled_mass
from rhodec_mav.runtime.step_resolution import SAMPLED_NOTE, close_period_belief
from tests.runtime.test_class_belief import _policy
from tests.test_factored import random_factored


@pytest.mark.parametrize("seed", range(4))
def test_the_particle_mean_is_the_exact_sum(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n, L = 3, 2 + seed % 2
    m = random_factored(rng, n_agents=n, n_obs=(2, 3, 2))
    b = rng.dirichlet(np.ones(m.n_states))
    pols = [_policy(rng, "full", L, 2, m.n_observations[i]) for i in range(n)]
    hist: list = [None, None,
                  [(int(rng.integers(2)), int(rng.integers(m.n_observations[2])))
                   for _ in range(L)]]
    exact = class_mass(m, b, pols, hist, L)
    # the mean of independent estimates: its error shrinks as 1/sqrt(K · runs)
    runs = [sampled_mass(m, b, pols, hist, L, particles=4000, seed=s) for s in range(10)]
    est = np.mean(runs, axis=0)
    sd = np.std(runs, axis=0, ddof=1) / np.sqrt(len(runs))
    assert np.all(np.abs(est - exact) <= 5 * sd + 1e-12), (est, exact, sd)
    assert est.sum() == pytest.approx(exact.sum(), rel=0.05)
    # no missing agent: the estimate is the exact filter
    full = [[(int(rng.integers(2)), int(rng.integers(m.n_observations[i]))) for _ in range(L)]
            for i in range(n)]
    np.testing.assert_allclose(sampled_mass(m, b, pols, full, L, particles=3),
                               class_mass(m, b, pols, full, L), rtol=1e-12, atol=1e-15)


def test_the_estimate_is_a_function_of_its_seed() -> None:
    rng = np.random.default_rng(7)
    m = random_factored(rng, n_agents=3, n_obs=(2, 3, 2))
    pols = [_policy(rng, "full", 3, 2, m.n_observations[i]) for i in range(3)]
    hist: list = [None, None, None]
    a = sampled_mass(m, m.b0, pols, hist, 3, particles=500, seed=3)
    assert np.array_equal(a, sampled_mass(m, m.b0, pols, hist, 3, particles=500, seed=3))
    assert not np.array_equal(a, sampled_mass(m, m.b0, pols, hist, 3, particles=500, seed=4))
    with pytest.raises(ValueError, match="particles"):
        sampled_mass(m, m.b0, pols, hist, 3, particles=0)


def test_eight_mavs_seven_reactive_missing_close_by_particles() -> None:
    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions

    m = mav_tracking_model(n_locations=8, mav_positions=spread_positions(8, 8))
    rng = np.random.default_rng(0)
    L = 3
    pols = [_policy(rng, "full", L, 2, 8) for _ in range(8)]
    hist: list = [[(int(rng.integers(2)), int(rng.integers(8))) for _ in range(L)]
                  for _ in range(8)]
    for k in range(1, 8):  # a radio outage: one history of the period arrived
        hist[k] = None
    with pytest.raises(PredictionTooLarge):  # what escaped the period close before
        period_belief(m, m.b0, pols, hist, L)
    res, note = close_period_belief(m, m.b0, pols, hist, L)
    assert note == SAMPLED_NOTE
    assert res.missing == tuple(range(1, 8)) and not res.exact_filter
    assert res.belief.shape == (m.n_states,) and res.belief.sum() == pytest.approx(1.0)
    assert np.all(res.belief >= 0) and res.probability > 0
    again, _ = close_period_belief(m, m.b0, pols, hist, L)  # the replay's recomputation
    assert np.array_equal(again.belief, res.belief)
    # the known observations carry information: not the belief with every history missing
    blind, _ = close_period_belief(m, m.b0, pols, [None] * 8, L)
    assert not np.allclose(blind.belief, res.belief, atol=1e-3)

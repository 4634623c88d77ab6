"""The successor-entropy shortcut (planners/structured.py): the same values as the generic
bound computation, and the same optimum as brute force and the generic planner."""

import numpy as np
import pytest

from rhodec_mav.belief import predict_all
from rhodec_mav.domains.sector_tracking import Estimate, SectorTrackingParams, sector_tracking_model
from rhodec_mav.planners import BruteForce, MAAStar, solve
from rhodec_mav.planners.bounds import MPOMDPBound, QBGBound
from rhodec_mav.planners.structured import (
    StructuredMPOMDPBound,
    StructuredQBGBound,
    SuccessorEntropy,
)
from tests.conftest import random_model


def shared_T(m):
    """The model with T[a] = T[0] for every a."""
    return m.replace(T=np.broadcast_to(m.T[:1], m.T.shape).copy())


def beliefs(rng, n, S, zeros=True):
    B = rng.dirichlet(np.full(S, 0.5), size=n)
    if zeros:
        B[: n // 3, : S // 2] = 0.0  # exact zeros (0 ln 0)
        B /= B.sum(axis=1, keepdims=True)
    return B


@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("g", ["entropy", "entropy-e"])
def test_successor_entropy_equals_the_generic_computation(shared, g):
    rng = np.random.default_rng(7)
    m = random_model(rng, n_states=5, n_actions=3, alpha=0.7, uncertainty=g,
                     objective="each_step_and_final", sparse=True)
    m = shared_T(m) if shared else m
    sc = SuccessorEntropy(m)
    assert (sc.shared_T is not None) == shared
    B = beliefs(rng, 40, 5)
    J = predict_all(m, B)  # [N, A, Z, S']
    generic = m.alpha * m.uncertainty.mass_weighted(J)  # [N, A, Z]
    np.testing.assert_allclose(sc.successor_costs(B), generic, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sc.terminal_future(B), -generic.sum(axis=-1), rtol=0, atol=1e-12)
    # 1-homogeneous: unnormalised masses give the mass-weighted value
    np.testing.assert_allclose(sc.terminal_future(0.3 * B), -0.3 * generic.sum(axis=-1),
                               rtol=0, atol=1e-12)


def test_no_shortcut_for_other_uncertainties():
    m = random_model(np.random.default_rng(0), alpha=1.0, uncertainty="1-max")
    assert SuccessorEntropy.of(m) is None
    assert type(MAAStar().bound_for(m, 3)) is MPOMDPBound


@pytest.mark.parametrize("objective", ["final", "each_step_and_final", "paper"])
@pytest.mark.parametrize("shared", [True, False])
def test_structured_bounds_equal_the_generic_ones(objective, shared):
    rng = np.random.default_rng(11)
    m = random_model(rng, n_states=4, alpha=1.3, objective=objective, discount=0.9)
    m = shared_T(m) if shared else m
    B = beliefs(rng, 12, 4)
    for fast, slow in ((StructuredMPOMDPBound(m), MPOMDPBound(m)),
                       (StructuredQBGBound(m), QBGBound(m))):
        for k in range(3):
            np.testing.assert_allclose(fast.value(B, k), slow.value(B, k), rtol=0, atol=1e-11)
            np.testing.assert_allclose(fast.stage_payoff(0.5 * B, k + 1),
                                       slow.stage_payoff(0.5 * B, k + 1), rtol=0, atol=1e-11)


@pytest.mark.parametrize("seed", range(2))
def test_maa_star_structured_equals_brute_force_and_the_generic_planner(seed):
    rng = np.random.default_rng(100 + seed)
    objective = ["final", "each_step_and_final"][seed % 2]
    m = random_model(rng, n_states=3, alpha=1.0, objective=objective)
    m = shared_T(m) if seed == 0 else m
    opt = solve(BruteForce(), m, 3).value
    fast = solve(MAAStar(), m, 3)
    slow = solve(MAAStar(structured=False, blas_threads=None), m, 3)
    assert "no-struct" in slow.planner and "no-struct" not in fast.planner
    assert fast.optimal and slow.optimal
    assert fast.value == pytest.approx(opt, abs=1e-9)
    assert fast.value == pytest.approx(slow.value, abs=1e-12)


def test_sector_model_uses_the_shortcut_and_keeps_the_optimum():
    params = SectorTrackingParams(objective="each_step_and_final")
    est = Estimate(np.array([0.2, 1.3, 0.05, -0.1]), np.diag([0.01, 0.02, 0.02, 0.02]))
    m = sector_tracking_model(params, est, est.mean[:2]).model
    planner = MAAStar()
    fast = solve(planner, m, 3)
    assert isinstance(planner.bound_for(m, 3), StructuredMPOMDPBound)
    assert SuccessorEntropy(m).shared_T is not None  # the target's motion ignores the sensors
    slow = solve(MAAStar(structured=False), m, 3)
    assert fast.optimal and slow.optimal
    assert fast.value == pytest.approx(slow.value, abs=1e-12)

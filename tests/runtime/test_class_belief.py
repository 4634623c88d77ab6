"""The period belief by history classes (runtime/class_belief.py) equals the joint-kernel path:
the period belief with missing histories and the predicted belief of epoch_planning.py, on
random factored models (1e-12), with reactive, partly reactive and open-loop policies."""

from __future__ import annotations

import numpy as np
import pytest

from rhodec_mav.policy import JointPolicy, LocalPolicy
from rhodec_mav.runtime.class_belief import PredictionTooLarge, class_mass
from rhodec_mav.runtime.epoch_planning import predicted_belief
from rhodec_mav.runtime.joint_belief import period_belief
from tests.test_factored import joint_twin, random_factored


def _policy(rng: np.random.Generator, kind: str, L: int, n_act: int, Z: int) -> LocalPolicy:
    rules = []
    for j in range(L):
        if kind == "open":  # ignores the observations
            rules.append(np.full(Z**j, rng.integers(n_act)))
        elif kind == "last" and j > 0:  # the last observation only
            last = rng.integers(0, n_act, Z)
            rules.append(last[np.arange(Z**j) % Z])
        else:
            rules.append(rng.integers(0, n_act, Z**j))
    return LocalPolicy(tuple(rules), Z)


@pytest.mark.parametrize("seed", range(12))
def test_class_mass_equals_the_joint_kernel(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 2 + seed % 2
    L = 1 + seed % 3
    m = random_factored(rng, n_agents=n, n_obs=(2, 3, 2))
    twin = joint_twin(m)
    b = rng.dirichlet(np.ones(m.n_states))
    kinds = ["open", "last", "full"]
    pols = [_policy(rng, kinds[(seed + i) % 3], L, 2, m.n_observations[i]) for i in range(n)]
    # every agent missing: the predicted belief of the continuation
    got = class_mass(m, b, pols, [None] * n, L)
    want = predicted_belief(twin, b, JointPolicy(tuple(pols)))
    np.testing.assert_allclose(got / got.sum(), want, rtol=0, atol=1e-12)
    assert got.sum() == pytest.approx(1.0, abs=1e-12)
    # some missing, some known (one observation undelivered)
    hist: list = []
    for i in range(n):
        if i == seed % n:
            hist.append(None)
        else:
            h = [(int(rng.integers(2)), int(rng.integers(m.n_observations[i])))
                 for _ in range(L)]
            if i == (seed + 1) % n:
                h[-1] = (h[-1][0], None)
            hist.append(h)
    ref = period_belief(twin, b, pols, hist, L)
    mass = class_mass(m, b, pols, hist, L)
    assert mass.sum() == pytest.approx(ref.probability, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(mass / mass.sum(), ref.belief, rtol=0, atol=1e-12)


def test_eight_mavs_on_eight_locations_predict_without_the_kernel() -> None:
    """8 MAVs, 8 locations (|Z| = 8^8): open-loop policies collapse to one class per agent,
    so the 5-stage prediction is a few vector products; a fully reactive team is refused."""
    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions

    m = mav_tracking_model(n_locations=8, mav_positions=spread_positions(8, 8))
    assert not m.joint_kernel_pays and "_TO" not in m.__dict__
    pol = JointPolicy(tuple(LocalPolicy(tuple(np.full(8**j, i % 2) for j in range(5)), 8)
                            for i in range(8)))
    b = predicted_belief(m, m.b0, pol)
    assert b.shape == (m.n_states,) and b.sum() == pytest.approx(1.0, abs=1e-12)
    assert "_TO" not in m.__dict__
    rng = np.random.default_rng(0)
    wild = JointPolicy(tuple(LocalPolicy(tuple(rng.integers(0, 2, 8**j) for j in range(3)), 8)
                             for _ in range(8)))
    with pytest.raises(PredictionTooLarge):
        predicted_belief(m, m.b0, wild)

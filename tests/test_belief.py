import numpy as np
import pytest

from rhodec_mav.belief import (
    ZeroProbabilityHistory,
    filter_history,
    observation_probability,
    predict_all,
    successor_entropy,
    successor_mass,
    update,
)
from tests.conftest import random_model


def bayes(model, b, a, z):
    """τ by the textbook formula, one state at a time."""
    S = model.n_states
    post = np.array(
        [model.O[a, s2, z] * sum(model.T[a, s, s2] * b[s] for s in range(S)) for s2 in range(S)]
    )
    return post / post.sum(), post.sum()


def test_update_matches_textbook_bayes():
    rng = np.random.default_rng(1)
    m = random_model(rng, n_states=4, n_actions=2, n_obs=3)
    b = m.b0
    for a in range(m.n_joint_actions):
        for z in range(m.n_joint_observations):
            post, eta = update(m, b, a, z)
            ref, ref_eta = bayes(m, b, a, z)
            assert np.allclose(post, ref) and eta == pytest.approx(ref_eta)


def test_batched_update_equals_loop_and_eta_sums_to_one():
    rng = np.random.default_rng(2)
    m = random_model(rng, n_states=3)
    B = rng.dirichlet(np.ones(3), size=20)
    a = rng.integers(0, m.n_joint_actions, size=20)
    z = rng.integers(0, m.n_joint_observations, size=20)
    post, eta = update(m, B, a, z)
    for k in range(20):
        p1, e1 = update(m, B[k], int(a[k]), int(z[k]))
        assert np.allclose(post[k], p1) and eta[k] == pytest.approx(e1)
    assert np.allclose(observation_probability(m, B, a).sum(axis=-1), 1.0)
    J = predict_all(m, B)
    assert J.shape == (20, m.n_joint_actions, m.n_joint_observations, 3)
    assert np.allclose(J.sum(axis=(2, 3)), 1.0)


def test_zero_probability_history_is_reported_not_divided():
    rng = np.random.default_rng(3)
    m = random_model(rng, n_states=2)
    O = m.O.copy()
    O[:, :, 0] = 0.0
    O /= O.sum(axis=-1, keepdims=True)
    m = m.replace(O=O)
    with pytest.raises(ZeroProbabilityHistory):
        update(m, m.b0, 0, 0)
    post, eta = update(m, np.stack([m.b0, m.b0]), 0, np.array([0, 1]), strict=False)
    assert eta[0] == 0.0 and np.all(post[0] == 0.0) and post[1].sum() == pytest.approx(1.0)
    with pytest.raises(ZeroProbabilityHistory, match="step 2"):
        filter_history(m, m.b0, [0, 1], [1, 0])


def test_filter_history_probability_is_product_of_etas():
    rng = np.random.default_rng(4)
    m = random_model(rng, n_states=3)
    b, p = filter_history(m, m.b0, [0, 3, 1], [2, 0, 1])
    b1, e1 = update(m, m.b0, 0, 2)
    b2, e2 = update(m, b1, 3, 0)
    b3, e3 = update(m, b2, 1, 1)
    assert np.allclose(b, b3) and p == pytest.approx(e1 * e2 * e3)


def test_successor_entropy_equals_the_entropy_of_the_formed_successors():
    """Σ_z η_z H(J_z/η_z) (nats) by the identity of successor_entropy against the formed
    successors J of successor_mass: joint models with zero probabilities, a factored one (the
    MAV domain, 3 MAVs), and rows of zero mass."""
    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions
    from rhodec_mav.uncertainty import shannon_entropy

    rng = np.random.default_rng(4)
    models = [random_model(rng, n_states=4, n_actions=2, n_obs=3, sparse=sparse)
              for sparse in (False, True)]
    models.append(mav_tracking_model(mav_positions=spread_positions(3, 4)))
    nats = shannon_entropy(np.e)
    for m in models:
        M = rng.dirichlet(np.ones(m.n_states), size=6) * rng.random((6, 1))
        M[2] = 0.0  # a history of probability zero
        for a in range(m.n_joint_actions):
            J = successor_mass(m, M, a).reshape(6, m.n_joint_observations, m.n_states)
            want = nats.mass_weighted(J).sum(axis=1)
            got = successor_entropy(m, M, a)
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)
            assert got[2] == 0.0 and np.all(got[[0, 1, 3, 4, 5]] > 0)

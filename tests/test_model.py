import math

import numpy as np
import pytest

from rhodec_mav.model import (
    ModelError,
    Objective,
    RhoDecPOMDP,
    custom_uncertainty,
    one_minus_max,
    one_minus_sum_squares,
    shannon_entropy,
)


def tiny(**kw):
    base = dict(
        T=np.full((4, 2, 2), 0.5),
        O=np.full((4, 2, 4), 0.25),
        R=np.zeros((2, 4)),
        b0=[0.5, 0.5],
        n_actions=(2, 2),
        n_observations=(2, 2),
    )
    base.update(kw)
    return RhoDecPOMDP(**base)


def test_valid_model_sizes_and_joint_indices():
    m = tiny()
    assert (m.n_agents, m.n_states, m.n_joint_actions, m.n_joint_observations) == (2, 2, 4, 4)
    assert m.joint_action((1, 0)) == 2  # last agent fastest
    assert m.individual_actions(3) == (1, 1)
    assert m.joint_observation((0, 1)) == 1
    assert np.allclose(m.TO.sum(axis=(2, 3)), 1.0)


def test_row_not_summing_to_one_names_tensor_and_index():
    T = np.full((4, 2, 2), 0.5)
    T[3, 1] = [0.2, 0.3]
    with pytest.raises(ModelError, match=r"T\[a=3, s=1, :\] sums to 0\.5"):
        tiny(T=T)


def test_negative_probability_is_reported():
    O = np.full((4, 2, 4), 0.25)
    O[1, 0] = [0.5, 0.5, 0.25, -0.25]
    with pytest.raises(ModelError, match=r"O\[1, 0, 3\] = -0.25 is negative"):
        tiny(O=O)


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(T=np.full((3, 2, 2), 0.5)), "T has shape"),
        (dict(O=np.full((4, 2, 3), 1 / 3)), "O has shape"),
        (dict(R=np.zeros((4, 2))), "R has shape"),
        (dict(b0=[1.0]), "b0 has shape"),
        (dict(b0=[0.7, 0.7]), "b0 sums to 1.4"),
        (dict(discount=1.5), "discount"),
        (dict(alpha=-1.0), "alpha"),
        (dict(objective="later"), "objective 'later' is not one of"),
        (dict(R=np.array([[np.nan, 0, 0, 0], [0, 0, 0, 0]])), r"R\[0, 0\] is nan"),
    ],
)
def test_bad_inputs_give_clear_errors(kw, msg):
    with pytest.raises(ModelError, match=msg):
        tiny(**kw)


def test_uncertainty_functions():
    b = np.array([[0.5, 0.5, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.25] * 4])
    assert np.allclose(shannon_entropy()(b), [1.0, 0.0, 2.0])
    assert np.allclose(shannon_entropy(math.e)(b), [math.log(2), 0.0, math.log(4)])
    assert np.allclose(one_minus_max()(b), [0.5, 0.0, 0.75])
    assert np.allclose(one_minus_sum_squares()(b), [0.5, 0.0, 0.75])
    per_row = custom_uncertainty(lambda row: float(1.0 - np.max(row)), "mine")
    assert np.allclose(per_row(b), [0.5, 0.0, 0.75])


def test_xlogx_at_zero_subnormals_nan_and_zero_dimensional_input():
    from rhodec_mav.uncertainty import xlogx

    x = np.array([0.0, 1e-320, 1e-300, 0.25, 1.0, 3.0])
    with np.errstate(divide="ignore"):
        want = np.where(x > 0, x * np.log(np.where(x > 0, x, 1.0)), 0.0)
    assert np.allclose(xlogx(x), want, rtol=1e-15, atol=1e-305) and xlogx(x)[0] == 0.0
    assert np.isnan(xlogx(np.array([np.nan, 0.5]))[0])
    for scalar in (0.5, np.float64(0.5), np.asarray(0.5)):  # a single belief's mass
        got = xlogx(scalar)
        assert got.shape == () and got == 0.5 * math.log(0.5)
    assert shannon_entropy().mass_weighted(np.array([0.25, 0.25])) == pytest.approx(0.5)


def test_rho_is_linear_minus_alpha_g():
    R = np.array([[1.0, 2.0, 3.0, 4.0], [-1.0, 0.0, 0.0, 0.0]])
    m = tiny(R=R, alpha=2.0)
    b = np.array([0.25, 0.75])
    expected = 0.25 * 2.0 + 0.75 * 0.0 - 2.0 * shannon_entropy()(b)
    assert m.rho(b, 1) == pytest.approx(expected)
    assert np.allclose(
        m.rho(np.stack([b, b]), np.array([1, 0])), [expected, -0.5 - 2 * 0.811278124459]
    )


@pytest.mark.parametrize("g", [shannon_entropy(), one_minus_max(), one_minus_sum_squares()])
def test_stage_reward_is_mass_times_rho_row_by_row(g):
    """r(β, a) = Σ_s R(s,a) β(s) − α m g(β/m), checked one row and one action at a time
    against ρ of the normalised belief; mass-0 rows give 0; every batch shape."""
    rng = np.random.default_rng(3)
    R = rng.normal(size=(2, 4))
    m = tiny(R=R, alpha=0.7, uncertainty=g)
    beta = rng.random((3, 5, 2)) * rng.random((3, 5, 1))  # unnormalised, masses in (0, 1)
    beta[1, 2] = 0.0  # a history of probability zero
    r = m.stage_reward(beta)
    assert r.shape == (3, 5, 4)
    for i, j in np.ndindex(3, 5):
        mass = beta[i, j].sum()
        for a in range(4):
            want = 0.0 if mass == 0 else mass * float(m.rho(beta[i, j] / mass, a))
            assert r[i, j, a] == pytest.approx(want, abs=1e-12)
    assert np.all(r[1, 2] == 0.0)
    acts = rng.integers(0, 4, size=(3, 5))
    picked = m.stage_reward(beta, acts)
    assert np.allclose(picked, np.take_along_axis(r, acts[..., None], axis=-1)[..., 0], atol=1e-12)
    assert m.belief_cost(beta)[1, 2] == 0.0


def test_stage_reward_charges_the_belief_term_as_the_objective_says():
    R = np.array([[1.0, 2.0, 3.0, 4.0], [-1.0, 0.0, 0.0, 0.0]])
    b = np.array([[0.25, 0.75]])
    linear = b @ R
    h = float(shannon_entropy()(b[0]))
    for objective, charged in [("paper", True), ("final", False), ("each_step_and_final", True)]:
        m = tiny(R=R, alpha=2.0, objective=objective)
        want = linear - 2.0 * h if charged else linear
        assert np.allclose(m.stage_reward(b), want, atol=1e-12)
        assert np.allclose(m.stage_reward(b, belief_term=True), linear - 2.0 * h, atol=1e-12)
        assert np.array_equal(m.stage_reward(b, belief_term=False), linear)
    assert np.array_equal(tiny(R=R, alpha=0.0).stage_reward(b), linear)
    m = tiny(R=R, alpha=2.0)
    # normalised rows: the same value by g(b) directly (ρ of the belief)
    assert np.allclose(m.stage_reward(b, normalised=True), m.stage_reward(b), atol=1e-12)
    assert np.array_equal(m.stage_reward(b, 1, normalised=True), m.rho(b, 1))


def test_objective_flags():
    assert Objective.PAPER.per_step and not Objective.PAPER.terminal
    assert Objective.FINAL.terminal and not Objective.FINAL.per_step
    assert Objective.EACH_STEP_AND_FINAL.per_step and Objective.EACH_STEP_AND_FINAL.terminal


def test_replace_revalidates():
    m = tiny()
    with pytest.raises(ModelError):
        m.replace(b0=[2.0, -1.0])
    assert m.replace(alpha=1.0).alpha == 1.0

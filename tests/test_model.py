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


def test_rho_is_linear_minus_alpha_g():
    R = np.array([[1.0, 2.0, 3.0, 4.0], [-1.0, 0.0, 0.0, 0.0]])
    m = tiny(R=R, alpha=2.0)
    b = np.array([0.25, 0.75])
    expected = 0.25 * 2.0 + 0.75 * 0.0 - 2.0 * shannon_entropy()(b)
    assert m.rho(b, 1) == pytest.approx(expected)
    assert np.allclose(
        m.rho(np.stack([b, b]), np.array([1, 0])), [expected, -0.5 - 2 * 0.811278124459]
    )


def test_objective_flags():
    assert Objective.PAPER.per_step and not Objective.PAPER.terminal
    assert Objective.FINAL.terminal and not Objective.FINAL.per_step
    assert Objective.EACH_STEP_AND_FINAL.per_step and Objective.EACH_STEP_AND_FINAL.terminal


def test_replace_revalidates():
    m = tiny()
    with pytest.raises(ModelError):
        m.replace(b0=[2.0, -1.0])
    assert m.replace(alpha=1.0).alpha == 1.0

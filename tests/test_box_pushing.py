"""Cooperative box pushing (rhodec_mav.domains.box_pushing): sizes, hand-checked dynamics and
rewards of both readings, the published values of MADP's boxPushing (h = 2, 3, 4), an
exhaustive cross-check at h = 2, and its .dpomdp file."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from rhodec_mav.domains.box_pushing import (
    NAME,
    NAME_SZ,
    PUBLISHED_VALUES,
    VALUES,
    VALUES_SZ,
    box_pushing,
    box_pushing_reward_next,
    write_box_pushing,
)
from rhodec_mav.domains.dpomdp import read_dpomdp
from rhodec_mav.planners import MAAStar, solve
from rhodec_mav.policy import evaluate

TL, TR, MF, ST = range(4)
EMPTY, WALL, AGENT, SMALL, LARGE = range(5)
GOALS = ("goalSmallLeft", "goalSmallRight", "goalSmallBoth", "goalLarge")


@pytest.fixture(scope="module")
def model():  # noqa: ANN201
    return box_pushing()


@pytest.fixture(scope="module")
def model_sz():  # noqa: ANN201
    return box_pushing(reading="sz")


def _s(model, name: str) -> int:  # noqa: ANN001
    return model.state_names.index(name)


def _a(model, a0: int, a1: int) -> int:  # noqa: ANN001
    return model.joint_action((a0, a1))


def _mdp_value(model, horizon: int) -> float:  # noqa: ANN001
    V = np.zeros(model.n_states)
    for _ in range(horizon):
        V = (model.R + model.expected_next(V)).max(axis=1)
    return float(model.b0 @ V)


def test_sizes_names_and_start(model, model_sz) -> None:  # noqa: ANN001
    assert model.name == NAME == "boxPushing" and model_sz.name == NAME_SZ
    for m in (model, model_sz):
        assert m.n_states == 100
        assert m.n_actions == (4, 4) and m.n_joint_actions == 16
        assert m.n_observations == (5, 5) and m.n_joint_observations == 25
        assert m.action_names[0] == ("turnLeft", "turnRight", "moveForward", "stay")
        assert m.observation_names[1] == ("empty", "wall", "agent", "smallBox", "largeBox")
        assert m.state_names[0] == "s0N1N" and m.state_names[-1] == "goalLarge"
        assert m.b0[_s(m, "s0E3W")] == 1.0 and m.discount == 1.0
        np.testing.assert_allclose(m.T.sum(axis=2), 1.0, atol=1e-12)
        np.testing.assert_allclose(m.O.sum(axis=2), 1.0, atol=1e-12)
    np.testing.assert_array_equal(model.O, model_sz.O)
    with pytest.raises(ValueError, match="reading"):
        box_pushing(reading="other")


def test_moves_succeed_with_0_9_and_agents_block_each_other(model) -> None:  # noqa: ANN001
    s, a = _s(model, "s0E3W"), _a(model, MF, MF)
    row = model.T[a, s]
    assert row[_s(model, "s1E2W")] == pytest.approx(0.81)
    assert row[_s(model, "s1E3W")] == pytest.approx(0.09)
    assert row[_s(model, "s0E2W")] == pytest.approx(0.09)
    assert row[s] == pytest.approx(0.01)
    assert model.R[s, a] == pytest.approx(-0.2)  # two agents' step costs, no bump
    # facing each other in columns 1, 2: both blocked; both chose to bump: -5 each, always
    s = _s(model, "s1E2W")
    assert model.T[a, s, s] == pytest.approx(1.0)
    assert model.R[s, a] == pytest.approx(-0.2 - 2 * 5)
    # both into the free middle cell: both stay when both moves are executed
    s = _s(model, "s0E2W")
    assert model.T[a, s, s] == pytest.approx(0.81 + 0.01)
    assert model.T[a, s, _s(model, "s1E2W")] == pytest.approx(0.09)
    assert model.T[a, s, _s(model, "s0E1W")] == pytest.approx(0.09)
    assert model.R[s, a] == pytest.approx(-0.2 - 2 * 5)
    assert model.R[_s(model, "s0W3W"), _a(model, MF, ST)] == pytest.approx(-5.2)  # the wall
    assert model.R[_s(model, "s0S3W"), _a(model, MF, ST)] == pytest.approx(-5.2)  # south


def test_turns_succeed_with_0_9(model, model_sz) -> None:  # noqa: ANN001
    s = _s(model, "s0E3W")
    row = model.T[_a(model, TL, TR), s]
    assert row[_s(model, "s0N3N")] == pytest.approx(0.81)
    assert row[_s(model, "s0E3N")] == pytest.approx(0.09)
    assert row[_s(model, "s0N3W")] == pytest.approx(0.09)
    assert row[s] == pytest.approx(0.01)
    assert model.R[s, _a(model, TL, TR)] == pytest.approx(-0.2)
    assert model.T[_a(model, ST, ST), s, s] == 1.0
    # the "sz" reading: turns always executed
    assert model_sz.T[_a(model_sz, TL, TR), s, _s(model_sz, "s0N3N")] == 1.0


def test_boxes_pay_as_chosen_and_the_reset(model) -> None:  # noqa: ANN001
    a = _a(model, MF, MF)
    s = _s(model, "s0N3N")  # both under a small box
    row = model.T[a, s]
    assert row[_s(model, "goalSmallBoth")] == pytest.approx(0.81)
    assert row[_s(model, "goalSmallLeft")] == pytest.approx(0.09)
    assert row[_s(model, "goalSmallRight")] == pytest.approx(0.09)
    assert row[s] == pytest.approx(0.01)
    assert model.R[s, a] == pytest.approx(-0.2 + 2 * 10)  # both pushes chosen
    s = _s(model, "s1N2N")  # the large box needs both executed pushes
    assert model.T[a, s, _s(model, "goalLarge")] == pytest.approx(0.81)
    assert model.T[a, s, s] == pytest.approx(0.19)
    assert model.R[s, a] == pytest.approx(-0.2 + 100)
    alone = _a(model, ST, MF)
    assert model.T[alone, s, s] == 1.0 and model.R[s, alone] == pytest.approx(-0.2 - 5)
    start = _s(model, "s0E3W")
    for g in GOALS:
        assert (model.T[:, _s(model, g), start] == 1.0).all()
        assert (model.R[_s(model, g)] == 0.0).all()
    rn = box_pushing_reward_next()
    np.testing.assert_allclose((model.T * rn).sum(axis=2).T, model.R, atol=1e-12)
    np.testing.assert_allclose(rn, np.where(model.T > 0, model.R.T[:, :, None], 0.0), atol=1e-12)


def test_the_sz_reading_pays_the_executed_outcomes(model, model_sz) -> None:  # noqa: ANN001
    m = model_sz
    np.testing.assert_array_equal(m.T[_a(m, MF, MF)], model.T[_a(model, MF, MF)])
    a = _a(m, MF, MF)
    assert m.R[_s(m, "s0N3N"), a] == pytest.approx(-0.2 + 10 * 1.8)
    assert m.R[_s(m, "s1N2N"), a] == pytest.approx(-0.2 + 100 * 0.81 - 5 * 2 * 0.09)
    assert m.R[_s(m, "s1E2W"), a] == pytest.approx(-0.2 - 2 * 0.9 * 5)
    rn = box_pushing_reward_next(reading="sz")
    np.testing.assert_allclose((m.T * rn).sum(axis=2).T, m.R, atol=1e-12)


@pytest.mark.parametrize(
    ("state", "seen"),
    [
        ("s0E3W", (EMPTY, EMPTY)),
        ("s0N3S", (SMALL, WALL)),
        ("s1E2W", (AGENT, AGENT)),
        ("s1N2N", (LARGE, LARGE)),
        ("s0W1N", (WALL, LARGE)),
        ("goalLarge", (EMPTY, EMPTY)),
    ],
)
def test_each_agent_sees_the_cell_in_front(model, state: str, seen: tuple[int, int]) -> None:  # noqa: ANN001
    z = model.joint_observation(seen)
    assert (model.O[:, _s(model, state), z] == 1.0).all()


def test_published_values_at_h2_h3_h4(model) -> None:  # noqa: ANN001
    """MAAStar's optima are MADP's published ones, truncated to the published decimals."""
    for h in (2, 3, 4):
        sol = solve(MAAStar(), model, horizon=h)
        value, decimals = PUBLISHED_VALUES[h]
        assert math.floor(sol.value * 10**decimals + 1e-6) == round(value * 10**decimals)
        assert abs(sol.value - value) < 10.0**-decimals
        assert sol.value == pytest.approx(VALUES[h], abs=1e-7)
        assert evaluate(model, sol.policy) == pytest.approx(sol.value, abs=1e-9)
    # the fully observable value bounds it: 106.4306 at h = 4
    assert _mdp_value(model, 4) == pytest.approx(106.4305882, abs=1e-6)


def test_h2_optimum_by_exhaustive_search(model) -> None:  # noqa: ANN001
    """Independent of the planners: every first joint action, then every second-stage rule
    of agent 0 (4^5) with agent 1's best response per observation; 17.6 at the start."""
    b0 = model.b0
    Rb = b0 @ model.R  # first-stage reward per joint action
    best = -math.inf
    rules0 = np.array(list(itertools.product(range(4), repeat=5)))  # (1024, 5)
    for a in range(16):
        a0, a1 = divmod(a, 4)
        nxt = b0 @ model.T[a]  # P(s')
        pz = np.einsum("s,sz->sz", nxt, model.O[a]).reshape(-1, 5, 5)  # (s', z0, z1)
        # u[z0, z1, a0', a1'] = Σ_s' P(s', z0, z1) R(s', (a0', a1'))
        u = np.einsum("sxy,sab->xyab", pz, model.R.reshape(-1, 4, 4))
        picked = u[np.arange(5)[None, :], :, rules0, :]  # (1024, z0, z1, a1')
        second = picked.sum(axis=1).max(axis=2).sum(axis=1).max()
        best = max(best, Rb[model.joint_action((a0, a1))] + second)
    assert best == pytest.approx(17.6, abs=1e-9)


def test_the_sz_reading_differs_at_h4(model_sz) -> None:  # noqa: ANN001
    """The "sz" reading equals MADP's at h = 2, 3; at h = 4 its MDP value is below 98.593."""
    for h in (2, 3):
        assert solve(MAAStar(), model_sz, horizon=h).value == pytest.approx(VALUES_SZ[h])
    assert _mdp_value(model_sz, 4) == pytest.approx(90.34462, abs=1e-5)
    assert _mdp_value(model_sz, 4) < PUBLISHED_VALUES[4][0]
    assert solve(MAAStar(), model_sz, horizon=4).value == pytest.approx(VALUES_SZ[4], abs=1e-5)


def test_sparse_file_reads_back(model, tmp_path: Path) -> None:  # noqa: ANN001
    path = tmp_path / "boxPushing.dpomdp"
    write_box_pushing(path)
    text = path.read_text()
    assert "T: turnLeft turnLeft : s0E3W : s0N3S : 0.81" in text
    assert "R: moveForward moveForward : s1N2N : * : * : 99.8" in text
    back = read_dpomdp(path)
    assert back.state_names == model.state_names
    np.testing.assert_array_equal(back.T, model.T)
    np.testing.assert_array_equal(back.O, model.O)
    np.testing.assert_allclose(back.R, model.R, atol=1e-12)
    np.testing.assert_array_equal(back.b0, model.b0)
    assert solve(MAAStar(), back, horizon=3).value == pytest.approx(VALUES[3], abs=1e-9)

"""Grid mapping of a KF estimate to the finite ρDec-POMDP, and the mission file."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rhodec_mav.domains.sector_tracking import (
    Estimate,
    SectorTrackingParams,
    grid_covariance,
    grid_transition,
    make_grid,
    rectangle_probabilities,
    sector_tracking_model,
)
from rhodec_mav.mission import load_mission
from rhodec_mav.model import shannon_entropy

REPO = Path(__file__).resolve().parents[1]


def estimate(v=(0.1, -0.05), pos_sd=(0.04, 0.06), vel_sd=0.03, mean=(0.2, 1.3)) -> Estimate:
    return Estimate(np.array([*mean, *v]),
                    np.diag([pos_sd[0] ** 2, pos_sd[1] ** 2, vel_sd**2, vel_sd**2]))


@pytest.mark.parametrize("which", ["current", "horizon"])
def test_grid_covers_three_sigma_centred_at_mean(which):
    p = SectorTrackingParams(grid_covariance=which)
    est = estimate()
    sm = sector_tracking_model(p, est)
    cov = grid_covariance(p, est)
    sx, sy = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    g = sm.grid
    assert g.n == 5
    assert g.x_edges[0] == pytest.approx(est.position[0] - 3 * sx)
    assert g.x_edges[-1] == pytest.approx(est.position[0] + 3 * sx)
    assert g.y_edges[0] == pytest.approx(est.position[1] - 3 * sy)
    assert g.y_edges[-1] == pytest.approx(est.position[1] + 3 * sy)
    assert g.cell_size == pytest.approx((6 * sx / 5, 6 * sy / 5))
    np.testing.assert_allclose(g.centres[12], est.position)  # s = ix·5 + iy, centre cell 12
    if which == "current":
        np.testing.assert_allclose(cov, est.position_cov)
    else:
        assert np.all(np.diag(cov) > np.diag(est.position_cov))


def test_state_index_order():
    g = make_grid(np.zeros(2), np.eye(2))
    c = g.centres
    assert c[1, 0] == c[0, 0] and c[1, 1] > c[0, 1]  # iy fastest
    assert c[5, 0] > c[0, 0] and c[5, 1] == c[0, 1]
    assert g.cell_of(c[17]) == 17
    assert g.cell_of([100.0, -100.0]) == 20  # clamped onto the grid


def test_probabilities_sum_to_one():
    sm = sector_tracking_model(SectorTrackingParams(), estimate())
    m = sm.model
    assert m.n_states == 25 and m.n_actions == (5, 5) and m.n_observations == (2, 2)
    np.testing.assert_allclose(m.b0.sum(), 1.0, atol=1e-12)
    np.testing.assert_allclose(m.T.sum(axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(m.O.sum(axis=-1), 1.0, atol=1e-12)
    assert np.all(m.T >= 0) and np.all(m.O >= 0)
    assert np.all(m.R == 0) and m.alpha == 1.0 and m.objective.value == "each_step_and_final"


def test_b0_matches_gaussian_cell_mass():
    p = SectorTrackingParams(grid_covariance="current")
    est = estimate(pos_sd=(0.05, 0.05))
    sm = sector_tracking_model(p, est)
    # per axis mass of a 1.2σ-wide cell centred at the mean, renormalised over ±3σ
    phi = lambda x: 0.5 * (1 + math.erf(x / math.sqrt(2)))  # noqa: E731
    centre = (phi(0.6) - phi(-0.6)) / (phi(3) - phi(-3))
    assert sm.model.b0[12] == pytest.approx(centre**2, rel=1e-9)


def test_rectangle_probabilities_correlated_against_sampling():
    rng = np.random.default_rng(3)
    cov = np.array([[0.04, 0.018], [0.018, 0.03]])
    mean = np.array([0.05, -0.02])
    edges = np.linspace(-0.5, 0.5, 6)
    P = rectangle_probabilities(mean, cov, edges, edges)
    X = rng.multivariate_normal(mean, cov, size=200_000)
    H, _, _ = np.histogram2d(X[:, 0], X[:, 1], bins=[edges, edges])
    np.testing.assert_allclose(P, H / len(X), atol=4e-3)
    diag = rectangle_probabilities(mean, np.diag(np.diag(cov)), edges, edges)
    assert not np.allclose(diag, P, atol=1e-3)  # the correlated branch is really used


def test_transition_moves_mass_by_velocity():
    g = make_grid(np.zeros(2), 0.01 * np.eye(2))  # σ = 0.1: cells 0.12 m
    v = np.array([0.12, 0.0])  # one cell to +x per step
    M = grid_transition(g, v, 1e-6 * np.eye(2), 1.0)
    assert M[12].argmax() == 17 and M[12, 17] > 0.99
    # the last column's mass leaves the grid: rows renormalised, stuck at the nearest cell
    assert M[22, 22] > 0.99
    np.testing.assert_allclose(M.sum(axis=1), 1.0)


def test_observation_model_in_and_out_of_sector_with_interference():
    p = SectorTrackingParams()
    sm = sector_tracking_model(p, estimate())
    m = sm.model
    j = m.joint_action((2, 0))  # middle sector of observer 1, far-off sector of observer 2
    f = sm.fractions[:, 2, 0]
    assert f[0] == 0.0
    for s in range(25):
        p1 = m.O[j, s, 2] + m.O[j, s, 3]  # z1 = detected (z = z1·2 + z2)
        expected = 1 - p.p_false_negative if sm.inside[0, 2, s] else p.p_false_positive
        assert p1 == pytest.approx(expected)
    # overlapping middle sectors raise both errors by f·(0.5 − p)
    j = m.joint_action((2, 2))
    f = sm.fractions[:, 2, 2]
    assert f[0] > 0
    s_in = int(np.flatnonzero(sm.inside[0, 2])[0])
    p1 = m.O[j, s_in, 2] + m.O[j, s_in, 3]
    assert p1 == pytest.approx(1 - (0.15 + f[0] * 0.35))
    assert sm.inside[0, 2, 12] and sm.inside[1, 2, 12]  # the centre cell is in both a3


def test_fast_entropy_equals_reference():
    sm = sector_tracking_model(SectorTrackingParams(), estimate())
    B = np.random.default_rng(0).dirichlet(np.ones(25) * 0.2, size=100)
    B[0] = np.eye(25)[3]
    np.testing.assert_allclose(sm.model.g(B), shannon_entropy()(B), atol=1e-12)
    assert sm.model.uncertainty.name == "entropy"


def test_mission_file_builds_model_for_initial_estimate():
    mission = load_mission(REPO / "missions" / "sector_tracking.toml")
    assert mission.domain_kind == "sector_tracking"
    assert mission.horizon == 3 and mission.communication_period == 3
    m = mission.model
    assert m.n_states == 25 and m.n_joint_actions == 25 and m.n_joint_observations == 4
    ref = sector_tracking_model(SectorTrackingParams()).model
    np.testing.assert_allclose(m.b0, ref.b0)
    np.testing.assert_allclose(m.O, ref.O)


def test_mission_rejects_unknown_domain_key(tmp_path):
    from rhodec_mav.mission import MissionError

    text = (REPO / "missions" / "sector_tracking.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("n_sectors = 5", "n_sectorz = 5"))
    with pytest.raises(MissionError, match="n_sectorz"):
        load_mission(bad)


def test_replace_keeps_validation():
    with pytest.raises(ValueError):
        replace(SectorTrackingParams(), grid_covariance="nope")

"""The simulation: common random numbers, KF, interference accounting, and the ρDec-POMDP
policy against the sweep heuristic over 10 fixed seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rhodec_mav.domains.sector_tracking import SectorTrackingParams, sector_fan
from rhodec_mav.experiments.report import write_sectors_outputs
from rhodec_mav.experiments.sectors import (
    RandomSectorController,
    SweepController,
    make_world,
    position_entropy,
    run_all_data,
    run_episode,
    run_sectors,
    sense,
)

P = SectorTrackingParams()


def test_world_is_deterministic_and_stays_in_box():
    a, b = make_world(P, 5, 50), make_world(P, 5, 50)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.draws, b.draws)
    c = make_world(P, 6, 50)
    assert not np.allclose(a.positions, c.positions)
    x0, x1, y0, y1 = P.box
    assert np.all((a.positions[:, 0] >= x0) & (a.positions[:, 0] <= x1))
    assert np.all((a.positions[:, 1] >= y0) & (a.positions[:, 1] <= y1))
    np.testing.assert_allclose(np.hypot(*a.velocities.T), P.target_speed)
    # a prefix of a longer world is the shorter world (streams keyed by step)
    np.testing.assert_array_equal(make_world(P, 5, 80).positions[:51], a.positions)


def test_sense_nominal_corrupted_and_false_positive():
    fan = sector_fan(P, 0, np.array(P.target_start))
    target = np.array(P.target_start)
    draws = np.array([0.9, 0.1, 0.0, 0.0, 0.5, 0.5])  # not corrupted, detect, zero noise
    r = sense(P, fan[2], target, 0.0, draws)
    assert r.detected and r.fed and not r.corrupted
    np.testing.assert_allclose(r.point, target)
    r = sense(P, fan[2], target, 0.95, draws)  # u_c = 0.9 < f: corrupted, point in sector
    assert r.corrupted and r.detected and fan[2].contains(r.point)
    r = sense(P, fan[0], target, 0.0, np.array([0.9, 0.01, 0, 0, 0.5, 0.5]))  # false positive
    assert r.detected and not fan[0].contains(target) and fan[0].contains(r.point)
    r = sense(P, fan[0], target, 0.0, np.array([0.9, 0.2, 0, 0, 0.5, 0.5]))
    assert not r.detected and not r.fed


def test_detection_frequencies_match_raised_probabilities():
    fan = sector_fan(P, 0, np.array(P.target_start))
    target = np.array(P.target_start)
    rng = np.random.default_rng(0)
    f = 0.4
    hits = sum(sense(P, fan[2], target, f, rng.random(6)).detected for _ in range(20000))
    assert hits / 20000 == pytest.approx(1 - (0.15 + f * 0.35), abs=0.012)


def test_entropy_formula():
    P2 = np.diag([0.01, 0.04, 1.0, 1.0])
    assert position_entropy(P2) == pytest.approx(
        0.5 * math.log((2 * math.pi * math.e) ** 2 * 0.0004))


def test_all_data_kf_tracks_truth():
    w = make_world(P, 2, 40)
    ref = run_all_data(P, w, 2)
    err = np.hypot(*(ref.means[5:] - w.positions[5:]).T)
    assert err.max() < 0.15 and ref.entropy[-1] < ref.entropy[0]


def test_common_random_numbers_and_sweep_pattern():
    w = make_world(P, 3, 15)
    ref = run_all_data(P, w, 3)
    e1 = run_episode(P, w, SweepController(), 3, ref)
    e2 = run_episode(P, w, SweepController(), 3, ref)
    np.testing.assert_array_equal(e1.means, e2.means)
    assert e1.actions[:6].tolist() == [[0, 4], [1, 3], [2, 2], [3, 1], [4, 0], [0, 4]]
    r = run_episode(P, w, RandomSectorController(3), 3, ref)
    again = run_episode(P, w, RandomSectorController(3), 3, ref)
    assert r.actions.tolist() == again.actions.tolist()
    # interference needs overlap
    assert not np.any(e1.interference & ~e1.overlap)


@pytest.mark.slow
def test_rho_beats_sweep_over_ten_seeds(tmp_path):
    """Fixed seeds 0..9, 9 steps (3 planning steps): the ρDec-POMDP policy (h = 3, c = 3,
    each_step_and_final) has lower mean entropy and fewer interference steps than the sweep."""
    res = run_sectors(P, seeds=range(10), steps=9, policies=("rho", "sweep", "all_data"))
    h_rho, h_sweep = res.metric("rho", "mean_entropy"), res.metric("sweep", "mean_entropy")
    i_rho = res.metric("rho", "interference_steps")
    i_sweep = res.metric("sweep", "interference_steps")
    assert h_rho.mean() < h_sweep.mean()
    assert i_rho.mean() < i_sweep.mean()
    assert len(res.solve_seconds("rho")) == 30
    paths = write_sectors_outputs(res, tmp_path)
    assert all(p.exists() and p.stat().st_size > 0 for p in paths)

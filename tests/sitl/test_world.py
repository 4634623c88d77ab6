"""The lockstep World: sampling reproduction, deadlines, idempotency, ground truth, statistics."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import pytest
from scipy import stats

from rhodec_mav import sampling
from rhodec_mav.domains.mav_tracking import mav_tracking_model
from sitl_mock.world import World, WorldError, read_ground_truth

MODEL = mav_tracking_model()


def test_world_reproduces_the_shared_sampler(tmp_path):
    seed = 11
    rng = np.random.default_rng(0)
    plan = rng.integers(0, 2, size=(30, 2))
    path = tmp_path / "truth.jsonl"
    world = World(MODEL, 2, seed, step_timeout=None, ground_truth=path)
    for acts in plan:
        world.run_joint(acts)
    world.close()
    s = sampling.initial_state(MODEL, seed)
    header, recs = read_ground_truth(path)
    assert header["seed"] == seed and header["initial_state"] == s
    assert recs == world.records and len(recs) == 30
    for k, acts in enumerate(plan):
        a = MODEL.joint_action(acts)
        s2 = sampling.next_state(MODEL, s, a, seed, k + 1)
        z = sampling.observations(MODEL, s2, a, seed, k + 1)
        assert (recs[k].state, recs[k].joint_action, recs[k].next_state) == (s, a, s2)
        assert recs[k].observations == z and recs[k].delivered == z
        s = s2


def test_world_keeps_a_bounded_window_and_the_file_everything(tmp_path):
    path = tmp_path / "truth.jsonl"
    world = World(MODEL, 2, 3, step_timeout=None, ground_truth=path, record_window=5)
    full = World(MODEL, 2, 3, step_timeout=None)  # same seed, default window
    for k in range(30):
        world.run_joint((k % 2, 1))
        full.run_joint((k % 2, 1))
    world.close()
    _, recs = read_ground_truth(path)
    assert recs == full.records and len(recs) == 30
    assert world.records == recs[-5:]
    assert world.result(29) == recs[29] and world.result(25) == recs[25]
    late = world.act(0, 1, 26)  # a late MAV inside the window still learns its step's outcome
    assert late.repeated and late.record == recs[26]
    for old in (world.result, lambda k: world.act(0, 0, k), lambda k: world.wait(k, 0.1)):
        with pytest.raises(WorldError, match="older than the 5 steps"):
            old(24)
    with pytest.raises(WorldError, match="record_window"):
        World(MODEL, 2, 0, record_window=0)


def test_vehicles_forget_captures_outside_the_window():
    from sitl_mock.mission import SitlMission
    from sitl_mock.vehicle import CAMERA, CAMERA_COMPONENT, DENIED, mavlink

    window = 4
    m = SitlMission(MODEL, seed=2, step_timeout=None, record_window=window)  # not started
    try:
        cmd = mavlink.MAV_CMD_IMAGE_START_CAPTURE
        for k in range(300):
            for v in m.vehicles:  # one camera capture per MAV and step, sequence key k + 1
                v._capture(CAMERA_COMPONENT, CAMERA, float(k + 1), (255, 190), cmd)
            for v in m.vehicles:
                v._drain_resolved()
                with contextlib.suppress(BlockingIOError):  # the thread's wake-ups: not running
                    v._wake_r.recv(4096)
        assert m.world.step == 300 and len(m.world.records) == window
        for v in m.vehicles:
            for table in (v._captures, v._booked, v._images):
                assert 0 < len(table) <= window + 64 + 1
            assert max(v._captures) == 299 and min(v._captures) >= 299 - window - 64
            assert v._request_detection(CAMERA_COMPONENT, 3, (255, 190)) == DENIED
            assert v._request_detection(CAMERA_COMPONENT, 299, (255, 190)) != DENIED
    finally:
        m.stop()


def test_deadline_counts_missing_mav_as_camera_without_observation():
    now = [0.0]
    world = World(MODEL, 2, 3, step_timeout=1.0, clock=lambda: now[0])
    r = world.act(1, 1, 0)
    assert r.record is None and world.tick() is None
    now[0] = 1.0
    rec = world.tick()
    assert rec is not None and rec.reason == "deadline"
    assert rec.acted == (False, True) and rec.actions == (0, 1)
    assert rec.delivered[0] is None and rec.delivered[1] == rec.observations[1]
    late = world.act(0, 1, 0)  # the late MAV learns it missed the step
    assert late.repeated and late.observation is None and world.step == 1


def test_a_stall_of_the_mock_is_not_a_missing_mav():
    """The mock's world counts its step deadline on a clock that skips the process's own
    stalls (SitlMission's StallClock): MAV 0 has acted, the process stalls for 2.5× the step
    timeout (1 s), the world ticks before MAV 1's act (waiting in its socket) is read: the step
    waits for it. A MAV that stays away is still counted absent after the timeout."""
    from sitl_mock.mission import SitlMission
    from tests.runtime_harness import hold_the_interpreter

    m = SitlMission(MODEL, seed=2, step_timeout=1.0).start()
    try:
        m.world.act(0, 1, 0)
        hold_the_interpreter(2.5)
        assert m.world.tick() is None and m.world.step == 0, "the stall was taken for MAV 1's"
        rec = m.world.act(1, 0, 0).record
        assert rec is not None and rec.reason == "all" and rec.acted == (True, True)
        t0 = time.monotonic()
        m.world.act(0, 1, 1)
        rec = m.world.wait(1, 10.0)
        assert rec is not None and rec.reason == "deadline" and rec.acted == (True, False)
        assert time.monotonic() - t0 >= 1.0
    finally:
        m.stop()


def test_a_step_resolved_by_the_deadline_inside_a_late_act_is_notified():
    """MAV 1 acts after step 0's deadline: the act resolves the step (MAV 1 absent) and the
    listeners hear of it — MAV 0's vehicle sends its detection from that notice (before the
    fix only a tick told them, so a vehicle whose MAV acted in time never sent it)."""
    now = [0.0]
    world = World(MODEL, 2, 3, step_timeout=1.0, clock=lambda: now[0])
    heard = []
    world.add_listener(heard.append)
    world.act(0, 1, 0)
    now[0] = 1.5
    late = world.act(1, 0, 0)
    assert late.repeated and late.observation is None and late.record is not None
    assert [r.step for r in heard] == [0] and heard[0].acted == (True, False)
    assert heard[0].delivered[0] is not None


def test_act_is_idempotent_and_checked():
    world = World(MODEL, 2, 0, step_timeout=None, n_steps=1)
    assert not world.act(0, 1, 0).repeated
    assert world.act(0, 1, 0).repeated
    with pytest.raises(WorldError, match="already took action 1"):
        world.act(0, 0, 0)
    with pytest.raises(WorldError, match="world is at step 0"):
        world.act(1, 0, 1)
    rec = world.act(1, 1, 0).record
    assert rec is not None and rec.joint_action == 3 and world.done
    assert world.act(1, 1, 0).observation == rec.observations[1]
    with pytest.raises(WorldError, match="mission is over"):
        world.act(0, 0, 1)
    with pytest.raises(WorldError, match="out of range"):
        World(MODEL, 2, 0).act(2, 0, 0)


@pytest.mark.parametrize("joint", [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_observation_statistics_match_the_domain_model(joint):
    """Chi-square of (s', z1, z2) counts against n(s')·O[a, s', z], fixed seed, α = 1e-4."""
    n = 6000
    world = World(MODEL, 2, 1000 + 7 * MODEL.joint_action(joint), step_timeout=None)
    counts = np.zeros((MODEL.n_states, MODEL.n_joint_observations))
    for _ in range(n):
        rec = world.run_joint(joint)
        counts[rec.next_state, MODEL.joint_observation(rec.observations)] += 1
    a = MODEL.joint_action(joint)
    expected = counts.sum(axis=1, keepdims=True) * MODEL.O[a]
    big = expected >= 5.0
    obs_cells, exp_cells = list(counts[big]), list(expected[big])
    obs_cells.append(counts[~big].sum())  # pool the small cells
    exp_cells.append(expected[~big].sum())
    groups = int((counts.sum(axis=1) > 0).sum())
    dof = len(obs_cells) - groups
    chi2 = float(sum((o - e) ** 2 / e for o, e in zip(obs_cells, exp_cells, strict=True) if e > 0))
    p = float(stats.chi2.sf(chi2, dof))
    assert p > 1e-4, f"joint action {joint}: chi2 {chi2:.1f} on {dof} dof, p = {p:.2e}"

"""The lockstep World: sampling reproduction, deadlines, idempotency, ground truth, statistics."""

from __future__ import annotations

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

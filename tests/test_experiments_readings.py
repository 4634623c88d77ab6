"""Table II readings (issue #19): the world's target status, what the planner plans from and
with, the horizon near the end, the score's reward term; and the figures' helpers."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from rhodec_mav.experiments.common import ExperimentSource, resolve_mission_path
from rhodec_mav.experiments.readings import (
    Reading,
    ReadingPlanner,
    planning_belief,
    world_initial_distribution,
)
from rhodec_mav.experiments.simulate import simulate_episode
from rhodec_mav.experiments.table2 import run_table2

SOURCE = ExperimentSource(str(resolve_mission_path(None)))


@pytest.fixture(scope="module")
def model():
    return SOURCE.load()[1]


def test_reading_rejects_unknown_values_and_labels_what_differs():
    with pytest.raises(ValueError, match="world_status"):
        Reading(world_status="friendly")
    with pytest.raises(ValueError, match="plan_from"):
        Reading(plan_from="nowhere")
    assert Reading().label() == "world sampled" and Reading().is_default_protocol
    r = Reading(world_status="hostile", plan_from="b0", score="state")
    assert r.label() == "world hostile, plan from b0, score R(s_t, a_t)"
    assert not r.is_default_protocol


def test_world_distribution_is_b0_given_the_status(model):
    assert world_initial_distribution(model, "sampled") is None
    for status in ("hostile", "neutral"):
        w = world_initial_distribution(model, status)
        names = model.state_names
        assert w.sum() == pytest.approx(1.0)
        for s, name in enumerate(names):
            assert (w[s] > 0) == name.endswith(status)
        np.testing.assert_allclose(w[w > 0], 0.25)  # location stays uniform


def test_planning_beliefs_keep_the_marginals_they_promise(model):
    rng = np.random.default_rng(3)
    b = rng.random(model.n_states)
    b /= b.sum()
    L = model.n_states // 2
    np.testing.assert_array_equal(planning_belief(model, "shared", b), b)
    np.testing.assert_allclose(planning_belief(model, "b0", b), model.b0)
    loc = planning_belief(model, "location", b).reshape(2, L)
    np.testing.assert_allclose(loc.sum(axis=0), b.reshape(2, L).sum(axis=0))
    np.testing.assert_allclose(loc.sum(axis=1), [0.5, 0.5])
    st = planning_belief(model, "status", b).reshape(2, L)
    np.testing.assert_allclose(st.sum(axis=1), b.reshape(2, L).sum(axis=1))
    np.testing.assert_allclose(st / st.sum(axis=1, keepdims=True), 0.25)


def test_hostile_world_keeps_the_planner_b0_and_is_recorded(tmp_path):
    from rhodec_mav.experiments.report import write_table2_outputs

    r = run_table2(SOURCE, episodes=4, steps=20, seed=1, workers=1, periods=(3,),
                   reading=Reading(world_status="hostile"))
    assert r.world_status == "hostile"
    assert all(e.status == "hostile" for eps in r.episodes_by_row.values() for e in eps)
    s = run_table2(SOURCE, episodes=4, steps=20, seed=1, workers=1, periods=(3,),
                   reading=Reading(world_status="neutral"))
    assert all(e.status == "neutral" for eps in s.episodes_by_row.values() for e in eps)
    # over 20 steps a neutral target costs less (it moves less, the sensors see it better)
    for row in ("cameras_only", "random"):
        assert s.returns(row).mean() > r.returns(row).mean()
    write_table2_outputs(r, tmp_path)
    data = json.loads((tmp_path / "table2.json").read_text())
    assert data["world_status"] == "hostile" and data["reading"]["plan_from"] == "shared"
    rows = list(csv.DictReader((tmp_path / "table2_summary.csv").open()))
    assert {x["world_status"] for x in rows} == {"hostile"}
    eps = list(csv.DictReader((tmp_path / "table2_episodes.csv").open()))
    assert {x["world_status"] for x in eps} == {"hostile"} and {x["status"] for x in eps} == {
        "hostile"}


def test_score_state_replaces_only_the_reward_term():
    a = run_table2(SOURCE, episodes=3, steps=8, seed=2, workers=1, periods=(2,),
                   reading=Reading(world_status="hostile"))
    b = run_table2(SOURCE, episodes=3, steps=8, seed=2, workers=1, periods=(2,),
                   reading=Reading(world_status="hostile", score="state"))
    for row, eps in a.episodes_by_row.items():
        for x, y in zip(eps, b.episodes_by_row[row], strict=True):
            assert x.total == pytest.approx(x.expected_reward_sum - x.uncertainty_sum)
            assert y.total == pytest.approx(y.state_reward_sum - y.uncertainty_sum)
            assert y.state_reward_sum == pytest.approx(x.state_reward_sum)


def test_plan_from_b0_with_c1_repeats_one_joint_action(model):
    from rhodec_mav.planners import MAAStar

    ctrl = ReadingPlanner(MAAStar, 3, 1, Reading(plan_from="b0"), steps=9)
    ep = simulate_episode(model, ctrl, 5, 9)
    assert len(set(ep.joint_actions.tolist())) == 1
    assert len({round(p.value, 9) for p in ep.plans}) == 1  # the same problem every time
    shared = simulate_episode(model, ReadingPlanner(MAAStar, 3, 1, Reading(), steps=9), 5, 9)
    assert len({round(p.value, 9) for p in shared.plans}) > 1


def test_shrinking_horizon_stops_at_the_last_decision(model):
    from rhodec_mav.planners import MAAStar

    for mode, last in (("constant", 3), ("shrinking", 1)):
        ctrl = ReadingPlanner(MAAStar, 3, 2, Reading(horizon_mode=mode), steps=7)
        ep = simulate_episode(model, ctrl, 0, 7)
        assert [p.start_step for p in ep.plans] == [0, 2, 4, 6]
        assert ep.plans[-1].stats["horizon"] == last
        assert ep.plans[0].stats["horizon"] == 3


def test_plan_objective_changes_planning_not_scoring():
    r = run_table2(SOURCE, episodes=1, steps=4, seed=0, workers=1, periods=(3,),
                   reading=Reading(plan_objective="each_step_and_final"))
    assert r.objective == "paper"
    e = r.episodes_by_row["optimal_c3"][0]
    assert e.total == pytest.approx(e.expected_reward_sum - e.uncertainty_sum)


def test_cli_world_status_option(tmp_path, capsys):
    from rhodec_mav.cli.experiment import main

    assert main(["table2", "--world-status", "hostile", "--episodes", "2", "--steps", "3",
                 "--periods", "3", "--workers", "1", "--quiet", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "table2.json").read_text())
    assert data["world_status"] == "hostile"
    with pytest.raises(SystemExit) as exc:
        main(["table2", "--world-status", "friendly"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


# ---- figures ----------------------------------------------------------------------------
def test_fig2_overlapping_lines_are_found_and_labelled(tmp_path):
    from rhodec_mav.experiments.fig2 import run_fig2
    from rhodec_mav.experiments.report import overlapping_lines, plot_fig2

    r = run_fig2(SOURCE, p_values=[0.0, 0.5, 1.0], workers=1)
    ov = overlapping_lines(r)
    assert ov == {"fixed_roles_rc": "fixed_roles_cr", "turn_taking_rc": "turn_taking_cr"}
    assert overlapping_lines(r, tol=-1.0) == {}
    assert plot_fig2(r, tmp_path / "f.png").stat().st_size > 0


def test_sector_entropy_band_only_from_ten_seeds():
    from rhodec_mav.experiments.sectors import MIN_SEEDS_FOR_CI, entropy_band

    rng = np.random.default_rng(0)
    assert entropy_band(rng.normal(size=(MIN_SEEDS_FOR_CI - 1, 5))) is None
    H = rng.normal(size=(MIN_SEEDS_FOR_CI, 5))
    half = entropy_band(H)
    assert half is not None and half.shape == (5,)
    np.testing.assert_allclose(half, 2.262157 * H.std(axis=0, ddof=1) / np.sqrt(10), rtol=1e-6)


def test_sectors_do_not_depend_on_the_number_of_workers(tmp_path):
    from rhodec_mav.domains.sector_tracking import SectorTrackingParams
    from rhodec_mav.experiments.report import write_sectors_outputs
    from rhodec_mav.experiments.sectors import run_sectors

    P = SectorTrackingParams()
    kw = dict(seeds=range(2), steps=3, policies=("rho", "sweep", "random", "all_data"))
    a = run_sectors(P, workers=1, **kw)
    b = run_sectors(P, workers=2, **kw)
    for p in kw["policies"]:
        for x, y in zip(a.episodes[p], b.episodes[p], strict=True):
            np.testing.assert_array_equal(x.entropy, y.entropy)
            np.testing.assert_array_equal(x.actions, y.actions)
    assert [e.seed for e in b.episodes["rho"]] == [0, 1]
    assert all(p.stat().st_size > 0 for p in write_sectors_outputs(b, tmp_path))


def test_a_reading_does_not_depend_on_the_number_of_workers():
    reading = Reading(world_status="hostile", plan_from="status", score="state")
    a = run_table2(SOURCE, episodes=2, steps=5, seed=7, workers=1, reading=reading)
    b = run_table2(SOURCE, episodes=2, steps=5, seed=7, workers=2, reading=reading)
    for row, eps in a.episodes_by_row.items():
        assert [e.total for e in eps] == [e.total for e in b.episodes_by_row[row]]

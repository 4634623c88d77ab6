"""Issue #4: the simulator, the Fig. 2 sweep, Table II and the experiment CLI."""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from rhodec_mav import sampling
from rhodec_mav.belief import filter_history
from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.experiments.common import ExperimentSource, resolve_mission_path
from rhodec_mav.experiments.fig2 import FIG2_POLICIES, default_p_values, format_fig2, run_fig2
from rhodec_mav.experiments.parallel import Progress
from rhodec_mav.experiments.simulate import (
    PeriodicPlanner,
    RandomTeamController,
    TeamController,
    episode_seed,
    heuristic_controller,
    simulate_episode,
)
from rhodec_mav.experiments.table2 import (
    HEURISTIC_ROWS,
    PAPER_TABLE_II,
    format_table2,
    run_table2,
)
from rhodec_mav.model import Objective
from rhodec_mav.planners import MAAStar, solve
from rhodec_mav.planners.baselines import HEURISTIC_POLICIES, heuristic_policy
from rhodec_mav.policy import evaluate

#: one pytest-xdist unit, so that its module fixtures (Fig. 2, a small Table II) are built once
pytestmark = pytest.mark.xdist_group("test_experiments")

MISSION = resolve_mission_path(None)
SOURCE = ExperimentSource(str(MISSION))


@pytest.fixture(scope="module")
def model():
    return mav_tracking_model()


# ---- sampling.action_stream -------------------------------------------------------------
def test_action_streams_are_seeded_and_apart_from_the_world_streams():
    a = sampling.action_stream(7, 3, 0).random(4)
    assert np.array_equal(a, sampling.action_stream(7, 3, 0).random(4))
    others = [
        sampling.stream(7, 3, 0), sampling.stream(7, 3, sampling.WORLD),
        sampling.action_stream(7, 3, 1), sampling.action_stream(7, 4, 0),
        sampling.action_stream(8, 3, 0),
    ]
    for rng in others:
        assert not np.array_equal(a, rng.random(4))


# ---- the simulator ----------------------------------------------------------------------
class Recorder(TeamController):
    """Cameras/radar by a fixed rule; records exactly what each agent was shown."""

    name = "recorder"

    def __init__(self, period: int) -> None:
        self.period = period
        self.seen: list[tuple[int, int, tuple[int, ...]]] = []
        self.shared: list[tuple[int, np.ndarray]] = []

    def communicate(self, step, belief):
        self.shared.append((step, belief))
        return None

    def action(self, agent, step, own_observations):
        self.seen.append((agent, step, tuple(own_observations)))
        return (step + agent + sum(own_observations)) % 2


def test_episode_record_is_consistent_with_the_filter_and_the_sampler(model):
    ctrl = Recorder(period=3)
    ep = simulate_episode(model, ctrl, seed=11, steps=10)
    T = ep.steps
    # The world is exactly the shared sampler's draws given the recorded actions.
    assert ep.states[0] == sampling.initial_state(model, 11)
    for t in range(T):
        a = int(ep.joint_actions[t])
        assert a == model.joint_action(ep.actions[t])
        assert ep.states[t + 1] == sampling.next_state(model, int(ep.states[t]), a, 11, t + 1)
        zs = sampling.observations(model, int(ep.states[t + 1]), a, 11, t + 1)
        assert tuple(ep.observations[t]) == zs
    # b_t is τ(θ_t, b0) of the true joint history; ρ and g are the model's.
    joint_obs = [model.joint_observation(z) for z in ep.observations]
    for t in range(T + 1):
        b, _ = filter_history(model, model.b0, list(ep.joint_actions[:t]), joint_obs[:t])
        np.testing.assert_allclose(ep.beliefs[t], b, atol=1e-12)
    np.testing.assert_allclose(ep.rho, model.rho(ep.beliefs[:T], ep.joint_actions), atol=1e-12)
    np.testing.assert_allclose(ep.uncertainty, model.g(ep.beliefs), atol=1e-12)
    # Each agent saw only its own observations since the last communication step.
    for agent, step, seen in ctrl.seen:
        start = step - step % 3
        assert seen == tuple(int(z) for z in ep.observations[start:step, agent])
    # The controller was shown b_t at t = 0, 3, 6, 9 only.
    assert [s for s, _ in ctrl.shared] == [0, 3, 6, 9]
    for s, b in ctrl.shared:
        np.testing.assert_allclose(b, ep.beliefs[s])


def test_episode_totals_follow_the_objective(model):
    ep = simulate_episode(model, RandomTeamController(), seed=3, steps=7)
    T = ep.steps
    g = model.alpha * ep.uncertainty
    assert ep.total("paper") == pytest.approx(ep.rho.sum())
    assert ep.total("final") == pytest.approx(ep.expected_reward.sum() - g[T])
    assert ep.total("each_step_and_final") == pytest.approx(ep.rho.sum() - g[T])


def test_same_seed_same_episode_and_common_random_numbers(model):
    a = simulate_episode(model, RandomTeamController(), seed=5, steps=12)
    b = simulate_episode(model, RandomTeamController(), seed=5, steps=12)
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.observations, b.observations)
    assert np.array_equal(a.beliefs, b.beliefs)
    # T does not depend on the action in the MAV domain: every controller sees one target path.
    c = simulate_episode(model, heuristic_controller("cameras_only", model), seed=5, steps=12)
    assert np.array_equal(a.states, c.states)
    assert not np.array_equal(a.actions, c.actions)


def test_random_controller_draws_from_the_action_streams(model):
    ep = simulate_episode(model, RandomTeamController(), seed=9, steps=40)
    for t in range(ep.steps):
        for i in range(model.n_agents):
            u = sampling.action_stream(9, t, i).random()
            assert ep.actions[t, i] == int(u >= 0.5)
    assert 5 < ep.actions.sum() < 75  # both actions occur for both agents


@pytest.mark.parametrize("name", HEURISTIC_POLICIES)
def test_heuristics_are_applied_by_absolute_step(model, name):
    ep = simulate_episode(model, heuristic_controller(name, model), seed=1, steps=6)
    policy = heuristic_policy(model, name, 6)
    for t in range(6):
        hist = [ep.observations[:t, i].tolist() for i in range(model.n_agents)]
        assert tuple(ep.actions[t]) == policy.actions(hist)
    if name.startswith("turn_taking"):
        assert not np.array_equal(ep.actions[0], ep.actions[1])
        assert np.array_equal(ep.actions[0], ep.actions[2])


@pytest.mark.parametrize("period", [1, 2, 3])
def test_periodic_planner_applies_the_optimal_policy_of_each_period(model, period):
    ctrl = PeriodicPlanner(MAAStar, horizon=3, period=period)
    ep = simulate_episode(model, ctrl, seed=21, steps=7)
    starts = list(range(0, 7, period))
    assert [p.start_step for p in ep.plans] == starts
    for k in starts:
        sol = solve(MAAStar(), model, 3, b0=ep.beliefs[k])
        plan = ep.plans[starts.index(k)]
        assert plan.value == pytest.approx(sol.value, abs=1e-12)
        for t in range(k, min(k + period, 7)):
            hist = [ep.observations[k:t, i].tolist() for i in range(model.n_agents)]
            assert tuple(ep.actions[t]) == sol.policy.actions(hist)


def test_periodic_planner_rejects_a_period_longer_than_the_horizon():
    with pytest.raises(ValueError, match="1 ≤ c ≤ h"):
        PeriodicPlanner(MAAStar, horizon=2, period=3)


def test_mean_episode_total_matches_the_exact_policy_value(model):
    """Monte Carlo over h-step episodes: E[Σ ρ(b_t, a_t)] is the exact value V(π) (Eq. 4)."""
    n = 1500
    for name in ("turn_taking_cr", "cameras_only"):
        exact = evaluate(model, heuristic_policy(model, name, 3))
        totals = [
            simulate_episode(model, heuristic_controller(name, model), seed=s, steps=3).total()
            for s in range(n)
        ]
        se = np.std(totals, ddof=1) / np.sqrt(n)
        assert abs(np.mean(totals) - exact) < 4 * se, (name, np.mean(totals), exact, se)


def test_mean_of_one_period_episodes_matches_the_optimal_value(model, monkeypatch):
    n = 600
    sol = solve(MAAStar(), model, 3)
    # every episode plans its one period from b0: the same exact solve, so it is done once
    # (the episodes then differ only in their world seeds, as before)
    solved: list[np.ndarray] = []

    def same_solve(planner, m, h, b0=None):
        assert m is model and h == 3 and isinstance(planner, MAAStar)
        assert np.array_equal(b0, model.b0)
        solved.append(b0)
        return sol

    monkeypatch.setattr("rhodec_mav.planners.solve", same_solve)
    totals = [
        simulate_episode(model, PeriodicPlanner(MAAStar, 3, 3), seed=s, steps=3).total()
        for s in range(n)
    ]
    assert len(solved) == n
    se = np.std(totals, ddof=1) / np.sqrt(n)
    assert abs(np.mean(totals) - sol.value) < 4 * se
    assert sol.value == pytest.approx(-7.159871, abs=1e-6)  # design.md §3 check value


def test_episode_seeds_are_distinct_and_reproducible():
    seeds = [episode_seed(0, e) for e in range(200)]
    assert len(set(seeds)) == 200 and seeds == [episode_seed(0, e) for e in range(200)]
    assert not set(seeds) & {episode_seed(1, e) for e in range(200)}


# ---- Fig. 2 -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fig2():
    return run_fig2(SOURCE, horizon=3, workers=1)


def test_fig2_optimal_is_never_below_any_heuristic(fig2):
    assert len(fig2.p_values) == 21
    np.testing.assert_allclose(fig2.p_values, np.arange(21) * 0.05, atol=1e-12)
    for k in FIG2_POLICIES[1:]:
        assert np.all(fig2.values["optimal"] >= fig2.values[k] - 1e-9), k
    assert np.all(fig2.values["optimal_upper_bound"] >= fig2.values["optimal"] - 1e-9)
    j = int(np.argmin(np.abs(fig2.p_values - 0.5)))
    assert fig2.values["optimal"][j] == pytest.approx(-7.159871, abs=1e-6)


def test_fig2_cameras_only_is_near_optimal_for_a_hostile_target(fig2):
    v, p = fig2.values, fig2.p_values
    others = ("fixed_roles_cr", "fixed_roles_rc", "turn_taking_cr", "turn_taking_rc")
    hostile = p <= 0.05
    assert np.all(v["optimal"][hostile] - v["cameras_only"][hostile] < 0.01)
    for k in others:  # ... and the best heuristic there, by a clear margin
        assert np.all(v["cameras_only"][hostile] > v[k][hostile] + 0.5)
    # The paper: cameras only is much worse when the target is likely neutral, where the
    # other four heuristics are about equal and close to optimal.
    neutral = p >= 0.8
    for k in others:
        assert np.all(v[k][neutral] > v["cameras_only"][neutral] + 0.3)
        assert np.all(v["optimal"][neutral] - v[k][neutral] < 0.2)
    spread = np.ptp(np.vstack([v[k] for k in others]), axis=0)
    assert np.all(spread < 0.05)
    # None of the heuristics is near-optimal everywhere.
    for k in FIG2_POLICIES[1:]:
        assert np.max(v["optimal"] - v[k]) > 0.1


def test_fig2_table_and_files(fig2, tmp_path):
    from rhodec_mav.experiments.report import write_fig2_outputs

    text = format_fig2(fig2)
    assert "P(neutral)" in text and len(text.splitlines()) == 3 + 21
    csv_path, png = write_fig2_outputs(fig2, tmp_path)
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) == 21 and set(FIG2_POLICIES) <= set(rows[0])
    assert float(rows[0]["cameras_only"]) == pytest.approx(fig2.values["cameras_only"][0])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_default_p_values():
    assert len(default_p_values(0.25)) == 5
    with pytest.raises(ValueError):
        default_p_values(0.3)


# ---- Table II ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def table2_small():
    return run_table2(SOURCE, episodes=8, steps=51, seed=0, workers=2)


def test_table2_rows_and_common_random_numbers(table2_small):
    r = table2_small
    assert set(r.episodes_by_row) == {"optimal_c1", "optimal_c2", "optimal_c3",
                                      *HEURISTIC_ROWS, "random"}
    seeds = {row: [e.seed for e in eps] for row, eps in r.episodes_by_row.items()}
    assert all(s == seeds["random"] for s in seeds.values())
    status = {row: [e.status for e in eps] for row, eps in r.episodes_by_row.items()}
    assert all(s == status["random"] for s in status.values())
    assert r.returns("fixed_roles").size == 16
    solves = {row: sum(e.solves for e in r.episodes_by_row[row]) for row in r.episodes_by_row}
    assert solves["optimal_c1"] == 8 * 51 and solves["optimal_c2"] == 8 * 26
    assert solves["optimal_c3"] == 8 * 17 and solves["cameras_only"] == 0
    assert all(e.radar_uses == 0 for e in r.episodes_by_row["cameras_only"])


def test_table2_optimal_rows_not_worse_than_heuristics_beyond_ci(table2_small):
    r = table2_small
    for c in (1, 2, 3):
        opt = r.summary(f"optimal_c{c}")
        for row in ("cameras_only", "fixed_roles", "turn_taking", "random", *HEURISTIC_ROWS):
            other = r.summary(row)
            assert opt.mean + opt.ci95 >= other.mean - other.ci95, (c, row)
    # With every decision's information inside the horizon (c ≤ 2), optimal beats every
    # heuristic episode by episode on average (paired over the common seeds).
    for c in (1, 2):
        for row in (*HEURISTIC_ROWS, "random"):
            assert r.paired_difference(f"optimal_c{c}", row).mean > 0, (c, row)


def test_table2_does_not_depend_on_the_number_of_workers():
    a = run_table2(SOURCE, episodes=3, steps=7, seed=4, workers=1)
    b = run_table2(SOURCE, episodes=3, steps=7, seed=4, workers=2)
    for row, eps in a.episodes_by_row.items():
        assert [e.total for e in eps] == [e.total for e in b.episodes_by_row[row]]
        assert [e.seed for e in eps] == [e.seed for e in b.episodes_by_row[row]]


def test_table2_format_and_files(table2_small, tmp_path):
    from rhodec_mav.experiments.report import write_table2_outputs

    text = format_table2(table2_small)
    for label in ("Optimal h=3, c=1", "Cameras only", "Fixed roles (pooled)", "Random"):
        assert label in text
    assert "-89.9 ± 1.2" in text and "wall clock" in text
    paths = write_table2_outputs(table2_small, tmp_path)
    data = json.loads((tmp_path / "table2.json").read_text())
    assert data["objective"] == "paper" and data["episodes"] == 8
    assert data["summary"]["turn_taking"]["n"] == 16
    assert data["summary"]["random"]["paper"] == list(PAPER_TABLE_II["random"])
    got = [e["total"] for e in data["episodes_by_row"]["optimal_c1"]]
    assert got == [e.total for e in table2_small.episodes_by_row["optimal_c1"]]
    rows = list(csv.DictReader((tmp_path / "table2_episodes.csv").open()))
    assert len(rows) == 8 * 9
    assert all(p.exists() and p.stat().st_size > 0 for p in paths)


def test_objective_switch_changes_planning_and_scoring():
    src = ExperimentSource(str(MISSION), "each_step_and_final")
    _, m = src.load()
    assert m.objective is Objective.EACH_STEP_AND_FINAL
    r = run_table2(src, periods=(3,), episodes=1, steps=4, seed=0, workers=1)
    assert r.objective == "each_step_and_final"
    e = r.episodes_by_row["optimal_c3"][0]
    assert e.total == pytest.approx(e.expected_reward_sum - e.uncertainty_sum - e.final_uncertainty)


# ---- CLI and progress -------------------------------------------------------------------
def _parse(argv):
    from rhodec_mav.cli.experiment import register

    parser = argparse.ArgumentParser(prog="rhodec-gcs")
    register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_cli_defaults_and_help():
    args = _parse(["experiment", "table2"])
    assert (args.episodes, args.steps, args.seed, args.periods) == (50, None, None, (1, 2, 3))
    assert args.workers is None and not args.quiet and args.objective is None
    args = _parse(["experiment", "fig2", "--horizon", "2", "--objective", "final"])
    assert (args.horizon, args.objective, args.step) == (2, "final", 0.05)
    with pytest.raises(SystemExit):
        _parse(["experiment", "table2", "--objective", "nonsense"])


def test_cli_table2_and_fig2_write_their_files(tmp_path, capsys):
    args = _parse(["experiment", "table2", "--episodes", "2", "--steps", "4", "--periods", "1,3",
                   "--workers", "1", "--out", str(tmp_path / "t2"), "--seed", "3"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "Optimal h=3, c=3" in out and "Optimal h=3, c=2" not in out
    data = json.loads((tmp_path / "t2" / "table2.json").read_text())
    assert data["seed"] == 3 and data["steps"] == 4 and data["communication_periods"] == [1, 3]
    args = _parse(["experiment", "fig2", "--step", "0.5", "--quiet", "--workers", "1",
                   "--out", str(tmp_path / "f2")])
    assert args.func(args) == 0
    assert capsys.readouterr().out == ""
    assert len(list(csv.DictReader((tmp_path / "f2" / "fig2.csv").open()))) == 3
    bad = _parse(["experiment", "table2", "--periods", "4"])
    with pytest.raises(SystemExit, match="exceed the horizon"):
        bad.func(bad)


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_rewrites_one_line_on_a_terminal():
    tty = _Tty()
    bar = Progress("table2", 4, stream=tty)
    for _ in range(4):
        bar.advance()
    bar.close()
    text = tty.getvalue()
    assert text.startswith("\rtable2") and text.endswith("\n") and text.count("\n") == 1
    assert "100.0%" in text
    quiet = _Tty()
    bar = Progress("table2", 4, stream=quiet, enabled=False)
    bar.advance()
    bar.close()
    assert quiet.getvalue() == ""


def test_mission_file_is_the_default_source():
    assert Path(MISSION).name == "two_mav_tracking.toml" and Path(MISSION).exists()

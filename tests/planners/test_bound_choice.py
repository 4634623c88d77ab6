"""``heuristic="auto"`` by predicted cost (planners/bound_choice.py): the cheap MDP-bound
search first where the exact bound is predicted costly, escalation where it stalls; the
values stay the published optima either way."""

from __future__ import annotations

import numpy as np
import pytest

from rhodec_mav.domains.benchmarks import benchmark_model, benchmark_values
from rhodec_mav.planners import MAAStar, bound_choice, solve
from rhodec_mav.planners.bound_choice import (
    QBG_MAX_ROOT_FLOATS,
    predicted_bound_floats,
    qbg_root_floats,
)
from rhodec_mav.planners.bounds import count_backups


def _mpomdp_when_auto(self: MAAStar, horizon: int, n_agents: int) -> str:
    return "mpomdp" if self.heuristic == "auto" else self.heuristic


PUBLISHED = {(r.problem, r.horizon): r.value for r in benchmark_values() if r.discount == 1}


def test_prediction_is_backups_times_update_size() -> None:
    m = benchmark_model("dectiger")
    n, floats = predicted_bound_floats(m, m.b0, 4, 1 << 20)
    A, Z = m.n_joint_actions, m.n_joint_observations
    assert n <= count_backups(m, m.b0, 4, 1 << 20) == 1 + A * Z + (A * Z) ** 2  # nominal
    assert 1 <= n and floats == n * A * Z * m.n_states * (A + 1)


def test_cheap_bound_is_not_used_where_the_exact_one_is_cheap() -> None:
    m = benchmark_model("dectiger")
    sol = solve(MAAStar(), m, 4)
    assert sol.stats["bound_choice"] == "exact"
    assert sol.value == pytest.approx(PUBLISHED[("dectiger", 4)], abs=1e-6)


@pytest.mark.parametrize(
    ("problem", "horizon"), [("dectiger", 3), ("dectiger", 4), ("recycling", 3),
                             ("broadcastChannel", 4)]
)
def test_cheap_first_finishes_optimal(problem: str, horizon: int,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bound_choice, "CHEAP_FIRST_FLOATS", 0)  # every bound "costly"
    monkeypatch.setattr(MAAStar, "heuristic_for", _mpomdp_when_auto)
    monkeypatch.setattr(bound_choice, "CHEAP_MIN_SECONDS", 60.0)
    sol = solve(MAAStar(), benchmark_model(problem, discount=1.0), horizon)
    assert sol.stats["bound_choice"] == "cheap" and sol.stats["heuristic"] == "mdp"
    assert sol.value == pytest.approx(PUBLISHED[(problem, horizon)], abs=1e-6)
    assert sol.upper_bound == pytest.approx(sol.value, abs=1e-9)


@pytest.mark.parametrize(("problem", "horizon"), [("dectiger", 4), ("GridSmall", 3)])
def test_a_stalled_cheap_search_escalates_and_stays_optimal(
    problem: str, horizon: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(bound_choice, "CHEAP_FIRST_FLOATS", 0)
    monkeypatch.setattr(MAAStar, "heuristic_for", _mpomdp_when_auto)
    monkeypatch.setattr(bound_choice, "CHEAP_MIN_SECONDS", 1e-4)
    monkeypatch.setattr(bound_choice, "SECONDS_PER_FLOAT", 1e-15)  # no time for the cheap one
    sol = solve(MAAStar(), benchmark_model(problem, discount=1.0), horizon)
    assert sol.stats["bound_choice"] == "cheap, then exact"
    assert sol.stats["heuristic"] != "mdp" and sol.stats["stopped"] == "optimal"
    assert sol.value == pytest.approx(PUBLISHED[(problem, horizon)], abs=1e-6)


def test_belief_dependent_rewards_keep_the_exact_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    from rhodec_mav.domains.mav_tracking import mav_tracking_model

    monkeypatch.setattr(bound_choice, "CHEAP_FIRST_FLOATS", 0)
    m = mav_tracking_model(topology="ring")
    sol = solve(MAAStar(), m, 2)
    assert sol.stats.get("bound_choice", "exact") == "exact"
    assert np.isfinite(sol.value)


def test_qbg_root_games_are_cheap_on_every_published_problem() -> None:
    """The Q_BG switch to mpomdp never fires on the published points (values and bounds
    there as before); it does on a first agent with 5 actions and 9 observations."""
    for problem in ("dectiger", "broadcastChannel", "recycling", "GridSmall", "2generals"):
        assert qbg_root_floats(benchmark_model(problem)) < 1e6 < QBG_MAX_ROOT_FLOATS
    from tests.conftest import random_model

    wide = random_model(np.random.default_rng(7), n_agents=2, n_states=3, n_actions=5, n_obs=9)
    assert qbg_root_floats(wide) == 25 * 5**9 * 81 * 25 > QBG_MAX_ROOT_FLOATS


def test_count_stops_at_the_memory_cap(monkeypatch: pytest.MonkeyPatch) -> None:
    """count_backups keeps one level's posteriors (|S| floats each): past COUNT_MAX_FLOATS
    it answers limit + 1 ("more than the limit") instead of growing (7 GB for 2025 states at
    h = 6 before the cap)."""
    from rhodec_mav.planners import belief_count

    m = benchmark_model("GridSmall")
    # distinct beliefs, counted: equal beliefs share a key rounded at 2^-44, so the last
    # digits follow the machine's float rounding (69 261 on one CPU, 69 266 on another)
    assert 69_000 < count_backups(m, m.b0, 6, 1 << 18) < 69_500
    monkeypatch.setattr(belief_count, "COUNT_MAX_FLOATS", 16 * 100)  # 100 beliefs
    assert count_backups(m, m.b0, 6, 1 << 18) == (1 << 18) + 1

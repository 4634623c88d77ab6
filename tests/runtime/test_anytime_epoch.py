"""Issue #14, item 3: a solve cut by the deadline gives the agents the search's best policy so
far with its bound — or the last epoch's policy, valued exactly on this epoch's model, when
that is better — never the fixed fallback rule (which is for a missing policy only)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rhodec_mav.mission import load_mission
from rhodec_mav.planners import solve
from rhodec_mav.policy import JointPolicy, LocalPolicy, constant_policy, evaluate
from rhodec_mav.runtime.epoch_planning import best_so_far, solve_epoch
from rhodec_mav.runtime.providers import make_provider
from rhodec_mav.runtime.settings import runtime_settings
from tests.runtime.test_ground_station import MISSION
from tests.runtime_harness import fly_in_process


def settings_with_deadline(deadline):
    s = runtime_settings(load_mission(MISSION), step_period=1.0)
    return dataclasses.replace(s, solve_deadline=deadline)


def test_a_cut_solve_answers_the_previous_epochs_policy_when_it_is_better():
    settings = settings_with_deadline(1e-9)  # every solve is stopped before a complete policy
    provider = make_provider(settings)
    model = provider.model(1)
    b = np.asarray(model.b0, dtype=float)
    h = settings.mission.horizon
    optimal = solve(settings.mission.planner(), model, h, b)
    cut, err = solve_epoch(settings, provider, 1, b)
    assert err is None and cut.stats["stopped"] == "deadline"
    assert cut.stats.get("fallback") == "constant joint action"  # no previous: the search's own
    sol, err = solve_epoch(settings, provider, 1, b, previous=optimal.policy)
    assert err is None and sol.planner == cut.planner  # the planner's answer, not "fallback"
    assert sol.stats["anytime"] == "previous epoch's policy"
    assert sol.policy.to_dict() == optimal.policy.to_dict()
    assert sol.value == pytest.approx(float(evaluate(model, optimal.policy, b)), abs=1e-12)
    assert sol.value > cut.value and sol.stats["search_value"] == cut.value
    assert sol.upper_bound >= sol.value and sol.upper_bound >= optimal.value - 1e-9


def test_the_previous_policy_is_ignored_unless_the_solve_was_cut_and_it_is_better():
    settings = settings_with_deadline(None)
    provider = make_provider(settings)
    model = provider.model(1)
    b = np.asarray(model.b0, dtype=float)
    worse = constant_policy(model, 6, (0, 0))
    exact, _ = solve_epoch(settings, provider, 1, b)
    with_prev, _ = solve_epoch(settings, provider, 1, b, previous=worse)
    assert with_prev.optimal and with_prev.policy.to_dict() == exact.policy.to_dict()
    # a stopped solve that is better than the previous policy keeps its own answer
    assert best_so_far(model, exact, worse, b) is exact
    # a policy of another shape (too short) keeps the search's answer
    assert best_so_far(model, exact, constant_policy(model, 1, (0, 0)), b) is exact


def test_end_to_end_cut_solves_reach_the_agents_as_planned_policies(tmp_path):
    """Ground station + two agents in process (memory transport, the SITL world driven
    directly): every solve after epoch 0 is cut by a 10⁻⁹ s deadline, yet every step runs on
    a planned policy — the ground station publishes the search's anytime answer (the better of
    its constant joint action and the last epoch's policy) with its bound, never the mission's
    fallback rule."""

    from rhodec_mav.runtime.agent import Agent
    from rhodec_mav.runtime.ground_station import GroundStation
    from rhodec_mav.runtime.mission_log import MissionLog, read_log
    from rhodec_mav.runtime.transport import MemoryBus
    from sitl_mock.world import World
    from tests.runtime.test_ground_station import NEVER, WorldPayload

    s = runtime_settings(load_mission(MISSION), c=3, steps=12, seed=0, step_period=0.0,
                         policy_timeout=NEVER, history_timeout=NEVER, exact=True)
    s = dataclasses.replace(s, solve_deadline=1e-9)
    world = World(s.model, seed=s.seed, step_timeout=NEVER, n_steps=s.steps)
    bus = MemoryBus()
    log = MissionLog(tmp_path / "log.jsonl")
    gs = GroundStation(s, bus.transport(), log)
    gs.start()
    agents = [Agent(s, i + 1, bus.transport(), WorldPayload(world, i), out=None)
              for i in range(2)]
    summary = fly_in_process(gs, agents, log, 60)
    assert summary is not None and summary["steps"] == 12
    assert summary["policy_steps"] == 12
    records, problems = read_log(tmp_path / "log.jsonl")
    assert not problems
    policies = [r for r in records if r["kind"] == "policy"]
    assert [r["epoch"] for r in policies] == [0, 1, 2, 3]
    assert not any(r["kind"] == "solve_error" for r in records)
    h = s.mission.horizon
    for prev, r in zip(policies, policies[1:], strict=False):
        assert r["stats"]["stopped"] == "deadline"
        assert r["upper_bound"] >= r["value"]
        # the better of the search's answer and the last epoch's policy (valued on this belief)
        last = JointPolicy.from_dict(prev["policy"])
        head = JointPolicy(tuple(LocalPolicy(lp.rules[:h], lp.n_observations)
                                 for lp in last.local))
        v_prev = float(evaluate(s.model, head, np.asarray(r["belief"])))
        assert r["value"] >= v_prev - 1e-12
        if "anytime" in r["stats"]:
            assert r["value"] == pytest.approx(v_prev) and r["value"] > r["stats"]["search_value"]

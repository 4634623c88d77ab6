"""8 MAVs on 8 locations, h = 3, c = 3, ``planner = "auto"`` through the ground station's own
code path (in-process: memory bus, the SITL world driven directly; issue #18 point 3): the
factored model (|Z| = 8^8: no joint tensor exists), epochs planned by JESP's anytime answer,
continuation stages from the predicted belief by history classes, a lost history marginalised
exactly, the log replayed."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from rhodec_mav.mission import load_mission
from rhodec_mav.policy import JointPolicy
from rhodec_mav.runtime.agent import Agent
from rhodec_mav.runtime.ground_station import GroundStation
from rhodec_mav.runtime.joint_belief import period_belief
from rhodec_mav.runtime.mission_log import MissionLog, read_log
from rhodec_mav.runtime.settings import runtime_settings
from rhodec_mav.runtime.transport import MemoryBus
from sitl_mock.world import World
from tests.conftest import REPO
from tests.runtime.test_ground_station import NEVER, WorldPayload
from tests.runtime_harness import fly_in_process

#: one pytest-xdist unit, so that its module fixture (the 8-MAV mission) is built once
pytestmark = pytest.mark.xdist_group("test_big_team")


def fleet(path, n: int = 8, locations: int = 8, h: int = 3, c: int = 3):  # noqa: ANN001, ANN201
    """The paper's mission for n MAVs on ``locations`` locations, planner auto, written to
    ``path`` (the log names it: replay reads it) and loaded."""
    text = (REPO / "missions" / "two_mav_tracking.toml").read_text()
    pos = [0 if i % 2 == 0 else locations - 1 for i in range(n)]
    text = (text.replace("mav_positions = [0, 3]", f"mav_positions = {pos}")
            .replace("n_locations = 4", f"n_locations = {locations}"))
    text = re.sub(r'^name = "maa_star"', 'name = "auto"', text, flags=re.M)
    text = re.sub(r"^horizon = \d+", f"horizon = {h}", text, flags=re.M)
    text = re.sub(r"^communication_period = \d+", f"communication_period = {c}", text,
                  flags=re.M)
    path.write_text(text)
    return load_mission(path)


@pytest.fixture(scope="module")
def mission8(tmp_path_factory):  # noqa: ANN001, ANN201
    """The 8-MAV, 8-location mission, loaded once for the module (the model takes ~0.5 s)."""
    return fleet(tmp_path_factory.mktemp("fleet") / "fleet8.toml")


@pytest.mark.slow
def test_eight_mavs_on_eight_locations_plan_through_the_ground_station(tmp_path, mission8):
    mission = mission8
    s = runtime_settings(mission, c=3, steps=6, seed=0, step_period=0.0, policy_timeout=NEVER,
                         history_timeout=0.3, exact=True)
    assert s.model.factored and not s.model.joint_kernel_pays
    world = World(s.model, seed=s.seed, step_timeout=NEVER, n_steps=s.steps)
    bus = MemoryBus()
    lost: list[bytes] = []

    def drop(key: str, payload: bytes) -> bool:  # agent 2's history of period 0, every copy
        if key.endswith("agent/2/history") and json.loads(payload)["period"] == 0:
            lost.append(payload)
            return True
        return False

    bus.dropped = drop
    log = MissionLog(tmp_path / "log.jsonl")
    gs = GroundStation(s, bus.transport(), log)
    gs.start()
    agents = [Agent(s, i + 1, bus.transport(), WorldPayload(world, i), out=None)
              for i in range(8)]
    summary = fly_in_process(gs, agents, log, 60)
    assert summary is not None and lost
    records, problems = read_log(tmp_path / "log.jsonl")
    assert not problems
    assert not [r for r in records if r["kind"] == "solve_error"]
    plans = [r for r in records if r["kind"] == "policy"]
    assert [p["epoch"] for p in plans] == [0, 1]
    for p in plans:
        assert p["stats"]["auto"] == "approximate"
        assert p["stats"]["value_method"].startswith("monte-carlo")
        assert p["upper_bound"] >= p["value"] - 1.0  # the certified bound (MC value ± CI)
    # epoch 0 carries continuation stages planned from the predicted belief (class path)
    pol0 = JointPolicy.from_dict(plans[0]["policy"])
    assert pol0.horizon > 3 and plans[0]["stats"].get("continuation") == "planned now"
    # period 0 with agent 2 missing: the exact marginal over its histories under its policy
    period0 = next(r for r in records if r["kind"] == "period" and r["period"] == 0)
    assert period0["missing"] == [2]
    steps = [r for r in records if r["kind"] == "step" and r["step"] < 3]
    hist = [[(st["actions"][i], st["observations"][i]) for st in steps] for i in range(8)]
    hist[1] = None
    want = period_belief(s.model, np.array(period0["prior"]), list(pol0.local), hist, 3)
    np.testing.assert_allclose(period0["belief"], want.belief, atol=1e-12)
    assert abs(sum(period0["belief"]) - 1.0) < 1e-12
    from rhodec_mav.runtime.replay import verify_log

    again, checks, _ = verify_log(tmp_path / "log.jsonl")
    assert checks["matches"] and checks["summary_matches"]
    assert again["marginalised_periods"] == [[0, [2]]]


def test_eight_mav_fallback_and_anytime_paths_do_not_value_exactly(mission8):
    """The fallback policy (planner failure, a restarted station catching up) and the anytime
    path's comparison with the previous epoch value a big team by seeded Monte Carlo or not at
    all: exact valuation enumerates 8^8 joint observations per stage (11 s here)."""
    from rhodec_mav.planners.base import Solution
    from rhodec_mav.runtime.epoch_planning import best_so_far, fallback_solution

    s = runtime_settings(mission8, c=3, steps=6, seed=0,
                         step_period=1.0, policy_timeout=0.9, history_timeout=0.5, exact=False)
    sol = fallback_solution(s, 2, s.model.b0, RuntimeError("planner failed"))
    assert sol.stats["value_method"] == "monte-carlo (64 episodes, seed 0)"
    again = fallback_solution(s, 2, s.model.b0, RuntimeError("planner failed"))
    assert again.value == sol.value  # seeded: the replay's value too
    cut = Solution(sol.policy, sol.value - 1.0, 0.0, {}, "paper", "auto(jesp)", 3)
    assert best_so_far(s.model, cut, sol.policy, s.model.b0) is cut


def test_monte_carlo_value_stopped_at_the_deadline_is_the_seeded_prefix(mission8):
    """JESP's valuation cut by ``stop_at`` is the mean of the first k seeded episodes (the
    same estimator with fewer samples; k ≥ 2, reported), so the deadline holds at 8 MAVs."""
    from rhodec_mav.planners.jesp import value_of
    from rhodec_mav.policy import constant_policy, simulate

    m = mission8.model
    pol = constant_policy(m, 3, (0,) * 8)
    v, how = value_of(m, pol, m.b0, 500, 3, stop_at=0.0)  # long past: the minimum
    assert how["value_method"] == "monte-carlo (2 episodes, seed 3)"
    assert v == float(simulate(m, pol, 2, seed=3, b0=m.b0).mean())

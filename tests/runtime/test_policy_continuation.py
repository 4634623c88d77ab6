"""Policy continuation (issue #13 point 6): policies carry H = 2c stages (the first h exactly
the periodic re-plan, the rest planned from the predicted belief); an agent whose next policy
never arrives keeps applying its current policy's remaining stages, then the fallback rule;
a late policy is switched to only at a period boundary. In-process: ground station + agents
on the in-memory transport, the SITL world driven directly."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rhodec_mav.mission import MissionError, load_mission
from rhodec_mav.planners import solve
from rhodec_mav.policy import JointPolicy, LocalPolicy
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.agent import Agent
from rhodec_mav.runtime.epoch_planning import (
    continue_policy,
    next_tail,
    planned_horizon,
    predicted_belief,
    tail_ahead,
    tail_of,
)
from rhodec_mav.runtime.ground_station import GroundStation
from rhodec_mav.runtime.joint_belief import period_belief
from rhodec_mav.runtime.mission_log import MissionLog, read_log
from rhodec_mav.runtime.replay import verify_log
from rhodec_mav.runtime.settings import runtime_settings
from rhodec_mav.runtime.transport import MemoryBus
from sitl_mock.world import World
from tests.runtime.test_ground_station import MISSION, NEVER, WorldPayload
from tests.runtime_harness import fly_in_process


def test_predicted_belief_is_the_period_belief_with_every_history_missing():
    model = load_mission(MISSION).model
    rng = np.random.default_rng(3)
    for L in (1, 2, 3):
        pol = JointPolicy(tuple(LocalPolicy(tuple(rng.integers(0, 2, 4**j) for j in range(L)),
                                            4) for _ in range(2)))
        b = rng.dirichlet(np.ones(model.n_states))
        want = period_belief(model, b, list(pol.local), [None, None], L).belief
        np.testing.assert_allclose(predicted_belief(model, b, pol), want, atol=1e-14)


def test_continuation_keeps_the_solve_and_appends_a_block_from_the_predicted_belief():
    mission = load_mission(MISSION)
    model = mission.model
    b0 = np.asarray(model.b0, dtype=float)
    first = solve(mission.planner(), model, 3, b0).policy
    pol = continue_policy(model, first, b0, 6,
                          lambda b, k: solve(mission.planner(), model, k, b).policy)
    assert pol.horizon == 6
    second = solve(mission.planner(), model, 3, predicted_belief(model, b0, first)).policy
    for lp, f, s2 in zip(pol.local, first.local, second.local, strict=True):
        for j in range(3):
            np.testing.assert_array_equal(lp.rules[j], f.rules[j])
        # stage 3 + j: the second block's rule on the last j observations
        for j in range(3):
            for hist in range(4**(3 + j)):
                assert lp.rules[3 + j][hist] == s2.rules[j][hist % 4**j]

    def no_time(b, k):
        raise TimeoutError

    assert continue_policy(model, first, b0, 6, no_time).horizon == 3


def test_the_tail_planned_ahead_is_next_epochs_or_none_when_nobody_can_fly_it(monkeypatch):
    """tail_ahead: epoch e + 1's continuation planned from epoch e's policy (next_tail, with
    half the time to the next epoch), epoch e's own tail when that fails, none when every
    agent is already past epoch e + 1's start, for the mission's last epoch or for a policy
    without continuation stages."""
    from rhodec_mav.runtime import epoch_planning

    mission = load_mission(MISSION)
    s = runtime_settings(mission, c=3, steps=12, seed=0, step_period=0.5, exact=True)
    model, b0 = s.model, np.asarray(s.model.b0, dtype=float)
    first = solve(mission.planner(), model, 3, b0).policy
    pol = continue_policy(model, first, b0, 6,
                          lambda b, k: solve(mission.planner(), model, k, b).policy)
    # an interval of NEVER: the budget (half of it) cannot run out, whatever the load
    got = tail_ahead(s, model, 0, pol, b0, slowest=0, interval=NEVER)
    want = next_tail(s, model, pol, b0, budget=NEVER / 2)
    assert got is not None and got[0] == 1 and want is not None
    assert got[1].to_dict(model) == want.to_dict(model)
    budgets: list[float | None] = []
    for planned in (None, first):  # next_tail fails / plans
        monkeypatch.setattr(epoch_planning, "next_tail",
                            lambda *a, budget=None, planned=planned: budgets.append(budget)
                            or planned)
        for interval in (0.0, 2.0):
            got = tail_ahead(s, model, 0, pol, b0, slowest=2, interval=interval)
            fell_back = tail_of(pol, 3) if planned is None else planned
            assert got is not None and got[1].to_dict(model) == fell_back.to_dict(model)
    assert budgets == [0.75, 1.0] * 2  # half of max(c · period, interval)
    assert tail_ahead(s, model, 0, pol, b0, slowest=3, interval=0.0) is None  # all past step 3
    assert tail_ahead(s, model, 3, pol, b0, slowest=0, interval=0.0) is None  # epoch 4: none
    assert tail_ahead(s, model, 0, first, b0, slowest=0, interval=0.0) is None  # H = h
    assert budgets == [0.75, 1.0] * 2


def test_planned_horizon_and_the_mission_keys(tmp_path):
    mission = load_mission(MISSION)
    assert planned_horizon(runtime_settings(mission)) == 6  # max(h, 2c), c = h = 3
    assert planned_horizon(runtime_settings(mission, c=1)) == 3  # h already covers 2c
    text = open(MISSION).read()
    for extra, want in (("continue_policy = false\n", 3), ("plan_horizon = 4\n", 4)):
        path = tmp_path / "m.toml"
        path.write_text(text + extra)
        assert planned_horizon(runtime_settings(load_mission(path))) == want
    for bad in ("plan_horizon = 2\n", "plan_horizon = -1\n", "plan_horizon = 1000\n",
                "plan_horizon = 4.5\n", "continue_policy = 1\n"):
        path = tmp_path / "bad.toml"
        path.write_text(text + bad)
        with pytest.raises(MissionError, match="runtime"):
            load_mission(path)


def _run(tmp_path, drop, steps=12, c=3, silence_queries=(2,), box=None, history_timeout=NEVER):
    """The in-process mission. Only the silenced agents wait a short time (1 s) for a policy:
    theirs is the wait that must end without one. Every other timeout is one that must not
    fire (``NEVER``), whatever the machine's load; ``history_timeout``: a short one where the
    test drops a history."""
    mission = load_mission(MISSION)
    s = runtime_settings(mission, c=c, steps=steps, seed=0, step_period=0.0,
                         policy_timeout=NEVER, history_timeout=history_timeout, exact=True)
    silenced = dataclasses.replace(s, policy_timeout=1.0)
    world = World(s.model, seed=s.seed, step_timeout=NEVER, n_steps=s.steps)
    bus = MemoryBus()
    bus.dropped = drop
    statuses: list[msg.StatusPacket] = []
    spy = bus.transport()
    spy.subscribe(s.keys.all_statuses,
                  lambda k, p: statuses.append(msg.decode(p, s.limits, "status", k)))
    log = MissionLog(tmp_path / "log.jsonl")
    gs = GroundStation(s, bus.transport(), log)
    gs.start()
    agents = [Agent(silenced if i + 1 in silence_queries else s, i + 1, bus.transport(),
                    WorldPayload(world, i), out=None) for i in range(2)]
    if box is not None:
        box["agent"] = agents[1]
    for a in agents:
        if a.id in silence_queries:  # no answer to its queries: it has only what is put
            a._query_policy = lambda: None  # type: ignore[method-assign]
    summary = fly_in_process(gs, agents, log, 180)
    return s, world, summary, statuses


def test_an_agent_whose_next_policy_never_arrives_continues_then_falls_back(tmp_path):
    def drop(key, payload):  # every policy for agent 2 after epoch 0
        return key.endswith("agent/2/policy") and json.loads(payload)["epoch"] >= 1

    s, world, summary, statuses = _run(tmp_path, drop)
    assert summary is not None and summary["steps"] == 12
    records, problems = read_log(tmp_path / "log.jsonl")
    assert not problems
    epoch0 = next(r for r in records if r["kind"] == "policy" and r["epoch"] == 0)
    pol = JointPolicy.from_dict(epoch0["policy"]).local[1]
    assert pol.horizon == 6
    mine = sorted((p for p in statuses if p.agent == 2), key=lambda p: p.step)
    assert [p.step for p in mine] == list(range(12))
    # steps 0..5: epoch 0's stages 0..5 on agent 2's own observations (3..5: continued)
    obs: list[int] = []
    for p in mine[:6]:
        assert (p.epoch, p.rule) == (0, "policy")
        assert p.action == pol.action(obs)
        assert p.observation is not None
        obs.append(p.observation)
    # then the policy has run out: the mission's fallback (cameras only)
    for p in mine[6:]:
        assert (p.epoch, p.rule, p.action) == (0, "fallback", 0)
    # agent 1 got every policy: on policy throughout, epoch t // c
    for p in statuses:
        if p.agent == 1:
            assert (p.epoch, p.rule) == (p.step // 3, "policy")
    # the station recorded what the world counted, and the replay agrees
    steps = [r for r in records if r["kind"] == "step"]
    truth = {rec.step: list(rec.actions) for rec in world.records}
    assert [r["actions"] for r in steps] == [truth[t] for t in range(12)]
    assert [r["rules"][1] for r in steps] == ["policy"] * 6 + ["fallback"] * 6
    assert summary["policy_steps"] == 6
    _, checks, _ = verify_log(tmp_path / "log.jsonl")
    assert checks["matches"] and checks["summary_matches"]


def test_a_late_policy_is_adopted_at_the_next_boundary_not_mid_period(tmp_path):
    """Epochs 1 and 2 are lost for agent 2 (its queries silenced); epoch 1's packet is then
    delivered late, right after agent 2's step 3: the agent stays on epoch 0's continuation
    stages for steps 3..5, switches to epoch 1 at the boundary 6 (its stages 3..5, on the
    agent's observations since step 3), and to epoch 3 at step 9."""
    held: dict[str, bytes] = {}
    box: dict[str, Agent] = {}

    def drop(key, payload):
        if key.endswith("agent/2/policy") and json.loads(payload)["epoch"] in (1, 2):
            held.setdefault(str(json.loads(payload)["epoch"]), bytes(payload))
            return True
        if key.endswith("agent/2/status") and json.loads(payload)["step"] == 3 and "1" in held:
            box["agent"]._inbox.put((key.replace("status", "policy"), held.pop("1")))
        return False

    s, world, summary, statuses = _run(tmp_path, drop, box=box)
    assert summary is not None
    records = read_log(tmp_path / "log.jsonl")[0]
    epoch1 = next(r for r in records if r["kind"] == "policy" and r["epoch"] == 1)
    pol1 = JointPolicy.from_dict(epoch1["policy"]).local[1]
    mine = sorted((p for p in statuses if p.agent == 2), key=lambda p: p.step)
    assert [(p.epoch, p.rule) for p in mine[3:6]] == [(0, "policy")] * 3
    assert [(p.epoch, p.rule) for p in mine[6:9]] == [(1, "policy")] * 3
    obs = [p.observation for p in mine[3:6]]
    assert [p.action for p in mine[6:9]] == [pol1.action(obs[:3 + j] + [
        q.observation for q in mine[6:6 + j]][:3 + j]) for j in range(3)]
    assert all((p.epoch, p.rule) == (3, "policy") for p in mine[9:])
    assert summary["policy_steps"] == 12
    truth = {rec.step: list(rec.actions) for rec in world.records}
    assert [r["actions"] for r in records if r["kind"] == "step"] == [truth[t]
                                                                       for t in range(12)]
    _, checks, _ = verify_log(tmp_path / "log.jsonl")
    assert checks["matches"] and checks["summary_matches"]


def test_a_missing_history_of_a_continued_period_is_marginalised_with_the_rules_flown(tmp_path):
    """Agent 2 never gets epoch 1 (it flies period 1 on epoch 0's stages 3..5) and its history
    of period 1 is lost (every copy); its statuses say epoch 0. The ground station marginalises
    period 1 with exactly those rules — checked against a brute-force sum over agent 2's
    observations with its real policy — and the replay rebuilds the same."""
    from rhodec_mav.belief import update

    def drop(key, payload):
        d = json.loads(payload)
        return ((key.endswith("agent/2/policy") and d["epoch"] == 1)
                or (key.endswith("agent/2/history") and d["period"] == 1))

    s, world, summary, statuses = _run(tmp_path, drop, history_timeout=1.0)
    assert summary is not None
    records = read_log(tmp_path / "log.jsonl")[0]
    period1 = next(r for r in records if r["kind"] == "period" and r["period"] == 1)
    assert period1["missing"] == [2] and period1["assumed"]["2"]["epoch"] == 0
    mine = sorted((p for p in statuses if p.agent == 2), key=lambda p: p.step)
    assert [(p.epoch, p.rule) for p in mine[:6]] == [(0, "policy")] * 6
    prefix = [p.observation for p in mine[:3]]
    assert period1["assumed"]["2"]["prefix"] == prefix
    pols = {r["epoch"]: JointPolicy.from_dict(r["policy"]) for r in records
            if r["kind"] == "policy"}
    flown = pols[0].local[1]  # agent 2's real rules: epoch 0 on its whole history since 0
    mine1 = sorted((p for p in statuses if p.agent == 1), key=lambda p: p.step)[3:6]
    model = s.model
    total, post = 0.0, np.zeros(model.n_states)
    for theta in np.ndindex(4, 4, 4):
        b, mass = np.asarray(period1["prior"], dtype=float), 1.0
        for j in range(3):
            a2 = flown.action(prefix + list(theta[:j]))
            b, eta = update(model, b, model.joint_action([mine1[j].action, a2]),
                            model.joint_observation([mine1[j].observation, theta[j]]))
            mass *= float(eta)
            if mass == 0.0:
                break
        if mass > 0.0:
            total += mass
            post += mass * b
    np.testing.assert_allclose(period1["belief"], post / total, atol=1e-12)
    _, checks, _ = verify_log(tmp_path / "log.jsonl")
    assert checks["matches"] and checks["summary_matches"]

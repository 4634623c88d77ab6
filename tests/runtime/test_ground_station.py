"""Ground station + agents in one process (in-memory transport, the SITL world driven directly):
same decisions as the in-process simulator for c = 1, 2, 3, one solve per period, switching at
the right step, exact marginalisation of a lost history, rejected packets, the mission log and
its replay."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from rhodec_mav.experiments.simulate import PeriodicPlanner, simulate_episode
from rhodec_mav.mission import load_mission
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.agent import Agent
from rhodec_mav.runtime.ground_station import GroundStation
from rhodec_mav.runtime.joint_belief import period_belief
from rhodec_mav.runtime.mission_log import MissionLog, read_log
from rhodec_mav.runtime.payload import Detection, PayloadController
from rhodec_mav.runtime.settings import runtime_settings
from rhodec_mav.runtime.transport import MemoryBus
from sitl_mock.world import World
from tests.conftest import REPO
from tests.runtime_harness import fly_in_process

MISSION = REPO / "missions" / "two_mav_tracking.toml"


class WorldPayload(PayloadController):
    """The payload interface straight onto the shared world (no MAVLink)."""

    def __init__(self, world: World, mav: int) -> None:
        super().__init__(mav + 1)
        self.world, self.mav = world, mav

    def connect(self, timeout: float = 5.0) -> None:
        pass

    def close(self) -> None:
        pass

    def set_radar(self, on: bool, deadline: float | None = None) -> None:
        pass

    def measure(self, action: int, step: int, deadline: float) -> Detection:
        res = self.world.act(self.mav, action, step)
        rec = res.record or self.world.wait(step, max(0.0, deadline - self.clock()))
        z = None if rec is None else rec.delivered[self.mav]
        return Detection(self.mav + 1, 1, step, -1 if z is None else z, action)


#: Seconds for a timeout that a test needs never to fire: the agents, the station and the
#: world share one process with the other xdist worker's tests, and a loaded CI machine may
#: stall them all for seconds (a short timeout then fires as a packet comes in on resume).
#: It costs nothing where every packet arrives: a wait ends when the packet does.
NEVER = 60.0


def run(tmp_path, c=3, steps=51, drop=None, inject=None, history_timeout=NEVER, watch=None):
    """One in-process mission. ``history_timeout``: pass a short one where the test drops a
    history (the station then waits that long for it); by default nothing closes by
    deadline, so the run is the simulator's whatever the machine's load."""
    mission = load_mission(MISSION)
    s = runtime_settings(mission, c=c, steps=steps, seed=0, step_period=0.0,
                         policy_timeout=NEVER, history_timeout=history_timeout, exact=True)
    world = World(s.model, seed=s.seed, step_timeout=NEVER, n_steps=s.steps)
    bus = MemoryBus()
    bus.dropped = drop
    statuses: list[msg.StatusPacket] = []
    spy = bus.transport()
    spy.subscribe(s.keys.all_statuses,
                  lambda k, p: statuses.append(msg.decode(p, s.limits, "status", k)))
    log = MissionLog(tmp_path / "log.jsonl")
    gs = GroundStation(s, bus.transport(), log)
    if watch is not None:
        watch(gs)
    gs.start()
    agents = [Agent(s, i + 1, bus.transport(), WorldPayload(world, i), out=None)
              for i in range(2)]

    def before_run() -> None:
        # an agent subscribes before it declares its token: inject once both tokens are up
        end = time.monotonic() + NEVER
        while time.monotonic() < end and len(
                [k for k in spy.alive(s.keys.all_alive) if k != s.keys.gcs_alive]) < 2:
            time.sleep(0.01)
        inject(spy, s)

    summary = fly_in_process(gs, agents, log, 180, None if inject is None else before_run)
    return s, gs, agents, summary, statuses, spy


def logged(kind: str, tmp_path) -> list[dict]:
    """The records of one kind in the run's mission log (the ground station keeps none of the
    per-step history in memory)."""
    return [r for r in read_log(tmp_path / "log.jsonl")[0] if r["kind"] == kind]


@pytest.mark.parametrize("c", [1, 2, 3])
def test_same_run_as_the_simulator_and_one_solve_per_period(tmp_path, c):
    s, gs, agents, summary, statuses, _ = run(tmp_path, c=c)
    assert summary is not None
    mission = s.mission
    ep = simulate_episode(s.model, PeriodicPlanner(mission.planner, mission.horizon, c),
                          s.seed, s.steps)
    assert summary["joint_actions"] == ep.joint_actions.tolist()
    assert summary["total_reward"] == pytest.approx(ep.total(), abs=1e-12)
    # every step's b_t as logged, and b_T the monitor holds at the end
    beliefs = [r["belief"] for r in logged("step", tmp_path)]
    assert [r["step"] for r in logged("step", tmp_path)] == list(range(s.steps))
    np.testing.assert_array_equal(np.array([*beliefs, gs.monitor_belief]), ep.beliefs)
    # the running totals agree with the summary computed from the log
    assert gs.totals.steps == s.steps and gs.totals.policy_steps == summary["policy_steps"]
    assert gs.totals.discounted_rho == pytest.approx(summary["total_reward"], abs=1e-9)
    # one solve per period, epoch k starting at step kc
    n_periods = -(-s.steps // c)
    plans = logged("policy", tmp_path)
    assert [p["epoch"] for p in plans] == list(range(n_periods))
    assert [p["start_step"] for p in plans] == [k * c for k in range(n_periods)]
    assert gs.totals.solves == summary["solves"] == n_periods
    assert len(ep.plans) == n_periods
    for mine, theirs in zip(plans, ep.plans, strict=True):
        assert mine["value"] == pytest.approx(theirs.value, abs=1e-12)
    # every agent acted at every step on the policy of epoch t // c
    assert len(statuses) == 2 * s.steps
    for p in statuses:
        assert p.epoch == p.step // c and p.rule == "policy"
    assert all(a.rejects.total == 0 for a in agents)


def test_ground_station_state_stays_bounded(tmp_path):
    """c = 1, 100 steps: at every closed step the ground station holds at most the open
    period's and the next epoch's belief and policy, a few open steps and periods, and a
    window of history packets — nothing that grows with the mission (the history is in the
    log, which has all of it)."""
    sizes: list[tuple[int, ...]] = []

    def watch(gs):
        record = gs._record_step

        def spy(*args):
            out = record(*args)
            sizes.append((len(gs.plan_beliefs), len(gs.plan_policies), len(gs.periods),
                          len(gs.steps), len(gs._hist_index), len(gs._policy_packets)))
            return out

        gs._record_step = spy

    s, gs, _, summary, _, _ = run(tmp_path, c=1, steps=100, watch=watch)
    assert summary is not None and summary["steps"] == 100 and len(sizes) == 100
    worst = tuple(max(x[i] for x in sizes) for i in range(6))
    assert worst[0] <= 2 and worst[1] <= 2 and worst[2] <= 3 and worst[3] <= 3, worst
    assert worst[4] <= 2 * 4 and worst[5] == 2, worst
    assert not hasattr(gs, "step_beliefs") and not hasattr(gs, "plans")
    assert gs.deadline_clock._thread is None  # its watchdog ended with the mission
    assert len(logged("step", tmp_path)) == 100 and len(logged("policy", tmp_path)) == 100


def test_lost_history_is_marginalised_with_the_agents_policy(tmp_path):
    lost = []

    def drop(key, payload):
        if key.endswith("agent/2/history") and json.loads(payload)["period"] == 2:
            lost.append(payload)
            return True
        return False

    s, gs, _, summary, statuses, _ = run(tmp_path, drop=drop, history_timeout=1.0)
    assert lost and summary is not None
    assert summary["marginalised_periods"] == [[2, [2]]]
    records, problems = read_log(tmp_path / "log.jsonl")
    assert not problems
    period2 = next(r for r in records if r["kind"] == "period" and r["period"] == 2)
    assert period2["used"]["2"] is None and period2["missing"] == [2]
    assert period2["reason"] == "deadline"
    # the logged belief is the exact marginal over agent 2's histories under its policy
    from rhodec_mav.policy import JointPolicy

    epoch2 = next(r for r in records if r["kind"] == "policy" and r["epoch"] == 2)
    pols = list(JointPolicy.from_dict(epoch2["policy"]).local)
    h1 = [(p.action, p.observation) for p in sorted(statuses, key=lambda p: p.step)
          if p.agent == 1 and 6 <= p.step < 9]
    want = period_belief(s.model, np.array(period2["prior"]), pols, [h1, None], 3)
    np.testing.assert_allclose(period2["belief"], want.belief, atol=1e-15)
    # the mission carried on: every step by policy, every period planned
    assert [r["epoch"] for r in records if r["kind"] == "policy"] == list(range(17))
    assert gs.totals.solves == summary["solves"] == 17
    from rhodec_mav.runtime.replay import verify_log

    again, checks, _ = verify_log(tmp_path / "log.jsonl")
    assert checks["matches"] and checks["summary_matches"]
    assert again["marginalised_periods"] == [[2, [2]]]


def test_bad_packets_are_rejected_counted_and_harmless(tmp_path):
    def inject(t, s):
        good = msg.HistoryPacket(s.name, 1, 0, 0, 0, 3, 0, (None, None, None), 0.0)
        other = msg.HistoryPacket("elsewhere", 1, 0, 0, 0, 3, 0, (None, None, None), 0.0)
        stranger = json.loads(msg.encode(good))
        stranger["agent"] = 9
        t.put(s.keys.history(1), b"\x00garbage")
        t.put(s.keys.history(1), msg.encode(other))
        t.put(s.keys.history(9), json.dumps(stranger).encode())
        t.put(s.keys.history(2), msg.encode(good))  # agent 1's packet on agent 2's key
        t.put(s.keys.status(1), b'{"schema": "rhodec-mav/runtime", "schema_version": 99}')
        t.put(s.keys.policy(1), b"not a policy")
        t.put(s.keys.policy(2), msg.encode(msg.PolicyPacket(
            s.name, 2, 0, 99, 0, 4, ((7,),), 0.0, 0.0)))  # action out of range

    s, gs, agents, summary, _, spy = run(tmp_path, inject=inject)
    assert summary is not None and len(summary["joint_actions"]) == s.steps
    assert gs.rejects.counts["malformed"] == 1
    assert gs.rejects.counts["wrong_mission"] == 1
    assert gs.rejects.counts["unknown_agent"] == 1
    assert gs.rejects.counts["key_mismatch"] == 1
    assert gs.rejects.counts["version"] == 1
    assert agents[0].rejects.total == 1 and agents[1].rejects.total == 1
    assert summary["rejected"] == {"malformed": 1, "wrong_mission": 1, "unknown_agent": 1,
                                   "key_mismatch": 1, "version": 1}
    records, _ = read_log(tmp_path / "log.jsonl")
    assert sum(1 for r in records if r["kind"] == "packet" and not r["accepted"]) == 5
    reply = spy.query(s.keys.gcs_status)
    status = msg.decode(reply[0][1], s.limits, "gcs_status")
    assert status.rejected["malformed"] == 1 and status.last_step == s.steps - 1


def test_log_survives_a_torn_last_line_and_replays(tmp_path):
    s, gs, _, summary, _, spy = run(tmp_path, steps=12)
    path = tmp_path / "log.jsonl"
    with open(path, "ab") as fh:
        fh.write(b'{"seq": 99999, "kind": "pack')  # killed mid-write
    records, problems = read_log(path)
    assert len(problems) == 1 and "torn" in problems[0]
    kinds = {r["kind"] for r in records}
    assert {"header", "packet", "period", "policy", "step", "summary", "alive"} <= kinds
    from rhodec_mav.runtime.replay import verify_log

    again, checks, _ = verify_log(path)
    assert checks["matches"] and checks["complete"]
    assert again["total_reward"] == summary["total_reward"]
    # a restarting agent's policy query is answered with the current policy
    reply = spy.query(s.keys.policy(1))
    pkt = msg.decode(reply[0][1], s.limits, "policy", reply[0][0])
    assert pkt.epoch == gs.epoch and pkt.start_step == gs.epoch * s.c
    with pytest.raises(Exception, match="already exists"):
        MissionLog(path)


def test_planner_failure_publishes_the_fallback_and_the_mission_goes_on(tmp_path, monkeypatch):
    import rhodec_mav.planners as planners

    def broken(*args, **kwargs):
        raise RuntimeError("planner exploded")

    monkeypatch.setattr(planners, "solve", broken)
    s, gs, _, summary, statuses, _ = run(tmp_path, steps=9)
    assert summary is not None and summary["radar_uses"] == [0, 0]  # cameras only
    assert all(p.rule == "policy" for p in statuses)  # the fallback arrives as a policy
    records, _ = read_log(tmp_path / "log.jsonl")
    assert sum(1 for r in records if r["kind"] == "solve_error") == 3


def test_log_sync_modes(tmp_path):
    for mode in ("always", "batch", "never"):
        with MissionLog(tmp_path / f"{mode}.jsonl", sync=mode) as log:
            log.write("header", log_version=1, x=float("inf"))
            log.sync()
        assert json.loads((tmp_path / f"{mode}.jsonl").read_text())["x"] is None
    with pytest.raises(Exception, match="sync"):
        MissionLog(tmp_path / "bad.jsonl", sync="sometimes")

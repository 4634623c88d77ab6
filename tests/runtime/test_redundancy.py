"""Redundant zenoh puts (rhodec_mav/runtime/redundancy.py, issue #13 point 6).

Every period's history goes out ``runtime.history_copies`` times and every policy packet
``runtime.policy_copies`` times; the copies never change what the ground station records and
are never counted late, and a lost first copy no longer costs a marginalised period.
"""

from __future__ import annotations

import json
import threading
import time

import pytest

from rhodec_mav.experiments.simulate import PeriodicPlanner, simulate_episode
from rhodec_mav.mission import MissionError, load_mission
from rhodec_mav.runtime.redundancy import Repeater, copy_interval, put_copies, query_times
from tests.conftest import REPO
from tests.runtime.test_ground_station import MISSION, logged, run


def _with_runtime(tmp_path, lines: str):
    path = tmp_path / "m.toml"
    path.write_text(MISSION.read_text().rstrip("\n") + "\n" + lines
                    if "[runtime]" in MISSION.read_text()
                    else MISSION.read_text().rstrip("\n") + "\n[runtime]\n" + lines)
    return path


def test_mission_keys_default_and_are_checked(tmp_path):
    rt = load_mission(MISSION).runtime
    assert (rt["history_copies"], rt["policy_copies"], rt["policy_queries"]) == (3, 2, 3)
    for key in ("history_copies", "policy_copies", "policy_queries"):
        for bad in ("0", "17", "true", "1.5", '"3"'):
            with pytest.raises(MissionError, match=f"runtime.{key}"):
                load_mission(_with_runtime(tmp_path, f"{key} = {bad}\n"))
        assert load_mission(_with_runtime(tmp_path, f"{key} = 1\n")).runtime[key] == 1


def test_query_cadence_one_is_the_cadence_before():
    """q = 1: first query at min(0.2, timeout / 2), then every 0.25 s (the code before) —
    for the times a wait of ``timeout`` reaches."""
    for timeout in (0.1, 0.2, 0.3, 0.45, 0.5, 1.0, 5.0, 30.0):
        first, every = query_times(timeout, 1)
        old = [min(0.2, timeout / 2)]
        new = [first]
        while old[-1] + 0.25 < timeout:
            old.append(old[-1] + 0.25)
        while new[-1] + every < timeout:
            new.append(new[-1] + every)
        assert new == pytest.approx(old), timeout
    # q = 3 within policy_timeout 0.2: three queries (before: one)
    first, every = query_times(0.2, 3)
    assert (first, every) == pytest.approx((0.05, 0.05))
    assert copy_interval(0.3, 3) == pytest.approx(0.05)


def test_put_copies_go_out_later_on_the_repeater_thread():
    got: list[tuple[bytes, str, float]] = []
    rep = Repeater("test")
    t0 = time.monotonic()
    put_copies(lambda p: got.append((p, threading.current_thread().name,
                                     time.monotonic() - t0)),
               [b"a", b"b", b"c"], 0.02, rep)
    assert [g[0] for g in got] == [b"a"]  # the first at once, on the caller's thread
    deadline = time.monotonic() + 5
    while len(got) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    rep.close()
    assert [g[0] for g in got] == [b"a", b"b", b"c"]
    assert got[1][1] == got[2][1] == "test"
    assert got[1][2] >= 0.02 and got[2][2] >= 0.04
    rep.later(0.0, lambda: got.append((b"x", "", 0.0)))  # closed: dropped
    time.sleep(0.05)
    assert len(got) == 3


@pytest.mark.parametrize("copies", [1, 3])
def test_copies_never_change_the_record_and_are_never_late(tmp_path, copies, monkeypatch):
    """Loss-free, with every put once or three times: the same run as the simulator, every
    extra history copy counted a duplicate and none late."""
    mission = load_mission(MISSION)
    for key in ("history_copies", "policy_copies", "policy_queries"):
        mission.runtime[key] = copies
    monkeypatch.setattr("tests.runtime.test_ground_station.load_mission",
                        lambda _path: mission)
    s, gs, agents, summary, statuses, _ = run(tmp_path, history_timeout=0.3)  # copies' spacing
    assert summary is not None
    ep = simulate_episode(s.model, PeriodicPlanner(s.mission.planner, s.mission.horizon, s.c),
                          s.seed, s.steps)
    assert summary["joint_actions"] == ep.joint_actions.tolist()
    assert summary["total_reward"] == pytest.approx(ep.total(), abs=1e-12)
    assert summary["marginalised_periods"] == []
    # late_packets: the log's late packets less the deliberate re-sends (an old period's
    # history sent again after the station pruned it, summary.count_resends)
    assert summary["late_packets"] == 0
    histories = [r for r in logged("packet", tmp_path) if r["key"].endswith("/history")]
    assert all(r["accepted"] for r in histories)
    per = {}
    for r in histories:
        d = json.loads(r["packet"])
        per.setdefault((d["agent"], d["period"]), set()).add(json.dumps(d["entries"]))
    # every copy of a period's history has the same entries
    assert all(len(v) == 1 for v in per.values())
    if copies > 1:
        assert gs.duplicates > 0
        assert len(histories) >= copies * len(per) - 2 * copies  # the last copies may be cut
    assert all(a.rejects.total == 0 for a in agents)


@pytest.mark.parametrize("copies", [1, 3])
def test_two_lost_puts_cost_a_period_only_without_copies(tmp_path, copies, monkeypatch):
    """The first two puts of every history of agent 2 are lost. With three copies (0, 0.05,
    0.1 s after the boundary) the third arrives within the 0.3 s history timeout: every period
    is planned from both histories and the run is the simulator's. With one (the query re-sends
    it at 0.2 s, lost too, then at 0.45 s) periods are marginalised. The timeout has to be
    short of the query's second re-send; both run on deadline clocks that skip a stall of the
    process (runtime/stall_clock.py), so a stalled machine does not shift the one against the
    other."""
    mission = load_mission(MISSION)
    mission.runtime.update(history_copies=copies, policy_queries=1)
    monkeypatch.setattr("tests.runtime.test_ground_station.load_mission",
                        lambda _path: mission)
    puts: dict[int, int] = {}

    def drop(key, payload):
        if key.endswith("agent/2/history"):
            period = json.loads(payload)["period"]
            puts[period] = puts.get(period, 0) + 1
            return puts[period] <= 2
        return False

    s, gs, _, summary, _, _ = run(tmp_path, drop=drop, history_timeout=0.3)
    assert summary is not None and len(puts) == 17
    if copies == 1:
        assert summary["marginalised_periods"]
        return
    assert summary["marginalised_periods"] == []
    ep = simulate_episode(s.model, PeriodicPlanner(s.mission.planner, s.mission.horizon, s.c),
                          s.seed, s.steps)
    assert summary["joint_actions"] == ep.joint_actions.tolist()
    assert summary["late_packets"] == 0


def test_repo_missions_load_with_the_new_keys():
    for path in sorted((REPO / "missions").glob("*.toml")):
        rt = load_mission(path).runtime
        assert 1 <= int(rt["history_copies"]) <= 16


# ---- a restarted agent and the late copy of an epoch that is over ---------------------------


def _signed_policy(s, auth, epoch: int, rule: int = 0) -> bytes:
    from rhodec_mav.runtime import messages as msg

    n_o = s.model.n_observations[1]
    rules = ((rule,), (rule,) * n_o, (rule,) * n_o**2)
    return msg.encode(msg.PolicyPacket(s.name, 2, epoch, epoch, epoch * s.c, n_o, rules), auth)


def test_a_restarted_agent_refuses_a_late_copy_of_an_epoch_that_is_over():
    """The CI failure of tests/e2e/test_distributed_mission.py (killed agent restarts): the
    late redundant copy of an old epoch's packet reached the restarted agent 2 ms after it
    began waiting, and it started there. Now a put received at start is checked against the
    station's answer to the policy query (its current epoch): the stale packet is refused,
    the current one adopted, and the stale one arriving again later is refused too."""
    from rhodec_mav.runtime.agent import Agent
    from rhodec_mav.runtime.mission_key import PacketAuth
    from rhodec_mav.runtime.transport import MemoryBus
    from tests.runtime.test_mission_key import KEY, Still, settings

    s = settings()
    bus = MemoryBus()
    station = bus.transport()
    auth = PacketAuth(KEY, "a" * 16, 1)
    stale, current = _signed_policy(s, auth, 2, rule=1), _signed_policy(s, auth, 4)
    asked = []
    station.queryable(s.keys.all_policies, lambda k, p: asked.append(k) or current)
    agent = Agent(s, 2, bus.transport(), Still(2), out=None, key=KEY)
    agent.start()
    station.put(s.keys.policy(2), stale)  # the late copy, before anything else
    assert agent._start_policy(timeout=5.0)
    assert asked == [s.keys.policy(2)]  # asked at once, not after the first query interval
    assert (agent.policy.epoch, agent.policy.start_step) == (4, 4 * s.c)
    assert agent.pending == {}
    station.put(s.keys.policy(2), stale)  # and again, later: still refused
    agent._drain()
    assert agent.policy.epoch == 4 and agent.pending == {}
    assert agent.rejects.total == 0
    agent.close()


def test_a_fresh_agent_still_starts_on_the_put_when_no_query_answers():
    """No answer to any query (the queryable unreachable, or every reply lost): the agent
    starts with the newest epoch it received, after ``policy_queries`` tries, not a wait."""
    from rhodec_mav.runtime.agent import Agent
    from rhodec_mav.runtime.transport import MemoryBus
    from tests.runtime.test_mission_key import Still, settings

    s = settings()
    bus = MemoryBus()
    agent = Agent(s, 2, bus.transport(), Still(2), out=None)
    tries = []
    agent._query_policy = lambda: tries.append(1) and False  # type: ignore[method-assign]
    agent.start()
    bus.transport().put(s.keys.policy(2), _signed_policy(s, None, 0))
    assert agent._start_policy(timeout=5.0)
    assert agent.policy.epoch == 0 and len(tries) == agent.policy_queries == 3
    agent.close()


def test_the_ground_station_drops_a_pending_copy_once_a_newer_policy_went_out():
    """PolicyPublisher: epoch 2's second copy is still pending when epoch 3's packet goes out
    for the same agent: it is dropped; epoch 3's copies and another agent's go out."""
    from rhodec_mav.runtime.redundancy import PolicyPublisher
    from rhodec_mav.runtime.transport import MemoryBus
    from tests.runtime.test_mission_key import settings

    s = settings()
    bus = MemoryBus()
    got: list[tuple[str, bytes]] = []
    bus.transport().subscribe(s.keys.all_policies, lambda k, p: got.append((k, p)))
    pub = PolicyPublisher(bus.transport(), s)
    assert pub.copies == 2
    pub.interval = 0.2  # the copies are due 0.2 s after their first put
    pub.put(2, b"epoch 2")
    pub.put(1, b"epoch 2 of agent 1")
    pub.put(2, b"epoch 3")
    deadline = time.monotonic() + 10
    while len(got) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    pub.close()
    p1, p2 = s.keys.policy(1), s.keys.policy(2)
    # the repeater runs the copies in due order: epoch 2's would have come before epoch 3's
    assert got == [(p2, b"epoch 2"), (p1, b"epoch 2 of agent 1"), (p2, b"epoch 3"),
                   (p1, b"epoch 2 of agent 1"), (p2, b"epoch 3")]

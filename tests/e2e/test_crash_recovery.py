"""Crashes (issue #8): kill -9 the ground station mid-mission and restart it — it rebuilds its
state from the mission log and the agents' republished histories and continues; kill -9 an
agent and restart it; take the SITL mock's MAV down and bring it back — its agent reports the
link lost and recovers. In every case the mission completes and the replay of the log finds
every step, period and policy exactly once and every recomputed value equal."""

from __future__ import annotations

import os
import re
import signal
import time

import pytest

from rhodec_mav.runtime.ground_station import KILL_AFTER_PERIOD_ENV
from rhodec_mav.runtime.mission_log import read_log
from tests.runtime_harness import launch, lines, true_outcome, wait_until


def closed_steps(log) -> int:
    try:
        recs, _ = read_log(log)
    except Exception:  # noqa: BLE001 - being written
        return -1
    return max((r["step"] for r in recs if r["kind"] == "step"), default=-1)


def assert_log_intact(run, steps: int, c: int, restarts: int = 0) -> list[dict]:
    rep = run.replay()
    assert rep.returncode == 0, rep.stdout + rep.stderr
    assert "everything matches the log" in rep.stdout and "(the run did not finish)" not in \
        rep.stdout
    if restarts:
        assert f"restarted {restarts} time(s)" in rep.stdout
    recs = run.records()
    assert sorted(r["step"] for r in recs if r["kind"] == "step") == list(range(steps))
    n_periods = (steps - 1) // c  # periods that end before the mission does are planned for
    assert sorted(r["period"] for r in recs if r["kind"] == "period") == list(range(n_periods))
    assert sorted(r["epoch"] for r in recs if r["kind"] == "policy") == \
        list(range(n_periods + 1))
    seqs = [r["seq"] for r in recs]
    assert seqs == sorted(set(seqs))
    assert sum(1 for r in recs if r["kind"] == "restart") == restarts
    return recs


def test_ground_station_kill_and_restart_resumes_from_the_log(procs, tmp_path):
    # long enough that the agents still fly when the restarted station is up (its start takes
    # seconds on a loaded machine): they must re-attach to it, not just finish without it
    steps, c = 75, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1, step_timeout=0.5,
                 history_timeout=0.5, policy_timeout=0.3)
    wait_until(lambda: closed_steps(run.log) >= 12, 40, "12 steps closed")
    assert run.gcs is not None
    os.kill(run.gcs.pid, signal.SIGKILL)
    run.gcs.wait(5)
    killed_at = closed_steps(run.log)
    time.sleep(0.3)
    run.start_gcs()
    assert run.gcs.wait(90) == 0, run.gcs_out()
    for a in run.agents:
        assert a.wait(30) == 0
    recs = assert_log_intact(run, steps, c, restarts=1)
    restart = next(r for r in recs if r["kind"] == "restart")
    assert restart["next_step"] == killed_at + 1 and restart["epoch"] >= 3
    # the agents went back to planned policies after the restart ...
    later = [x for x in lines(tmp_path / "agent1.out")
             if " step " in x and " policy:" in x
             and int(x.split(" step ")[1].split()[0]) > killed_at + 9]
    assert later, "no planned step after the restart"
    # ... and the monitor knows what the MAVs did while the ground station was down (from
    # their republished histories): its actions are the world's
    assert run.summary()["joint_actions"] == true_outcome(tmp_path)["joint_actions"]


def test_ground_station_killed_between_period_and_policy_records(procs, tmp_path):
    """The crash window inside a re-plan: the period record of period k is in the log, the
    policy record of epoch k + 1 is not (and that epoch never went out). The test hook makes
    the ground station SIGKILL itself at exactly that point; restarted, it plans epoch k + 1
    from the logged period belief and publishes it, and the log has every step, period and
    epoch exactly once."""
    steps, c, k = 75, 3, 4  # (long enough to re-attach: see the test above)
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1, step_timeout=0.5,
                 history_timeout=0.5, policy_timeout=0.3, gcs_env={KILL_AFTER_PERIOD_ENV: str(k)})
    assert run.gcs is not None
    assert run.gcs.wait(40) == -signal.SIGKILL, run.gcs_out()  # killed itself, at period k
    recs = run.records()
    assert max(r["period"] for r in recs if r["kind"] == "period") == k
    assert max(r["epoch"] for r in recs if r["kind"] == "policy") == k  # epoch k+1: not logged
    time.sleep(0.3)
    run.start_gcs()  # the same log, without the hook
    assert run.gcs.wait(90) == 0, run.gcs_out()
    for a in run.agents:
        assert a.wait(30) == 0
    recs = assert_log_intact(run, steps, c, restarts=1)
    restart = next(i for i, r in enumerate(recs) if r["kind"] == "restart")
    assert (recs[restart]["epoch"], recs[restart]["next_period"]) == (k, k + 1)
    # epoch k + 1 was planned once, after the restart, from the logged belief of period k
    period_k = next(r for r in recs if r["kind"] == "period" and r["period"] == k)
    epoch_k1 = [(i, r) for i, r in enumerate(recs) if r["kind"] == "policy"
                and r["epoch"] == k + 1]
    assert len(epoch_k1) == 1 and epoch_k1[0][0] > restart
    assert epoch_k1[0][1]["reason"] == "resume"
    assert epoch_k1[0][1]["belief"] == period_k.get("plan_belief", period_k["belief"])
    # the agents flew planned policies of the epochs after it, and the monitor equals the world
    for i in (1, 2):
        flown = {int(m.group(1)) for x in lines(tmp_path / f"agent{i}.out")
                 if (m := re.search(r"agent \d+: step \d+ epoch (\d+) policy:", x))}
        assert max(flown) == (steps - 1) // c and any(e > k for e in flown), flown
    assert run.summary()["joint_actions"] == true_outcome(tmp_path)["joint_actions"]


def test_agent_kill_and_restart_keeps_the_log_intact(procs, tmp_path):
    steps, c = 36, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.05, step_timeout=0.25,
                 history_timeout=0.4)
    wait_until(lambda: any(" step 8 " in x for x in lines(tmp_path / "agent2.out")), 30,
               "agent 2 at step 8")
    os.kill(run.agents[1].pid, signal.SIGKILL)
    run.agents[1].wait(5)
    time.sleep(0.4)
    restarted = run.start_agent(2, tag="b")
    assert run.gcs is not None and run.gcs.wait(90) == 0, run.gcs_out()
    assert run.agents[0].wait(20) == 0 and restarted.wait(20) == 0
    recs = assert_log_intact(run, steps, c)
    assert any(r["kind"] == "period" and 2 in r["missing"] for r in recs)
    text = lines(tmp_path / "agent2b.out")
    assert any("starting at step" in x for x in text) and any(" policy:" in x for x in text)


def test_mav_down_link_lost_and_recovered(procs, tmp_path):
    steps, c = 45, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1, step_timeout=0.3,
                 history_timeout=0.5, policy_timeout=0.3,
                 agent_extra=["--heartbeat-timeout", "0.8"])
    a1 = tmp_path / "agent1.out"
    wait_until(lambda: any(" step 5 " in x for x in lines(a1)), 30, "agent 1 at step 5")
    assert run.sitl is not None
    os.kill(run.sitl.pid, signal.SIGUSR1)  # MAV 1 goes dark
    wait_until(lambda: any("link to MAV 1 LOST" in x for x in lines(a1)), 10, "link lost")
    time.sleep(0.5)
    os.kill(run.sitl.pid, signal.SIGUSR2)  # and comes back
    wait_until(lambda: any("link to MAV 1 REGAINED" in x for x in lines(a1)), 10,
               "link regained")
    assert run.gcs is not None and run.gcs.wait(90) == 0, run.gcs_out()
    for a in run.agents:
        assert a.wait(30) == 0
    text = lines(a1)
    back = next(i for i, x in enumerate(text) if "REGAINED" in x)
    assert any(" z=" in x and " z=-" not in x for x in text[back:])  # observations again
    world = true_outcome(tmp_path)
    assert world["steps"] == steps and world["missed"] >= 1  # the world went on without it
    assert_log_intact(run, steps, c)


# ---- units behind the crash tests ---------------------------------------------------------------


def test_mission_log_resume_cuts_a_torn_line_and_continues_the_numbering(tmp_path):
    from rhodec_mav.runtime.mission_log import LOG_VERSION, MissionLog

    path = tmp_path / "log.jsonl"
    with MissionLog(path) as log:
        log.write("header", log_version=LOG_VERSION, mission="m")
        log.write("step", step=0)
    with open(path, "ab") as fh:
        fh.write(b'{"seq": 2, "kind": "st')  # killed mid-write
    log, records, problems = MissionLog.resume(path)
    with log:
        assert [r["seq"] for r in records] == [0, 1] and len(problems) == 1
        assert log.write("restart", epoch=0) == 2
    recs, problems = read_log(path)
    assert [r["seq"] for r in recs] == [0, 1, 2] and not problems


def test_step_missed_keeps_the_booked_steps_observation():
    from rhodec_mav.runtime.payload import Detection, PayloadController, StepMissed

    class Late(PayloadController):
        def connect(self, timeout: float = 5.0) -> None: ...
        def close(self) -> None: ...
        def set_radar(self, on: bool, deadline: float | None = None) -> None: ...

        def measure(self, action: int, step: int, deadline: float) -> Detection:
            return Detection(1, 100, step + 2, 3, action)  # booked two steps later

    p = Late(1)
    with pytest.raises(StepMissed) as info:
        p.trigger(0, step=5)
    e = info.value
    assert (e.step, e.booked, e.observation, e.action) == (5, 7, 3, 0)
    assert p.next_step == 8 and "booked for step 7 (observation 3)" in str(e)
    # the agent records that observation for the booked step (and the skipped one as missed)
    from rhodec_mav.mission import load_mission
    from rhodec_mav.runtime import messages as msg
    from rhodec_mav.runtime.agent import Agent
    from rhodec_mav.runtime.settings import runtime_settings
    from rhodec_mav.runtime.transport import MemoryBus
    from tests.runtime_harness import MISSION

    agent = Agent(runtime_settings(load_mission(MISSION)), 1, MemoryBus().transport(), Late(1),
                  out=None)
    agent.fresh = False
    nxt, settled = agent.trigger(5, 1, "policy")
    assert nxt == 8
    assert settled == [(5, msg.HistoryEntry(5, 0, None, "missed")),
                       (6, msg.HistoryEntry(6, 0, None, "missed")),
                       (7, msg.HistoryEntry(7, 1, 3, "missed"))]

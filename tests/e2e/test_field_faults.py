"""Field faults of issue #13, points 1–3, against the running system (SITL mock, ground station,
two agents on loopback): a ground station restarted after an outage of 1, 3, 10 (and 30) s;
forged and replayed status packets (one copied from an earlier run's log); forged agent
histories for future periods; a process that takes the ground station's endpoint while it is
down. In each, the mission finishes, every step the ground station recorded equals the SITL
ground truth (actions and delivered observations), no step is closed "silent", the rejected
packets are counted by reason, and ``rhodec-gcs replay`` verifies the log."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from rhodec_mav.mission import load_mission
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.mission_key import PacketAuth, new_instance
from rhodec_mav.runtime.processes import python_cmd
from tests.e2e.test_crash_recovery import assert_log_intact, closed_steps
from tests.runtime_harness import MISSION, launch, lines, truth, wait_until

NAME = load_mission(MISSION).name
MODEL = load_mission(MISSION).model
RADAR = [names.index("radar") for names in MODEL.action_names]


def assert_recorded_as_the_world(run, steps: int, c: int, restarts: int = 0) -> dict:
    """The log verifies (replay), has every record once, and every recorded step equals the
    SITL ground truth; returns the summary."""
    recs = assert_log_intact(run, steps, c, restarts=restarts)
    world = {r["step"]: r for r in truth(run.work)}
    logged = {r["step"]: r for r in recs if r["kind"] == "step"}
    differ = [t for t in range(steps)
              if logged[t]["actions"] != world[t]["actions"]
              or logged[t]["observations"] != world[t]["delivered"]]
    assert differ == [], f"steps recorded unlike the world: {differ}"
    silent = [t for t, r in logged.items() if "silent" in r["rules"]]
    assert silent == [], f"steps closed silent: {silent}"
    return run.summary()


def finish(run, timeout: float = 90) -> None:
    assert run.gcs is not None and run.gcs.wait(timeout) == 0, run.gcs_out()
    for a in run.agents:
        assert a.wait(30) == 0


def intruder(procs, work: Path, packets: list[tuple[str, bytes]], *, connect: str | None = None,
             listen: str | None = None, seconds: float = 2.0, answer: bool = False,
             tag: str = "intruder") -> subprocess.Popen:
    """Start tests/zenoh_intruder.py putting ``packets`` for ``seconds``."""
    f = work / f"{tag}.jsonl"
    f.write_text("".join(json.dumps({"key": k, "payload": p.decode()}) + "\n"
                         for k, p in packets))
    cmd = python_cmd("tests.zenoh_intruder", "--packets", str(f), "--seconds", str(seconds))
    cmd += ["--connect", connect] if connect else ["--listen", str(listen)]
    if answer:
        cmd.append("--answer-policies")
    out = open(work / f"{tag}.out", "w")  # noqa: SIM115
    return procs.start(tag, cmd, out)


# ---- point 1: restart is resumption ---------------------------------------------------------


@pytest.mark.parametrize("outages", [(1.0, 3.0), pytest.param((10.0, 30.0),
                                                                marks=pytest.mark.slow)],
                         ids=["1s+3s", "10s+30s"])
def test_ground_station_restart_after_an_outage_loses_nothing(procs, tmp_path, outages):
    """kill -9 at step ≥ 9, restarted ``outage`` seconds later on the same log: the agents
    re-attach (the restarted station's incarnation), re-send what it missed, and nothing is
    closed silent — every step equals the world's. The two outages of a pair are two
    independent missions flown side by side (own SITL, ports, log), so the test waits out
    the longer outage only."""
    c, period = 3, 0.1
    runs = []
    for outage in outages:
        # agents fly on without the station at about (c·period + policy_timeout) per period;
        # the mission must outlast the outage, and the outage stay within 30 re-sendable
        # periods (Agent.MAX_RESEND) with a wide margin for the restart itself, which takes
        # seconds on a loaded machine (the suite runs on two workers): 30 · 1.3 s = 39 s for
        # outages up to 10 s, 30 · 2.3 s = 69 s for 30 s
        policy_timeout = 1.0 if outage <= 10 else 2.0
        per_step = (c * period + policy_timeout) / c
        steps = 12 + int((outage + 5.0) / per_step) + 30  # (+5 s: the restart itself, loaded)
        steps -= steps % c
        work = tmp_path / f"outage{outage:g}"
        work.mkdir()
        run = launch(procs, work, c=c, steps=steps, period=period, step_timeout=0.5,
                     history_timeout=0.5, policy_timeout=policy_timeout, timeout=150)
        runs.append((outage, run, steps, work))
    killed_at, down = {}, {}
    for outage, run, _, _ in runs:
        wait_until(lambda run=run: closed_steps(run.log) >= 9, 40, "9 steps closed")
        assert run.gcs is not None
        os.kill(run.gcs.pid, signal.SIGKILL)
        down[outage] = time.monotonic()  # each run's outage from its own kill
        run.gcs.wait(5)
        killed_at[outage] = closed_steps(run.log)
    for outage, run, _, _ in sorted(runs, key=lambda r: down[r[0]] + r[0]):
        time.sleep(max(0.0, down[outage] + outage - time.monotonic()))
        run.start_gcs()
    for outage, run, steps, work in runs:
        finish(run, 120)
        assert_recorded_as_the_world(run, steps, c, restarts=1)
        recs = run.records()
        restart = next(r for r in recs if r["kind"] == "restart")
        assert restart["next_step"] == killed_at[outage] + 1 and restart["incarnation"] == 2
        for i in (1, 2):
            text = lines(work / f"agent{i}.out")
            back = [j for j, x in enumerate(text) if "ground station incarnation 2" in x]
            assert back, f"outage {outage:g} s: agent {i} never re-attached"
            assert any(" policy:" in x for x in text[back[0]:]), \
                f"outage {outage:g} s: agent {i}: no plan after"


# ---- point 2: plausibility, not just schema ---------------------------------------------------


def _status(agent: int, step: int, seq: int = 10_000) -> msg.StatusPacket:
    return msg.StatusPacket(NAME, agent, seq, step, 0, RADAR[agent - 1], 1, "policy",
                            time.time())


def test_forged_and_replayed_status_packets_are_rejected(procs, tmp_path):
    """A status of step 50 without the key, one signed by an earlier run (copied verbatim from
    its log), one with a forged MAC, and a copy of a genuine status of this run: each rejected
    by its reason; nothing closes early, every step equals the world's."""
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    with type(procs)() as p0:
        r0 = launch(p0, earlier, c=3, steps=51, period=0.01, step_timeout=0.5)
        assert r0.gcs is not None and r0.gcs.wait(60) == 0, r0.gcs_out()
    copied = next(r for r in r0.records() if r["kind"] == "packet" and r["accepted"]
                  and "/status" in r["key"] and json.loads(r["packet"])["step"] >= 45)
    steps, c = 45, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1, step_timeout=0.5,
                 history_timeout=0.5, policy_timeout=0.3)
    keys = msg.Keys(NAME)
    wait_until(lambda: closed_steps(run.log) >= 3, 40, "3 steps closed")
    genuine = next(r for r in run.records() if r["kind"] == "packet" and r["accepted"]
                   and "/status" in r["key"])
    wrong_key = PacketAuth(os.urandom(32), new_instance(), 1)
    forged = json.loads(msg.encode(_status(1, 50)))
    instance = run.records()[0]["instance"]  # sniffable: every packet carries it
    forged |= {"instance": instance, "incarnation": 1, "mac": "0" * 64}
    packets = [(keys.status(1), msg.encode(_status(1, 50))),
               (keys.status(2), msg.encode(_status(2, 50), wrong_key)),
               (keys.status(1), json.dumps(forged).encode()),
               (copied["key"], copied["packet"].encode()),
               (genuine["key"], genuine["packet"].encode())]
    bad = intruder(procs, tmp_path, packets, connect=run.endpoint, seconds=3.0)
    finish(run)
    assert bad.wait(10) == 0
    summary = assert_recorded_as_the_world(run, steps, c)
    rejected = summary["rejected"]
    assert rejected.get("unauthenticated", 0) >= 2, rejected
    assert rejected.get("wrong_instance", 0) >= 2 and rejected.get("replayed", 0) >= 1, \
        rejected


def test_forged_histories_for_future_periods_are_rejected(procs, tmp_path):
    """Agent-1 histories of periods 4–16 (radar on every step) from a process without the key:
    rejected (unauthenticated), the station plans from the real ones, every step is the
    world's."""
    steps, c = 45, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1, step_timeout=0.5,
                 history_timeout=0.5, policy_timeout=0.3)
    keys = msg.Keys(NAME)
    packets = []
    for k in range(4, 17):
        entries = tuple(msg.HistoryEntry(t, RADAR[0], 1, "policy")
                        for t in range(k * c, k * c + c))
        pkt = msg.HistoryPacket(NAME, 1, 100 + k, k, k * c, k * c + c, 0, entries, time.time())
        packets.append((keys.history(1), msg.encode(pkt)))
    wait_until(lambda: closed_steps(run.log) >= 0, 40, "the first step closed")
    bad = intruder(procs, tmp_path, packets, connect=run.endpoint, seconds=4.0)
    finish(run)
    assert bad.wait(10) == 0
    summary = assert_recorded_as_the_world(run, steps, c)
    assert summary["rejected"].get("unauthenticated", 0) >= 13, summary["rejected"]
    # the periods were closed with the genuine histories (none marginalised)
    periods = [r for r in run.records() if r["kind"] == "period"]
    assert all(not r["missing"] for r in periods)


# ---- point 3: who may steer --------------------------------------------------------------------


def test_endpoint_taken_over_while_the_station_is_down(procs, tmp_path):
    """The ground station is killed; for 3 s a process listens on its endpoint, holds its
    liveliness token, publishes policies of epoch 912 (radar on every step) and answers the
    agents' policy queries with them. No agent adopts them (they are not signed with the
    mission key); the restarted station regains control and every step equals the world's."""
    steps, c = 60, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1, step_timeout=0.5,
                 history_timeout=0.5, policy_timeout=0.3)
    keys = msg.Keys(NAME)
    packets = []
    for i in (1, 2):
        n_o = MODEL.n_observations[i - 1]
        rules = tuple(tuple([RADAR[i - 1]] * n_o**t) for t in range(3))
        pkt = msg.PolicyPacket(NAME, i, 0, 912, 0, n_o, rules, 0.0, time.time())
        packets.append((keys.policy(i), msg.encode(pkt)))
    wait_until(lambda: closed_steps(run.log) >= 9, 40, "9 steps closed")
    assert run.gcs is not None
    os.kill(run.gcs.pid, signal.SIGKILL)
    run.gcs.wait(5)
    time.sleep(0.3)
    bad = intruder(procs, tmp_path, packets, listen=run.endpoint, seconds=3.0, answer=True)
    assert bad.wait(20) == 0, (tmp_path / "intruder.out").read_text()
    run.start_gcs()
    finish(run)
    assert_recorded_as_the_world(run, steps, c, restarts=1)
    for i in (1, 2):
        text = lines(tmp_path / f"agent{i}.out")
        epochs = {int(m.group(1)) for x in text
                  if (m := re.search(r"agent \d+: step \d+ epoch (\d+)", x))}
        assert max(epochs) <= (steps - 1) // c, epochs  # never 912
        assert any("unauthenticated" in x for x in text), f"agent {i} saw no forged policy"

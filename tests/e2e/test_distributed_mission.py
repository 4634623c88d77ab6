"""End to end with real processes on loopback: the SITL mock (MAVLink over UDP), one agent
process per MAV and the ground station (zenoh peers on free TCP ports), step period 0.02 s,
exact solves. Every process is stopped by its PID in a finaliser."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rhodec_mav.experiments.simulate import PeriodicPlanner, simulate_episode
from rhodec_mav.mission import load_mission
from rhodec_mav.runtime.mission_log import read_log
from rhodec_mav.runtime.processes import (
    agent_cmd,
    free_port,
    gcs_cmd,
    python_cmd,
    start_sitl,
)
from tests.conftest import REPO
from tests.runtime_harness import lines, wait_until

MISSION = str(REPO / "missions" / "two_mav_tracking.toml")
PERIOD = 0.02


def launch(procs, tmp_path, c, steps, *, step_timeout=1.0, history_timeout=0.5, period=PERIOD):
    options = ["--c", str(c), "--steps", str(steps), "--seed", "0",
               "--step-period", str(period), "--policy-timeout", "5",
               "--history-timeout", str(history_timeout), "--startup-timeout", "20"]
    _, ports = start_sitl(procs, MISSION, 0, steps, step_timeout, tmp_path / "truth.jsonl")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gcs_out = open(tmp_path / "gcs.out", "w")  # noqa: SIM115
    gcs = procs.start("gcs", gcs_cmd(MISSION, endpoint, tmp_path / "log.jsonl", options + [
        "--exact", "--summary-json", str(tmp_path / "summary.json"), "--timeout", "60"]),
        gcs_out)
    options = options + ["--mission-key", str(tmp_path / "log.jsonl.key")]  # agents only
    agents = []
    procs.agent_endpoints = []
    for i, port in enumerate(ports, 1):
        out = open(tmp_path / f"agent{i}.out", "w")  # noqa: SIM115
        listen = f"tcp/127.0.0.1:{free_port()}"  # so that a test can reach the agent directly
        procs.agent_endpoints.append(listen)
        agents.append(procs.start(f"agent{i}", agent_cmd(MISSION, i, port, endpoint, options
                                                         + ["--listen", listen]), out))
    return gcs, agents, ports, endpoint, options


def simulator(c, steps):
    m = load_mission(MISSION)
    return simulate_episode(m.model, PeriodicPlanner(m.planner, m.horizon, c), 0, steps)


@pytest.mark.parametrize(("c", "steps"), [(3, 51), (2, 16), (1, 9)])
def test_distributed_run_equals_the_in_process_simulator(procs, tmp_path, c, steps):
    gcs, agents, _, _, _ = launch(procs, tmp_path, c, steps)
    assert gcs.wait(90) == 0, (tmp_path / "gcs.out").read_text()[-2000:]
    for a in agents:
        assert a.wait(20) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    ep = simulator(c, steps)
    assert summary["joint_actions"] == ep.joint_actions.tolist()
    assert summary["total_reward"] == pytest.approx(ep.total(), abs=1e-12)
    assert summary["observations"] == ep.observations.tolist()
    records, problems = read_log(tmp_path / "log.jsonl")
    assert not problems
    policies = [r for r in records if r["kind"] == "policy"]
    assert [r["start_step"] for r in policies] == list(range(0, steps, c))  # one per period
    assert sum(1 for r in records if r["kind"] == "period") == len(policies) - 1
    # the agents switched at the step each policy names
    for i in (1, 2):
        for line in lines(tmp_path / f"agent{i}.out"):
            if " epoch " in line and line.split()[2] == "step":
                step, epoch = int(line.split()[3]), int(line.split()[5])
                assert epoch == step // c and "policy:" in line, line
    # ground truth of the world agrees: every MAV acted in every step
    truth = [json.loads(x) for x in lines(tmp_path / "truth.jsonl")[1:]]
    assert [t["joint_action"] for t in truth] == ep.joint_actions.tolist()
    assert all(all(t["acted"]) and t["reason"] == "all" for t in truth)
    out = subprocess.run(python_cmd("rhodec_mav.cli.main", "replay", str(tmp_path / "log.jsonl")),
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0 and "everything matches the log" in out.stdout
    assert f"{summary['total_reward']:.6f}" in out.stdout


def test_killed_agent_restarts_fetches_its_policy_and_continues(procs, tmp_path):
    steps, c = 36, 3
    gcs, agents, ports, endpoint, options = launch(procs, tmp_path, c, steps, step_timeout=0.25,
                                                   history_timeout=0.4)
    a2 = tmp_path / "agent2.out"
    wait_until(lambda: any(" step 10 " in x for x in lines(a2)), 30, "agent 2 at step 10")
    os.kill(agents[1].pid, signal.SIGKILL)
    agents[1].wait(5)
    log = tmp_path / "log.jsonl"

    def marginalised():
        try:
            recs, _ = read_log(log)
        except Exception:  # noqa: BLE001 - the log is being written
            return False
        return any(r["kind"] == "period" and r["missing"] == [2] for r in recs)

    wait_until(marginalised, 30, "a period marginalised over agent 2")
    out = open(tmp_path / "agent2-restart.out", "w")  # noqa: SIM115
    restarted = procs.start("agent2b", agent_cmd(MISSION, 2, ports[1], endpoint, options), out)
    assert gcs.wait(90) == 0, (tmp_path / "gcs.out").read_text()[-2000:]
    assert agents[0].wait(20) == 0 and restarted.wait(20) == 0
    text = lines(tmp_path / "agent2-restart.out")
    start = next(x for x in text if "starting at step" in x)
    first_step = int(start.split("starting at step ")[1].split()[0])
    epoch = int(start.split("epoch ")[1])
    assert first_step == epoch * c and first_step >= 12
    assert any("policy:" in x for x in text)  # it went back to planned decisions
    records, _ = read_log(log)
    periods = [r for r in records if r["kind"] == "period"]
    missing = [r["period"] for r in periods if r["missing"] == [2]]
    assert missing and all(3 <= k for k in missing)
    later = [r for r in periods if r["period"] > max(missing)]
    assert later and all(r["used"]["2"] is not None for r in later)  # histories again
    alive = [(r["agent"], r["alive"]) for r in records if r["kind"] == "alive"]
    assert (2, False) in alive and alive.count((2, True)) >= 2
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert len(summary["joint_actions"]) == steps
    assert [k for k, _ in summary["marginalised_periods"]] == missing


def test_bad_packets_status_and_kill_of_the_ground_station(procs, tmp_path):
    from rhodec_mav.runtime import messages as msg
    from rhodec_mav.runtime.transport import ZenohTransport

    steps = 51
    gcs, agents, _, endpoint, _ = launch(procs, tmp_path, 3, steps, period=0.1)
    keys = msg.Keys("two_mav_tracking")
    a1 = tmp_path / "agent1.out"
    wait_until(lambda: any(" step 5 " in x for x in lines(a1)), 30, "agent 1 at step 5")
    with ZenohTransport(connect=[endpoint, *procs.agent_endpoints]) as t:
        time.sleep(0.3)
        t.put(keys.history(1), b"\xffnot json")
        t.put(keys.history(1), json.dumps({"schema": "rhodec-mav/runtime"}).encode())
        other = msg.StatusPacket("another_mission", 1, 0, 3, 0, 0, 1, "policy", 0.0)
        t.put(keys.status(1), msg.encode(other))
        t.put("rhodec/two_mav_tracking/agent/7/status", msg.encode(msg.StatusPacket(
            "two_mav_tracking", 7, 0, 3, 0, 0, 1, "policy", 0.0)))
        t.put(keys.policy(1), b"{}")
        t.put(keys.policy(2), msg.encode(msg.PolicyPacket(
            "another_mission", 2, 0, 50, 0, 4, ((0,),), 0.0, 0.0)))
        time.sleep(0.5)
    out = subprocess.run(
        python_cmd("rhodec_mav.cli.main", "status", "--mission", MISSION, "--connect", endpoint),
        capture_output=True, text=True, timeout=30, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "ground station up" in out.stdout and "agents alive (liveliness): 1, 2" in out.stdout
    want = "rejected packets 4 (malformed 1, version 1, wrong_mission 1, unknown_agent 1)"
    assert want in out.stdout
    rows = [x.split() for x in out.stdout.splitlines() if x.strip()[:1] in "12"]
    assert [r[:2] for r in rows] == [["1", "yes"], ["2", "yes"]]
    # both agents are still flying and counted the bad policies
    wait_until(lambda: any(" step 20 " in x for x in lines(a1)), 30, "agent 1 at step 20")
    assert any("rejected packet" in x for x in lines(a1))
    assert any("rejected packet" in x for x in lines(tmp_path / "agent2.out"))
    os.kill(gcs.pid, signal.SIGKILL)  # the log must survive a kill
    gcs.wait(5)
    records, problems = read_log(tmp_path / "log.jsonl")
    assert len(problems) <= 1
    assert sum(1 for r in records if r["kind"] == "packet" and not r["accepted"]) == 4
    assert sum(1 for r in records if r["kind"] == "step") >= 15
    rep = subprocess.run(python_cmd("rhodec_mav.cli.main", "replay", str(tmp_path / "log.jsonl")),
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert rep.returncode == 0 and "everything matches the log (the run did not finish)" in \
        rep.stdout


def test_demo_command(tmp_path):
    out = subprocess.run(
        python_cmd("rhodec_mav.cli.main", "demo", "--period", "0", "--steps", "9",
                   "--workdir", str(tmp_path)),
        capture_output=True, text=True, timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "step   8 |" in out.stdout and "joint actions and total EQUAL" in out.stdout
    assert "turn_taking_cr (in-process)" in out.stdout


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(d.name))
    return kids


def _interactive_sigint() -> None:
    """In the child: SIGINT as in a terminal. A shell without job control starts background
    jobs with SIGINT ignored, and Python keeps an inherited SIG_IGN (no KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_demo_stops_every_process_on_ctrl_c(tmp_path):
    proc = subprocess.Popen(
        python_cmd("rhodec_mav.cli.main", "demo", "--period", "0.5", "--workdir", str(tmp_path)),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO)), preexec_fn=_interactive_sigint)
    try:
        wait_until(lambda: len(_children(proc.pid)) >= 4, 30, "the demo's 4 processes")
        kids = _children(proc.pid)
        wait_until(lambda: (tmp_path / "mission-log.jsonl").exists(), 30, "the mission log")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 130
        for k in kids:
            wait_until(lambda k=k: not Path(f"/proc/{k}").exists()
                       or "Z" in Path(f"/proc/{k}/stat").read_text().split(")")[1][:3], 10,
                       f"child {k} to stop")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert sys.executable  # keep the import used

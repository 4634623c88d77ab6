"""MAVLink 2 signing end to end (issue #8): SITL mock, agents and ground station as processes
with signing on; a process without the key that commands the MAVs throughout the mission moves
no payload — the world counts exactly the agents' actions, the mission equals the in-process
simulator — while the same intruder *with* the key is obeyed (so the test can fail)."""

from __future__ import annotations

import json
import os
import subprocess

from rhodec_mav.experiments.simulate import PeriodicPlanner, simulate_episode
from rhodec_mav.mission import load_mission
from rhodec_mav.runtime.processes import Processes, python_cmd
from tests.runtime_harness import MISSION, REPO, launch, lines, truth, wait_until


def intruder(procs: Processes, port: int, seconds: float, key: str | None = None
             ) -> subprocess.Popen[str]:
    cmd = python_cmd("tests.mav_intruder", "--port", str(port), "--seconds", str(seconds))
    if key:
        cmd += ["--key", key]
    return procs.start(f"intruder-{port}-{bool(key)}", cmd, subprocess.PIPE)


def result(proc: subprocess.Popen[str]) -> dict:
    out, _ = proc.communicate(timeout=30)
    return json.loads(out.strip().splitlines()[-1])


def test_signed_mission_ignores_an_intruder_without_the_key(procs, tmp_path):
    key = tmp_path / "mav.key"
    key.write_text(os.urandom(32).hex())
    steps, c = 15, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.1,
                 sitl_extra=["--signing-key", str(key), "--linger", "60"],
                 agent_extra=["--signing-key", str(key)])
    wait_until(lambda: any(" step 1 " in x for x in lines(tmp_path / "agent1.out")), 30,
               "agent 1 flying")
    # two intruders without the key, one per MAV, for most of the mission
    bad = [intruder(procs, port, 1.0) for port in run.ports]
    got = [result(p) for p in bad]
    assert run.gcs is not None and run.gcs.wait(60) == 0, run.gcs_out()
    for a in run.agents:
        assert a.wait(20) == 0
    for g in got:
        assert g["sent"] >= 30
        assert g["acks"] == {} and g["heard"] == {}  # not even a heartbeat back
    # the world counted exactly the planned actions: same run as the simulator
    m = load_mission(MISSION)
    ep = simulate_episode(m.model, PeriodicPlanner(m.planner, m.horizon, c), 0, steps)
    world = truth(tmp_path)
    assert [t["joint_action"] for t in world] == ep.joint_actions.tolist()
    assert all(all(t["acted"]) and t["reason"] == "all" for t in world)
    assert run.summary()["joint_actions"] == ep.joint_actions.tolist()
    # control: the same intruder with the key is obeyed by the (still lingering) mock
    good = result(intruder(procs, run.ports[0], 0.3, str(key)))
    assert good["acks"].get("ACCEPTED", 0) > 0, good


def test_agent_without_the_key_cannot_fly_a_signed_mav(procs, tmp_path):
    key = tmp_path / "mav.key"
    key.write_text("a passphrase for the test")
    run = launch(procs, tmp_path, c=3, steps=6, period=0.05,
                 sitl_extra=["--signing-key", str(key), "--linger", "60"], start_agents=False)
    out = subprocess.run(
        python_cmd("rhodec_mav.runtime.agent", "--mission", MISSION, "--agent", "1",
                   "--mavlink", f"udpout:127.0.0.1:{run.ports[0]}", "--connect", run.endpoint,
                   *run.options, "--mission-key", str(run.key_path), "--startup-timeout", "1.5"),
        capture_output=True, text=True, timeout=60, cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert out.returncode == 2
    assert "rhodec-agent: error: no HEARTBEAT from system 1" in out.stderr
    assert not truth(tmp_path)  # the world never advanced

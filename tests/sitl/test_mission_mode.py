"""``rhodec-sitl --mission FILE``: the mission's world as a process (what ``rhodec-gcs demo`` and
the e2e tests start), the first stdout line the vehicles' ports, and one line, exit 2, for a
mission the mock cannot simulate or options that contradict the mission file."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from pymavlink import mavutil

from tests.conftest import REPO
from tests.sitl.test_vehicle import command, recv

MAV_MISSION = str(REPO / "missions" / "two_mav_tracking.toml")


def sitl(*args: str, **kw) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "sitl_mock", *args], capture_output=True,
                          text=True, timeout=60, env=env, **kw)


def test_a_mission_it_cannot_simulate_is_refused_in_one_line(tmp_path, problems_dir):
    mission = tmp_path / "tiger.toml"
    mission.write_text(
        '[mission]\nname = "tiger"\nhorizon = 2\nfallback = "first_action"\n'
        f'[domain]\nkind = "dpomdp"\nfile = "{problems_dir / "dectiger.dpomdp"}"\n')
    out = sitl("--mission", str(mission), "--base-port", "0")
    assert out.returncode == 2 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rhodec-sitl: error: mission tiger")
    assert "camera, radar" in lines[0] and "Traceback" not in out.stderr


def test_bad_mission_file_and_contradicting_options_are_one_line(tmp_path):
    out = sitl("--mission", str(tmp_path / "nope.toml"))
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "nope.toml" in out.stderr and "Traceback" not in out.stderr
    out = sitl("--mission", MAV_MISSION, "--mavs", "3")
    assert out.returncode == 2 and "--mavs and --topology come from the mission file" in out.stderr


def test_mission_mode_prints_the_ports_first_and_runs_the_missions_world(tmp_path):
    truth = tmp_path / "truth.jsonl"
    mission = tmp_path / "seven.toml"
    text = open(MAV_MISSION, encoding="utf-8").read()
    assert "\nseed = 0\n" in text
    mission.write_text(text.replace("\nseed = 0\n", "\nseed = 7\n"))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_mock", "--mission", str(mission), "--base-port", "0",
         "--steps", "1", "--step-timeout", "0.05", "--heartbeat", "0.1", "--linger", "0.2",
         "--ground-truth", str(truth)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        ports = json.loads(proc.stdout.readline())["ports"]
        assert len(ports) == 2
        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports[0]}", source_system=255,
                                       dialect="common")
        try:
            c.mav.heartbeat_send(6, 8, 0, 0, 0)
            recv(c, "HEARTBEAT", 1, timeout=5)
            # MAV 1 takes a photo at step 0; MAV 2 is silent: the step resolves at its deadline
            assert command(c, 100, 2000, 0, 0, 1, 1).result == 0
            recv(c, "DEBUG_VECT", 100, time_usec=0, timeout=3)
        finally:
            c.close()
        assert proc.wait(timeout=20) == 0  # the one step is over: linger, then exit
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    header = json.loads(truth.read_text().splitlines()[0])
    assert header["seed"] == 7 and header["n_mavs"] == 2  # the mission's seed and team

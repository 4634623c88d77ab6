"""The world-hash exchange with real processes: ``rhodec-gcs run`` for an edited mission against
``rhodec-sitl`` running the default mission refuses to start, naming both hashes (exit 2, in
bounded time); against vehicles that offer no hash (a real autopilot) the mission runs, with a
logged warning. ``rhodec-sitl --mission`` simulates an edited MAV tracking mission (three
MAVs) and publishes that mission's hash."""

from __future__ import annotations

import subprocess
import time

import pytest
from pymavlink import mavutil

from rhodec_mav.mission import load_mission
from rhodec_mav.runtime.processes import agent_cmd, free_port, gcs_cmd, start_sitl
from rhodec_mav.runtime.world_check import HASH_PARAMS, hash_from_words, mission_world_hash
from sitl_mock.mission import SitlMission
from sitl_mock.world import World
from tests.conftest import REPO

MISSION = REPO / "missions" / "two_mav_tracking.toml"
OPTIONS = ["--steps", "6", "--step-period", "0", "--seed", "0", "--startup-timeout", "20",
           "--policy-timeout", "5"]


def KEY(tmp_path):  # noqa: N802 - the agents' --mission-key option (LOG.key of log.jsonl)
    return ["--mission-key", str(tmp_path / "log.jsonl.key")]


def edited(tmp_path, old="p_stay = [0.85, 0.6]", new="p_stay = [0.8, 0.6]"):
    text = MISSION.read_text()
    assert old in text
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize("agents_mission", ["default", "edited"])
def test_gcs_refuses_an_edited_mission_against_a_default_sitl(procs, tmp_path, agents_mission):
    mine = edited(tmp_path)
    want, theirs = mission_world_hash(load_mission(mine)), mission_world_hash(load_mission(MISSION))
    assert want != theirs
    _sitl, ports = start_sitl(procs, str(MISSION), 0, 6, 1.0)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    gcs = procs.start("gcs", gcs_cmd(str(mine), endpoint, tmp_path / "log.jsonl", OPTIONS),
                      subprocess.PIPE, subprocess.PIPE)
    agent_file = MISSION if agents_mission == "default" else mine
    # an agent that sees the mismatch itself waits until the station asks for its report, at
    # most its startup timeout: the station refuses on the first report and never asks the
    # other agent, which then waits all of it (8 s here; the station's stays 20 s)
    agent_opts = OPTIONS + KEY(tmp_path) + (["--startup-timeout", "8"]
                                             if agents_mission == "edited" else [])
    agents = [procs.start(f"agent {i}",
                          agent_cmd(str(agent_file), i, port, endpoint, agent_opts),
                          subprocess.PIPE, subprocess.PIPE) for i, port in enumerate(ports, 1)]
    out, err = gcs.communicate(timeout=60)
    elapsed = time.monotonic() - t0
    assert gcs.returncode == 2, out + err
    # one line, besides a warning that the machine stalled the station (stall_clock.py)
    lines = [x for x in err.strip().splitlines() if "runtime.stall_clock" not in x]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("rhodec-gcs: error: mission two_mav_tracking: agent ")
    assert f"simulates world model {theirs}" in lines[0]
    assert f"this mission's model is {want}" in lines[0]
    assert elapsed < 30, elapsed  # well inside the startup timeout of 20 s + start-up
    assert "step   0" not in out  # no step was flown
    if agents_mission == "edited":  # the agents see the mismatch themselves and refuse too
        for a in agents:
            a_out, a_err = a.communicate(timeout=30)
            assert a.returncode == 2, a_err
            last = a_err.strip().splitlines()[-1]
            assert last.startswith("rhodec-agent: error: mission two_mav_tracking: the vehicle "
                                   f"simulates world model {theirs}") and want in last


def test_a_vehicle_without_a_hash_still_flies_with_a_warning(procs, tmp_path):
    s = load_mission(MISSION)
    world = World(s.model, s.model.n_agents, 0, step_timeout=1.0, n_steps=6)
    with SitlMission(s.model, 0, world=world) as sitl:  # no world hash: no RDEC_MHASH params
        assert sitl.world_hash is None
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        gcs = procs.start("gcs", gcs_cmd(str(MISSION), endpoint, tmp_path / "log.jsonl",
                                         OPTIONS + ["--exact"]), subprocess.PIPE, subprocess.PIPE)
        logs = tmp_path / "logs"
        agents = [procs.start(f"agent {i}", agent_cmd(str(MISSION), i, port, endpoint,
                                                      [*OPTIONS, "--log-dir", str(logs),
                                                       *KEY(tmp_path)]),
                              subprocess.DEVNULL, subprocess.DEVNULL)
                  for i, (_h, port) in enumerate(sitl.addresses, 1)]
        out, err = gcs.communicate(timeout=90)
        for a in agents:
            a.wait(30)
    assert gcs.returncode == 0, out + err
    assert "step   5" in out
    assert "agent 1's vehicle offers no world-model hash" in err
    text = (logs / "agent-1.log").read_text()
    assert "WARNING rhodec_mav.runtime.world_check: agent 1's vehicle offers no world-model " \
           "hash" in text
    assert "agent 1: step 5 " in text


def test_the_sitl_simulates_an_edited_mission_and_publishes_its_hash(procs, tmp_path):
    three = edited(tmp_path, "mav_positions = [0, 3]", "mav_positions = [0, 1, 3]")
    _sitl, ports = start_sitl(procs, str(three), 0, 6, 1.0)
    assert len(ports) == 3
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports[2]}", source_system=3,
                                      source_component=191)
    try:
        values: dict[str, float] = {}
        end = time.monotonic() + 10
        while len(values) < len(HASH_PARAMS) and time.monotonic() < end:
            for name in HASH_PARAMS:
                if name not in values:
                    conn.mav.param_request_read_send(3, 1, name.encode(), -1)
            t = time.monotonic() + 0.3
            while time.monotonic() < t:
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if m is not None:
                    values[m.param_id] = m.param_value
    finally:
        conn.close()
    got = hash_from_words([values[n] for n in HASH_PARAMS])
    assert got == mission_world_hash(load_mission(three)) != mission_world_hash(
        load_mission(MISSION))


def test_the_sitl_refuses_a_dpomdp_file_as_its_mission_in_one_line(tmp_path):
    import sys

    from rhodec_mav.domains.benchmarks import benchmark_model
    from rhodec_mav.domains.dpomdp import dumps_dpomdp

    f = tmp_path / "dectiger.dpomdp"
    f.write_text(dumps_dpomdp(benchmark_model("dectiger")))
    out = subprocess.run([sys.executable, "-m", "sitl_mock", "--mission", str(f), "--base-port",
                          "0"], capture_output=True, text=True, timeout=60, cwd=REPO)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and out.stdout == "" and len(lines) == 1, out.stderr
    assert "is a .dpomdp model, not a mission file" in lines[0]

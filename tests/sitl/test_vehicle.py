"""The mock vehicles over real loopback UDP, spoken to with raw pymavlink; and the CLI."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from rhodec_mav.domains.mav_tracking import mav_tracking_model  # noqa: E402
from sitl_mock.faults import MavFaults  # noqa: E402
from sitl_mock.mission import SitlMission  # noqa: E402
from sitl_mock.world import read_ground_truth  # noqa: E402

MODEL = mav_tracking_model()


@pytest.fixture
def mission():
    m = SitlMission(MODEL, seed=5, step_timeout=0.5, heartbeat_interval=0.1,
                    telemetry_interval=0.05,
                    faults={2: MavFaults(silent_at_step=1)})
    m.start()
    yield m
    m.stop()


@pytest.fixture
def client(mission):
    host, port = mission.addresses[0]
    c = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=255,
                                   source_component=190, dialect="common")
    c.mav.heartbeat_send(6, 8, 0, 0, 0)
    yield c
    c.close()


def recv(c, mtype, comp=None, timeout=10.0, **match):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = c.recv_match(type=mtype, blocking=True, timeout=0.05)
        if m is None or (comp is not None and m.get_srcComponent() != comp):
            continue
        if all(getattr(m, k) == v for k, v in match.items()):
            return m
    raise AssertionError(f"no {mtype} {match} within {timeout} s")


def command(c, comp, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    c.mav.command_long_send(1, comp, cmd, 0, *p)
    return recv(c, "COMMAND_ACK", comp, command=cmd)


def test_autopilot_heartbeat_telemetry_and_commands(client):
    hb = recv(client, "HEARTBEAT", 1)
    assert hb.get_srcSystem() == 1 and hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    cam = recv(client, "HEARTBEAT", 100)
    assert cam.type == mavutil.mavlink.MAV_TYPE_CAMERA
    pos = recv(client, "GLOBAL_POSITION_INT", 1)
    assert abs(pos.lat / 1e7 - 47.397742) < 1e-6 and pos.relative_alt == 20000
    recv(client, "SYS_STATUS", 1)
    assert command(client, 1, 512, 148).result == 0  # REQUEST_MESSAGE AUTOPILOT_VERSION
    ver = recv(client, "AUTOPILOT_VERSION", 1)
    assert ver.capabilities & mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert command(client, 1, 400, 1).result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED  # arm
    assert command(client, 1, 512, 9999).result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
    assert command(client, 1, 181, 0, 1).result == 0  # relay 0 on
    assert recv(client, "RELAY_STATUS", 1, on=1).present == 1
    assert command(client, 1, 181, 3, 1).result == mavutil.mavlink.MAV_RESULT_DENIED


def test_camera_protocol_and_detection(client, mission):
    assert command(client, 100, 512, 259).result == 0
    info = recv(client, "CAMERA_INFORMATION", 100)
    assert info.flags & mavutil.mavlink.CAMERA_CAP_FLAGS_CAPTURE_IMAGE
    assert command(client, 100, 530, 0, 0).result == 0  # SET_CAMERA_MODE image
    assert command(client, 100, 2000, 0, 0, 1, 1).result == 0  # capture, step 0
    img = recv(client, "CAMERA_IMAGE_CAPTURED", 100, timeout=3.0)  # sent first
    det = recv(client, "DEBUG_VECT", 100)
    rec = mission.world.result(0)
    assert rec is not None and rec.acted == (True, False)  # MAV 2 never acted: deadline
    assert det.name == "RDEC_DET" and det.time_usec == 0 and det.x == rec.delivered[0]
    assert img.image_index == 0 and img.capture_result == 1
    # radar measurement without radar power is denied
    assert command(client, 1, 31010, 2).result == mavutil.mavlink.MAV_RESULT_DENIED
    # re-request of the detection of step 0
    assert command(client, 100, 512, 250, 0).result == 0
    assert recv(client, "DEBUG_VECT", 100, time_usec=0).x == det.x


def test_silent_mav_stops_talking_at_its_step(mission):
    host, port = mission.addresses[1]
    c = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=255, dialect="common")
    try:
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        recv(c, "HEARTBEAT", 1)
        mission.world.act(0, 0, 0)
        assert mission.world.wait(0, 2.0) is not None  # step 0 resolves by deadline
        time.sleep(0.2)
        while c.recv_match(blocking=False) is not None:
            pass
        assert c.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is None
    finally:
        c.close()


def test_cli_help_and_short_run(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    out = subprocess.run([sys.executable, "-m", "sitl_mock", "--help"], capture_output=True,
                         text=True, timeout=30, env=env)
    assert out.returncode == 0 and "rhodec-sitl" in out.stdout and "--loss" in out.stdout
    truth = tmp_path / "truth.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl_mock", "--base-port", "0", "--steps", "2",
         "--step-timeout", "0.05", "--heartbeat", "0.1", "--ground-truth", str(truth),
         "--duration", "10"],
        stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        port = int(line.split("udp 127.0.0.1:")[1].split()[0])
        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                       dialect="common")
        try:
            c.mav.heartbeat_send(6, 8, 0, 0, 0)
            recv(c, "HEARTBEAT", 1, timeout=5)
            for step in range(2):
                assert command(c, 100, 2000, 0, 0, 1, step + 1).result == 0
                recv(c, "DEBUG_VECT", 100, time_usec=step, timeout=3)
        finally:
            c.close()
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        proc.stdout.close()
    header, recs = read_ground_truth(truth)
    assert header["n_mavs"] == 2 and [r.step for r in recs] == [0, 1]

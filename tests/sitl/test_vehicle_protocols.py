"""The mock vehicle's protocol servers, spoken to with raw pymavlink over loopback UDP (issue
#16): parameters, missions, FTP, message intervals, telemetry, TIMESYNC, the still camera,
STATUSTEXT for payload faults, and commands from a companion computer speaking as the vehicle's
own system."""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from sitl_mock.mission import SitlMission  # noqa: E402
from sitl_mock.mission_protocol import ftp_reply_payload  # noqa: E402
from sitl_mock.params import float32  # noqa: E402
from sitl_mock.telemetry import SENSORS, Streams  # noqa: E402
from tests.conftest import own_clock  # noqa: E402

M = mavutil.mavlink
MODEL = mav_tracking_model(mav_positions=spread_positions(1))


@pytest.fixture
def mission():
    with SitlMission(MODEL, seed=2, step_timeout=0.3) as m:
        yield m


def connect(mission, source=(255, 190)):
    host, port = mission.addresses[0]
    c = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=source[0],
                                   source_component=source[1], dialect="common")
    c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return c


@pytest.fixture
def gcs(mission):
    c = connect(mission)
    yield c
    c.close()


def recv(c, mtype, timeout=10.0, comp=None, **match):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = c.recv_match(type=mtype, blocking=True, timeout=0.05)
        if m is None or (comp is not None and m.get_srcComponent() != comp):
            continue
        if all(getattr(m, k) == v for k, v in match.items()):
            return m
    raise AssertionError(f"no {mtype} {match} within {timeout} s")


def collect(c, seconds, types):
    """The messages of ``types`` heard in ``seconds`` of this process's own running: a stall
    of the host (which stops the in-process mock too) does not count (StallClock)."""
    out = {t: [] for t in types}
    clock = own_clock()
    try:
        end = clock.now() + seconds
        while clock.now() < end:
            m = c.recv_match(blocking=True, timeout=0.05)
            if m is not None and m.get_type() in out:
                out[m.get_type()].append(m)
    finally:
        clock.stop()
    return out


def command(c, comp, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    c.mav.command_long_send(1, comp, cmd, 0, *p)
    return recv(c, "COMMAND_ACK", comp=comp, command=cmd).result


def pname(m):
    return m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id.decode()


def fetch_all(c, n_expected, timeout=3.0):
    c.mav.param_request_list_send(1, 1)
    got = {}
    end = time.monotonic() + timeout
    while len(got) < n_expected and time.monotonic() < end:
        m = c.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.05)
        if m is not None:
            got[m.param_index] = m
    return got


def param_set(c, name, value, texts=None):
    """PARAM_SET → the value in the PARAM_VALUE answer; STATUSTEXTs seen go to ``texts``."""
    c.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    answer = None
    end = time.monotonic() + 2.0  # then 0.2 s more after the answer, for its STATUSTEXT
    while time.monotonic() < end:
        m = c.recv_match(type=["PARAM_VALUE", "STATUSTEXT"], blocking=True, timeout=0.05)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            if texts is not None:
                texts.append(m.text)
        elif pname(m) == name and answer is None:
            answer, end = m.param_value, time.monotonic() + 0.2
    assert answer is not None, f"no PARAM_VALUE {name}"
    return answer


def test_parameter_list_read_and_set(mission, gcs):
    v = mission.vehicle(1)
    names = v.params.names()
    got = fetch_all(gcs, len(names))
    assert sorted(got) == list(range(len(names)))
    assert [pname(got[i]) for i in range(len(names))] == names
    assert all(m.param_count == len(names) and m.param_type == M.MAV_PARAM_TYPE_REAL32
               for m in got.values())
    values = {pname(m): m.param_value for m in got.values()}
    assert values["MAV_SYS_ID"] == 1 and values["RDEC_CAM_COMP"] == 100
    assert values["RDEC_SILENT_AT"] == -1 and values["RDEC_BATT_PCT"] == 100
    # read by name (index −1) and by index
    gcs.mav.param_request_read_send(1, 1, b"RDEC_HOVER_AGL", -1)
    assert recv(gcs, "PARAM_VALUE", param_id="RDEC_HOVER_AGL").param_value == 20.0
    gcs.mav.param_request_read_send(1, 1, b"", 3)
    assert recv(gcs, "PARAM_VALUE", param_index=3).param_id == names[3]
    # a writable parameter changes the vehicle; read-only / out of range are refused
    assert param_set(gcs, "RDEC_LOSS", 0.125) == 0.125 and v.faults.link.loss == 0.125
    assert param_set(gcs, "RDEC_LOSS", 0.0) == 0.0 and v._shaper.faults.loss == 0.0
    texts: list[str] = []
    assert param_set(gcs, "MAV_SYS_ID", 7, texts) == 1
    assert texts == ["param refused: MAV_SYS_ID is read-only"]
    assert param_set(gcs, "RDEC_CAM_FAULT", 9, texts) == 0
    assert texts[-1] == "param refused: RDEC_CAM_FAULT: 9 is outside 0..3"
    assert param_set(gcs, "RDEC_INPROG_S", 0.2) == float32(0.2)
    assert v.in_progress_delay == float32(0.2)


def test_fault_parameters_change_behaviour_and_are_announced(mission, gcs):
    texts: list[str] = []
    assert param_set(gcs, "RDEC_CAM_FAULT", 1, texts) == 1  # deny
    assert texts == ["RDEC: camera payload fault deny"]
    assert command(gcs, 100, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1) == M.MAV_RESULT_DENIED
    st = recv(gcs, "STATUSTEXT")
    assert st.severity == M.MAV_SEVERITY_WARNING and "camera fault deny" in st.text
    assert param_set(gcs, "RDEC_CAM_FAULT", 0) == 0
    assert command(gcs, 100, M.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 1) == M.MAV_RESULT_ACCEPTED
    assert param_set(gcs, "RDEC_RAD_FAULT", 2) == 2  # silent: relay command unanswered
    gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_RELAY, 0, 0, 1, 0, 0, 0, 0, 0)
    assert gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5) is None
    # sensor settings: GPS failure shows in GPS_RAW_INT and the SYS_STATUS health bits
    assert param_set(gcs, "RDEC_GPS_FAIL", 1) == 1
    assert command(gcs, 1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_RAW_INT) == 0
    assert recv(gcs, "GPS_RAW_INT").fix_type == M.GPS_FIX_TYPE_NO_FIX
    assert command(gcs, 1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS) == 0
    s = recv(gcs, "SYS_STATUS")
    assert s.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS
    assert not s.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert param_set(gcs, "RDEC_BATT_PCT", 42) == 42
    assert command(gcs, 1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_BATTERY_STATUS) == 0
    assert recv(gcs, "BATTERY_STATUS").battery_remaining == 42


def test_default_telemetry_a_ground_station_expects(mission, gcs):
    types = ["HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GPS_RAW_INT", "GLOBAL_POSITION_INT",
             "HOME_POSITION", "BATTERY_STATUS", "EXTENDED_SYS_STATE", "SYSTEM_TIME",
             "RELAY_STATUS"]
    got = collect(gcs, 2.5, types)
    assert all(got[t] for t in types), {t: len(x) for t, x in got.items()}
    hb = next(m for m in got["HEARTBEAT"] if m.get_srcComponent() == 1)
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    s = got["SYS_STATUS"][0]
    assert s.onboard_control_sensors_present == s.onboard_control_sensors_enabled == SENSORS
    assert s.onboard_control_sensors_health == SENSORS | M.MAV_SYS_STATUS_GEOFENCE  # no breach
    assert s.voltage_battery == 12600 and s.battery_remaining == 100
    assert got["GPS_RAW_INT"][0].fix_type == M.GPS_FIX_TYPE_3D_FIX
    assert got["EXTENDED_SYS_STATE"][0].landed_state == M.MAV_LANDED_STATE_IN_AIR
    first = got["SYSTEM_TIME"][0]  # the vehicle's UTC against when it came (pymavlink's stamp)
    assert abs(first.time_unix_usec / 1e6 - first._timestamp) < 5
    assert got["HOME_POSITION"][0].altitude == 488_000
    assert len(got["ATTITUDE"]) >= 5 and abs(rate(got["ATTITUDE"]) - 10.0) <= 1.0  # default
    assert all(math.isfinite(a.roll) and a.roll == 0 for a in got["ATTITUDE"])
    gcs.mav.timesync_send(0, 123456789)
    ts = recv(gcs, "TIMESYNC", ts1=123456789)
    assert ts.tc1 > 0


def rate(msgs):
    """Messages per second by the vehicle's own clock (time_boot_ms): one over the median gap
    between two messages, so a stall of the loaded machine (one long gap: the vehicle catches
    up at most one interval, it never bursts) does not count as a slower stream."""
    t = np.diff([m.time_boot_ms for m in msgs])
    return 1000.0 / float(np.median(t))


def test_set_message_interval_is_honoured_per_message(mission, gcs):
    pos, att = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE
    assert command(gcs, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, pos, 200_000) == 0  # 5 Hz
    assert recv(gcs, "MESSAGE_INTERVAL", message_id=pos).interval_us == 200_000
    assert command(gcs, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 40_000) == 0  # 25 Hz
    assert command(gcs, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYSTEM_TIME, -1) == 0
    time.sleep(0.3)
    got = collect(gcs, 3.0, ["GLOBAL_POSITION_INT", "ATTITUDE", "SYSTEM_TIME"])
    r_pos, r_att = rate(got["GLOBAL_POSITION_INT"]), rate(got["ATTITUDE"])
    print(f"measured: GLOBAL_POSITION_INT {r_pos:.2f} Hz (asked 5), ATTITUDE {r_att:.2f} Hz "
          f"(asked 25), SYSTEM_TIME {len(got['SYSTEM_TIME'])} in 3 s (off)")
    assert abs(r_pos - 5.0) <= 0.5 and 6 <= len(got["GLOBAL_POSITION_INT"]) <= 17  # no burst
    assert abs(r_att - 25.0) <= 2.5
    assert got["SYSTEM_TIME"] == []
    # read back, reset to the default (0), unknown message
    assert command(gcs, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYSTEM_TIME) == 0
    assert recv(gcs, "MESSAGE_INTERVAL", message_id=M.MAVLINK_MSG_ID_SYSTEM_TIME).interval_us == -1
    assert command(gcs, 1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_MESSAGE_INTERVAL, att) == 0
    assert recv(gcs, "MESSAGE_INTERVAL", message_id=att).interval_us == 40_000
    assert command(gcs, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, pos, 0) == 0
    assert recv(gcs, "MESSAGE_INTERVAL", message_id=pos).interval_us == 250_000
    assert command(gcs, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == M.MAV_RESULT_UNSUPPORTED


def test_request_message_for_every_stream(mission, gcs):
    for mid in mission.vehicle(1).streams.defaults:
        assert command(gcs, 1, M.MAV_CMD_REQUEST_MESSAGE, mid) == 0
        recv(gcs, M.mavlink_map[mid].msgname)


def test_streams_keep_their_rate_and_do_not_burst():
    s = Streams({1: 0.1, 2: None}, now=0.0)
    sent = sum(len(s.due(t / 1000)) for t in range(0, 1000, 7))  # 1 s, a 7 ms loop
    assert sent == 10
    s.set(2, 0.001, now=1.0)  # below the minimum interval: 100 Hz at most
    assert s.interval[2] == 0.01
    assert len(s.due(5.0)) == 2  # a stalled loop sends each due message once


def test_mission_protocol_is_empty_and_refuses_uploads(mission, gcs):
    for mtype in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                  M.MAV_MISSION_TYPE_RALLY):
        gcs.mav.mission_request_list_send(1, 1, mtype)
        assert recv(gcs, "MISSION_COUNT", mission_type=mtype).count == 0
    gcs.mav.mission_count_send(1, 1, 3, M.MAV_MISSION_TYPE_MISSION)
    assert recv(gcs, "MISSION_ACK").type == M.MAV_MISSION_DENIED
    assert "mission upload refused" in recv(gcs, "STATUSTEXT").text
    gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert recv(gcs, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_request_int_send(1, 1, 0, M.MAV_MISSION_TYPE_MISSION)
    assert recv(gcs, "MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE


def test_ftp_requests_are_answered_with_a_nak(mission, gcs):
    path = b"@PARAM/param.pck"
    req = bytes([7, 0, 0, M.MAV_FTP_OPCODE_OPENFILERO, len(path), 0, 0, 0, 0, 0, 0, 0]) + path
    gcs.mav.file_transfer_protocol_send(0, 1, 1, list(req + bytes(251 - len(req))))
    reply = bytes(recv(gcs, "FILE_TRANSFER_PROTOCOL").payload)
    assert reply[0] == 8 and reply[3] == M.MAV_FTP_OPCODE_NAK  # seq + 1, NAK
    assert reply[5] == M.MAV_FTP_OPCODE_OPENFILERO and reply[12] == M.MAV_FTP_ERR_FILENOTFOUND
    ack = ftp_reply_payload(bytes([1, 0, 3, M.MAV_FTP_OPCODE_TERMINATESESSION]) + bytes(8))
    assert ack is not None and ack[3] == M.MAV_FTP_OPCODE_ACK and ack[2] == 3
    assert ftp_reply_payload(bytes([1, 0, 0, M.MAV_FTP_OPCODE_NAK]) + bytes(8)) is None


def test_still_camera_capabilities_and_stop_capture(mission, gcs):
    assert command(gcs, 100, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_CAMERA_INFORMATION) == 0
    info = recv(gcs, "CAMERA_INFORMATION", comp=100)
    assert info.flags == M.CAMERA_CAP_FLAGS_CAPTURE_IMAGE  # no video, no modes, no stream
    assert command(gcs, 100, M.MAV_CMD_IMAGE_STOP_CAPTURE) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, 100, M.MAV_CMD_SET_CAMERA_MODE, 0, M.CAMERA_MODE_VIDEO) == \
        M.MAV_RESULT_DENIED
    assert command(gcs, 100, M.MAV_CMD_SET_CAMERA_MODE, 0, M.CAMERA_MODE_IMAGE) == 0


def test_companion_computer_speaking_as_the_vehicle_is_obeyed(mission):
    c = connect(mission, source=(1, 191))
    try:
        assert command(c, 1, M.MAV_CMD_DO_SET_RELAY, 0, 1) == 0
        assert recv(c, "RELAY_STATUS", on=1).present == 1
        assert mission.vehicle(1).stats.last_command_source == (1, 191)
        assert mission.vehicle(1).relay_on
    finally:
        c.close()

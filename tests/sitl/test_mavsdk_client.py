"""MAVSDK (4.x, in-process) as the ground station of a one-MAV mock (issue #16): position,
attitude and battery telemetry finite within 2 s of discovery, ``Param.get_all_params()``
equal to the mock's parameter table, an empty mission download (mission, fence and rally),
the upload refused, and ``take_photo`` acknowledged and captured."""

from __future__ import annotations

import math
import socket
import time

import pytest

pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.camera import Camera  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionError, MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.mission_raw import MissionRaw  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from sitl_mock.mission import SitlMission  # noqa: E402
from tests.conftest import own_clock  # noqa: E402


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def test_mavsdk_ground_station_telemetry_params_mission_photo():
    port = free_udp_port()
    model = mav_tracking_model(mav_positions=spread_positions(1))
    with SitlMission(model, seed=4, step_timeout=0.2, peers={1: [("127.0.0.1", port)]}) as m:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            sdk.add_any_connection_with_handle(f"udpin://127.0.0.1:{port}")
            system = sdk.first_autopilot(10.0)
            assert system is not None and system.get_system_id() == 1
            tel = Telemetry(system)
            # the waits count this process's own running (the mock is in it; a stall of the
            # host stops both, and MAVSDK's server then times the heartbeats out once)
            clock = own_clock()
            t0 = clock.now()
            while clock.now() - t0 < 2.0:
                p, a, b = tel.position(), tel.attitude_euler(), tel.battery()
                if finite(p.latitude_deg, p.longitude_deg, p.relative_altitude_m, a.roll_deg,
                          a.pitch_deg, a.yaw_deg, b.voltage_v, b.remaining_percent):
                    break
                time.sleep(0.02)
            waited = clock.now() - t0
            print(f"MAVSDK: telemetry finite {waited:.2f} s after discovery: {p} {a} "
                  f"voltage {b.voltage_v:.2f} V, {b.remaining_percent:.0f} %")
            assert finite(p.latitude_deg, p.relative_altitude_m, a.roll_deg, a.yaw_deg,
                          b.voltage_v, b.remaining_percent), (p, a, b)
            assert abs(p.latitude_deg - 47.397742) < 1e-6 and abs(p.relative_altitude_m - 20) < 0.01
            assert b.remaining_percent == 100 and abs(b.voltage_v - 12.6) < 1e-3

            allp = Param(system).get_all_params()
            table = m.vehicle(1).params
            got = {x.name: x.value for x in allp.float_params}
            print(f"MAVSDK: get_all_params → {len(got)} float, {len(allp.int_params)} int")
            assert sorted(got) == sorted(table.names()) and allp.int_params == []
            assert all(got[n] == table.value(n) for n in got if n != "RDEC_STEP")

            plan = Mission(system).download_mission()
            assert plan.mission_items == []
            raw = MissionRaw(system)
            assert raw.download_geofence() == [] and raw.download_rallypoints() == []
            item = MissionItem(latitude_deg=47.4, longitude_deg=8.5, relative_altitude_m=20,
                               speed_m_s=5, is_fly_through=True)
            with pytest.raises(MissionError):
                Mission(system).upload_mission(MissionPlan([item]))
            print("MAVSDK: mission download [] (mission, fence, rally); upload refused")

            cam = Camera(system)
            captured = []
            cam.subscribe_capture_info(lambda info, _ud: captured.append(info))
            end = clock.now() + 5
            while not cam.camera_list().cameras and clock.now() < end:
                time.sleep(0.05)
            cam.take_photo(100)
            while not captured and clock.now() < end:
                time.sleep(0.05)
            clock.stop()
            assert captured and captured[0].is_success
            print(f"MAVSDK: take_photo → {captured[0].file_url}")
            assert m.vehicle(1).stats.messages.get("PARAM_REQUEST_LIST", 0) >= 1
        finally:
            sdk.destroy()

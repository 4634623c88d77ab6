"""MAVSDK 4: the payload backend, and MAVSDK as an independent ground station."""

from __future__ import annotations

import socket
import threading
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.camera import Camera  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

from rhodec_mav.domains.mav_tracking import mav_tracking_model  # noqa: E402
from rhodec_mav.runtime.mavsdk_backend import MavsdkPayload  # noqa: E402
from sitl_mock.mission import SitlMission  # noqa: E402

MODEL = mav_tracking_model()
PLAN = [[(k * (i + 1) // 3 + i) % 2 for k in range(50)] for i in range(2)]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_mavsdk_backend_fifty_steps():
    with SitlMission(MODEL, seed=8, step_timeout=5.0, heartbeat_interval=0.1) as mission:
        ctrls = [MavsdkPayload(f"udpout://{h}:{p}", i + 1)
                 for i, (h, p) in enumerate(mission.addresses)]
        try:
            for c in ctrls:
                c.connect(5)
            out: list[list[int]] = [[], []]
            errors: list[Exception] = []

            def run(i: int) -> None:
                try:
                    for k in range(50):
                        out[i].append(ctrls[i].trigger(PLAN[i][k], timeout=10))
                except Exception as exc:  # noqa: BLE001
                    errors.append(exc)

            threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(60)
            assert not errors, errors
            recs = mission.world.records
            assert len(recs) == 50
            for i in range(2):
                assert out[i] == [r.delivered[i] for r in recs]
                assert [r.actions[i] for r in recs] == PLAN[i]
        finally:
            for c in ctrls:
                c.close()


def test_mavsdk_ground_station_discovers_reads_telemetry_and_takes_a_photo():
    port = free_udp_port()
    with SitlMission(MODEL, seed=4, step_timeout=0.2, heartbeat_interval=0.2,
                     peers={1: [("127.0.0.1", port)]}) as mission:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            sdk.add_any_connection_with_handle(f"udpin://127.0.0.1:{port}")
            system = sdk.first_autopilot(5.0)
            assert system is not None and system.get_system_id() == 1 and system.has_autopilot()
            end = time.monotonic() + 5
            while not system.has_camera() and time.monotonic() < end:
                time.sleep(0.05)
            assert system.has_camera() and 100 in system.component_ids()
            tel = Telemetry(system)
            pos = tel.position()
            while not pos.latitude_deg == pos.latitude_deg and time.monotonic() < end:  # NaN first
                time.sleep(0.05)
                pos = tel.position()
            assert abs(pos.latitude_deg - 47.397742) < 1e-6
            assert abs(pos.relative_altitude_m - 20) < 0.01
            cam = Camera(system)
            captured = []
            cam.subscribe_capture_info(lambda info, _ud: captured.append(info))
            while not cam.camera_list().cameras and time.monotonic() < end:
                time.sleep(0.05)
            assert cam.camera_list().cameras
            cam.take_photo(100)
            end = time.monotonic() + 5
            while not captured and time.monotonic() < end:
                time.sleep(0.05)
            assert captured and captured[0].is_success and captured[0].component_id == 100
            rec = mission.world.result(0)
            assert rec is not None and rec.acted == (True, False)
            assert captured[0].file_url == f"rhodec://sys1/step0/z{rec.delivered[0]}"
        finally:
            sdk.destroy()

"""The world-hash exchange (rhodec_mav/runtime/world_check.py) in one process: the mock's
RDEC_MHASH parameters read back over MAVLink, a vehicle without them (a real autopilot), and
the ground station's refusal on a memory bus."""

from __future__ import annotations

import logging
import struct

import pytest

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.mission import load_mission
from rhodec_mav.runtime.ground_station import GroundStation
from rhodec_mav.runtime.mavlink_backend import MavlinkPayload
from rhodec_mav.runtime.settings import runtime_settings
from rhodec_mav.runtime.transport import MemoryBus
from rhodec_mav.runtime.world_check import (
    HASH_PARAMS,
    WorldMismatch,
    WorldReport,
    hash_from_words,
    hash_words,
    mission_world_hash,
    read_vehicle_hash,
    world_hash,
    world_key,
)
from sitl_mock.mission import SitlMission
from sitl_mock.world import World
from tests.conftest import REPO

MISSION = REPO / "missions" / "two_mav_tracking.toml"


def edited(tmp_path, old="p_stay = [0.85, 0.6]", new="p_stay = [0.8, 0.6]"):
    text = MISSION.read_text()
    assert old in text
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(old, new))
    return path


def test_the_hash_covers_the_world_not_the_planner(tmp_path):
    base = load_mission(MISSION)
    h = mission_world_hash(base)
    assert h == world_hash(mav_tracking_model())  # rhodec-sitl without --mission: the same
    assert mission_world_hash(load_mission(edited(tmp_path))) != h  # T differs
    assert mission_world_hash(load_mission(edited(
        tmp_path, "p_neutral = 0.5", "p_neutral = 0.4"))) != h  # b0 differs
    # the rewards and the planner's settings are not the world's
    assert mission_world_hash(load_mission(edited(
        tmp_path, "radar_cost = 0.1", "radar_cost = 0.3"))) == h
    assert mission_world_hash(load_mission(edited(tmp_path, "horizon = 3", "horizon = 4"))) == h


def test_the_parameter_words_round_trip_exactly_through_float32():
    h = world_hash(mav_tracking_model())
    words = hash_words(h)
    as_f32 = [struct.unpack("<f", struct.pack("<f", float(w)))[0] for w in words]
    assert hash_from_words(as_f32) == h and all(0 <= w < 2 ** 24 for w in words)
    assert hash_from_words([1.5, 0, 0, 0]) is None and hash_from_words([0, 0, 0]) is None


def test_the_agent_reads_the_mock_vehicles_hash_and_a_real_vehicle_offers_none(caplog):
    model = mav_tracking_model()
    with SitlMission(model, seed=1, step_timeout=0.2) as sitl:
        host, port = sitl.addresses[0]
        pay = MavlinkPayload(f"udpout:{host}:{port}", 1, command_timeout=0.2)
        try:
            pay.connect(timeout=5)
            assert read_vehicle_hash(pay) == world_hash(model) == sitl.world_hash
        finally:
            pay.close()
    # a vehicle without the parameters: no reply to PARAM_REQUEST_READ, a warning, no hash
    world = World(model, model.n_agents, 1, step_timeout=0.2)
    with SitlMission(model, seed=1, world=world) as sitl:
        assert "RDEC_MHASH0" not in sitl.vehicle(1).params.names()
        host, port = sitl.addresses[0]
        pay = MavlinkPayload(f"udpout:{host}:{port}", 1, command_timeout=0.2)
        try:
            pay.connect(timeout=5)
            with caplog.at_level(logging.WARNING, logger="rhodec_mav.runtime.world_check"):
                assert read_vehicle_hash(pay, timeout=0.2, attempts=2) is None
        finally:
            pay.close()
    assert any("offers no world-model hash" in r.getMessage() for r in caplog.records)


def _gcs_with_report(report: WorldReport | None, startup_timeout: float = 30.0):
    s = runtime_settings(load_mission(MISSION), steps=3, step_period=0.0, exact=True,
                         startup_timeout=startup_timeout)
    bus = MemoryBus()
    agent_side = bus.transport()
    if report is not None:
        agent_side.queryable(world_key(s.keys.root, report.agent), lambda k, p: report.encode())
    gs = GroundStation(s, bus.transport())
    gs.start()
    return gs, s


def test_the_ground_station_refuses_a_vehicle_that_simulates_another_model(tmp_path):
    other = mission_world_hash(load_mission(edited(tmp_path)))
    gs, s = _gcs_with_report(WorldReport(1, other, other))
    mine = mission_world_hash(s.mission)
    with pytest.raises(WorldMismatch) as exc:
        gs.poll()
    assert other in str(exc.value) and mine in str(exc.value)
    assert "agent 1's vehicle" in str(exc.value)
    gs.close()


def test_a_vehicle_without_a_hash_is_a_warning_and_the_start_goes_on(caplog):
    s = runtime_settings(load_mission(MISSION))
    with caplog.at_level(logging.WARNING, logger="rhodec_mav.runtime.world_check"):
        gs, _ = _gcs_with_report(WorldReport(2, None, mission_world_hash(s.mission)),
                                 startup_timeout=0.0)
        gs.poll()
    msgs = [r.getMessage() for r in caplog.records]
    assert any("agent 2's vehicle offers no world-model hash" in m for m in msgs)
    assert any("agent 1 did not report" in m for m in msgs)
    assert gs.epoch == 0  # epoch 0 went out: the check did not stop the start
    gs.close()


def test_report_decoding_is_strict():
    good = WorldReport(1, None, "0" * 24)
    assert WorldReport.decode(good.encode(), 2) == good
    assert WorldReport.decode(b"not json", 2) is None
    assert WorldReport.decode(WorldReport(3, None, "0" * 24).encode(), 2) is None
    assert WorldReport.decode(b'{"kind": "world", "agent": 1, "vehicle_hash": "xyz", '
                              b'"mission_hash": "' + b"0" * 24 + b'"}', 2) is None
    assert HASH_PARAMS[0] == "RDEC_MHASH0"

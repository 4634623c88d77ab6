"""The sector-tracking mission's runtime parts (issue #7): the gimbal yaw ↔ sector mapping, the
gimbal command over real MAVLink against the mock (ACK, pointing, attitude report, DENIED), the
mock's sensor against experiments/sectors.py, the optional versioned packet fields, the ground
station's KF provider (feeding rule, re-mapping, restore from its log record) and a mission-file
mistake."""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest

from rhodec_mav.domains.sector_kf import gated, make_kf, project_to_box
from rhodec_mav.domains.sector_simulation import make_world, sense
from rhodec_mav.domains.sector_tracking import (
    SectorTrackingParams,
    initial_estimate,
    sector_fan,
    sector_tracking_model,
)
from rhodec_mav.mission import load_mission
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.payload import CommandRejected
from rhodec_mav.runtime.sector_payload import SectorPayload, as_float32
from rhodec_mav.runtime.sector_planning import (
    SectorModelProvider,
    direction_from_yaw,
    fan_yaws,
    sector_for_yaw,
    sector_index,
    yaw_from_direction,
)
from rhodec_mav.runtime.settings import runtime_settings
from sitl_mock.mission import SitlMission
from sitl_mock.sector import SectorVehicle, SectorWorld
from tests.conftest import REPO

MISSION = REPO / "missions" / "sector_tracking.toml"
P = SectorTrackingParams()


# ---- gimbal yaw <-> sector ---------------------------------------------------------------------


@pytest.mark.parametrize(("theta_deg", "yaw"), [(0, 90), (90, 0), (180, -90), (-90, -180),
                                                (45, 45), (-45, 135), (135, -45)])
def test_yaw_is_clockwise_from_north_of_the_ccw_from_east_direction(theta_deg, yaw):
    assert yaw_from_direction(math.radians(theta_deg)) == pytest.approx(yaw)
    back = direction_from_yaw(yaw)
    assert math.cos(back - math.radians(theta_deg)) == pytest.approx(1.0)


def test_fan_yaws_point_each_action_at_its_sector():
    anchor = (0.3, 1.4)
    yaws = fan_yaws(P, anchor)
    for k in range(2):
        fan = sector_fan(P, k, anchor)
        assert len(yaws[k]) == 5
        for j, sec in enumerate(fan):
            # over MAVLink the yaw is a float32: the sector is the same to ~1e-6 rad
            got = sector_for_yaw(P, k, as_float32(yaws[k][j]))
            assert abs(math.remainder(got.direction - sec.direction, 2 * math.pi)) < 1e-6
            assert got.origin == sec.origin and got.range == sec.range
            assert sector_index(yaws[k], as_float32(yaws[k][j]), P.sector_width_deg) == j
        # a3 points at the anchor; a1 is the most clockwise sector, i.e. the largest yaw
        o = P.observers[k]
        bearing = 90 - math.degrees(math.atan2(anchor[1] - o[1], anchor[0] - o[0]))
        assert yaws[k][2] == pytest.approx(bearing)
        assert [round(yaws[k][j] - yaws[k][2], 9) for j in range(5)] == [30, 15, 0, -15, -30]
    assert sector_index(yaws[0], yaws[0][0] + 40.0, P.sector_width_deg) is None


# ---- the gimbal over MAVLink (real protocol, in-process mock) ----------------------------------


@pytest.fixture
def sector_sitl():
    world = SectorWorld(P, 3, step_timeout=2.0, n_steps=8)
    model = sector_tracking_model(P).model
    with SitlMission(model, 3, world=world, vehicle_class=SectorVehicle) as sitl:
        pays = [SectorPayload(f"udpout:127.0.0.1:{port}", i + 1, command_timeout=0.05)
                for i, (_, port) in enumerate(sitl.addresses)]
        try:
            for p in pays:
                p.connect(5.0)
            yield sitl, world, pays
        finally:
            for p in pays:
                p.close()


def test_gimbal_command_is_acked_points_the_sensor_and_reports_the_attitude(sector_sitl):
    sitl, world, pays = sector_sitl
    pay, vehicle = pays[0], sitl.vehicle(1)
    acked = vehicle.stats.acks.get(0, 0)
    # point() returns once a COMMAND_ACK ACCEPTED has come back (CommandRejected otherwise)
    assert pay.point(-33.25) == as_float32(-33.25)
    assert vehicle.stats.acks.get(0, 0) == acked + 1 and pay.stats.round_trips
    assert vehicle.stats.last_params[1000][:2] == (0.0, as_float32(-33.25))
    assert vehicle.stats.last_params[1000][4] == 16  # GIMBAL_MANAGER_FLAGS_YAW_LOCK
    assert vehicle.gimbal_acks == 1 and vehicle.gimbal_yaw == as_float32(-33.25)
    assert pay.pointed == as_float32(-33.25)
    pause = threading.Event()
    for _ in range(100):  # GIMBAL_DEVICE_ATTITUDE_STATUS from component 154 follows the ACK
        if pay.reported_yaw is not None and abs(pay.reported_yaw + 33.25) < 1e-4:
            break
        pause.wait(0.01)
    assert pay.reported_yaw == pytest.approx(-33.25, abs=1e-4)
    for bad in (400.0, math.nan):
        with pytest.raises(CommandRejected, match="DENIED"):
            pay.point(bad)
    assert vehicle.gimbal_yaw == as_float32(-33.25)  # a refused command does not move it


def test_a_step_points_the_commanded_sector_and_returns_the_mocks_detection(sector_sitl):
    sitl, world, pays = sector_sitl
    yaws = fan_yaws(P, P.target_start)
    actions = [(2, 0), (1, 1), (2, 3), (0, 4)]
    got: dict[int, list] = {0: [], 1: []}

    def fly(i: int) -> None:
        pays[i].set_action_parameters(yaws[i])
        for k, a in enumerate(actions):
            z = pays[i].trigger(a[i], step=k)
            got[i].append((z, pays[i].sensor_report(k)))

    threads = [threading.Thread(target=fly, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    sim = make_world(P, 3, 8)
    recs = world.records
    assert [r.step for r in recs] == list(range(len(actions)))
    for k, rec in enumerate(recs):
        assert rec.target == tuple(sim.positions[k + 1])  # the experiment's trajectory
        secs = [sector_for_yaw(P, i, as_float32(yaws[i][actions[k][i]])) for i in range(2)]
        from rhodec_mav.domains.sector_tracking import overlap_area

        inter = overlap_area(*secs)
        for i in range(2):
            assert rec.yaw_deg[i] == as_float32(yaws[i][actions[k][i]])  # pointed as commanded
            f = min(1.0, inter / secs[i].area)
            ref = sense(P, secs[i], sim.positions[k + 1], f, sim.draws[k + 1, i])
            assert rec.observations[i] == int(ref.fed) and rec.corrupted[i] == ref.corrupted
            z, report = got[i][k]
            assert z == rec.delivered[i] == int(ref.fed)
            assert report.yaw_deg == rec.yaw_deg[i]
            if z:  # the detection position, as float32 over DEBUG_VECT
                assert report.point == pytest.approx(tuple(ref.point), abs=1e-6)
                assert secs[i].contains(np.asarray(report.point))
            else:
                assert report.point is None
    # a pointing command only when the sector changes: (2, 1, 2, 0) and (0, 1, 3, 4) → 4 each;
    # the same sector twice in a row needs none
    assert recs[-1].gimbal_commands == (4, 4)
    pays[0].trigger(0, step=len(actions))
    assert world.records[-1].gimbal_commands[0] == 4


# ---- the ground station's KF provider ---------------------------------------------------------


def _settings():
    return runtime_settings(load_mission(MISSION), steps=12, exact=True)


def test_provider_feeds_in_sector_gated_detections_and_remaps_the_grid_at_the_kf_mean():
    s = _settings()
    prov = SectorModelProvider(s)
    m0 = prov.model(0)
    assert np.array_equal(m0.b0, sector_tracking_model(prov.params).model.b0)
    yaws = fan_yaws(prov.params, prov.params.target_start)
    # agent 1: a fix in its a3 sector, an out-of-sector point, a gated-out point in sector;
    # agent 2: nothing detected
    pts = [(0.05, 1.18), (-1.0, 2.0), (-0.6, 1.3)]
    e1 = tuple(msg.HistoryEntry(t, 2, 1) for t in range(3))
    r1 = tuple(msg.SensorReport(as_float32(yaws[0][2]), p) for p in pts)
    e2 = tuple(msg.HistoryEntry(t, 0, 0) for t in range(3))
    r2 = tuple(msg.SensorReport(as_float32(yaws[1][0])) for _ in range(3))
    h1 = msg.HistoryPacket(s.name, 1, 0, 0, 0, 3, 0, e1, 0.0, r1)
    h2 = msg.HistoryPacket(s.name, 2, 0, 0, 0, 3, 0, e2, 0.0, r2)
    b, state = prov.next_epoch(0, np.full(25, 1 / 25), {1: (h1, 11), 2: (h2, 12)})
    # the same filter by hand with experiments/sectors.py
    kf = make_kf(prov.params)
    sec = sector_for_yaw(prov.params, 0, as_float32(yaws[0][2]))
    fed = []
    for p in pts:
        kf.predict()
        p = np.asarray(p)
        if sec.contains(p) and gated(kf, p, prov.params.gate):
            kf.update(p.reshape(2, 1))
            fed.append([1])
        else:
            fed.append([])
        project_to_box(kf, prov.params.box)
    assert fed == [[1], [], []] and state["fed"] == fed  # only the first point goes in
    assert state["mean"] == kf.x[:, 0].tolist() and state["cov"] == kf.P.tolist()
    assert state["packets"] == {"1": 11, "2": 12} and state["detections"] == 3
    # re-mapped: the new grid is centred at the KF mean and its b0 is the belief planned from
    assert state["grid_centre"] == pytest.approx(state["mean"][:2], abs=1e-12)
    assert state["anchor"] == state["mean"][:2]
    m1 = prov.sector_model(1)
    assert np.array_equal(b, m1.model.b0) and m1.grid.cell_size != prov.sector_model(0).grid \
        .cell_size
    assert prov.policy_fields(1, 2)["gimbal_yaw_deg"] == fan_yaws(prov.params,
                                                                  state["mean"][:2])[1]
    assert np.array_equal(prov.step_prior(3, np.zeros(25)), m1.model.b0)
    assert np.array_equal(prov.step_prior(4, b * 0 + 1), b * 0 + 1)
    # a restarted ground station: the KF and model from the logged record, bit-identical
    again = SectorModelProvider(s)
    again.restore(1, json.loads(json.dumps(state)))
    assert np.array_equal(again.kf.x, prov.kf.x) and np.array_equal(again.kf.P, prov.kf.P)
    assert np.array_equal(again.model(1).O, m1.model.O)
    assert np.array_equal(again.model(1).T, m1.model.T)
    b2, s2 = again.next_epoch(1, b, {})
    b3, s3 = prov.next_epoch(1, b, {})
    assert s2["mean"] == s3["mean"] and np.array_equal(b2, b3)


def test_initial_estimate_is_epoch_zero():
    prov = SectorModelProvider(_settings())
    est = prov.estimate(0)
    ref = initial_estimate(prov.params)
    assert np.array_equal(est.mean, ref.mean) and np.array_equal(est.cov, ref.cov)


def test_provider_memory_is_bounded_and_its_totals_count_every_period(monkeypatch):
    import rhodec_mav.runtime.sector_planning as sp

    monkeypatch.setattr(sp, "STATE_WINDOW", 3)
    prov = SectorModelProvider(_settings())
    b = prov.model(0).b0
    for k in range(10):
        b, _ = prov.next_epoch(k, b, {})  # nothing detected: predictions only
    assert sorted(prov._states) == [7, 8, 9, 10] and sorted(prov._records) == [7, 8, 9, 10]
    assert len(prov._models) <= sp.MODEL_CACHE
    summary = prov.summary()
    assert summary["kf_steps"] == 10 * prov.c and summary["detections"] == 0
    # the KF's position entropy only grows without detections
    assert summary["final_position_entropy_nats"] > summary["mean_position_entropy_nats"]

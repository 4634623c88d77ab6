"""pymavlink payload backend against the SITL mock over real loopback UDP."""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time

import pytest

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.runtime.mavlink_backend import MavlinkPayload
from rhodec_mav.runtime.payload import (
    CommandRejected,
    CommandTimeout,
    ConnectionTimeout,
    LinkEvent,
)
from sitl_mock.faults import LinkFaults, MavFaults, PayloadFault
from sitl_mock.mission import SitlMission

MODEL = mav_tracking_model()
PLAN = [[(k * (i + 1) // 3 + i) % 2 for k in range(50)] for i in range(2)]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_mission(ctrls, plan, steps=50):
    out = [[] for _ in ctrls]
    errors = []

    def run(i):
        try:
            for k in range(steps):
                out[i].append(ctrls[i].trigger(plan[i][k], timeout=10.0))
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(ctrls))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors, errors
    return out


@pytest.fixture
def make():
    made = []

    def factory(*, faults=None, signing_key=None, n=2, **kw):
        m = SitlMission(MODEL, seed=21, step_timeout=60.0, heartbeat_interval=0.1,
                        faults=faults, signing_key=signing_key).start()
        made.append(m)
        ctrls = []
        for i, (h, p) in enumerate(m.addresses[:n]):
            c = MavlinkPayload(f"udpout:{h}:{p}", i + 1, **kw)
            made.append(c)
            ctrls.append(c)
        return m, ctrls

    yield factory
    for obj in reversed(made):
        obj.close() if isinstance(obj, MavlinkPayload) else obj.stop()


def test_fifty_steps_receive_the_logged_observations(make):
    mission, ctrls = make()
    for c in ctrls:
        c.connect(3)
    out = run_mission(ctrls, PLAN)
    recs = mission.world.records
    assert len(recs) == 50 and all(r.reason == "all" for r in recs)
    for i in range(2):
        assert out[i] == [r.delivered[i] for r in recs]
        assert [r.actions[i] for r in recs] == PLAN[i]
    assert any(r.joint_action == 3 for r in recs)  # interference steps were exercised


def test_twenty_percent_loss_survived_by_retries(make):
    """20 % seeded loss each way: an attempt succeeds w.p. 0.8² = 0.64. With 20 attempts a
    command fails w.p. 0.36²⁰ = 1.3e-9; a 50-step run has ≤ 150 commands and detection
    rounds, so it fails w.p. < 150 · 1.3e-9 = 2e-7 < 1e-6."""
    lossy = MavFaults(link=LinkFaults(loss=0.2))
    mission, ctrls = make(faults={1: lossy, 2: lossy}, command_timeout=0.03,
                          command_attempts=20, detection_retry=0.05)
    for c in ctrls:
        c.connect(5)
    out = run_mission(ctrls, PLAN)
    recs = mission.world.records
    for i in range(2):
        assert out[i] == [r.delivered[i] for r in recs]
    assert sum(c.stats.retries for c in ctrls) > 10  # losses really happened
    assert all(v._shaper.dropped_rx + v._shaper.dropped_tx > 10 for v in mission.vehicles)


def test_half_the_datagrams_lost_every_step_still_gets_its_observation(make):
    """50 % seeded loss each way and only 3 transmissions allowed per command: retransmitting
    each command until the step's deadline (the default) — the measurement until its
    detection arrives — gets every step's observation through, and each equals the world's;
    lost detections came again as answers to retransmitted captures (the vehicle sent more
    detections than there were measurements). With 3 transmissions a round trip alone would
    fail w.p. 0.75³ = 0.42 per command."""
    lossy = MavFaults(link=LinkFaults(loss=0.5))
    mission, ctrls = make(faults={1: lossy, 2: lossy}, command_timeout=0.03,
                          command_attempts=3)
    for c in ctrls:
        c.connect(5)
    steps = 20
    out = run_mission(ctrls, PLAN, steps)
    recs = mission.world.records
    assert len(recs) == steps and all(r.reason == "all" for r in recs)
    for i in range(2):
        assert out[i] == [r.delivered[i] for r in recs]
        assert [r.actions[i] for r in recs] == PLAN[i][:steps]
    assert sum(c.stats.attempts - c.stats.commands for c in ctrls) > steps  # retransmitted
    assert sum(v.stats.detections_sent for v in mission.vehicles) > 2 * steps


@pytest.mark.parametrize("to_deadline", [False, True])
def test_silent_payload_times_out_with_a_clear_error(make, to_deadline):
    """Without retry_to_deadline (the behaviour before) a command is sent command_attempts
    times; with it (the default) it is retransmitted every command_timeout until the step's
    deadline while the vehicle's link (its autopilot heartbeat) is up — here the camera alone
    is silent, so far more than 5 transmissions."""
    mission, (c,) = make(faults={1: MavFaults(camera=PayloadFault.SILENT)}, n=1,
                         command_timeout=0.02, command_attempts=5,
                         retry_to_deadline=to_deadline)
    c.connect(3)
    with pytest.raises(CommandTimeout) as err:
        # to the deadline: 4 s, at least 1 s of it running beside a 3 s stall; without it,
        # the deadline never ends 5 attempts of 0.02 s, even on a stalled machine
        c.trigger(0, timeout=4.0 if to_deadline else 10.0)
    msg = str(err.value)
    assert "MAV_CMD_IMAGE_START_CAPTURE" in msg and "system 1 component 100" in msg
    if to_deadline:
        assert err.value.attempts > 10, msg
    else:
        assert "5 attempt(s)" in msg and err.value.attempts == 5


def test_denied_payload_and_in_progress(make):
    faults = {1: MavFaults(radar=PayloadFault.DENY), 2: MavFaults(camera=PayloadFault.IN_PROGRESS)}
    mission, (c1, c2) = make(faults=faults)
    c1.connect(3)
    c2.connect(3)
    with pytest.raises(CommandRejected, match="MAV_CMD_DO_SET_RELAY.*DENIED") as err:
        c1.trigger(1)
    assert err.value.result == 2 and err.value.attempts == 1
    # IN_PROGRESS then ACCEPTED: the command is not retransmitted and completes
    mission.world.act(0, 0, 0)
    assert c2.trigger(0, step=0) == mission.world.result(0).delivered[1]
    assert c2.stats.retries == 0


@contextlib.contextmanager
def udpin_link(events):
    """MAV 1 (silent from step 1 on) sending to a ``udpin`` payload controller with a 0.3 s
    heartbeat timeout, its link events appended to ``events``; yields (mission, controller),
    connected."""
    port = free_udp_port()
    with SitlMission(MODEL, seed=2, heartbeat_interval=0.05,
                     peers={1: [("127.0.0.1", port)]},
                     faults={1: MavFaults(silent_at_step=1)}) as mission:
        c = MavlinkPayload(f"udpin:127.0.0.1:{port}", 1, heartbeat_timeout=0.3)
        try:
            c.on_link_event(lambda ev, sysid: events.append((ev, sysid)))
            c.connect(3)
            yield mission, c
        finally:
            c.close()


def fall_silent(mission, events):
    """The world reaches step 1, so MAV 1 falls silent; wait (≤ 10 s) for the LOST event."""
    mission.world.run_joint((0, 0))
    end = time.monotonic() + 10
    while (not events or events[-1] != (LinkEvent.LOST, 1)) and time.monotonic() < end:
        time.sleep(0.02)


def test_udpin_connection_and_link_events():
    events = []
    with udpin_link(events) as (mission, c):
        assert events == [(LinkEvent.REGAINED, 1)]
        fall_silent(mission, events)
        assert events[-1] == (LinkEvent.LOST, 1) and not c.link_up


def test_a_stalled_reader_is_not_a_lost_link_and_a_silent_vehicle_still_is():
    """This process stalls (CPU load, a paused VM) for three heartbeat timeouts: the vehicle's
    HEARTBEATs wait unread in the socket, and pymavlink's wait comes back empty. That is no
    link loss (no LOST event, commands may still be retransmitted); a vehicle that really
    falls silent is still declared lost."""
    events = []
    with udpin_link(events) as (mission, c):
        real = c._conn.recv_match
        stalled, resumed = threading.Event(), threading.Event()

        def recv_match(*args, **kwargs):
            if not stalled.is_set():
                stalled.set()
                time.sleep(0.9)  # the reader starved; the wait then times out unread
                resumed.set()
                return None
            return real(*args, **kwargs)

        c._conn.recv_match = recv_match
        stalled.wait(5)
        time.sleep(0.45)  # mid-stall, the command thread's view: heard from
        assert c._may_retry(time.monotonic() + 5)
        assert resumed.wait(5)
        time.sleep(0.6)  # two heartbeat timeouts past the stall
        assert events == [(LinkEvent.REGAINED, 1)] and c.link_up
        fall_silent(mission, events)
        assert events == [(LinkEvent.REGAINED, 1), (LinkEvent.LOST, 1)]
        assert not c._may_retry(time.monotonic() + 5)  # silent, the reader running


def test_signing_accepts_signed_and_rejects_unsigned(make, tmp_path):
    key = os.urandom(32)
    keyfile = tmp_path / "mav.key"
    keyfile.write_text(key.hex())
    mission, (signed,) = make(signing_key=key, n=1, signing_key_file=keyfile)
    signed.connect(3)
    signed.set_radar(True)  # a correctly signed command is ACKed
    assert mission.vehicle(1).relay_on
    h, p = mission.addresses[0]
    unsigned = MavlinkPayload(f"udpout:{h}:{p}", 1, command_timeout=0.02, command_attempts=3)
    wrong = MavlinkPayload(f"udpout:{h}:{p}", 1, command_timeout=0.02, command_attempts=3,
                           signing_key=bytes(32))
    try:
        before = mission.vehicle(1).stats.rejected_signature
        for c in (unsigned, wrong):
            with pytest.raises(CommandTimeout):
                c.set_radar(False)
        assert mission.vehicle(1).relay_on  # neither command was executed
        assert mission.vehicle(1).stats.rejected_signature >= before + 6
        # the vehicle does not even answer unauthenticated clients
        assert not wrong.link_up and not unsigned.link_up
    finally:
        unsigned.close()
        wrong.close()


def test_signed_client_rejects_an_unsigned_vehicle(make):
    mission, (c,) = make(n=1, signing_key=None)
    h, p = mission.addresses[0]
    signed = MavlinkPayload(f"udpout:{h}:{p}", 1, signing_key=os.urandom(32))
    try:
        with pytest.raises(ConnectionTimeout, match="no HEARTBEAT from system 1"):
            signed.connect(0.5)
        assert signed.rejected_messages > 0
    finally:
        signed.close()

"""Issue #13, points 2–3 in one process: the mission key file, packet authentication (HMAC,
instance id), the ground station's plausibility and replay checks, the evidence it needs
before it declares the agents gone, and an agent that adopts only signed policies of its
instance and follows a restarted station's incarnation."""

from __future__ import annotations

import json
import os
import stat
import time

import pytest

from rhodec_mav.mission import load_mission
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.agent import Agent
from rhodec_mav.runtime.gcs_state import Plausibility, Presence, ReplayGuard
from rhodec_mav.runtime.ground_station import GroundStation
from rhodec_mav.runtime.mission_key import (
    MissionKeyError,
    PacketAuth,
    create_key,
    load_key,
    load_or_create_key,
    wait_for_key,
)
from rhodec_mav.runtime.payload import Detection, PayloadController
from rhodec_mav.runtime.settings import runtime_settings
from rhodec_mav.runtime.transport import MemoryBus
from tests.conftest import REPO

MISSION = REPO / "missions" / "two_mav_tracking.toml"
KEY = bytes(range(32))


def settings(period: float = 0.3):
    return runtime_settings(load_mission(MISSION), c=3, steps=30, seed=0, step_period=period,
                            policy_timeout=0.2, history_timeout=0.3, exact=True)


def status(s, agent: int, step: int, seq: int = 0, epoch: int = 0) -> msg.StatusPacket:
    return msg.StatusPacket(s.name, agent, seq, step, epoch, 0, 0, "policy", time.time())


# ---- the key file -------------------------------------------------------------------------------


def test_key_file_is_created_private_and_never_overwritten(tmp_path):
    p = tmp_path / "log.jsonl.key"
    key = create_key(p)
    assert len(key) == 32 and stat.S_IMODE(p.stat().st_mode) == 0o600
    assert load_key(p) == key and load_or_create_key(p) == (key, False)
    with pytest.raises(MissionKeyError, match="already exists"):
        create_key(p)
    os.chmod(p, 0o644)
    with pytest.raises(MissionKeyError, match="chmod 600"):
        load_key(p)
    bad = tmp_path / "bad.key"
    bad.write_text("zz" * 32)
    os.chmod(bad, 0o600)
    with pytest.raises(MissionKeyError, match="64 hex"):
        load_key(bad)
    with pytest.raises(MissionKeyError, match="no such file after 0.1 s"):
        wait_for_key(tmp_path / "never.key", 0.1)


# ---- packets -------------------------------------------------------------------------------------


def test_signed_packets_verify_and_every_forgery_is_rejected_by_reason():
    s = settings()
    pkt = status(s, 1, 4)
    good = msg.encode(pkt, PacketAuth(KEY, "a" * 16, 7))
    back = msg.decode(good, s.limits, "status", auth=PacketAuth(KEY, "a" * 16))
    assert (back.instance, back.incarnation, back.step) == ("a" * 16, 7, 4)
    assert msg.decode(good, s.limits, "status") == back  # without auth: read, not checked
    cases = {
        "unauthenticated": [msg.encode(pkt),  # unsigned
                            msg.encode(pkt, PacketAuth(bytes(32), "a" * 16, 7)),  # other key
                            good.replace(b'"step":4', b'"step":9')],  # tampered
        "wrong_instance": [msg.encode(pkt, PacketAuth(KEY, "b" * 16, 7))],
    }
    for reason, payloads in cases.items():
        for p in payloads:
            with pytest.raises(msg.PacketError) as info:
                msg.decode(p, s.limits, "status", auth=PacketAuth(KEY, "a" * 16))
            assert info.value.reason == reason, p
    # an agent before it pinned an instance accepts any instance signed with the key
    assert msg.decode(msg.encode(pkt, PacketAuth(KEY, "b" * 16)), s.limits,
                      auth=PacketAuth(KEY)).instance == "b" * 16


def test_plausibility_bounds_steps_by_the_clock_and_epochs_by_the_station():
    s = settings(period=0.3)
    p = Plausibility(c=3, step_period=0.3, started_at=100.0)
    assert p.max_step(102.0) == int(1.25 * 2 / 0.3) + 5 == 13
    p.check(status(s, 1, 13), 102.0, epoch=0)
    for pkt, epoch in ((status(s, 1, 50), 3), (status(s, 1, 2, epoch=4), 3)):
        with pytest.raises(msg.PacketError) as info:
            p.check(pkt, 102.0, epoch)
        assert info.value.reason == "implausible_step"
    assert Plausibility(3, 0.0, 100.0).max_step(100.0) is None  # as fast as possible
    assert Plausibility(3, 0.3).max_step(5.0) == 4  # before the start: the first period only


def test_replay_guard_and_presence_evidence():
    g = ReplayGuard()
    assert g.fresh(1, 5, 0) and not g.fresh(1, 5, 0) and g.fresh(1, 6, 0) and g.fresh(2, 5, 0)
    pr = Presence(2, since=0.0, resumed=True, startup_timeout=10.0, grace=1.0, linger=1.0)
    assert not pr.all_left(5.0) and not pr.deadlines_open(5.0)  # own outage: no evidence
    pr.on_alive(1, True, 6.0)
    pr.on_alive(2, True, 6.5)
    assert not pr.deadlines_open(7.0) and pr.deadlines_open(7.5)  # back, then the grace
    pr.on_alive(1, False, 8.0)
    assert not pr.all_left(20.0)  # agent 2 is still up
    pr.on_alive(2, False, 9.0)
    assert not pr.all_left(9.5) and pr.all_left(10.0)  # both lost while up, then linger
    nobody = Presence(2, since=0.0, startup_timeout=10.0)
    assert not nobody.all_left(9.9) and nobody.all_left(10.0)


# ---- the ground station and an agent ---------------------------------------------------------


class Still(PayloadController):
    def connect(self, timeout: float = 5.0) -> None: ...
    def close(self) -> None: ...
    def set_radar(self, on: bool, deadline: float | None = None) -> None: ...

    def measure(self, action: int, step: int, deadline: float) -> Detection:
        return Detection(self.system_id, 1, step, 0, action)


def test_ground_station_rejects_signed_but_implausible_and_replayed_packets():
    # Δ = 3 s: steps 15 and 50 stay implausible for 24 s after the start (gcs_state.py
    # Plausible.max_step), however long the machine stalls between start and puts
    s = settings(period=3.0)
    bus = MemoryBus()
    gs = GroundStation(s, bus.transport(), auth=PacketAuth(KEY))
    gs.start()
    peer = bus.transport()
    for i in (1, 2):
        peer.declare_token(s.keys.alive(i))
    gs.poll()
    assert gs.epoch == 0 and len(gs.instance) == 16
    agent1 = PacketAuth(KEY, gs.instance, 123)
    c = s.c
    entries = tuple(msg.HistoryEntry(t, 0, 0, "policy") for t in range(5 * c, 6 * c))
    future = msg.HistoryPacket(s.name, 1, 1, 5, 5 * c, 6 * c, 0, entries, time.time())
    ok = msg.encode(status(s, 1, 0, seq=2), agent1)
    for payload, key in ((msg.encode(status(s, 1, 50, seq=0), agent1), s.keys.status(1)),
                         (msg.encode(future, agent1), s.keys.history(1)),
                         (ok, s.keys.status(1)), (ok, s.keys.status(1)),
                         (msg.encode(status(s, 1, 1, seq=3)), s.keys.status(1))):
        peer.put(key, payload)
    gs.poll()
    counts = gs.rejects.counts
    assert (counts["implausible_step"], counts["replayed"], counts["unauthenticated"]) == \
        (2, 1, 1), counts
    assert gs.next_period == 0 and 50 not in gs.steps  # nothing closed by them
    recs = gs.log.records
    assert recs[0]["instance"] == gs.instance
    assert sum(1 for r in recs if r["kind"] == "packet" and not r["accepted"]) == 4
    gs.close()


def test_agent_adopts_only_signed_policies_of_its_instance_and_follows_a_restart():
    s = settings()
    bus = MemoryBus()
    agent = Agent(s, 1, bus.transport(), Still(1), out=None, key=KEY)
    agent.start()
    gcs = bus.transport()
    n_o = s.model.n_observations[0]

    def policy(epoch: int, auth: PacketAuth | None, rule: int = 0) -> bytes:
        rules = ((rule,), (rule,) * n_o, (rule,) * n_o**2)
        return msg.encode(msg.PolicyPacket(s.name, 1, epoch, epoch, epoch * 3, n_o, rules),
                          auth)

    gcs.put(s.keys.policy(1), policy(912, None, 1))  # unsigned: a takeover
    gcs.put(s.keys.policy(1), policy(911, PacketAuth(bytes(32), "c" * 16, 9), 1))
    agent._drain()
    assert agent.pending == {} and agent.rejects.counts["unauthenticated"] == 2
    gcs.put(s.keys.policy(1), policy(0, PacketAuth(KEY, "a" * 16, 1)))
    agent._drain()
    agent._adopt(0)
    assert agent.policy is not None and agent.instance == "a" * 16
    gcs.put(s.keys.policy(1), policy(3, PacketAuth(KEY, "b" * 16, 5), 1))  # another run
    agent._drain()
    assert agent.rejects.counts["wrong_instance"] == 1 and not agent.pending
    gcs.put(s.keys.policy(1), policy(4, PacketAuth(KEY, "a" * 16, 1)))
    agent._drain()
    agent._adopt(12)
    assert agent.policy.epoch == 4
    # the station restarted (incarnation 2) at epoch 2: followed, although 2 < 4
    gcs.put(s.keys.policy(1), policy(2, PacketAuth(KEY, "a" * 16, 2)))
    gcs.put(s.keys.policy(1), policy(4, PacketAuth(KEY, "a" * 16, 1)))  # the old one: ignored
    agent._drain()
    agent._adopt(12)
    assert (agent.policy.epoch, agent.policy.incarnation, agent.gcs_incarnation) == (2, 2, 2)
    # its own packets carry the pinned instance and verify with the key
    agent.entries = {t: msg.HistoryEntry(t, 0, 0, "policy") for t in range(3)}
    got = []
    bus.transport().subscribe(s.keys.history(1), lambda k, p: got.append(p))
    agent.publish_history(0)
    d = json.loads(got[0])
    assert d["instance"] == "a" * 16 and PacketAuth(KEY).verifies(d)
    agent.close()


def test_a_restart_without_its_key_file_and_an_agent_without_a_key_refuse_in_one_line(tmp_path):
    import subprocess
    import sys

    log = tmp_path / "log.jsonl"
    log.write_text(json.dumps({"seq": 0, "t": 0.0, "kind": "header", "log_version": 1}) + "\n")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-m", "rhodec_mav.cli.main", "run", "--mission",
                          str(MISSION), "--log", str(log), "--quiet"], capture_output=True,
                         text=True, timeout=60, cwd=REPO, env=env)
    err = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(err) == 1 and "log.jsonl.key: no such file" in err[0], \
        out.stderr
    out = subprocess.run([sys.executable, "-m", "rhodec_mav.runtime.agent", "--mission",
                          str(MISSION), "--agent", "1", "--mavlink", "udpout:127.0.0.1:9"],
                         capture_output=True, text=True, timeout=60, cwd=REPO, env=env)
    err = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(err) == 1 and "no --mission-key" in err[0], out.stderr

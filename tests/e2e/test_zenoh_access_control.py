"""Who may talk over zenoh (issue #8, design.md §5): the demo configuration of
:mod:`rhodec_mav.runtime.secure` — the ground station a zenoh router with mTLS, user/password
and ``access_control``, the agents its clients — with certificates made here by the
``cryptography`` package. A mission runs through it unchanged; a peer without credentials (or
with a wrong password) cannot connect; an authenticated peer that is not an agent, or an agent
using another agent's keys, gets no policy, cannot publish a history the ground station
accepts, and cannot put a policy. ``rhodec-gcs status`` works with its own read-only identity,
which gets no policy and can put nothing the ground station or an agent accepts."""

from __future__ import annotations

import json
import time

import pytest

from rhodec_mav.experiments.simulate import PeriodicPlanner, simulate_episode
from rhodec_mav.mission import load_mission
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.processes import free_port, python_cmd
from rhodec_mav.runtime.secure import client_config, write_demo
from rhodec_mav.runtime.transport import TransportError, ZenohTransport
from tests.runtime_harness import MISSION, launch, lines, wait_until

NAME = "two_mav_tracking"
KEYS = msg.Keys(NAME)
FORGED_SEQ = 777_777


def forged_history(agent: int, seq: int) -> bytes:
    entries = tuple(msg.HistoryEntry(t, 1, 0) for t in range(3))
    return msg.encode(msg.HistoryPacket(NAME, agent, seq, 0, 0, 3, 0, entries, 0.0))


def forged_policy(agent: int) -> bytes:
    return msg.encode(msg.PolicyPacket(NAME, agent, 0, 99, 3, 4, ((1,), (1,) * 4, (1,) * 16),
                                       0.0, 0.0))


def test_secured_mission_refuses_outsiders_and_foreign_keys(procs, tmp_path):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    certs = tmp_path / "secure"
    paths = write_demo(NAME, 2, certs, endpoint, extra_identities=["intruder"])
    steps, c = 30, 3
    run = launch(procs, tmp_path, c=c, steps=steps, period=0.15, start_agents=False,
                 endpoint=endpoint, gcs_extra=["--zenoh-config", str(paths["gcs"])])
    assert run.gcs is not None
    for i in (1, 2):
        run.start_agent(i, extra=["--zenoh-config", str(paths[f"agent-{i}"])])
    wait_until(lambda: any(" step 3 " in x for x in lines(tmp_path / "agent1.out")), 40,
               "agent 1 flying with the secured configuration")
    # the operator's rhodec-gcs status while the mission flies: with its read-only identity,
    # and (control) with the intruder's, which the access control gives no status
    outs = {who: open(tmp_path / f"status-{who}.out", "w")  # noqa: SIM115 - closed below
            for who in ("status", "intruder")}
    status = {who: procs.start(f"status-{who}", python_cmd(
        "rhodec_mav.cli.main", "status", "--mission", MISSION, "--zenoh-config",
        str(paths[who]), "--timeout", "15" if who == "status" else "3"), fh)
        for who, fh in outs.items()}

    # no credentials at all, and the right certificate with a wrong password: no link
    outsider = tmp_path / "outsider.json5"
    outsider.write_text(json.dumps(client_config(endpoint, certs, None, None)))
    wrong_pw = tmp_path / "wrong.json5"
    wrong_pw.write_text(json.dumps(client_config(endpoint, certs, "agent-1", "not-the-password")))
    for cfg in (outsider, wrong_pw):
        t0 = time.monotonic()
        with pytest.raises(TransportError, match="cannot open zenoh session"):
            ZenohTransport(config_file=cfg)
        assert time.monotonic() - t0 < 15

    # authenticated but not agent 1: an intruder identity, and agent 2's own identity
    with ZenohTransport(config_file=paths["intruder"]) as intr, \
            ZenohTransport(config_file=paths["agent-2"]) as a2, \
            ZenohTransport(config_file=paths["status"]) as op:
        time.sleep(0.5)
        assert intr.query(KEYS.policy(1), timeout=1.0) == []  # gets no policy
        assert a2.query(KEYS.policy(1), timeout=1.0) == []    # nor another agent's
        assert op.query(KEYS.policy(1), timeout=1.0) == []    # the operator neither
        own = a2.query(KEYS.policy(2), timeout=1.0)            # control: its own it gets
        assert own and msg.decode(own[0][1], msg.Limits(NAME, 2)).agent == 2
        seen = op.query(KEYS.gcs_status, timeout=1.0)         # control: status it may ask
        assert seen and isinstance(msg.decode(seen[0][1], msg.Limits(NAME, 2)),
                                   msg.GcsStatusPacket)
        for t in (intr, a2, op):
            for r in range(3):
                t.put(KEYS.history(1), forged_history(1, FORGED_SEQ + r))
                t.put(KEYS.status(1), msg.encode(msg.StatusPacket(
                    NAME, 1, FORGED_SEQ + r, 4, 1, 1, 0, "policy", 0.0)))
                t.put(KEYS.policy(1), forged_policy(1))
                t.put(KEYS.policy(2), forged_policy(2))
                time.sleep(0.05)
        time.sleep(0.3)
    assert run.gcs.poll() is None  # the forgeries were put while the agents were listening
    codes = {who: proc.wait(30) for who, proc in status.items()}
    for fh in outs.values():
        fh.close()
    shown = (tmp_path / "status-status.out").read_text()
    assert codes["status"] == 0, shown
    assert f"mission {NAME}: ground station up" in shown, shown
    assert "agents alive (liveliness): 1, 2" in shown and "tokens seen from here: 1, 2, gcs" \
        in shown, shown
    assert codes["intruder"] == 1 and "no ground station answered" in \
        (tmp_path / "status-intruder.out").read_text()

    assert run.gcs.wait(60) == 0, run.gcs_out()
    for a in run.agents:
        assert a.wait(20) == 0
    # nothing forged reached the ground station ...
    for r in run.records():
        if r["kind"] == "packet":
            assert r["accepted"], r
            assert json.loads(r["packet"])["seq"] < FORGED_SEQ, r
    # ... nor the agents: no epoch 99, no rejected packet, every step on its epoch's policy
    for i in (1, 2):
        text = lines(tmp_path / f"agent{i}.out")
        assert not any("rejected packet on" in x or " epoch 99 " in x for x in text)
        assert text[-1].endswith("rejected packets: 0")
    m = load_mission(MISSION)
    ep = simulate_episode(m.model, PeriodicPlanner(m.planner, m.horizon, c), 0, steps)
    assert run.summary()["joint_actions"] == ep.joint_actions.tolist()
    assert run.summary()["total_reward"] == pytest.approx(ep.total(), abs=1e-12)

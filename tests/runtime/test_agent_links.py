"""The agent on real links (issue #16): a 9-step mission with agent 1 on a serial
pseudo-terminal at 921 600 baud, a TCP link, the link options (system id, component id, baud,
command timeout and attempts used as given) and one-line errors for bad links."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
import termios
import threading
import time

import pytest

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.runtime.agent_cli import make_payload
from rhodec_mav.runtime.links import LinkError, parse_link
from rhodec_mav.runtime.mavlink_backend import MavlinkPayload
from rhodec_mav.runtime.payload import CommandTimeout
from rhodec_mav.runtime.processes import Processes
from sitl_mock.mission import SitlMission
from sitl_mock.pty_bridge import PtyBridge
from tests.runtime_harness import MISSION, REPO, agent_rules, launch, lines, truth

RUNTIME = {"command_timeout": 0.25, "command_retries": 10}
M_DO_SET_RELAY = 181


@pytest.fixture
def procs():
    p = Processes()
    yield p
    p.stop_all()


def test_agent_over_a_serial_pty_at_921600_baud_flies_a_nine_step_mission(procs, tmp_path):
    steps = 9
    # nobody may miss a step or fly one off the policy, even on a stalled machine: the
    # timeouts are for packets that do not come, and here every packet comes
    run = launch(procs, tmp_path, c=3, steps=steps, period=0.05, step_timeout=30.0,
                 policy_timeout=30.0, history_timeout=5.0, start_agents=False)
    with PtyBridge(("127.0.0.1", run.ports[0])) as bridge:
        serial = f"{bridge.path}:921600"
        run.start_agent(1, extra=["--mavlink", serial])  # the last --mavlink counts
        run.start_agent(2)
        assert run.gcs is not None and run.gcs.wait(90) == 0, run.gcs_out()
        for a in run.agents:
            assert a.wait(30) == 0
        speed = termios.tcgetattr(bridge.slave)[4:6]
        moved = (bridge.to_udp, bridge.to_pty)
    out = lines(tmp_path / "agent1.out")
    print("\n".join(out[:3] + out[-3:]))
    print(f"bridge: {moved[0]} bytes agent→vehicle, {moved[1]} bytes vehicle→agent")
    assert any(f"MAVLink system 1 on serial {bridge.path} at 921600 baud" in x for x in out)
    assert speed == [termios.B921600, termios.B921600]  # pyserial set the line to 921 600
    assert moved[0] > 9 * 30 and moved[1] > 9 * 30  # ≥ 9 commands one way, their ACKs back
    assert run.summary()["steps"] == steps
    recs = truth(tmp_path)
    assert len(recs) == steps and all(all(r["acted"]) for r in recs)  # nobody missed a step
    assert agent_rules(tmp_path, 2, steps)["policy"] == steps


class TcpToUdp:
    """A TCP server (one client) relaying bytes to and from a mock vehicle's UDP port."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        self.server.settimeout(5.0)
        try:
            conn, _ = self.server.accept()
        except OSError:
            return
        with conn:
            while not self.stop.is_set():
                ready, _, _ = select.select([conn, self.udp], [], [], 0.05)
                try:
                    if conn in ready:
                        data = conn.recv(4096)
                        if not data:
                            return
                        self.udp.sendto(data, self.target)
                    if self.udp in ready:
                        conn.sendall(self.udp.recv(65535))
                except OSError:  # the client closed the connection
                    return

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.server.close()
        self.udp.close()


def test_tcp_link_and_the_companion_identity():
    with SitlMission(mav_tracking_model(), seed=1, step_timeout=0.2) as mission:
        relay = TcpToUdp(mission.addresses[0])
        p = make_payload("pymavlink", f"tcp:127.0.0.1:{relay.port}", 1, RUNTIME, None)
        try:
            assert isinstance(p, MavlinkPayload) and p.source == (1, 191)
            p.connect(5)
            obs = [p.trigger(a, timeout=5) for a in (0, 1, 0)]
            assert obs == [r.delivered[0] for r in mission.world.records]
            assert mission.vehicle(1).stats.last_command_source == (1, 191)
        finally:
            p.close()
            relay.close()


def test_link_options_and_the_command_timeout_used_as_given():
    p = make_payload("pymavlink", "udpout:127.0.0.1:9", 2, RUNTIME, None, system_id=7,
                     component_id=190, command_timeout=0.3, command_retries=1)
    try:
        assert (p.system_id, p.source) == (7, (7, 190))
        assert (p.command_timeout, p.command_attempts) == (0.3, 2)  # no 50 ms cap
        t0 = time.monotonic()
        with pytest.raises(CommandTimeout) as err:
            p.set_radar(True)  # nobody answers on port 9 (discard)
        waited = time.monotonic() - t0
        assert err.value.attempts == 2 and 0.55 <= waited < 10.0  # not retried to a deadline
    finally:
        p.close()
    q = make_payload("pymavlink", "udpout:127.0.0.1:9", 1, RUNTIME, None)
    try:
        assert (q.command_timeout, q.command_attempts, q.source) == (0.25, 11, (1, 191))
    finally:
        q.close()


def test_radar_served_by_another_component():
    """--radar-component: relay and radar measurement go to that component (a companion
    radar process); the mock's autopilot (component 1) then never sees them."""
    with SitlMission(mav_tracking_model(), seed=1, step_timeout=0.2) as mission:
        h, port = mission.addresses[0]
        p = make_payload("pymavlink", f"udpout:{h}:{port}", 1, RUNTIME, None,
                         radar_component=158, command_timeout=0.05, command_retries=2)
        try:
            p.connect(5)
            with pytest.raises(CommandTimeout, match="component 158"):
                p.set_radar(True)
            assert not mission.vehicle(1).relay_on
            assert M_DO_SET_RELAY not in mission.vehicle(1).stats.commands
        finally:
            p.close()


def test_link_strings():
    assert parse_link("/dev/null:921600").baud == 921600
    assert parse_link("/dev/null", 115200).pymavlink() == "/dev/null"
    assert parse_link("serial:///dev/null:921600").mavsdk() == "serial:///dev/null:921600"
    assert parse_link("udpin://0.0.0.0:14540").pymavlink() == "udpin:0.0.0.0:14540"
    assert parse_link("tcp:127.0.0.1:5760").mavsdk() == "tcpout://127.0.0.1:5760"
    for bad in ("udpout:127.0.0.1:70000", "udpout:127.0.0.1:0", "/dev/rhodec-missing",
                "bogus", "tcp:5760", "/dev/null:x:y:0"):
        with pytest.raises(LinkError):
            parse_link(bad)


@pytest.mark.parametrize(("args", "message"), [
    (["--mavlink", "udpout:127.0.0.1:70000"], "bad port 70000"),
    (["--mavlink", "/dev/rhodec-missing:921600"], "serial device /dev/rhodec-missing does "
                                                  "not exist"),
    (["--mavlink", "/dev/null:57600", "--baud", "921600"], "says 57600 baud but --baud"),
    (["--mavlink", "udpout:127.0.0.1:14561", "--system-id", "0"], "--system-id 0"),
    (["--mavlink", "udpout:127.0.0.1:14561", "--backend", "mavsdk", "--signing-key", "k"],
     "signing is not available with the MAVSDK backend"),
])
def test_bad_links_are_one_line_and_exit_2(tmp_path, args, message):
    (tmp_path / "k").write_text("passphrase")
    args = [a if a != "k" else str(tmp_path / "k") for a in args]
    out = subprocess.run([sys.executable, "-m", "rhodec_mav.runtime.agent", "--mission",
                          MISSION, "--agent", "1", "--startup-timeout", "1", *args],
                         capture_output=True, text=True, timeout=60, cwd=REPO,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 2
    err = out.stderr.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in out.stderr, out.stderr

"""MAVProxy, a real ground station, against ``rhodec-sitl --mavs 1`` (issue #16), driven
through its standard input: it downloads the whole parameter list (its "Received N parameters"
equals the mock's parameter count), sets relay 0 on and off with RELAY_STATUS following, reads
the empty mission, and prints no fence or FTP error in the ~15 s it runs."""

from __future__ import annotations

import os
import queue
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("MAVProxy")

from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from sitl_mock.mission import SitlMission  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
#: Lines that would mean the ground station does not accept the mock (issue #16).
BAD = re.compile(r"fence breach|FTP|ftp|timed out|Traceback|Exception", re.IGNORECASE)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop_process(proc: subprocess.Popen[str]) -> None:
    """Stop one child by its PID: SIGTERM, then SIGKILL after 3 s."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(3)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(3)


def mock_param_names() -> list[str]:
    """The parameter names of MAV 1 of a one-MAV mock (built, not started)."""
    m = SitlMission(mav_tracking_model(mav_positions=spread_positions(1)), ports=[0])
    try:
        return m.vehicle(1).params.names()
    finally:
        m.stop()


class Console:
    """A child process whose stdout lines are collected by a thread."""

    def __init__(self, cmd: list[str], cwd: Path, env: dict[str, str]) -> None:
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, cwd=cwd, env=env,
                                     start_new_session=True)
        self.lines: list[str] = []
        self._q: queue.SimpleQueue[str] = queue.SimpleQueue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._q.put(line.rstrip("\n"))

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def wait_for(self, pattern: str, timeout: float, start: int = 0) -> re.Match[str]:
        """The first line from index ``start`` on matching ``pattern``, within ``timeout`` s."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        i = start
        while True:
            while i < len(self.lines):
                m = rx.search(self.lines[i])
                if m:
                    return m
                i += 1
            left = end - time.monotonic()
            if left <= 0:
                tail = "\n".join(self.lines[-30:])
                raise AssertionError(f"no line matching {pattern!r} in {timeout} s:\n{tail}")
            try:
                self.lines.append(self._q.get(timeout=min(left, 0.1)))
            except queue.Empty:
                pass

    def drain(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                self.lines.append(self._q.get(timeout=0.05))
            except queue.Empty:
                pass


def test_mavproxy_accepts_the_mock_as_a_vehicle(tmp_path):
    names = mock_param_names()
    port = free_udp_port()
    env = {**os.environ, "PYTHONPATH": str(REPO), "HOME": str(tmp_path),
           "PYTHONUNBUFFERED": "1"}
    sitl_cmd = [sys.executable, "-m", "sitl_mock", "--mavs", "1", "--base-port", "0",
                "--peer", f"1=127.0.0.1:{port}", "--duration", "60"]
    sitl = subprocess.Popen(sitl_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                            cwd=REPO, env=env, start_new_session=True)
    mavproxy = None
    try:
        cmd = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
               "--no-state"]
        mavproxy = Console(cmd, tmp_path, env)
        t0 = time.monotonic()
        mavproxy.wait_for(r"Detected vehicle 1:1\b", 30)
        got = mavproxy.wait_for(r"Received (\d+) parameters", 30)
        t_params = time.monotonic() - t0
        assert int(got.group(1)) == len(names)
        mavproxy.send("watch RELAY_STATUS")
        mavproxy.wait_for(r"Watching", 10)
        mark = len(mavproxy.lines)
        mavproxy.send("relay set 0 1")
        mavproxy.wait_for(r"DO_SET_RELAY: ACCEPTED", 10, mark)
        mavproxy.wait_for(r"RELAY_STATUS \{.*on : 1, present : 1", 10, mark)
        mark = len(mavproxy.lines)
        mavproxy.send("relay set 0 0")
        mavproxy.wait_for(r"DO_SET_RELAY: ACCEPTED", 10, mark)
        mavproxy.wait_for(r"RELAY_STATUS \{.*on : 0, present : 1", 10, mark)
        mavproxy.send("watch")  # stop watching
        mavproxy.send("param show RDEC_CAM_FAULT")
        mavproxy.wait_for(r"RDEC_CAM_FAULT\s+0(\.0)?$", 10)
        mavproxy.send("wp list")
        mavproxy.wait_for(r"Requesting 0 waypoints", 10)
        # stay connected long enough for an unanswered FTP request to time out (~10 s)
        mavproxy.drain(max(0.0, 15.0 - (time.monotonic() - t0)))
        mavproxy.send("exit")
        assert mavproxy.proc.stdin is not None
        mavproxy.proc.stdin.close()  # end of input: MAVProxy's input loop stops
        mavproxy.proc.wait(20)
        mavproxy.drain(0.5)
        bad = [x for x in mavproxy.lines if BAD.search(x) and not x.startswith("Unloading")]
        print("\n".join(x for x in mavproxy.lines if not x.startswith("Unloading"))[-3000:])
        print(f"parameters received {t_params:.1f} s after start")
        assert bad == []
    finally:
        if mavproxy is not None:
            stop_process(mavproxy.proc)
        stop_process(sitl)

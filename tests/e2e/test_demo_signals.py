"""Issue #13 point 4: no child of ``rhodec-gcs demo`` outlives it — after SIGTERM, SIGHUP,
SIGINT (the demo stops its children) and SIGKILL (the children get SIGTERM from the kernel,
``PR_SET_PDEATHSIG``) — and a child that fails at start fails the demo with its error.

Every demo runs with a unique token in its environment, which its children inherit; a child
is "alive" while some non-zombie process in /proc carries the token."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from rhodec_mav.log_formats import RECORD_LINE
from tests.conftest import REPO

MISSION = REPO / "missions" / "two_mav_tracking.toml"
TOKEN_VAR = "RHODEC_TEST_DEMO_TOKEN"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="PR_SET_PDEATHSIG and /proc are Linux's")


def carriers(token: str) -> list[int]:
    """PIDs of live (non-zombie) processes whose environment holds ``TOKEN_VAR=token``."""
    needle = f"{TOKEN_VAR}={token}".encode()
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if needle not in (d / "environ").read_bytes():
                continue
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.append(int(d.name))
    return out


def start_demo(token: str, mission: Path = MISSION, steps: int = 400
               ) -> tuple[subprocess.Popen[str], list[str]]:
    env = dict(os.environ, PYTHONPATH=str(REPO), **{TOKEN_VAR: token})
    proc = subprocess.Popen(
        [sys.executable, "-m", "rhodec_mav.cli.main", "demo", "--mission", str(mission),
         "--steps", str(steps), "--period", "0.1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)

    threading.Thread(target=read, daemon=True).start()
    return proc, lines


def _until(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.1)
    return bool(cond())


def signal_demo(sig: signal.Signals) -> str:
    """Start a demo, signal it once the first steps ran, and report what outlived it ('' =
    nothing)."""
    token = uuid.uuid4().hex
    proc, lines = start_demo(token)
    try:
        if not _until(lambda: any(ln.startswith("step") or " plan epoch" in ln
                                  for ln in lines), 120):
            return f"{sig.name}: the demo did not start: {''.join(lines)[-400:]}"
        pids = [int(x.split("=")[1]) for ln in lines if ln.startswith("demo: processes")
                for x in ln.split("processes", 1)[1].split(",")]
        if len(pids) != 4 or sorted(pids) != sorted(p for p in carriers(token)
                                                    if p != proc.pid):
            return f"{sig.name}: children {pids} vs token carriers {carriers(token)}"
        os.kill(proc.pid, sig)
        code = proc.wait(30)
        t0 = time.monotonic()
        gone = _until(lambda: not carriers(token), 5.0)
        left = carriers(token)
        if not gone:
            return f"{sig.name}: alive 5 s after the demo ended: {left}"
        want = -signal.SIGKILL if sig == signal.SIGKILL else 128 + int(sig)
        if code != want:
            return f"{sig.name}: demo exit {code}, expected {want}"
        return f"ok {sig.name} (children gone {time.monotonic() - t0:.1f} s after)"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        for pid in carriers(token):  # never leave a test's own children behind
            os.kill(pid, signal.SIGKILL)


def test_no_child_outlives_the_demo_after_any_signal():
    sigs = [signal.SIGTERM, signal.SIGHUP, signal.SIGINT, signal.SIGKILL]
    # SIGINT as in a terminal: a suite started as a background job (a shell without job
    # control, nohup) has SIGINT ignored, and a child inherits SIG_IGN (Python then raises no
    # KeyboardInterrupt); a handler here is reset to the default in the demo at exec
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with ThreadPoolExecutor(max_workers=2) as pool:
            results = list(pool.map(signal_demo, sigs))
    finally:
        signal.signal(signal.SIGINT, previous)
    assert all(r.startswith("ok") for r in results), results


def test_a_child_that_fails_at_start_fails_the_demo_with_its_error(tmp_path):
    mission = tmp_path / "nokey.toml"
    mission.write_text(MISSION.read_text(encoding="utf-8").replace(
        "[runtime]\n", f'[runtime]\nsigning_key = "{tmp_path / "missing.key"}"\n', 1))
    token = uuid.uuid4().hex
    t0 = time.monotonic()
    proc, lines = start_demo(token, mission, steps=51)
    try:
        code = proc.wait(120)
        took = time.monotonic() - t0
        assert proc.stderr is not None
        # the demo's stderr: its one error line, beside any log record a child's console
        # relayed (a stall warning of the ground station on a loaded host, say)
        err = [ln for ln in proc.stderr.read().splitlines()
               if ln.strip() and not RECORD_LINE.match(ln)]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 2
    assert len(err) == 1 and "agent" in err[0] and "missing.key" in err[0], err
    assert took < 60  # not the whole all-silent mission
    assert _until(lambda: not carriers(token), 5.0)

"""The runtime's processes as children of one run: start the SITL mock, the agents and the
ground station on loopback, each in its own session, and stop each by its PID.

The demo (``rhodec-gcs demo``), the end-to-end and fault tests and the benchmarks start their
processes with this toolkit. Every child gets ``PYTHONUNBUFFERED=1`` and this checkout on its
``PYTHONPATH``; :meth:`Processes.stop_all` sends SIGTERM, then SIGKILL after a grace period, to
each child it started (never to a process group or by name), all at once so that stopping a
whole run takes one grace period, not one per child.

No orphans (issue #13): on Linux every child started from the main thread asks the kernel to
send it SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG, SIGTERM)`` through ctypes, set
between fork and exec; a child whose parent is already gone at that point terminates itself),
so even a ``kill -9`` of the demo or of a test ends its children, which handle SIGTERM by
stopping cleanly. The signal follows the *thread* that started the child, so children started
from another thread do not get it (they are stopped by :meth:`Processes.stop_all`). On other
systems there is no such guard: stop the run with SIGTERM/SIGINT, which the demo forwards.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any


class ProcessError(RuntimeError):
    """A child did not come up as expected (one line for the user)."""



def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A currently free loopback port (TCP by default)."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def python_cmd(module: str, *args: str) -> list[str]:
    """``python -m module args…`` with this interpreter."""
    return [sys.executable, "-m", module, *args]


#: ``prctl`` option: the signal a process receives when its parent dies (linux/prctl.h).
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> Any:  # noqa: ANN401
    """A ``preexec_fn`` that makes the child receive SIGTERM when this process dies (Linux,
    main thread only; module docstring), or None where that is not available."""
    if not sys.platform.startswith("linux") or \
            threading.current_thread() is not threading.main_thread():
        return None
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)  # loaded before the fork
        prctl = libc.prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os.kill(os.getpid(), signal.SIGTERM)

    return preexec


def stop_process(proc: subprocess.Popen[Any], grace: float = 3.0) -> None:
    """Stop one child by its PID: SIGTERM, then SIGKILL after ``grace`` seconds."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(grace)


class Processes:
    """Children of one demo/test run; :meth:`stop_all` stops each by its PID."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen[Any]]] = []

    def start(self, name: str, cmd: list[str], stdout: IO[Any] | int | None,
              stderr: IO[Any] | int | None = subprocess.STDOUT,
              extra_env: dict[str, str] | None = None) -> subprocess.Popen[Any]:
        """Start one child (its own session) with this environment plus ``extra_env``."""
        env = dict(os.environ) | (extra_env or {})
        env["PYTHONUNBUFFERED"] = "1"
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                    else "")
        proc = subprocess.Popen(cmd, stdout=stdout, stderr=stderr, env=env,
                                start_new_session=True, text=True,
                                preexec_fn=_die_with_parent())  # noqa: PLW1509
        self.procs.append((name, proc))
        return proc

    def stop_all(self, grace: float = 3.0) -> None:
        """SIGTERM to every child still running (by PID), then SIGKILL to those still running
        ``grace`` seconds later; returns once every child has been reaped."""
        import time

        running = [p for _, p in reversed(self.procs) if p.poll() is None]
        for proc in running:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGTERM)
        end = time.monotonic() + grace
        for proc in running:
            try:
                proc.wait(max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, signal.SIGKILL)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(grace)

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def read_ready_line(proc: subprocess.Popen[Any], timeout: float) -> dict[str, Any]:
    """The SITL process's first stdout line (JSON), within ``timeout`` seconds."""
    result: dict[str, Any] = {}

    def reader() -> None:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        with contextlib.suppress(json.JSONDecodeError):
            result.update(json.loads(line))

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    th.join(timeout)
    if "ports" not in result:
        raise ProcessError(f"the SITL mock did not come up within {timeout:g} s "
                       f"(exit status {proc.poll()})")
    return result


def start_sitl(procs: Processes, mission: str, seed: int, steps: int, step_timeout: float,
               ground_truth: Path | None = None, extra: Sequence[str] = (),
               stderr: IO[Any] | int | None = None,
               ) -> tuple[subprocess.Popen[Any], list[int]]:
    """``rhodec-sitl --mission`` as a child on ephemeral loopback ports (``extra``: more of its
    options; ``stderr``: where its log records go, default this process's stderr); returns the
    process and the vehicles' UDP ports once it is up."""
    cmd = python_cmd("sitl_mock", "--mission", mission, "--seed", str(seed), "--steps",
                     str(steps), "--step-timeout", str(step_timeout), "--base-port", "0",
                     "--heartbeat", "0.2", *extra)
    if ground_truth is not None:
        cmd += ["--ground-truth", str(ground_truth)]
    proc = procs.start("sitl", cmd, subprocess.PIPE, stderr)
    ready = read_ready_line(proc, 20.0)
    return proc, [int(p) for p in ready["ports"]]


def agent_cmd(mission: str, agent: int, mav_port: int, gcs_endpoint: str,
              options: Sequence[str]) -> list[str]:
    """The command line of ``rhodec-agent`` for agent ``agent`` on vehicle port ``mav_port``."""
    return python_cmd("rhodec_mav.runtime.agent", "--mission", mission, "--agent", str(agent),
                      "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--connect", gcs_endpoint,
                      *options)


def gcs_cmd(mission: str, endpoint: str, log: Path, options: Sequence[str]) -> list[str]:
    """The command line of ``rhodec-gcs run`` listening on ``endpoint``, logging to ``log``."""
    return python_cmd("rhodec_mav.cli.main", "run", "--mission", mission, "--listen", endpoint,
                      "--log", str(log), *options)

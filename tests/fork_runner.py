"""Run many short ``python -m MODULE ARGS`` command lines cheaply: each one a forked child of
a warm interpreter that imported the heavy modules once (numpy, pymavlink, the CLIs), instead
of a fresh interpreter that imports them again (about 0.5 s of CPU each).

The child is still its own process, run as ``python -m`` runs a module
(``runpy.run_module(MODULE, run_name="__main__", alter_sys=True)``, so ``sys.argv[0]`` is the
module's file): its stdout and stderr go to their own files, its exit status is what the
interpreter's would be (``SystemExit``: its code, None → 0, a message → printed, 1; an
uncaught exception: the traceback on stderr, 1), non-daemon threads are joined and ``atexit``
functions run before it exits. What only a fresh interpreter shows (output at import time)
is not seen here: run one case of each module as a real subprocess for that.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path

_SERVER = r'''
import atexit, json, os, runpy, sys, threading, traceback
for name in sys.argv[1:]:
    __import__(name)
reply = os.fdopen(os.dup(1), "w")
os.dup2(os.open(os.devnull, os.O_WRONLY), 1)  # nothing of ours on the children's stdout
for line in sys.stdin:
    req = json.loads(line)
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.dup2(os.open(req["out"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 1)
            os.dup2(os.open(req["err"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 2)
            os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
            try:
                sys.argv = [req["module"], *req["argv"]]
                sys.modules.pop(req["module"], None)  # as -m: not imported under its name
                runpy.run_module(req["module"], run_name="__main__", alter_sys=True)
                code = 0
            except SystemExit as exc:
                if exc.code is None:
                    code = 0
                elif isinstance(exc.code, int):
                    code = exc.code
                else:
                    print(exc.code, file=sys.stderr)
                    code = 1
            except BaseException:
                traceback.print_exc()
                code = 1
            threading._shutdown()
            atexit._run_exitfuncs()
        finally:
            try:
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(code & 0xFF)
    _, status = os.waitpid(pid, 0)
    reply.write(json.dumps({"returncode": os.waitstatus_to_exitcode(status)}) + "\n")
    reply.flush()
'''


class ForkServer:
    """One warm interpreter (``python -c``) with ``preload`` imported, started in ``cwd``
    with ``env``; :meth:`run` runs one command line as its forked child (one at a time)."""

    def __init__(self, preload: Sequence[str], *, cwd: str | Path, env: dict[str, str]) -> None:
        self._dir = tempfile.TemporaryDirectory(prefix="rhodec-fork-")
        self._proc = subprocess.Popen([sys.executable, "-c", _SERVER, *preload], cwd=str(cwd),
                                      env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      text=True)
        self._lock = threading.Lock()
        self._n = 0

    def run(self, module: str, argv: Sequence[str], timeout: float = 120.0
            ) -> subprocess.CompletedProcess[str]:
        """``python -m module *argv`` as a forked child: its exit status, stdout, stderr."""
        assert self._proc.stdin is not None and self._proc.stdout is not None
        with self._lock:
            self._n += 1
            out = Path(self._dir.name) / f"{self._n}.out"
            err = Path(self._dir.name) / f"{self._n}.err"
            self._proc.stdin.write(json.dumps({"module": module, "argv": list(argv),
                                               "out": str(out), "err": str(err)}) + "\n")
            self._proc.stdin.flush()
            timer = threading.Timer(timeout, self._proc.kill)
            timer.start()
            try:
                line = self._proc.stdout.readline()
            finally:
                timer.cancel()
            if not line:
                raise RuntimeError(f"fork server died running {module} {list(argv)}")
            code = int(json.loads(line)["returncode"])
            return subprocess.CompletedProcess([sys.executable, "-m", module, *argv], code,
                                               out.read_text(errors="replace"),
                                               err.read_text(errors="replace"))

    def close(self) -> None:
        """End the server (its stdin closed: it leaves its loop) and remove the files."""
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        try:
            self._proc.wait(10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(5)
        if self._proc.stdout is not None:
            self._proc.stdout.close()
        self._dir.cleanup()

    def __enter__(self) -> ForkServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


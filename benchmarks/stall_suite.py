"""Run tests with the whole machine "stalling": pytest (one process, its own session) and every
process below it are paused together (SIGSTOP to the process group it leads and to every
descendant in another group or session, found in /proc) for ``--stop``
seconds after every ``--run`` seconds of running, as a loaded CI host or a paused VM does.
Prints a table of the tests that failed and the pytest summary line.

A test whose timeouts hold on a loaded machine passes; a test that fails names a timeout
that was too short for what it claims (or a claim about a time window).

    python benchmarks/stall_suite.py --run 1 --stop 3 tests/runtime
    python benchmarks/stall_suite.py --run 5 --stop 1.5 tests

Parameters (command line)
-------------------------
--run : float
    seconds the tests run between two pauses (default 1).
--stop : float
    seconds of each pause (default 3).
--limit : float
    seconds after which the run is ended (default 3600): the loop is bounded.
--keep : path
    also write pytest's whole output there (tracebacks of the failures).
the rest : the pytest arguments (one process: ``-n 0`` is added).

Only the process group this script started and that group's descendants are signalled, by
their PIDs.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _descendants(root: int) -> list[int]:
    """The PIDs of every process below ``root`` (from /proc), whatever session or group
    they are in: the mission processes of the e2e tests run in sessions of their own."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue  # ended meanwhile
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [root]
    while todo and len(out) < 10_000:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _pause(pid: int) -> list[int]:
    """SIGSTOP pytest's process group and every other descendant of it; returns the latter."""
    os.killpg(pid, signal.SIGSTOP)
    others = [d for d in _descendants(pid) if _pgid(d) != pid]
    for d in others:
        _signal(d, signal.SIGSTOP)
    return others


def _resume(pid: int, others: list[int]) -> None:
    for d in others:
        _signal(d, signal.SIGCONT)
    os.killpg(pid, signal.SIGCONT)


def _pgid(pid: int) -> int | None:
    try:
        return os.getpgid(pid)
    except ProcessLookupError:
        return None


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=float, default=1.0, help="seconds between pauses (default 1)")
    p.add_argument("--stop", type=float, default=3.0, help="seconds per pause (default 3)")
    p.add_argument("--limit", type=float, default=3600.0,
                   help="end the run after this many seconds (default 3600)")
    p.add_argument("--keep", type=Path, default=None,
                   help="also write pytest's whole output to this file")
    args, rest = p.parse_known_args(argv)
    if args.run <= 0 or args.stop < 0 or args.limit <= 0:
        p.error("--run and --limit must be > 0, --stop ≥ 0")
    with tempfile.TemporaryFile("w+") as out:
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "0", *rest]
        env = {**os.environ, "COLUMNS": "400"}  # pytest's summary lines keep their reason
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True, env=env)
        t0, pauses, stopped = time.monotonic(), 0, []
        try:
            while time.monotonic() - t0 < args.limit:
                try:
                    proc.wait(args.run)
                    break
                except subprocess.TimeoutExpired:
                    pass
                stopped = _pause(proc.pid)
                pauses += 1
                time.sleep(args.stop)
                _resume(proc.pid, stopped)
                stopped = []
            else:
                os.killpg(proc.pid, signal.SIGKILL)
        finally:
            for d in stopped:  # interrupted during a pause: nothing stays stopped
                _signal(d, signal.SIGCONT)
            try:
                os.killpg(proc.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        rc = proc.wait()
        out.seek(0)
        text = out.read()
    if args.keep is not None:
        args.keep.write_text(text)
    failed = re.findall(r"^FAILED (\S+)(?: - (.*))?$", text, flags=re.M)
    summary = [x for x in text.splitlines() if re.search(r"\d+ (passed|failed)", x)]
    print(f"pauses of {args.stop:g} s every {args.run:g} s: {pauses} pauses, "
          f"{time.monotonic() - t0:.0f} s, pytest exit {rc}")
    print("| failed test | why (pytest's summary line) |\n|---|---|")
    for name, why in failed:
        print(f"| {name} | {why[:160].replace('|', '/')} |")
    if not failed:
        print("| (none) | |")
    print(summary[-1] if summary else text[-2000:])
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

"""Run tests with the whole machine "stalling": pytest (one process, its own session) and every
process it starts are paused together (SIGSTOP to the process group it leads) for ``--stop``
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
the rest : the pytest arguments (one process: ``-n 0`` is added).

Only the process group this script started is signalled, by its PID.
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=float, default=1.0, help="seconds between pauses (default 1)")
    p.add_argument("--stop", type=float, default=3.0, help="seconds per pause (default 3)")
    p.add_argument("--limit", type=float, default=3600.0,
                   help="end the run after this many seconds (default 3600)")
    args, rest = p.parse_known_args(argv)
    if args.run <= 0 or args.stop < 0 or args.limit <= 0:
        p.error("--run and --limit must be > 0, --stop ≥ 0")
    with tempfile.TemporaryFile("w+") as out:
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "0", *rest]
        env = {**os.environ, "COLUMNS": "400"}  # pytest's summary lines keep their reason
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True, env=env)
        t0, pauses = time.monotonic(), 0
        try:
            while time.monotonic() - t0 < args.limit:
                try:
                    proc.wait(args.run)
                    break
                except subprocess.TimeoutExpired:
                    pass
                os.killpg(proc.pid, signal.SIGSTOP)
                pauses += 1
                time.sleep(args.stop)
                os.killpg(proc.pid, signal.SIGCONT)
            else:
                os.killpg(proc.pid, signal.SIGKILL)
        finally:
            try:
                os.killpg(proc.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        rc = proc.wait()
        out.seek(0)
        text = out.read()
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

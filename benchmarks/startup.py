"""Start-up of ``rhodec-gcs``: whole-process wall time, min of N runs (hyperfine-like).

Rows: ``python -c pass``, ``python -c 'import numpy'``, the same with
``OPENBLAS_NUM_THREADS=1`` (``solve`` with MAA* starts numpy with that one-thread BLAS pool,
``rhodec_mav/planners/threads.py``: this row shows what of its margin is the cheaper numpy),
``rhodec-gcs --help``, ``rhodec-gcs solve --help``, ``rhodec-gcs solve dectiger --horizon
2`` (the whole process: start-up, model, search, output) and, when the shared problems are
beside the repository, ``benchmarks/solve.py``'s whole-process command for dectiger h5 (the
``.dpomdp`` file read, ``--json``: its ``process s`` column, MADP's 0.20 s in issue #18)
and ``solve Mars.dpomdp --horizon 2`` when ``$RHODEC_EXTRA_PROBLEMS`` (default
``../extra_problems``) holds MADP's file,
each run as ``python -m rhodec_mav.cli.main`` with this interpreter: wall time and CPU time
(user + system of the child, which load on the machine disturbs less), each also above
``import numpy`` (issue #18's target: within 50 ms for ``solve``). ``--compare PATH`` adds a
column for another checkout (its ``PATH`` first on ``PYTHONPATH``, e.g. the main branch
before the lazy imports).
Runs alternate between the rows (and the trees), so load changes hit every row alike.
``PYTHONDONTWRITEBYTECODE`` is removed from the children's environment (an installed package
has its ``__pycache__``; without it every module is compiled at every start-up); the caches go
to ``PYTHONPYCACHEPREFIX`` in the temporary directory, written by one warm-up round.

    python benchmarks/startup.py [--runs 15] [--compare /work/main]

For where the time goes: ``python -X importtime -m rhodec_mav.cli.main solve --help``.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Bytecode caches of the children (PYTHONPYCACHEPREFIX: nothing is written into the trees).
CACHE = Path(tempfile.gettempdir()) / "rhodec-startup-pycache"

CLI = ["-m", "rhodec_mav.cli.main"]
#: (label, arguments, environment variables set for the row).
ROWS: list[tuple[str, list[str], dict[str, str]]] = [
    ("python -c pass", ["-c", "pass"], {}),
    ("python -c 'import numpy'", ["-c", "import numpy"], {}),
    ("  the same, 1 BLAS thread", ["-c", "import numpy"], {"OPENBLAS_NUM_THREADS": "1"}),
    ("rhodec-gcs --help", [*CLI, "--help"], {}),
    ("rhodec-gcs solve --help", [*CLI, "solve", "--help"], {}),
    ("rhodec-gcs solve dectiger --horizon 2", [*CLI, "solve", "dectiger", "--horizon", "2"], {}),
]
#: benchmarks/solve.py's whole-process command for dectiger h5 (issue #18's MADP table).
DECTIGER = REPO.parent / "shared" / "problems" / "dectiger.dpomdp"
if DECTIGER.is_file():
    ROWS.append(("solve dectiger.dpomdp --horizon 5 --json", [
        *CLI, "solve", str(DECTIGER), "--horizon", "5", "--json", "--discount", "1.0",
        "--heuristic", "auto"], {}))
#: MADP's 256-state Mars file (not in the repository), as benchmarks/dpomdp_read.py: the
#: whole process of a big sparse ``.dpomdp`` read and solved.
MARS = Path(os.environ.get("RHODEC_EXTRA_PROBLEMS", str(REPO.parent / "extra_problems"))
            ) / "Mars.dpomdp"
if MARS.is_file():
    ROWS.append(("solve Mars.dpomdp --horizon 2", [*CLI, "solve", str(MARS), "--horizon", "2"],
                 {}))
#: Set by the user, these would change what the rows measure (the BLAS pool's size).
POOL_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def run_once(args: list[str], tree: Path, extra: dict[str, str]) -> tuple[float, float]:
    """(wall seconds, CPU seconds user + system) of one child process."""
    env = {k: v for k, v in os.environ.items() if k not in POOL_VARIABLES}
    env.update(extra, PYTHONPATH=str(tree), PYTHONPYCACHEPREFIX=str(CACHE / tree.name))
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as installed: compiled modules are cached
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # cwd = the tree: ``-m`` puts the working directory first on sys.path. A blocking wait
    # (a timer kills a child past 120 s): ``subprocess.run(timeout=…)`` polls with sleeps
    # that grow to 50 ms, which rounded every wall time up to a 50 ms step.
    proc = subprocess.Popen([sys.executable, *args], env=env, cwd=tree,
                            stdout=subprocess.DEVNULL)
    timer = threading.Timer(120, proc.kill)
    timer.start()
    try:
        rc = proc.wait()
    finally:
        timer.cancel()
    if rc != 0:
        raise subprocess.CalledProcessError(rc, args)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="runs per row (min is reported)")
    ap.add_argument("--compare", type=Path, help="another checkout to time beside this one")
    args = ap.parse_args()
    trees = [REPO] + ([args.compare.resolve()] if args.compare else [])
    inf = float("inf")
    wall = {(label, t): inf for label, _, _ in ROWS for t in range(len(trees))}
    cpu = dict(wall)
    for _label, cmd, extra in ROWS:  # warm-up: write the bytecode caches
        for tree in trees:
            run_once(cmd, tree, extra)
    for _ in range(args.runs):
        for label, cmd, extra in ROWS:
            for t, tree in enumerate(trees):
                w, c = run_once(cmd, tree, extra)
                wall[label, t] = min(wall[label, t], w)
                cpu[label, t] = min(cpu[label, t], c)
    numpy_label = "python -c 'import numpy'"
    head = f"{'command (min of ' + str(args.runs) + ')':40}"
    for name in ["this tree"] + (["compare"] if args.compare else []):
        head += f" | {name + ' wall ms':>16} {'- numpy':>8} {'CPU ms':>7} {'- numpy':>8}"
    print(head)
    for label, _, _ in ROWS:
        line = f"{label:40}"
        for t in range(len(trees)):
            w, c = 1000 * wall[label, t], 1000 * cpu[label, t]
            w0, c0 = 1000 * wall[numpy_label, t], 1000 * cpu[numpy_label, t]
            line += f" | {w:16.0f} {w - w0:8.0f} {c:7.0f} {c - c0:8.0f}"
        print(line)
    if args.compare:
        print(f"compare = {trees[1]}")
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} (at the end)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

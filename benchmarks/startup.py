"""Start-up of ``rhodec-gcs``: whole-process wall time, min of N runs (hyperfine-like).

Rows: ``python -c pass``, ``python -c 'import numpy'``, ``rhodec-gcs --help``,
``rhodec-gcs solve --help`` and ``rhodec-gcs solve dectiger --horizon 2`` (the whole
process: start-up, model, search, output), each run as ``python -m rhodec_mav.cli.main``
with this interpreter. The last column is the time above ``import numpy`` (issue #18's
target: within 50 ms for ``solve``). ``--compare PATH`` adds a column for another checkout
(its ``PATH`` first on ``PYTHONPATH``, e.g. the main branch before the lazy imports).
Runs alternate between the rows (and the trees), so load changes hit every row alike.

    python benchmarks/startup.py [--runs 15] [--compare /work/main]

For where the time goes: ``python -X importtime -m rhodec_mav.cli.main solve --help``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CLI = ["-m", "rhodec_mav.cli.main"]
ROWS: list[tuple[str, list[str]]] = [
    ("python -c pass", ["-c", "pass"]),
    ("python -c 'import numpy'", ["-c", "import numpy"]),
    ("rhodec-gcs --help", [*CLI, "--help"]),
    ("rhodec-gcs solve --help", [*CLI, "solve", "--help"]),
    ("rhodec-gcs solve dectiger --horizon 2", [*CLI, "solve", "dectiger", "--horizon", "2"]),
]


def run_once(args: list[str], tree: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, *args], env=env, stdout=subprocess.DEVNULL, check=True, timeout=120
    )
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="runs per row (min is reported)")
    ap.add_argument("--compare", type=Path, help="another checkout to time beside this one")
    args = ap.parse_args()
    trees = [REPO] + ([args.compare.resolve()] if args.compare else [])
    best = {(label, t): float("inf") for label, _ in ROWS for t in range(len(trees))}
    for _ in range(args.runs):
        for label, cmd in ROWS:
            for t, tree in enumerate(trees):
                best[label, t] = min(best[label, t], run_once(cmd, tree))
    numpy_t = [best["python -c 'import numpy'", t] for t in range(len(trees))]
    head = f"{'command (min of ' + str(args.runs) + ')':42} {'this tree ms':>13} {'- numpy ms':>11}"
    if args.compare:
        head += f" {'compare ms':>11} {'- numpy ms':>11}"
    print(head)
    for label, _ in ROWS:
        line = f"{label:42}"
        for t in range(len(trees)):
            ms = 1000 * best[label, t]
            line += f" {ms:13.0f} {ms - 1000 * numpy_t[t]:11.0f}"
        print(line)
    if args.compare:
        print(f"compare = {trees[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

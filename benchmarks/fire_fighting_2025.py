"""MADP's fireFighting_2_4_3 with the agents' positions (2 agents, 4 houses, 3 fire levels:
|S| = 3^4 · 5^2 = 2025, 16 joint actions, 4 joint observations; issue #18), end to end:
build (T in CSR), write in MADP's sparse layout, read back (T kept sparse), solve.

    python benchmarks/fire_fighting_2025.py [--dir DIR] [--horizons 2 3 4] [--deadline 120]

Prints one table: the step, its wall-clock seconds (``time.perf_counter``, one run) and
what it gave; the file (~25 MB) is written to DIR (default: a temporary directory, removed
afterwards). Too slow for the test suite (the tests use the 81-state form with the limits
monkeypatched: tests/test_dpomdp_big_t.py). Peak memory of the whole command-line solve:
``/usr/bin/time -f "%e s %M KB" rhodec-gcs solve FILE --horizon 2``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rhodec_mav.domains.dpomdp import read_dpomdp
from rhodec_mav.domains.fire_fighting import fire_fighting, write_fire_fighting
from rhodec_mav.planners import MAAStar, solve


def main() -> None:
    """Run the steps and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, default=None)
    ap.add_argument("--horizons", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--deadline", type=float, default=120.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.dir or Path(tmp)
        path = folder / "fireFighting_2_4_3_pos.dpomdp"
        rows: list[tuple[str, float, str]] = []
        t = time.perf_counter()
        built = fire_fighting(2, 4, 3, positions=True)
        rows.append(("build (CSR T)", time.perf_counter() - t,
                     f"{built.n_states} states, nnz(T) = {built.T_sparse.nnz}"))
        t = time.perf_counter()
        write_fire_fighting(path, 2, 4, 3, positions=True, form="sparse")
        rows.append(("write (sparse layout)", time.perf_counter() - t,
                     f"{path.stat().st_size / 1e6:.1f} MB"))
        t = time.perf_counter()
        model = read_dpomdp(path)
        same = all(np.array_equal(getattr(model.T_sparse, k), getattr(built.T_sparse, k))
                   for k in ("indptr", "indices", "data"))
        rows.append(("read", time.perf_counter() - t,
                     f"T sparse: {'T' not in model.__dict__}, T equal: {same}, "
                     f"|R - R_built| = {float(np.abs(model.R - built.R).max()):.1e}"))
        for h in args.horizons:
            t = time.perf_counter()
            sol = solve(MAAStar(), model, horizon=h, deadline=args.deadline)
            rows.append((f"solve h{h}", time.perf_counter() - t,
                         f"value {sol.value:.9f}, bound {sol.upper_bound:.9f}, "
                         f"stopped={sol.stats.get('stopped')}"))
    print("| step | seconds | result |\n|---|---|---|")
    for step, sec, what in rows:
        print(f"| {step} | {sec:.2f} | {what} |")


if __name__ == "__main__":
    main()

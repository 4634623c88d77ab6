"""x ln x, the kernel of every Shannon-entropy term: the masked log it was
(``np.log(x, where=x > 0)``, frozen here) against ``uncertainty.xlogx`` now (one pass,
x·ln(max(x, tiny))), interleaved round by round, min of the rounds.

First the kernel on arrays of three sizes, then whole solves whose entropy terms go through
``shannon_entropy`` (the belief costs of MAA*'s search and its bounds, exact evaluation of
JESP's policies, brute force): each solve is run with ``rhodec_mav.uncertainty.xlogx`` set to
either kernel, and the values are compared (they agree to rounding).

    OPENBLAS_NUM_THREADS=1 python benchmarks/xlogx.py [--rounds 5]

Parameters (command line)
-------------------------
--rounds : int
    rounds per row (default 5); the table shows the minimum of each column.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rhodec_mav.uncertainty as uncertainty  # noqa: E402
from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from rhodec_mav.planners import JESP, BruteForce, MAAStar, solve  # noqa: E402

NOW = uncertainty.xlogx


def masked_xlogx(x: np.ndarray) -> np.ndarray:
    """The kernel as it was (frozen): x ln x, 0 where x ≤ 0, the log only where x > 0."""
    x = np.asarray(x, dtype=float)
    out = np.zeros_like(x)
    np.log(x, out=out, where=x > 0.0)
    out *= x
    return out


def _time(fn: Callable[[], object], repeat: int) -> float:
    t = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t) / repeat


def kernel_rows(rounds: int) -> list[list[str]]:
    rng = np.random.default_rng(0)
    rows = []
    for shape in ((16,), (1000, 16), (256, 4096)):
        x = rng.random(shape)
        x[x < 0.3] = 0.0  # zeros, as in beliefs
        assert np.array_equal(masked_xlogx(x), NOW(x))
        repeat = max(3, int(2e6 / x.size))
        best = {"before": np.inf, "now": np.inf}
        for _ in range(rounds):
            for name, fn in (("before", masked_xlogx), ("now", NOW)):
                best[name] = min(best[name], _time(lambda fn=fn, x=x: fn(x), repeat))
        rows.append([f"xlogx on {'×'.join(map(str, shape))} floats", "equal",
                     f"{1e6 * best['before']:.1f} µs", f"{1e6 * best['now']:.1f} µs",
                     f"{best['before'] / best['now']:.2f}×"])
    return rows


SOLVES = (  # (what, n MAVs, L, objective, horizon, planner)
    ("MAA*, 2 MAVs paper h4", 2, 4, "paper", 4, lambda: MAAStar()),
    ("MAA*, 2 MAVs final h3", 2, 4, "final", 3, lambda: MAAStar()),
    ("MAA*, 3 MAVs paper h3", 3, 4, "paper", 3, lambda: MAAStar()),
    ("JESP, 3 MAVs paper h4", 3, 4, "paper", 4, lambda: JESP()),
    ("brute force, 2 MAVs paper h2", 2, 4, "paper", 2, lambda: BruteForce()),
)


def solve_rows(rounds: int) -> list[list[str]]:
    rows = []
    for what, n, L, obj, h, make in SOLVES:
        model = mav_tracking_model(mav_positions=spread_positions(n, L), n_locations=L,
                                   objective=obj)
        best = {"before": np.inf, "now": np.inf}
        values: dict[str, float] = {}
        for _ in range(rounds):
            for name, kernel in (("before", masked_xlogx), ("now", NOW)):
                uncertainty.xlogx = kernel
                try:
                    t = time.perf_counter()
                    sol = solve(make(), model, h)
                    best[name] = min(best[name], time.perf_counter() - t)
                finally:
                    uncertainty.xlogx = NOW
                values[name] = sol.value
        diff = abs(values["before"] - values["now"])
        rows.append([what, f"{values['now']:.6f} (Δ {diff:.1e})", f"{best['before']:.3f} s",
                     f"{best['now']:.3f} s", f"{best['before'] / best['now']:.2f}×"])
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=5, help="rounds per row (default 5)")
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error("--rounds must be ≥ 1")
    print("| work | value | before (masked log) | now (one pass) | before / now |")
    print("|---|---|---|---|---|")
    for row in kernel_rows(args.rounds) + solve_rows(args.rounds):
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

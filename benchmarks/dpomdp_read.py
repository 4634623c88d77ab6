"""``.dpomdp`` read times before / after issue #18, in one run, on the same files.

"before" is the frozen pre-#18 parser (benchmarks/dpomdp_baseline.py), "after" the package's
:func:`rhodec_mav.domains.dpomdp.parse_dpomdp`; both parse the same text (file already in
memory; CPU time of this process, the min of N runs of each, interleaved: round k runs the
new reader, the old one and the numpy path once each, so a slow phase of a shared machine
falls on all three alike rather than on one block of runs). The new reader returns T in CSR
(``parsed.T_sparse``, :mod:`rhodec_mav.domains.dpomdp_sparse_t`) when every T entry of a big
file is a scalar ``T: a : s : s' : p`` (column "T": csr / dense); ``same`` then compares its
dense form, built on first access of ``parsed.T`` after the timed runs, bit for bit. Files:
the shared problems (``../shared/problems/*.dpomdp`` beside the repo; else the built-in
benchmarks written with ``write_dpomdp``), MADP's own ``Mars.dpomdp`` and
``Grid3x3corners.dpomdp`` when ``$RHODEC_EXTRA_PROBLEMS`` (default ``../extra_problems``, as
benchmarks/solve.py) holds them, and fire-fighting files built by
:mod:`rhodec_mav.domains.fire_fighting`, in the explicit matrix layout of ``write_dpomdp``,
in a row layout (each matrix as |S| ``T: a : s :`` / ``O: a : s' :`` entries, each followed
by its row) and in MADP's own sparse layout (one line per non-zero T / O entry and one
``R: a : s : s' : * : r`` line per (a, s, s'), which is what MADP's 432-state
``fireFighting_2_3_3`` file with positions looks like). Each row also checks that both
parsers give the same T, O, b0 and R (R to 1e-12: the new reader sums the expectation in
another order).

    python benchmarks/dpomdp_read.py [--repeat 3] [--quick] [--baseline-limit 120]

``--baseline-limit`` skips the old parser on a file after one run slower than that many
seconds (its time is then that one run, marked ``1×``).

"after" reads with the compiled kernels of the reader where the install built them
(:mod:`rhodec_mav.domains.dpomdp_kernels`); "numpy path" is the same reader with them off
(``KERNELS = None``), in the same run — what an install without a C compiler gets.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import numpy as np  # noqa: E402
from dpomdp_baseline import parse_dpomdp_baseline  # noqa: E402

from rhodec_mav.domains.dpomdp import dumps_dpomdp, parse_dpomdp  # noqa: E402
from rhodec_mav.domains.fire_fighting import (  # noqa: E402
    fire_fighting,
    fire_fighting_name,
    reward_by_next_state,
)

SHARED = REPO.parent / "shared" / "problems"
#: MADP's own big files (not in the repository or in shared/), as benchmarks/solve.py:
#: read from $RHODEC_EXTRA_PROBLEMS (default ../extra_problems) when present.
EXTRA = Path(os.environ.get("RHODEC_EXTRA_PROBLEMS", str(REPO.parent / "extra_problems")))
EXTRA_FILES = ("Mars.dpomdp", "Grid3x3corners.dpomdp")

#: (n_agents, n_houses, n_levels, positions, layout)
FIRE_FIGHTING = [
    (2, 3, 3, False, "matrix"),  # fireFighting_2_3_3: 27 states
    (2, 3, 3, False, "sparse"),
    (2, 4, 3, False, "matrix"),  # 81 states, 16 joint actions
    (2, 4, 3, False, "sparse"),
    (2, 3, 5, False, "matrix"),  # 125 states
    (2, 4, 3, False, "rows"),  # "T: a : s :" / "O: a : s' :" each followed by a row
    (2, 3, 3, True, "matrix"),  # 432 states, 9 joint actions (MADP's file size)
    (2, 3, 3, True, "rows"),
    (2, 3, 3, True, "sparse"),  # ... in MADP's layout: 1.68 M reward lines
]
QUICK = [(2, 3, 3, False, "matrix"), (2, 3, 3, False, "sparse"), (2, 4, 3, False, "sparse")]


def mars_sized(seed: int = 0, successors: int = 3, observations: int = 2):  # noqa: ANN201
    """A stand-in of the size of MADP's 256-state, 36-joint-action problem (Mars: 2 agents,
    6 actions and 8 observations each; not in shared/): ``successors`` next states per
    (a, s), ``observations`` joint observations per (a, s') (Mars' are nearly
    deterministic), probabilities w / Σw with integer weights w, R(s, a) with 2 decimals."""
    from rhodec_mav.model import RhoDecPOMDP

    rng = np.random.default_rng(seed)
    A, S, Z = 36, 256, 64

    def sparse_dist(shape: tuple[int, int, int], k: int) -> np.ndarray:
        P = np.zeros(shape)
        cols = np.argsort(rng.random(shape), axis=-1)[..., :k]
        w = rng.integers(1, 10, shape[:-1] + (k,)).astype(float)
        np.put_along_axis(P, cols, w / w.sum(axis=-1, keepdims=True), axis=-1)
        return P

    return RhoDecPOMDP(
        T=sparse_dist((A, S, S), successors), O=sparse_dist((A, S, Z), observations),
        R=rng.normal(size=(S, A)).round(2), b0=np.full(S, 1.0 / S),
        n_actions=(6, 6), n_observations=(8, 8), name="mars_sized",
    )


def row_layout(text: str, n_states: int) -> str:
    """The matrix-layout text of :func:`dumps_dpomdp` with each ``T: a :`` / ``O: a :``
    matrix written as |S| row-form entries ``T: a : s :`` + row (the states by index)."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        line = lines[i]
        if line[:2] in ("T:", "O:") and line.count(":") == 2 and line.endswith(":"):
            for s in range(n_states):
                out += [f"{line} {s} :", lines[i + 1 + s]]
            i += 1 + n_states
        else:
            out.append(line)
            i += 1
    return "\n".join(out)


def sources(quick: bool) -> list[tuple[str, str]]:
    """(label, text) of every file of the benchmark."""
    out: list[tuple[str, str]] = []
    if SHARED.is_dir():
        out += [(p.name, p.read_text()) for p in sorted(SHARED.glob("*.dpomdp"))]
    else:
        from rhodec_mav.domains.benchmarks import benchmark_model, benchmark_names

        out += [(f"{n} (written)", dumps_dpomdp(benchmark_model(n))) for n in benchmark_names()]
    if not quick:
        out += [(f"{name} (MADP's file)", (EXTRA / name).read_text()) for name in EXTRA_FILES
                if (EXTRA / name).is_file()]
        out.append(("256-state stand-in [sparse]", dumps_dpomdp(mars_sized(), form="sparse")))
    for n, h, f, pos, layout in QUICK if quick else FIRE_FIGHTING:
        model = fire_fighting(n, h, f, positions=pos)
        if layout == "sparse":
            text = dumps_dpomdp(model, form="sparse", reward_next=reward_by_next_state(model))
        else:
            text = dumps_dpomdp(model)
            if layout == "rows":
                text = row_layout(text, len(model.T[0]))
        out.append((f"{fire_fighting_name(n, h, f, positions=pos)} [{layout}]", text))
    return out


def cpu_times(fns: list, text: str, repeat: int, limits: list[float]
              ) -> list[tuple[float, int, object]]:  # noqa: ANN001
    """(min CPU time, runs, last result) of each of ``fns`` on ``text``: ``repeat`` rounds,
    each running every function once in turn; a function stops being run after a run
    slower than its limit."""
    best = [float("inf")] * len(fns)
    runs = [0] * len(fns)
    result: list[object] = [None] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            if runs[i] and best[i] > limits[i]:
                continue
            t0 = time.process_time()
            result[i] = fn(text)
            best[i] = min(best[i], time.process_time() - t0)
            runs[i] += 1
    return list(zip(best, runs, result, strict=True))


def _numpy_path(kernels):  # noqa: ANN001, ANN202
    """parse_dpomdp with the compiled kernels off (the reader's numpy paths)."""
    from rhodec_mav.domains import dpomdp_kernels

    def parse(text: str):  # noqa: ANN202
        dpomdp_kernels.KERNELS = None
        try:
            return parse_dpomdp(text, strict=False)
        finally:
            dpomdp_kernels.KERNELS = kernels
    return parse


def same(a, b) -> bool:  # noqa: ANN001
    return (
        a.T.tobytes() == b.T.tobytes()
        and a.O.tobytes() == b.O.tobytes()
        and a.b0.tobytes() == b.b0.tobytes()
        and np.allclose(a.R, b.R, rtol=1e-12, atol=1e-12)
        and a.T_lines.tobytes() == b.T_lines.tobytes()
        and a.O_lines.tobytes() == b.O_lines.tobytes()
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="shared problems + 3 small files")
    ap.add_argument("--baseline-limit", type=float, default=120.0)
    args = ap.parse_args()
    from rhodec_mav.domains import dpomdp_kernels

    kernels = dpomdp_kernels.KERNELS
    print(f"compiled kernels: {'built' if kernels is not None else 'not built'}")
    print("| file | |S| | |A| | lines | MB | before s | after s | speed-up | numpy path s | "
          "speed-up | T | same |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory():
        for label, text in sources(args.quick):
            (new_t, _, new), (old_t, runs, old), (np_t, _, plain) = cpu_times(
                [lambda t: parse_dpomdp(t, strict=False),
                 lambda t: parse_dpomdp_baseline(t, strict=False), _numpy_path(kernels)],
                text, args.repeat, [float("inf"), args.baseline_limit, float("inf")])
            mark = "" if runs == args.repeat else f" ({runs}×)"
            form = "dense" if new.T_sparse is None else "csr"  # (same() densifies it)
            print(
                f"| {label} | {new.n_states} | {new.T_shape[0]} | {text.count(chr(10)):,} | "
                f"{len(text) / 1e6:.1f} | {old_t:.3f} | {new_t:.3f} | {old_t / new_t:.1f}× | "
                f"{np_t:.3f} | {old_t / np_t:.1f}× | {form} | "
                f"{'yes' if same(old, new) and same(old, plain) else 'NO'}{mark} |"
                .replace(",", " "),
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``.dpomdp`` read times before / after issue #18, in one run, on the same files.

"before" is the frozen pre-#18 parser (benchmarks/dpomdp_baseline.py), "after" the package's
:func:`rhodec_mav.domains.dpomdp.parse_dpomdp`; both parse the same text (file already in
memory; min of N runs, CPU time of this process). Files: the shared problems
(``../shared/problems/*.dpomdp`` beside the repo; else the built-in benchmarks written with
``write_dpomdp``) and fire-fighting files built by :mod:`rhodec_mav.domains.fire_fighting`,
in the explicit matrix layout of ``write_dpomdp`` and in MADP's own sparse layout (one line
per non-zero T / O entry and one ``R: a : s : s' : * : r`` line per (a, s, s'), which is what
MADP's 432-state ``fireFighting_2_3_3`` file with positions looks like). Each row also checks
that both parsers give the same T, O, b0 and R (R to 1e-12: the new reader sums the
expectation in another order).

    python benchmarks/dpomdp_read.py [--repeat 3] [--quick] [--baseline-limit 120]

``--baseline-limit`` skips the old parser on a file after one run slower than that many
seconds (its time is then that one run, marked ``1×``).
"""

from __future__ import annotations

import argparse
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

#: (n_agents, n_houses, n_levels, positions, layout)
FIRE_FIGHTING = [
    (2, 3, 3, False, "matrix"),  # fireFighting_2_3_3: 27 states
    (2, 3, 3, False, "sparse"),
    (2, 4, 3, False, "matrix"),  # 81 states, 16 joint actions
    (2, 4, 3, False, "sparse"),
    (2, 3, 5, False, "matrix"),  # 125 states
    (2, 3, 3, True, "matrix"),  # 432 states, 9 joint actions (MADP's file size)
    (2, 3, 3, True, "sparse"),  # ... in MADP's layout: 1.68 M reward lines
]
QUICK = [(2, 3, 3, False, "matrix"), (2, 3, 3, False, "sparse"), (2, 4, 3, False, "sparse")]


def sources(quick: bool) -> list[tuple[str, str]]:
    """(label, text) of every file of the benchmark."""
    out: list[tuple[str, str]] = []
    if SHARED.is_dir():
        out += [(p.name, p.read_text()) for p in sorted(SHARED.glob("*.dpomdp"))]
    else:
        from rhodec_mav.domains.benchmarks import benchmark_model, benchmark_names

        out += [(f"{n} (written)", dumps_dpomdp(benchmark_model(n))) for n in benchmark_names()]
    for n, h, f, pos, layout in QUICK if quick else FIRE_FIGHTING:
        model = fire_fighting(n, h, f, positions=pos)
        if layout == "sparse":
            text = dumps_dpomdp(model, form="sparse", reward_next=reward_by_next_state(model))
        else:
            text = dumps_dpomdp(model)
        out.append((f"{fire_fighting_name(n, h, f, positions=pos)} [{layout}]", text))
    return out


def cpu_time(fn, text: str, repeat: int, limit: float) -> tuple[float, int, object]:  # noqa: ANN001
    best, runs, result = float("inf"), 0, None
    for _ in range(repeat):
        t0 = time.process_time()
        result = fn(text)
        best = min(best, time.process_time() - t0)
        runs += 1
        if best > limit:
            break
    return best, runs, result


def same(a, b) -> bool:  # noqa: ANN001
    return (
        a.T.tobytes() == b.T.tobytes()
        and a.O.tobytes() == b.O.tobytes()
        and a.b0.tobytes() == b.b0.tobytes()
        and np.allclose(a.R, b.R, rtol=1e-12, atol=1e-12)
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="shared problems + 3 small files")
    ap.add_argument("--baseline-limit", type=float, default=120.0)
    args = ap.parse_args()
    print(f"{'file':34} {'|S|':>5} {'|A|':>4} {'lines':>9} {'MB':>6} "
          f"{'before s':>10} {'after s':>9} {'speed-up':>9}  same")
    with tempfile.TemporaryDirectory():
        for label, text in sources(args.quick):
            new_t, _, new = cpu_time(
                lambda t: parse_dpomdp(t, strict=False), text, args.repeat, float("inf")
            )
            old_t, runs, old = cpu_time(
                lambda t: parse_dpomdp_baseline(t, strict=False), text, args.repeat,
                args.baseline_limit,
            )
            mark = "" if runs == args.repeat else f" ({runs}×)"
            print(
                f"{label:34} {new.n_states:5d} {new.T.shape[0]:4d} {text.count(chr(10)):9d} "
                f"{len(text) / 1e6:6.1f} {old_t:10.3f} {new_t:9.3f} {old_t / new_t:8.1f}×  "
                f"{'yes' if same(old, new) else 'NO'}{mark}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``.dpomdp`` read times of two checkouts of the package, interleaved in one run.

Each checkout (this one, and ``--other DIR``, e.g. the main branch's) runs in a worker
process of its own (``DIR`` first on ``sys.path``); the workers parse the same texts in
turn, round after round, so both see the same machine load. Per file: the CPU time (min
over ``--repeat`` rounds) of :func:`parse_dpomdp` and of ``parsed.to_model()``, and the
frozen pre-#18 parser (benchmarks/dpomdp_baseline.py, in this checkout's worker, min of 3
runs, stopped after one run past ``--baseline-limit`` s) for the speed-up of each against
it. With ``--fresh`` each round's parse is the first big one of a new worker (warmed up
on a small file only), as in ``rhodec-gcs solve FILE``: the first touch of the pages of a
big fresh array is then paid (a long-lived process reuses freed memory). Files: MADP's
``Mars.dpomdp`` (``$RHODEC_EXTRA_PROBLEMS``, default ``../extra_problems``), the 256-state
stand-in and ``fireFighting_2_3_3_pos`` in MADP's sparse layout (both built as in
benchmarks/dpomdp_read.py).

    python benchmarks/dpomdp_read_ab.py --other ../main [--repeat 7] [--fresh]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

WORKER = r"""
import sys, time
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[1] + "/benchmarks")
from rhodec_mav.domains.dpomdp import parse_dpomdp
from rhodec_mav.domains.benchmarks import benchmark_model
from rhodec_mav.domains.dpomdp import dumps_dpomdp
texts = [open(p).read() for p in sys.argv[2:]]
parse_dpomdp(dumps_dpomdp(benchmark_model("dectiger"))).to_model()  # (warm-up: small)
for line in sys.stdin:
    cmd, i = line.split()
    text = texts[int(i)]
    if cmd == "run":
        t0 = time.process_time()
        parsed = parse_dpomdp(text, strict=False)
        t1 = time.process_time()
        parsed.to_model()
        t2 = time.process_time()
        print(t1 - t0, t2 - t1, flush=True)
    else:
        from dpomdp_baseline import parse_dpomdp_baseline
        t0 = time.process_time()
        parse_dpomdp_baseline(text, strict=False)
        print(time.process_time() - t0, 0.0, flush=True)
"""


def texts() -> list[tuple[str, str]]:
    """(label, text) of the files compared."""
    sys.path.insert(0, str(REPO))
    sys.path.insert(0, str(REPO / "benchmarks"))
    from dpomdp_read import EXTRA, mars_sized

    from rhodec_mav.domains.dpomdp import dumps_dpomdp
    from rhodec_mav.domains.fire_fighting import (
        fire_fighting,
        fire_fighting_name,
        reward_by_next_state,
    )

    out = []
    if (EXTRA / "Mars.dpomdp").is_file():
        out.append(("Mars.dpomdp (MADP's file)", (EXTRA / "Mars.dpomdp").read_text()))
    out.append(("256-state stand-in [sparse]", dumps_dpomdp(mars_sized(), form="sparse")))
    ff = fire_fighting(2, 3, 3, positions=True)
    out.append((f"{fire_fighting_name(2, 3, 3, positions=True)} [sparse]",
                dumps_dpomdp(ff, form="sparse", reward_next=reward_by_next_state(ff))))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", type=Path, required=True, help="the other checkout")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--baseline-limit", type=float, default=120.0)
    ap.add_argument("--fresh", action="store_true", help="a new worker for every round")
    args = ap.parse_args()
    files = texts()
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for k, (_, text) in enumerate(files):
            paths.append(os.path.join(tmp, f"{k}.dpomdp"))
            Path(paths[-1]).write_text(text)
        env = dict(os.environ, PYTHONPATH="")
        roots = {"other": args.other.resolve(), "this": REPO}

        def start(name: str) -> subprocess.Popen:
            return subprocess.Popen([sys.executable, "-c", WORKER, str(roots[name]), *paths],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                    env=env, cwd=tmp)

        def stop(w: subprocess.Popen) -> None:
            assert w.stdin is not None
            w.stdin.close()
            w.wait(timeout=60)

        workers = {name: start(name) for name in roots}

        def ask(name: str, cmd: str, i: int) -> tuple[float, float]:
            w = workers[name]
            assert w.stdin is not None and w.stdout is not None
            w.stdin.write(f"{cmd} {i}\n")
            w.stdin.flush()
            a, b = w.stdout.readline().split()
            return float(a), float(b)

        fresh = " (each the first big parse of a fresh process)" if args.fresh else ""
        print(f"other = {args.other}; CPU s, min of {args.repeat} interleaved rounds{fresh}")
        print("| file | baseline parse s | other parse s | this parse s | other × | this × "
              "| other to_model s | this to_model s |")
        print("|---|---|---|---|---|---|---|---|")
        for i, (label, _) in enumerate(files):
            base = float("inf")
            for _ in range(3):
                base = min(base, ask("this", "base", i)[0])
                if base > args.baseline_limit:
                    break
            best = {name: [float("inf"), float("inf")] for name in workers}
            for _ in range(args.repeat):
                for name in ("other", "this"):
                    got = ask(name, "run", i)
                    if args.fresh:
                        stop(workers[name])
                        workers[name] = start(name)
                    best[name] = [min(x, y) for x, y in zip(best[name], got, strict=True)]
            o, t = best["other"], best["this"]
            print(f"| {label} | {base:.3f} | {o[0]:.4f} | {t[0]:.4f} | {base / o[0]:.1f}× | "
                  f"{base / t[0]:.1f}× | {o[1]:.4f} | {t[1]:.4f} |", flush=True)
        for w in workers.values():
            stop(w)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Planner benchmark: every row of benchmark_values.tsv plus the MAV domain, per variant.

For each point (problem, discount, horizon) and each planner variant it prints the value
found, whether it matches the published value (1e-6) and every other variant, nodes
expanded, median seconds over repeated runs, and — for the default variant — the speed-up
over BruteForce measured in the same run where BruteForce finishes. Each run is a child
process with a time limit (default 60 s); a variant that times out is skipped at longer
horizons of the same problem.

Variants: auto (the default: mpomdp bound for h <= 3, qbg beyond, the grid bound when the
exact bound at the root would need more than 2^20 belief backups — 2^25 for two agents
without a deadline), mpomdp, qbg, hybrid, grid,
mdp, qbg without clustering (no-cluster), mpomdp without incremental expansion (no-ice), qbg
without two-stage completions (one-stage: every last-stage node is searched and solved alone),
qbg without the two-step-delayed payoff (no-delay: children scored by Q_BG itself).
A run that does not finish within the limit is repeated once with ``deadline`` = 0.9 × limit
and its anytime answer printed: best value found, upper bound, gap.

``median s`` is the solve alone (model in memory); ``process s`` the whole process, min of
``--repeat`` runs of ``rhodec-gcs solve FILE --horizon H --json --discount D --heuristic X``
(start-up, reading the shared ``.dpomdp`` file, planning, output; ``-`` for the MAV points and
for variants without a command-line flag; ``DIFFERS`` if its value is not the solve's).
``--process-rounds K`` adds K runs of each point of the MADP table (issue #18's column) at
the end, one point after the other in each round: that table's min then spans the whole
benchmark, not a few seconds of it.
The fire-fighting and box-pushing points (``boxPushing``: domains/box_pushing.py, MADP's
boxPushing, equal to its published optima at h2-h4) are built in code and written as sparse
``.dpomdp`` files.

    python benchmarks/solve.py [--limit 60] [--repeat 3] [--quick] [--variants auto,qbg]
                               [--only fireFighting,boxPushing] [--process-rounds K]
"""

from __future__ import annotations

import argparse
import atexit
import json
import multiprocessing as mp
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

MAV_POINTS = [
    ("mav_ring", 1, 2, -5.267424),
    ("mav_ring", 1, 3, -7.159871),
    ("mav_line", 1, 3, -7.087850),
    ("mav_ring", 1, 4, None),
    ("mav_ring", 1, 5, None),
    ("mav_ring_final", 1, 3, None),
    ("mav_ring_final", 1, 4, None),
    ("mav_ring_final", 1, 5, None),
]


def load(problem: str, discount: float):  # noqa: ANN201
    """A benchmark model: a benchmark name (domains/benchmarks.py) or
    mav_<topology>[_<n>mav][_<objective>]."""
    if problem.startswith("mav_"):
        from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions

        parts = problem.split("_")
        n_mavs, objective = 2, "paper"
        for part in parts[2:]:
            if part.endswith("mav"):
                n_mavs = int(part[:-3])
            else:
                objective = {"final": "final", "each": "each_step_and_final"}[part]
        return mav_tracking_model(
            topology=parts[1], objective=objective, mav_positions=spread_positions(n_mavs)
        )
    if problem.startswith(("boxPushing", "fireFighting")):
        from rhodec_mav.domains.generated import generated_model

        return generated_model(problem)
    if problem in {p for p, _ in EXTRA_VALUES}:
        from rhodec_mav.domains.dpomdp import read_dpomdp

        return read_dpomdp(EXTRA / f"{problem}.dpomdp")
    from rhodec_mav.domains.benchmarks import benchmark_model

    return benchmark_model(problem, discount=discount)


VARIANTS = {
    "auto": dict(heuristic="auto"),
    "mpomdp": dict(heuristic="mpomdp"),
    "qbg": dict(heuristic="qbg"),
    "hybrid": dict(heuristic="hybrid"),
    "mdp": dict(heuristic="mdp"),
    "no-cluster": dict(heuristic="qbg", clustering=False),
    "no-ice": dict(heuristic="mpomdp", incremental=False),
    "grid": dict(heuristic="grid"),
    "one-stage": dict(heuristic="qbg", two_stage=False),
    "no-delay": dict(heuristic="qbg", delayed=False),
}
#: Issue #18's side-by-side run (min of 3, same machine): MADP's GMAA*-ICE ``Overall`` s in its
#: fastest configuration per point, and rhodec's whole-process and solve seconds then.
MADP_ISSUE18 = {
    ("dectiger", 4): ("0.06", "0.21", "0.018"),
    ("dectiger", 5): ("0.20", "0.20", "0.018"),
    ("dectiger", 6): ("12.8", "0.23", "0.037"),
    ("broadcastChannel", 6): ("0.04", "0.24", "0.019"),
    ("broadcastChannel", 7): ("0.04", "0.22", "0.021"),
    ("recycling", 5): ("0.05", "0.20", "0.024"),
    ("recycling", 6): ("0.04", "0.23", "0.027"),
    ("GridSmall", 4): ("3.15", "0.30", "0.096"),
    ("GridSmall", 5): ("out of memory", "0.54", "0.305"),
    ("fireFighting_2_3_3_pos", 2): ("0.79", "8.14", "0.036"),
    ("fireFighting_2_3_3_pos", 3): ("1.48", "7.65", "0.216"),
    ("fireFighting_2_3_3_pos", 4): ("26.5", "8.36", "1.19"),
}
#: MADP's files that are not in shared/problems (public data of unknown licence, never in the
#: repository): read from $RHODEC_EXTRA_PROBLEMS (default ../extra_problems) when present.
#: Published optima (undiscounted; Oliehoek et al., JAIR 2013, GMAA*-ICE tables), given to
#: the decimals published: (value, decimals); ``ok`` there means equal to within 10^-decimals.
EXTRA = Path(os.environ.get("RHODEC_EXTRA_PROBLEMS", str(REPO.parent / "extra_problems")))
EXTRA_VALUES = {
    ("Mars", 2): (5.80, 2), ("Mars", 3): (9.38, 2), ("Mars", 4): (10.18, 2),
    ("Grid3x3corners", 2): (0.0, 3), ("Grid3x3corners", 3): (0.1332, 4),
    ("Grid3x3corners", 4): (0.433, 3),
}
EXTRA_VALUES = {k: v for k, v in EXTRA_VALUES.items() if (EXTRA / f"{k[0]}.dpomdp").is_file()}
MADP_ISSUE18.update({  # the issue's 256-state and 81-state rows
    ("Mars", 2): ("0.83", "3.44", "1.16"), ("Mars", 3): ("0.93", "13.6", "14.3"),
    ("Grid3x3corners", 2): ("0.48", "0.50", "0.091"),
    ("Grid3x3corners", 3): ("0.52", "0.63", "0.258"),
    ("Grid3x3corners", 4): ("0.55", "MemoryError", "-"),
})
EXTRA_POINTS = [(p, 1.0, h, v[0]) for (p, h), v in EXTRA_VALUES.items()]
#: Cooperative box pushing built in code (domains/box_pushing.py, MADP's boxPushing),
#: compared with its published optima (value, decimals; the published figures are the optima
#: truncated: 98.5936 at h4). Written as a sparse .dpomdp file for the whole process (its
#: reading included). The literal reading (``box_pushing(reading="sz")``, equal at h2, h3
#: only) is loaded for the name ``boxPushing_sz`` but is no point of the suite.
BOX_VALUES = {("boxPushing", 2): (17.60, 2), ("boxPushing", 3): (66.081, 3),
              ("boxPushing", 4): (98.593, 3)}
BOX_POINTS = [(p, 1.0, h, v[0]) for (p, h), v in BOX_VALUES.items()]
MADP_ISSUE18.update({  # the issue's "100-state, 16-joint-action problem" (MADP's boxPushing)
    ("boxPushing", 2): ("0.21", "0.38", "0.055"),
    ("boxPushing", 3): ("0.18", "0.31", "0.069"),
    ("boxPushing", 4): ("133.9", "1.17", "1.14"),
})
#: Published values given to a number of decimals: ``ok`` = equal within 10^-decimals.
DECIMALS = {**EXTRA_VALUES, **BOX_VALUES}
#: The 432-state fire-fighting file (MADP's size and layout), built and written once.
FIRE_POINTS = [("fireFighting_2_3_3_pos", 1.0, h, None) for h in (2, 3, 4)]
#: The C++ MADP toolbox's GMAA*-ICE on this machine type (Q computation plus planning, best
#: heuristic), as given in issue #3 — context only, not measured in this run.
MADP_REFERENCE = {
    ("dectiger", 4): "0.06",
    ("dectiger", 5): "3.4",
    ("dectiger", 6): ">240",
    ("broadcastChannel", 6): "1.4",
    ("broadcastChannel", 7): "25.7",
    ("GridSmall", 4): "3.4",
    ("GridSmall", 5): "OOM",
    ("recycling", 5): "0.65",
    ("recycling", 6): "19.4",
}


def run_point(
    problem: str,
    discount: float,
    horizon: int,
    planner: str,
    heuristic: str,
    repeat: int,
    budget: float,
    out: mp.Queue,
    deadline: float | None = None,
) -> None:
    from rhodec_mav.planners import BruteForce, MAAStar, solve
    from rhodec_mav.planners.base import PlannerError

    model = load(problem, discount)
    if deadline is not None:
        sol = solve(MAAStar(**VARIANTS[heuristic]), model, horizon, deadline=deadline)
        out.put(("anytime", sol.value, sol.upper_bound, float(sol.stats["seconds"])))
        return
    times, sol = [], None
    start = time.perf_counter()
    for _ in range(repeat):
        p = MAAStar(**VARIANTS[heuristic]) if planner == "maa" else BruteForce()
        t = time.perf_counter()
        try:
            sol = solve(p, model, horizon)
        except PlannerError as exc:
            out.put(str(exc))
            return
        times.append(time.perf_counter() - t)
        if time.perf_counter() - start > budget:
            break
    assert sol is not None
    out.put(
        (
            sol.value,
            int(sol.stats.get("expanded", sol.stats.get("joint_policies", 0))),
            statistics.median(times),
            len(times),
        )
    )


def timed(
    problem: str,
    discount: float,
    horizon: int,
    planner: str,
    heuristic: str,
    repeat: int,
    limit: float,
    deadline: float | None = None,
) -> tuple | str:
    q: mp.Queue = mp.Queue()
    proc = mp.Process(
        target=run_point,
        args=(problem, discount, horizon, planner, heuristic, repeat, limit / 4, q, deadline),
    )
    proc.start()
    proc.join(limit)
    if proc.is_alive():
        proc.kill()
        proc.join()
        return "timeout"
    if proc.exitcode != 0 or q.empty():
        return f"failed (exit {proc.exitcode})"
    res = q.get()
    return f"refused: {res}" if isinstance(res, str) else res


SHARED = REPO.parent / "shared" / "problems"


def cli_target(problem: str) -> str | None:
    """What ``rhodec-gcs solve`` is given for a point: the shared ``.dpomdp`` file when
    present (the reader is part of the whole process), else the benchmark's name; None for
    the MAV points (a mission, not a file of the suite)."""
    if problem.startswith("mav_"):
        return None
    if problem.startswith("fireFighting") or problem.startswith("boxPushing"):
        return sparse_file(problem)
    if problem in {p for p, _ in EXTRA_VALUES}:
        return str(EXTRA / f"{problem}.dpomdp")
    path = SHARED / f"{problem}.dpomdp"
    return str(path) if path.is_file() else problem


#: The children's environment: bytecode cached (an installed package has its __pycache__;
#: with PYTHONDONTWRITEBYTECODE every module would be compiled at every start-up), in
#: PYTHONPYCACHEPREFIX so that nothing is written into the tree (as benchmarks/startup.py).
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
ENV["PYTHONPYCACHEPREFIX"] = str(Path(tempfile.gettempdir()) / "rhodec-startup-pycache")
_SPARSE_FILES: dict[str, str] = {}


def sparse_file(problem: str) -> str:
    """A fire-fighting (R per (a, s, s')) or box-pushing (R per (a, s)) model written in
    MADP's sparse layout to a temporary file."""
    if problem not in _SPARSE_FILES:
        from rhodec_mav.domains.dpomdp import dumps_dpomdp
        from rhodec_mav.domains.fire_fighting import reward_by_next_state

        model = load(problem, 1.0)
        nxt = None if problem.startswith("boxPushing") else reward_by_next_state(model)
        text = dumps_dpomdp(model, form="sparse", reward_next=nxt)
        tmp = tempfile.mkdtemp(prefix="rhodec-solve-")
        atexit.register(shutil.rmtree, tmp, True)
        path = Path(tmp) / f"{problem}.dpomdp"
        path.write_text(text)
        _SPARSE_FILES[problem] = str(path)
    return _SPARSE_FILES[problem]


def process_command(problem: str, discount: float, horizon: int, variant: str
                    ) -> list[str] | None:
    """The ``rhodec-gcs solve TARGET --horizon H --json`` command of a point (None where the
    point has no file or the variant is more than a heuristic)."""
    target = cli_target(problem)
    options = VARIANTS[variant]
    if target is None or set(options) != {"heuristic"}:
        return None
    return [
        sys.executable, "-m", "rhodec_mav.cli.main", "solve", target, "--horizon", str(horizon),
        "--json", "--discount", repr(float(discount)), "--heuristic", str(options["heuristic"]),
    ]


def process_run(cmd: list[str], limit: float) -> tuple[float, float] | str:
    """(wall seconds, value) of one fresh run of ``cmd``, or why there is none."""
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=limit, env=ENV)
    except subprocess.TimeoutExpired:
        return "timeout"
    took = time.perf_counter() - t0
    if proc.returncode != 0:
        return f"exit {proc.returncode}"
    return took, float(json.loads(proc.stdout)["value"])


def whole_process(
    problem: str, discount: float, horizon: int, variant: str, repeat: int, limit: float
) -> tuple[float, float] | str:
    """(min wall seconds, value) of ``rhodec-gcs solve TARGET --horizon H --json`` as a
    fresh process (start-up, reading and output included), ``repeat`` runs."""
    cmd = process_command(problem, discount, horizon, variant)
    if cmd is None:
        return "-"
    try:
        subprocess.run(cmd, capture_output=True, timeout=limit, env=ENV)  # warm-up: the caches
    except subprocess.TimeoutExpired:
        return "timeout"
    best, value = float("inf"), float("nan")
    for _ in range(repeat):
        got = process_run(cmd, limit)
        if isinstance(got, str):
            return got
        best, value = min(best, got[0]), got[1]
    return best, value


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--limit", type=float, default=60.0, help="seconds per run (default 60)")
    ap.add_argument(
        "--repeat", type=int, default=3, help="runs per point for the median (default 3)"
    )
    ap.add_argument(
        "--process-rounds", type=int, default=0, metavar="K",
        help="after the points, K more whole-process runs of each point of the MADP table, "
             "one point after the other in each round (its min then spans the whole run)"
    )
    ap.add_argument(
        "--variants",
        default="auto,mpomdp,qbg,hybrid,grid,no-cluster,no-ice,one-stage",
        help="comma-separated planner variants (default: all but mdp)",
    )
    ap.add_argument("--quick", action="store_true", help="only points with horizon <= 4")
    ap.add_argument("--no-mav", action="store_true", help="leave out the MAV domain's points")
    ap.add_argument("--only", default="",
                    help="comma-separated problems to keep: a name, or text a name contains")
    ap.add_argument(
        "--suite",
        choices=("published", "mav", "madp"),
        default="published",
        help="published: benchmark_values.tsv + the paper's MAV values (default); "
        "mav: the MAV domain with 2, 3, 4 MAVs, objectives paper and final, "
        "h = 2..6 until a horizon does not finish; madp: the points of issue #18's MADP table",
    )
    ap.add_argument(
        "--brute-force-limit",
        type=float,
        default=20.0,
        help="seconds allowed to BruteForce per point (default 20)",
    )
    args = ap.parse_args()
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    for v in variants:
        if v not in VARIANTS:
            ap.error(f"unknown variant {v!r} (known: {', '.join(VARIANTS)})")

    from rhodec_mav.domains.benchmarks import benchmark_values

    points = [(r.problem, r.discount, r.horizon, r.value) for r in benchmark_values()]
    points += FIRE_POINTS + BOX_POINTS + EXTRA_POINTS + MAV_POINTS
    if args.suite == "madp":
        points = [p for p in points if (p[0], p[2]) in MADP_ISSUE18 and p[1] == 1]
    if args.suite == "mav":
        points = [
            (
                f"mav_ring_{n}mav" + ("" if obj == "paper" else f"_{obj}"),
                1.0,
                h,
                -7.159871 if (n, obj, h) == (2, "paper", 3) else None,
            )
            for n in (2, 3, 4)
            for obj in ("paper", "final")
            for h in range(2, 7)
        ]
    if args.quick:
        points = [p for p in points if p[2] <= 4]
    if args.no_mav:
        points = [p for p in points if not p[0].startswith("mav_")]
    if args.only:
        keep = {s.strip() for s in args.only.split(",") if s.strip()}
        points = [p for p in points if any(k == p[0] or k in p[0] for k in keep)]
    header = (
        f"{'problem':17} {'disc':>4} {'h':>2} {'variant':>10} {'value':>13} {'ok':>3} "
        f"{'nodes':>7} {'median s':>9} {'process s':>9} {'runs':>4} {'vs brute force':>15} "
        f"{'MADP s':>7}"
    )
    print(
        f"limit {args.limit:g} s per run; ok = matches the published value (1e-6) and the "
        "other variants"
    )
    print(header)
    print("-" * len(header))
    dead: set[tuple[str, float, str]] = set()
    summary: list[str] = []
    for problem, disc, h, published in points:
        values = []
        for variant in variants:
            tag = f"{problem:17} {disc:>4g} {h:>2} {variant:>10}"
            if (problem, disc, variant) in dead:
                print(f"{tag} {'(skipped: a shorter horizon did not finish)':>40}")
                continue
            res = timed(problem, disc, h, "maa", variant, args.repeat, args.limit)
            if isinstance(res, str):
                dead.add((problem, disc, variant))
                anytime = (
                    timed(problem, disc, h, "maa", variant, 1, 2 * args.limit, 0.9 * args.limit)
                    if res == "timeout"
                    else res
                )
                if isinstance(anytime, tuple):
                    _, lo, hi, secs = anytime
                    res = (
                        f"not optimal in {args.limit:g} s; with deadline {0.9 * args.limit:g} s "
                        f"({secs:.1f} s): best {lo:.6f}, bound {hi:.6f}, gap {hi - lo:.4f}"
                    )
                print(f"{tag} {res[:120]}", flush=True)
                continue
            value, nodes, med, runs = res
            values.append(value)
            tol = 10.0 ** -DECIMALS[(problem, h)][1] if (problem, h) in DECIMALS else 1e-6
            ok = (
                ("yes" if abs(value - published) <= tol else "NO")
                if published is not None
                else ("yes" if abs(value - values[0]) <= 1e-6 else "NO")
            )
            ratio = ""
            if variant == variants[0]:
                bf = timed(problem, disc, h, "bf", variant, 1, args.brute_force_limit)
                if isinstance(bf, str):
                    ratio = "(bf too large)" if bf.startswith("refused") else f"(bf {bf})"
                else:
                    ratio = f"{bf[2] / med:.1f}x faster" if med > 0 else "-"
            ref = MADP_REFERENCE.get((problem, h), "") if disc == 1 else ""
            proc = whole_process(problem, disc, h, variant, args.repeat, args.limit)
            if isinstance(proc, tuple):
                whole = f"{proc[0]:.3f}" if abs(proc[1] - value) <= 1e-6 else "DIFFERS"
            else:
                whole = proc
            print(
                f"{tag} {value:>13.9f} {ok:>3} {nodes:>7} {med:>9.4f} {whole:>9} {runs:>4} "
                f"{ratio:>15} {ref:>7}",
                flush=True,
            )
            madp = MADP_ISSUE18.get((problem, h)) if disc == 1 else None
            if madp is not None and variant == variants[0]:
                summary.append([f"| {problem} h{h} | {madp[0]} | ", whole,
                                f" | {med:.3f} | {madp[1]} | {madp[2]} | {ok} |",
                                process_command(problem, disc, h, variant), value])
        if values and max(values) - min(values) > 1e-6:
            print(f"{'':17} VARIANTS DISAGREE: {values}")
    if summary:
        # more whole-process runs, one per point in each round, so that a slow phase of a
        # shared machine does not fall on all the runs of one point
        for _ in range(args.process_rounds):
            for row in summary:
                if row[3] is None or not row[1][:1].isdigit():
                    continue
                got = process_run(row[3], args.limit)
                if isinstance(got, tuple) and abs(got[1] - row[4]) <= 1e-6:
                    row[1] = f"{min(float(row[1]), got[0]):.3f}"
        rounds = (f", then {args.process_rounds} interleaved rounds over every point"
                  if args.process_rounds else "")
        print(f"\nIssue #18's MADP column beside this run ({variants[0]}; process = whole "
              f"`rhodec-gcs solve FILE --horizon H`, min of the runs{rounds}; solve = "
              "median):\n")
        print("| point | MADP Overall s (issue) | process s | solve s | issue: process s | "
              "issue: solve s | optimal |")
        print("|---|---|---|---|---|---|---|")
        print("\n".join(row[0] + row[1] + row[2] for row in summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())

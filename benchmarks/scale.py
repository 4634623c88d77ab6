"""Scale benchmark: team sizes, locations and horizons beyond the exact search (issue #18).

Table 1, the MAV domain for n MAVs (``spread_positions``) on L locations, every horizon h
and both objectives (paper / final): the exact optimum by MAA* when it finishes within
``--exact-seconds`` (default 60; a series (n, L, objective) whose exact search did not finish
skips it at longer horizons), the approximate planner's (:class:`~rhodec_mav.planners.JESP`)
value, certified upper bound and gap after 1 s and 10 s (``--budgets``), how its value was
obtained (exact, or Monte Carlo with its 95 % half-width), and the best and worst of the
paper's five heuristic policies. The policy-graph search (``pg``,
:class:`~rhodec_mav.planners.PolicyGraphSearch`: the approximate planner where no exact best
response fits) gets the same four columns per budget, and ``pg − best heuristic`` per
budget: its policy minus the best heuristic, exact where the evaluation fits, else the mean
paired difference ± 95 % half-width on one common batched Monte-Carlo sample
(``COMPARE_EPISODES`` episodes, seed ``COMPARE_SEED``, independent of the planners' own
samples) — the heuristics' columns are valued on that sample too. ``--planners jesp|pg``
runs one of the two, ``--exact-seconds 0`` skips MAA*. The MAV model is factored
(O_i[a, s', z_i], sparse T where smaller), so every point up to 8 MAVs on 8 locations builds
(|A|·|S|·(|S| + Σ_i |Z_i|) ≤ 2^25 entries; the joint O of 8 MAVs on 8 locations alone would
have 6.9·10^10); a point past even that is listed as "model too large".

Table 2, the generated Dec-POMDP benchmarks with a published optimum
(:func:`~rhodec_mav.domains.benchmarks.benchmark_values`): JESP's value after the first
budget, its relative error to the optimum and its bound.

Table 3 (``--known-optima``, instead of Tables 1–2): only the points whose optimum is known
(:data:`KNOWN_OPTIMA`, MAA* run to the end; README), without re-running the exact search:
the approximate planner's value, bound, gap and seconds taken per budget, its error to the
optimum and whether it is within 1 % after the first budget, the start its answer came from,
and the best heuristic. ``--repeat k`` runs every point k times and reports the worst error
and the longest time (the 1 s budget is wall clock: say the load average beside it).

    nice -n 10 python benchmarks/scale.py            # the full table (CPU heavy)
    python benchmarks/scale.py --quick               # n ≤ 3, L = 4, h ≤ 4, 10 s exact budget
    python benchmarks/scale.py --known-optima --budgets 1 --repeat 3
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rhodec_mav.domains.benchmarks import benchmark_model, benchmark_values  # noqa: E402
from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from rhodec_mav.graph_mc import simulate_batch  # noqa: E402
from rhodec_mav.model import ModelError  # noqa: E402
from rhodec_mav.planners import JESP, MAAStar, PlannerError, PolicyGraphSearch, solve  # noqa: E402
from rhodec_mav.planners.baselines import HEURISTIC_POLICIES, heuristic_policy  # noqa: E402
from rhodec_mav.planners.jesp import exact_evaluation_fits  # noqa: E402
from rhodec_mav.policy import evaluate_batch  # noqa: E402

#: Episodes (and seed) of the common sample on which the heuristics and the policy-graph
#: answer are valued side by side (independent of every sample the planners drew).
COMPARE_EPISODES, COMPARE_SEED = 4000, 987_654

#: (n MAVs, L, objective, h) → optimum, MAA* run to the end (README's tables; 3 MAVs paper
#: h3 and 2 MAVs on 8 locations paper h3: ``solve(MAAStar(memory_mb=1500.0), m, 3)``,
#: optimal in 1.9 s and 2.0 s, docs/approximate.md; 3 MAVs on 8 locations paper h3 the
#: same way, optimal in 10.7 s, found by the full table of docs/approximate.md).
KNOWN_OPTIMA: dict[tuple[int, int, str, int], float] = {
    (2, 4, "paper", 3): -7.159870519,
    (2, 4, "paper", 4): -8.922516928,
    (2, 4, "paper", 5): -10.599652644,
    (2, 4, "final", 3): -1.957951094,
    (2, 4, "final", 4): -1.895471892,
    (2, 4, "final", 5): -1.850311573,
    (3, 4, "paper", 3): -6.358586574,
    (3, 4, "paper", 4): -7.705035471,
    (3, 4, "final", 3): -1.509343972,
    (4, 4, "paper", 3): -5.981658624,
    (4, 4, "final", 2): -1.408601210,
    (3, 8, "paper", 3): -8.578420868,
    (2, 8, "paper", 3): -10.004127389,
}


def fmt(x: float | None, nd: int = 4) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x:.{nd}f}"


def exact(model, h: int, seconds: float) -> tuple[float | None, str]:
    """MAA*'s optimum within ``seconds`` (None and why when it does not finish)."""
    try:
        t = time.perf_counter()
        sol = solve(MAAStar(memory_mb=1500.0), model, h, deadline=seconds)
        el = time.perf_counter() - t
    except (PlannerError, MemoryError) as exc:
        return None, f"refused: {str(exc)[:40]}"
    if sol.optimal:
        return sol.value, f"{el:.1f}s"
    return None, f"not in {seconds:g}s ({sol.stats.get('stopped')})"


def side_by_side(m, h: int, policies: list) -> tuple[list[float], list, str]:
    """Values of ``policies`` — exact where the evaluation fits, else the means of one common
    batched Monte-Carlo sample (``COMPARE_EPISODES``, ``COMPARE_SEED``) — and per policy its
    returns (None when exact), so that paired differences can be formed."""
    if exact_evaluation_fits(m, h):
        return [e.value for e in evaluate_batch(m, policies, m.b0)], [None] * len(policies), \
            "exact"
    rets = [simulate_batch(m, p, COMPARE_EPISODES, COMPARE_SEED) for p in policies]
    return [float(r.mean()) for r in rets], rets, f"MC {COMPARE_EPISODES}"


def paired(a, b) -> str:
    """mean(a − b) ± its 95 % half-width (exact values: the difference alone)."""
    if isinstance(a, float):
        return f"{a - b:+.4f}"
    d = a - b
    return f"{d.mean():+.4f} ± {1.96 * d.std(ddof=1) / math.sqrt(len(d)):.4f}"


def mav_table(args: argparse.Namespace) -> None:
    budgets = [float(b) for b in args.budgets.split(",")]
    planners = args.planners.split(",")
    head = ["n", "L", "h", "obj", "exact", "exact time"]
    for b in budgets:
        if "jesp" in planners:
            head += [f"value {b:g}s", f"bound {b:g}s", f"gap {b:g}s", f"s {b:g}s"]
        if "pg" in planners:
            head += [f"pg value {b:g}s", f"pg bound {b:g}s", f"pg gap {b:g}s", f"pg s {b:g}s"]
    head += ["value by", "within 1%", "best heuristic", "worst heuristic"]
    if "pg" in planners:
        head += [f"pg − best heuristic {b:g}s" for b in budgets] + ["heuristics valued by"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    skip: set[tuple[int, int, str]] = set()
    for n in args.n:
        for L in args.L:
            for obj in ("paper", "final"):
                for h in args.h:
                    try:
                        m = mav_tracking_model(mav_positions=spread_positions(n, L),
                                               n_locations=L, objective=obj)
                    except ModelError:
                        print(f"| {n} | {L} | {h} | {obj} | model too large |"
                              + " |" * (len(head) - 5))
                        continue
                    key = (n, L, obj)
                    if args.exact_seconds == 0:
                        opt, why = None, "not run"
                    elif key in skip:
                        opt, why = None, "skipped (shorter h timed out)"
                    else:
                        opt, why = exact(m, h, args.exact_seconds)
                        if opt is None:
                            skip.add(key)
                    row = [str(n), str(L), str(h), obj, fmt(opt), why]
                    first = None
                    how = ""
                    pg_sols = []
                    for b in budgets:
                        for which in ("jesp", "pg"):
                            if which not in planners:
                                continue
                            planner = JESP() if which == "jesp" else PolicyGraphSearch()
                            t = time.perf_counter()
                            try:
                                sol = solve(planner, m, h, deadline=b)
                            except PlannerError as exc:
                                row += ["refused", str(exc)[:30], "", ""]
                                continue
                            el = time.perf_counter() - t
                            ci = sol.stats.get("value_ci95")
                            if which == "jesp" or "jesp" not in planners:
                                first = sol if first is None else first
                                how = "exact" if ci is None else f"MC ±{float(ci):.3f}"
                            if which == "pg":
                                pg_sols.append(sol)
                            row += [fmt(sol.value), fmt(sol.upper_bound), fmt(sol.gap, 3),
                                    f"{el:.2f}"]
                    within = "—"
                    if opt is not None and first is not None:
                        err = (opt - first.value) / max(1e-12, abs(opt))
                        within = f"{'yes' if err <= 0.01 else 'NO'} ({100 * err:.2f}%)"
                    pols = [heuristic_policy(m, name, h) for name in HEURISTIC_POLICIES]
                    pols += [sol.policy for sol in pg_sols]
                    vals, rets, valued = side_by_side(m, h, pols)
                    nh = len(HEURISTIC_POLICIES)
                    heur = vals[:nh]
                    row += [how, within, fmt(max(heur)), fmt(min(heur))]
                    if "pg" in planners:
                        k = max(range(nh), key=lambda j: heur[j])
                        for j in range(nh, len(pols)):
                            a, b0 = (vals[j], heur[k]) if rets[j] is None else (rets[j], rets[k])
                            row.append(paired(a, b0))
                        row.append(valued)
                    print("| " + " | ".join(row) + " |", flush=True)


def known_optima_table(args: argparse.Namespace) -> None:
    """Table 3: the approximate planner against the known optima (module docstring)."""
    budgets = [float(b) for b in args.budgets.split(",")]
    head = ["n", "L", "h", "obj", "optimum"]
    for b in budgets:
        head += [f"value {b:g}s", f"bound {b:g}s", f"gap {b:g}s", f"s {b:g}s",
                 f"error {b:g}s"]
    head += [f"within 1% at {budgets[0]:g}s", "answer from", "best heuristic"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    worst_all = -math.inf
    for (n, L, obj, h), opt in KNOWN_OPTIMA.items():
        if n not in args.n or L not in args.L or h not in args.h:
            continue
        m = mav_tracking_model(mav_positions=spread_positions(n, L), n_locations=L,
                               objective=obj)
        row = [str(n), str(L), str(h), obj, f"{opt:.6f}"]
        first_err, start = -math.inf, ""
        for j, b in enumerate(budgets):
            worst = None
            longest = 0.0
            for _ in range(args.repeat):
                t = time.perf_counter()
                sol = solve(JESP(), m, h, deadline=b)
                longest = max(longest, time.perf_counter() - t)
                if worst is None or sol.value < worst.value:
                    worst = sol
            assert worst is not None
            err = (opt - worst.value) / abs(opt)
            if j == 0:
                first_err, start = err, str(worst.stats.get("best_start", ""))
            row += [fmt(worst.value), fmt(worst.upper_bound), fmt(worst.gap, 3),
                    f"{longest:.2f}", f"{100 * err:.2f}%"]
        worst_all = max(worst_all, first_err)
        heur = max(side_by_side(m, h, [heuristic_policy(m, name, h)
                                       for name in HEURISTIC_POLICIES])[0])
        row += [f"{'yes' if first_err <= 0.01 else 'NO'}", start.split(":")[0] + (
            ")" if ":" in start else ""), fmt(heur)]
        print("| " + " | ".join(row) + " |", flush=True)
    if math.isfinite(worst_all):
        print(f"\nworst error after {budgets[0]:g} s: {100 * worst_all:.2f}%")


def benchmark_table(args: argparse.Namespace) -> None:
    b = float(args.budgets.split(",")[0])
    print()
    print(f"| problem | discount | h | optimum | JESP {b:g}s | error | bound | s |")
    print("|---|---|---|---|---|---|---|---|")
    for row in benchmark_values():
        if row.horizon > args.max_benchmark_h:
            continue
        m = benchmark_model(row.problem, discount=row.discount)
        t = time.perf_counter()
        try:
            sol = solve(JESP(), m, row.horizon, deadline=b)
        except PlannerError as exc:
            print(f"| {row.problem} | {row.discount:g} | {row.horizon} | {row.value:.4f} | "
                  f"refused: {str(exc)[:40]} | | | |")
            continue
        el = time.perf_counter() - t
        err = (row.value - sol.value) / max(1e-12, abs(row.value))
        print(f"| {row.problem} | {row.discount:g} | {row.horizon} | {row.value:.4f} | "
              f"{sol.value:.4f} | {100 * err:.2f}% | {sol.upper_bound:.4f} | {el:.1f} |",
              flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="n ≤ 3, L = 4, h ≤ 4, exact budget 10 s, budgets 1 s")
    ap.add_argument("--exact-seconds", type=float, default=60.0,
                    help="MAA*'s budget per point (0: not run)")
    ap.add_argument("--budgets", default="1,10", help="JESP deadlines (seconds, comma list)")
    ap.add_argument("--n", type=int, nargs="+", default=[2, 3, 4, 6, 8])
    ap.add_argument("--L", type=int, nargs="+", default=[4, 8])
    ap.add_argument("--h", type=int, nargs="+", default=None,
                    help="horizons (default 3 4 5 6; with --known-optima every known one)")
    ap.add_argument("--max-benchmark-h", type=int, default=6)
    ap.add_argument("--no-benchmarks", action="store_true")
    ap.add_argument("--known-optima", action="store_true",
                    help="only the points with a known optimum (KNOWN_OPTIMA): Table 3")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs per point and budget (--known-optima): worst value reported")
    ap.add_argument("--planners", default="jesp,pg",
                    help="approximate planners of table 1: jesp, pg (policy graphs), or both")
    args = ap.parse_args(argv)
    if args.h is None:
        args.h = sorted({k[3] for k in KNOWN_OPTIMA}) if args.known_optima else [3, 4, 5, 6]
    if args.quick:
        args.n, args.L, args.h = [2, 3], [4], [3, 4]
        args.exact_seconds, args.budgets, args.max_benchmark_h = 10.0, "1", 4
    if args.exact_seconds < 0 or any(float(b) <= 0 for b in args.budgets.split(",")):
        print("scale.py: budgets must be positive", file=sys.stderr)
        return 2
    if args.repeat < 1:
        print("scale.py: --repeat must be ≥ 1", file=sys.stderr)
        return 2
    if args.known_optima:
        known_optima_table(args)
        return 0
    mav_table(args)
    if not args.no_benchmarks:
        benchmark_table(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``rhodec-gcs experiment fig2|table2``: the paper's simulation experiments (Section V-B).

Settings come from a mission file (``missions/two_mav_tracking.toml`` by default); options
given on the command line override the mission's horizon, steps and seed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rhodec_mav.cli.executor_options import add_executor_options, executor_from_args
from rhodec_mav.model import Objective

_OBJECTIVES = [o.value for o in Objective]


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer ≥ 1, got {text}")
    return value


def _periods(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a comma-separated list like 1,2,3, got {text!r}"
        ) from None
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"periods must be integers ≥ 1, got {text!r}")
    return values


def _common(p: argparse.ArgumentParser, out_default: str) -> None:
    p.add_argument("--mission", default=None, metavar="FILE",
                   help="mission file to read the model and settings from "
                        "(default: missions/two_mav_tracking.toml)")
    p.add_argument("--objective", choices=_OBJECTIVES, default=None,
                   help="objective to plan and score with, overriding the mission's "
                        "(paper: Σ_t ρ(b_t,a_t); final: Σ_t R − α g(b_h); "
                        "each_step_and_final: paper − α g(b_h))")
    p.add_argument("--horizon", type=_positive_int, default=None,
                   help="planning horizon h (default: the mission's, 3 for the paper)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="worker processes (default: all cores; with --executor dask, the "
                        "local cluster's, default 2); results do not depend on it")
    add_executor_options(p)
    p.add_argument("--out", default=out_default, metavar="DIR",
                   help=f"directory for the CSV/JSON/PNG outputs (default: {out_default})")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar and no table on the terminal (for scripts)")


def register(subparsers: Any) -> None:
    """Add ``experiment`` with the ``fig2`` and ``table2`` sub-subcommands."""
    exp = subparsers.add_parser(
        "experiment", help="run the paper's experiments (Fig. 2, Table II, sector tracking)",
        description="Reproduce the simulation experiments of Lauri et al. (ICRA 2017), Sec. V-B.",
    )
    sub = exp.add_subparsers(dest="experiment", required=True, metavar="{fig2,table2,sectors}")

    f2 = sub.add_parser(
        "fig2", help="values of optimal, heuristic and random policies vs P(target neutral)",
        description="Exact values for horizon h of the optimal policy (MAA*), the five "
                    "heuristic policies and random, b0 uniform over location, as a function "
                    "of the initial probability that the target is neutral.",
    )
    _common(f2, "results/fig2")
    f2.add_argument("--step", type=float, default=0.05,
                    help="spacing of the P(neutral) sweep from 0 to 1 (default: 0.05, 21 points)")
    f2.set_defaults(func=run_fig2_command)

    t2 = sub.add_parser(
        "table2", help="episode rewards under periodic communication, c = 1, 2, 3",
        description="Simulate episodes from b0: optimal h-step policies re-planned every c "
                    "steps from the shared joint belief, against the heuristics and random "
                    "on the same episodes (common random numbers). Prints mean ± 95% CI "
                    "beside the paper's Table II.",
    )
    _common(t2, "results/table2")
    t2.add_argument("--episodes", type=_positive_int, default=50,
                    help="episodes per policy (default: 50, the paper's)")
    t2.add_argument("--steps", type=_positive_int, default=None,
                    help="decisions per episode (default: the mission's, 51 for the paper)")
    t2.add_argument("--seed", type=int, default=None,
                    help="base seed of the episodes (default: the mission's)")
    t2.add_argument("--periods", type=_periods, default=(1, 2, 3),
                    help="communication periods c of the optimal rows (default: 1,2,3)")
    t2.add_argument("--world-status", choices=["sampled", "hostile", "neutral"],
                    default="sampled",
                    help="the world's target status per episode, independent of the planner's "
                         "b0 (sampled: s0 ~ b0, the default; hostile/neutral: every episode's "
                         "target has that status, location uniform)")
    t2.add_argument("--plan-from", choices=["shared", "b0", "location", "status"],
                    default="shared",
                    help="belief each re-plan starts from: shared (b_t, default), b0 (never "
                         "the shared data), location (location marginal × status prior), "
                         "status (status posterior × prior location)")
    t2.add_argument("--plan-objective", choices=_OBJECTIVES, default=None,
                    help="objective of each h-step solve, scoring unchanged "
                         "(default: the scoring objective)")
    t2.add_argument("--horizon-mode", choices=["constant", "shrinking"], default="constant",
                    help="constant h (default) or min(h, T − t) near the episode's end")
    t2.add_argument("--score", choices=["belief", "state"], default="belief",
                    help="reward term of the score: belief Σ_s R(s,a_t) b_t(s) (default) or "
                         "state R(s_t, a_t) of the true state")
    t2.set_defaults(func=run_table2_command)

    from rhodec_mav.cli.sectors import register_sectors

    register_sectors(sub)


def _source(args: argparse.Namespace) -> Any:
    from rhodec_mav.experiments.common import ExperimentSource, resolve_mission_path

    path = resolve_mission_path(args.mission)
    if not path.exists():
        raise SystemExit(f"error: mission file {path} not found (give one with --mission)")
    return ExperimentSource(str(path), args.objective)


def run_fig2_command(args: argparse.Namespace) -> int:
    from rhodec_mav.experiments.fig2 import default_p_values, format_fig2, run_fig2
    from rhodec_mav.experiments.report import write_fig2_outputs
    from rhodec_mav.extras import require_extra

    require_extra("experiments", "matplotlib", "experiment fig2")

    executor = executor_from_args(args)
    source = _source(args)
    mission, _ = source.load()
    horizon = args.horizon if args.horizon is not None else int(mission.horizon)
    try:
        ps = default_p_values(args.step)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    result = run_fig2(source, horizon=horizon, p_values=ps, workers=args.workers,
                      progress=not args.quiet, executor=executor)
    paths = write_fig2_outputs(result, Path(args.out))
    if not args.quiet:
        print(format_fig2(result))
        print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def table2_from_args(args: argparse.Namespace) -> Any:
    """Run the Table II experiment the parsed ``experiment table2`` options describe (the
    :class:`~rhodec_mav.experiments.table2.Table2Result`; nothing written or printed)."""
    from rhodec_mav.experiments.table2 import run_table2

    executor = executor_from_args(args)
    source = _source(args)
    mission, _ = source.load()
    horizon = args.horizon if args.horizon is not None else int(mission.horizon)
    steps = args.steps if args.steps is not None else int(mission.steps)
    seed = args.seed if args.seed is not None else int(mission.seed)
    bad = [c for c in args.periods if c > horizon]
    if bad:
        raise SystemExit(f"error: communication periods {bad} exceed the horizon h = {horizon}")
    from rhodec_mav.experiments.readings import Reading

    reading = Reading(world_status=args.world_status, plan_from=args.plan_from,
                      plan_objective=args.plan_objective, horizon_mode=args.horizon_mode,
                      score=args.score)
    return run_table2(source, horizon=horizon, periods=args.periods, episodes=args.episodes,
                      steps=steps, seed=seed, workers=args.workers, progress=not args.quiet,
                      reading=reading, executor=executor)


def run_table2_command(args: argparse.Namespace) -> int:
    from rhodec_mav.experiments.report import write_table2_outputs
    from rhodec_mav.experiments.table2 import format_table2
    from rhodec_mav.extras import require_extra

    require_extra("experiments", "matplotlib", "experiment table2")

    result = table2_from_args(args)
    paths = write_table2_outputs(result, Path(args.out))
    if not args.quiet:
        print(format_table2(result))
        print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m rhodec_mav.cli.experiment fig2 …``)."""
    parser = argparse.ArgumentParser(prog="rhodec-gcs")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["experiment", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())

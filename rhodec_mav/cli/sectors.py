"""``rhodec-gcs experiment sectors``: the simulated sector-tracking experiment (Sec. VI, issue #7).

The lead wires it with ``register_sectors(experiment_subparsers)`` from
``rhodec_mav.cli.experiment``; ``python -m rhodec_mav.cli.sectors`` runs it stand-alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rhodec_mav.cli.executor_options import add_executor_options, executor_from_args
from rhodec_mav.model import Objective


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer ≥ 1, got {text}")
    return value


def register_sectors(experiment_subparsers: Any) -> None:
    """Add ``sectors`` to the ``experiment`` sub-subcommands."""
    p = experiment_subparsers.add_parser(
        "sectors", help="sector-tracking simulation (Sec. VI): ρDec-POMDP vs sweep vs random",
        description="Two observers pick one of five 15° detection sectors per 1 s step; a "
                    "Kalman filter tracks a random-walk target. The ρDec-POMDP policy (h = 3, "
                    "re-planned every 3 steps, objectives each_step_and_final and paper), the "
                    "sweep heuristic, random and the all-data KF run on the same trajectory "
                    "and sensor noise per seed. Prints mean ± 95%% CI over seeds beside the "
                    "paper's figures and writes CSV, JSON and a PNG of the entropy over time.",
    )
    p.add_argument("--mission", default=None, metavar="FILE",
                   help="sector-tracking mission file (default: missions/sector_tracking.toml)")
    p.add_argument("--steps", type=_positive_int, default=None,
                   help="steps per episode (default: the mission's, 100)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    p.add_argument("--seeds", type=_positive_int, default=10,
                   help="number of seeds seed, seed+1, … (default: 10)")
    p.add_argument("--objective", choices=[o.value for o in Objective], default=None,
                   help="objective of the 'rho' row (default: the mission's, "
                        "each_step_and_final); 'rho_paper' always uses paper")
    p.add_argument("--policies", default="rho,rho_paper,sweep,random,all_data",
                   help="comma-separated subset of rho,rho_paper,sweep,random,all_data")
    p.add_argument("--deadline", type=float, default=None,
                   help="anytime deadline per solve in seconds (default: none, exact)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="worker processes, one seed per task (default: all cores; with "
                        "--executor dask, the local cluster's, default 2); results do not "
                        "depend on it")
    add_executor_options(p)
    p.add_argument("--out", default="results/sectors", metavar="DIR",
                   help="directory for the CSV/JSON/PNG outputs (default: results/sectors)")
    p.add_argument("--quiet", action="store_true", help="no progress and no table")
    p.set_defaults(func=run_sectors_command)


def run_sectors_command(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from rhodec_mav.experiments.report import write_sectors_outputs
    from rhodec_mav.experiments.sectors import (
        POLICIES,
        format_sectors,
        params_from_mission,
        run_sectors,
    )
    from rhodec_mav.extras import require_extra

    require_extra("gcs", "filterpy", "experiment sectors")
    require_extra("experiments", "matplotlib", "experiment sectors")

    executor = executor_from_args(args)
    params = params_from_mission(args.mission)
    if args.objective is not None:
        params = replace(params, objective=args.objective)
    policies = [x.strip() for x in args.policies.split(",") if x.strip()]
    bad = [x for x in policies if x not in POLICIES]
    if bad or not policies:
        raise SystemExit(f"error: unknown policies {bad} (known: {', '.join(POLICIES)})")

    result = run_sectors(params, seeds=range(args.seed, args.seed + args.seeds),
                         policies=policies, steps=args.steps, deadline=args.deadline,
                         progress=not args.quiet, workers=args.workers, executor=executor)
    paths = write_sectors_outputs(result, Path(args.out))
    if not args.quiet:
        print(format_sectors(result))
        print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m rhodec_mav.cli.sectors [options]``."""
    parser = argparse.ArgumentParser(prog="rhodec-gcs experiment")
    register_sectors(parser.add_subparsers(dest="experiment", required=True))
    args = parser.parse_args(["sectors", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())

"""``rhodec-gcs export TARGET OUT.dpomdp``: a model for other Dec-POMDP solvers (MADP)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from rhodec_mav.cli.plan import load_target, parse_belief


def cmd_export(args: argparse.Namespace) -> int:
    """Write the target's model in the MADP ``.dpomdp`` format.

    The format holds a standard Dec-POMDP: T, O, R, b0, discount and the names. The
    belief-dependent part −α g(b) of ρ is not representable, so the file is the α = 0 part of
    the model (a note on stderr says so when α > 0). ``--belief`` and ``--discount`` change
    what is written as ``start:`` and ``discount:``.
    """
    from rhodec_mav.domains.dpomdp import write_dpomdp
    from rhodec_mav.model import ModelError

    prob = load_target(args.target, args.lenient)
    model = prob.model
    if args.discount is not None:
        model = model.replace(discount=args.discount)
    if args.belief is not None:
        model = model.replace(b0=parse_belief(args.belief, model))
    if model.alpha > 0:
        logging.getLogger(__name__).warning(
            ".dpomdp has no belief-dependent reward; wrote the alpha = 0 part of %s (alpha %g, "
            "g %s omitted)", model.name, model.alpha, model.uncertainty.name)
    out = Path(args.out)
    try:
        write_dpomdp(model, out)
    except ValueError as exc:
        raise ModelError(f"{out}: {exc}") from None
    print(
        f"wrote {out}: {model.n_agents} agents, {model.n_states} states, discount "
        f"{model.discount:g}"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write a mission's model as a MADP .dpomdp file",
        description="Write the model of a mission, a .dpomdp file or a benchmark as an "
        "explicit MADP .dpomdp file (the alpha = 0 part: T, O, R, b0, discount and names), "
        "for other Dec-POMDP solvers.",
    )
    p.add_argument("target", metavar="MISSION|FILE.dpomdp|BENCHMARK", help="what to export")
    p.add_argument("out", metavar="OUT.dpomdp", help="the file to write")
    p.add_argument("--belief", metavar="B", help="start belief to write (as for solve)")
    p.add_argument("--discount", type=float, metavar="D", help="discount to write")
    p.add_argument(
        "--lenient", action="store_true", help=".dpomdp input: skip out-of-range entries"
    )
    p.set_defaults(func=cmd_export)

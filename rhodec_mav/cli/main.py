"""``rhodec-gcs``: the ground-station command line.

Each subcommand lives in its own module with ``register(subparsers)``; this module builds the
parser, runs the chosen command and turns user mistakes into one-line errors (exit status 2).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from rhodec_mav.errors import one_line_error, user_errors

#: Modules that add subcommands, in --help order.
COMMAND_MODULES = (
    "rhodec_mav.cli.plan",
    "rhodec_mav.cli.export",
    "rhodec_mav.cli.experiment",
    "rhodec_mav.cli.run",
    "rhodec_mav.cli.demo",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rhodec-gcs",
        description=(
            "Ground station of rhodec-mav: plan optimal rhoDec-POMDP policies for a team of "
            "MAVs that communicate every c steps (Lauri et al., ICRA 2017), evaluate them, "
            "and reproduce the paper's experiments."
        ),
        epilog="Run 'rhodec-gcs COMMAND --help' for the options of one command.",
    )
    from rhodec_mav import __version__

    parser.add_argument("--version", action="version", version=f"rhodec-gcs {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue  # a command module not present in this build
            raise
        module.register(sub)
    one_line_error(parser)  # a bad argument: one line, exit 2 (no usage block)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except user_errors() as exc:
        msg = str(exc)
        if isinstance(exc, OSError) and exc.filename:
            msg = f"{exc.filename}: {exc.strerror}"
        print(f"rhodec-gcs: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rhodec-gcs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""The exception types that are the user's mistake (bad mission, model, planner or policy
input, a missing or unreadable file): every command line reports them in one line, exit 2."""

from __future__ import annotations


def user_errors() -> tuple[type[BaseException], ...]:
    """Exception types that are the user's mistake: reported in one line, no traceback.

    Imported lazily so that a process that only needs this tuple does not load the planners
    and domains before it has parsed its arguments.
    """
    from rhodec_mav.extras import MissingExtra
    from rhodec_mav.mission import MissionError
    from rhodec_mav.model import ModelError
    from rhodec_mav.planners.base import PlannerError
    from rhodec_mav.policy import PolicyError

    errors: list[type[BaseException]] = [
        MissingExtra,
        MissionError,
        ModelError,
        PlannerError,
        PolicyError,
        FileNotFoundError,
        IsADirectoryError,
        PermissionError,
        InputTooLarge,
        NotADirectoryError,
        ExecutorUnavailable,
    ]
    try:
        from rhodec_mav.domains.dpomdp import DPOMDPError

        errors.append(DPOMDPError)
    except ImportError:
        pass
    return tuple(errors)


# ---- command-line argument checks (issue #13: every input checked, one line, exit 2) --------


def one_line_error(parser: object) -> None:
    """Make ``parser`` (an ``argparse.ArgumentParser`` and its subparsers) report a bad
    argument in one line ``prog: error: message`` on stderr, exit status 2 (no usage block)."""
    import argparse
    import sys

    def error(self: argparse.ArgumentParser, message: str) -> None:  # noqa: ARG001
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)

    assert isinstance(parser, argparse.ArgumentParser)
    parser.error = error.__get__(parser)  # type: ignore[method-assign]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                one_line_error(sub)


def finite_float(lo: float | None = None, hi: float | None = None, *,
                 lo_open: bool = False) -> object:
    """An argparse ``type``: a finite float (NaN and ±inf refused) with ``lo ≤ x ≤ hi``
    (``lo < x`` when ``lo_open``)."""
    import argparse
    import math

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(
                f"expected a number {'>' if lo_open else '≥'} {lo:g}, got {text}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"expected a number ≤ {hi:g}, got {text}")
        return v

    parse.__name__ = "number"
    return parse


def bounded_int(lo: int | None = None, hi: int | None = None) -> object:
    """An argparse ``type``: an integer with ``lo ≤ n ≤ hi``."""
    import argparse

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            span = f"{lo if lo is not None else '-∞'}..{hi if hi is not None else '∞'}"
            raise argparse.ArgumentTypeError(f"expected an integer in {span}, got {text}")
        return v

    parse.__name__ = "integer"
    return parse


#: Largest model, mission or policy file read (bytes): checked before reading, so that
#: ``/dev/zero`` or a huge file is refused in one line instead of filling memory.
MAX_INPUT_BYTES = 64 * 1024 * 1024


def read_bounded(path: object, what: str = "file", limit: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of ``path``, at most ``limit`` of them: a larger (or endless, like
    ``/dev/zero``) file raises ``InputTooLarge`` (a ``ValueError``) before it fills memory."""
    from pathlib import Path

    p = Path(str(path))
    with open(p, "rb") as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise InputTooLarge(f"{p}: {what} larger than {limit // (1024 * 1024)} MiB; refused")
    return data


class InputTooLarge(ValueError):
    """An input file exceeds :data:`MAX_INPUT_BYTES`."""


class ExecutorUnavailable(RuntimeError):
    """The sweep's executor cannot run: no Dask scheduler answers at the given address, or
    the local cluster did not start in time (``rhodec-gcs experiment … --executor dask``)."""

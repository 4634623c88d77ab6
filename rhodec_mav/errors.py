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
    ]
    try:
        from rhodec_mav.domains.dpomdp import DPOMDPError

        errors.append(DPOMDPError)
    except ImportError:
        pass
    return tuple(errors)

"""The exceptions a planner's search raises to stop early (caught by the search itself).

MAA* (:mod:`rhodec_mav.planners.maa_star`), its bounds (:mod:`rhodec_mav.planners.bounds`)
and the Bayesian-game solver (:mod:`rhodec_mav.planners.bayesian_game`) raise them from deep
inside a computation; the search catches them and returns its anytime answer. A user error
is :class:`~rhodec_mav.planners.base.PlannerError` instead.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar


class SearchMemoryExceeded(Exception):
    """A search structure (a branch-and-bound frontier) grew past the planner's memory limit,
    or an array it was about to allocate would (:func:`check_floats`)."""


class DeadlineReached(Exception):
    """A bound computation passed the planner's deadline.

    ``incumbent`` may carry the best complete policy found by the interrupted work.
    """

    incumbent: object = None


#: float64 entries one array of the running search may hold (set by :func:`memory_budget`).
_BUDGET_FLOATS: ContextVar[float] = ContextVar("rhodec_memory_budget_floats", default=math.inf)


def check_floats(n_floats: float, what: str) -> None:
    """Raise :class:`SearchMemoryExceeded` if an array of ``n_floats`` float64 entries would
    pass the memory budget of the running search (no budget: never).

    Call it before allocating anything whose size grows with the model (rule tables,
    Bayesian-game payoffs, belief batches), so that a solve that does not fit ends with
    ``stopped = "memory"`` and its anytime answer instead of a MemoryError.
    """
    limit = _BUDGET_FLOATS.get()
    if n_floats > limit:
        raise SearchMemoryExceeded(
            f"{what} needs {n_floats * 8 / 1e6:.1f} MB, more than the memory limit "
            f"({limit * 8 / 1e6:.1f} MB)"
        )


def budget_floats() -> float:
    """The float64 entries one array may hold under the running budget (inf if none)."""
    return _BUDGET_FLOATS.get()


@contextmanager
def memory_budget(memory_mb: float) -> Iterator[None]:
    """Within the block, :func:`check_floats` refuses arrays above ``memory_mb`` MB."""
    token = _BUDGET_FLOATS.set(float(memory_mb) * 1e6 / 8.0)
    try:
        yield
    finally:
        _BUDGET_FLOATS.reset(token)

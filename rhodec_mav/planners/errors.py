"""The exceptions a planner's search raises to stop early (caught by the search itself).

MAA* (:mod:`rhodec_mav.planners.maa_star`), its bounds (:mod:`rhodec_mav.planners.bounds`)
and the Bayesian-game solver (:mod:`rhodec_mav.planners.bayesian_game`) raise them from deep
inside a computation; the search catches them and returns its anytime answer. A user error
is :class:`~rhodec_mav.planners.base.PlannerError` instead.
"""

from __future__ import annotations


class SearchMemoryExceeded(Exception):
    """A search structure (a branch-and-bound frontier) grew past the planner's memory limit."""


class DeadlineReached(Exception):
    """A bound computation passed the planner's deadline.

    ``incumbent`` may carry the best complete policy found by the interrupted work.
    """

    incumbent: object = None

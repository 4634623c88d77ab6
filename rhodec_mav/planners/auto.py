"""``planner = "auto"``: the approximate answer first, then the exact search from it.

:class:`AutoPlanner` runs :class:`~rhodec_mav.planners.jesp.JESP` for a short budget — at most
``approx_seconds``, and at most ``approx_share`` of the deadline (the whole deadline when the
problem is past the exact search's limits) — and then, when the exact
search can represent the problem (:func:`~rhodec_mav.planners.base.check_size`) and time is
left, :class:`~rhodec_mav.planners.maa_star.MAAStar` with the approximate policy as its first
incumbent for the rest of the deadline. The answer is MAA*'s (optimal when it finishes; else
the better of its best and the incumbent), with the upper bound the smaller of the two
planners' (both admissible); otherwise the approximate answer alone.
``stats["auto"]`` says which: ``exact`` (MAA* proved optimality), ``exact-search`` (MAA*
stopped early), ``approximate`` (JESP only: the problem is past the exact search's limits or
no time was left).
"""

from __future__ import annotations

import time

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import PlannerError, Solution, check_size
from rhodec_mav.planners.jesp import JESP
from rhodec_mav.planners.maa_star import DEFAULT_MEMORY_MB, MAAStar

#: The exact search is not started with less than this many seconds left.
MIN_EXACT_SECONDS = 0.02


class AutoPlanner:
    """JESP, then MAA* from its answer (module docstring).

    Parameters
    ----------
    heuristic : MAA*'s bound (``auto`` or a key of :data:`~rhodec_mav.planners.bounds.BOUNDS`)
    approx_seconds : JESP's budget at most (seconds)
    approx_share : JESP's share of a deadline at most
    memory_mb : MAA*'s memory limit
    seed : JESP's seed
    """

    name = "auto"
    enumerates_joint_histories = False

    def __init__(self, heuristic: str = "auto", *, approx_seconds: float = 1.0,
                 approx_share: float = 0.3, memory_mb: float = DEFAULT_MEMORY_MB,
                 seed: int = 0) -> None:
        if not approx_seconds > 0 or not 0 < approx_share < 1:
            raise PlannerError("auto: approx_seconds > 0 and 0 < approx_share < 1")
        self.heuristic = heuristic
        self.approx_seconds, self.approx_share = approx_seconds, approx_share
        self.memory_mb, self.seed = memory_mb, seed

    def solve(
        self, model: RhoDecPOMDP, horizon: int, b0: np.ndarray, deadline: float | None = None
    ) -> Solution:
        start = time.perf_counter()
        try:
            check_size(model, horizon)
            representable = True
        except PlannerError:
            representable = False
        budget = self.approx_seconds
        if deadline is not None:
            # past the exact search's limits JESP's answer is the answer: it gets the deadline
            budget = (min(budget, self.approx_share * float(deadline)) if representable
                      else float(deadline))
        approx = JESP(seed=self.seed).solve(model, horizon, b0, deadline=budget)
        left = None if deadline is None else float(deadline) - (time.perf_counter() - start)
        stats_a = {f"approx_{k}": v for k, v in approx.stats.items()
                   if k in ("value_method", "bound", "best_start", "seconds")}
        stats_a.update(approx_value=approx.value, approx_bound=approx.upper_bound)
        exact_ok = representable and approx.stats.get("value_method") == "exact"
        if not exact_ok or (left is not None and left < MIN_EXACT_SECONDS):
            stats = dict(approx.stats, auto="approximate", seconds=time.perf_counter() - start)
            return Solution(approx.policy, approx.value, approx.upper_bound, stats,
                            approx.objective, "auto(jesp)", horizon)
        exact = MAAStar(heuristic=self.heuristic, memory_mb=self.memory_mb)
        try:
            sol = exact.solve(model, horizon, b0, deadline=left,
                              incumbent=(approx.policy, approx.value))
        except PlannerError as exc:
            stats = dict(approx.stats, auto="approximate", exact_error=str(exc),
                         seconds=time.perf_counter() - start)
            return Solution(approx.policy, approx.value, approx.upper_bound, stats,
                            approx.objective, "auto(jesp)", horizon)
        upper = max(sol.value, min(sol.upper_bound, approx.upper_bound))
        stats = dict(sol.stats, **stats_a,
                     auto="exact" if sol.stats.get("stopped") == "optimal" else "exact-search",
                     seconds=time.perf_counter() - start)
        return Solution(sol.policy, sol.value, upper, stats, sol.objective,
                        f"auto(jesp+{sol.planner})", horizon)

"""``planner = "auto"``: the approximate answer first, then the exact search from it.

:class:`AutoPlanner` runs :class:`~rhodec_mav.planners.jesp.JESP` for a short budget — at
most ``approx_seconds``, and at most ``approx_share`` of the deadline (all of the deadline
when the exact search cannot represent the problem,
:func:`~rhodec_mav.planners.base.check_size`). Where no agent's exact best response fits
(:func:`~rhodec_mav.planners.best_response.best_response_floats` above ``BR_MAX_FLOATS``:
JESP would return its best start) the policy-graph search
(:class:`~rhodec_mav.planners.policy_graph.PolicyGraphSearch`) from JESP's starts runs
instead. Then, when the exact search can represent the problem and time is left,
:class:`~rhodec_mav.planners.maa_star.MAAStar` with the approximate policy as its first
incumbent for the rest of the deadline. The answer is MAA*'s (optimal when it finishes; else
the better of its best and the incumbent), with the upper bound the smaller of the two
planners' (both admissible); otherwise the approximate answer alone.
``stats["auto"]`` says which: ``exact`` (MAA* proved optimality), ``exact-search`` (MAA*
stopped early), ``approximate`` (JESP or the policy-graph search only: the problem is past the
exact search's limits or no time was left); the planner's name says which approximate one
(``auto(jesp)``, ``auto(policy_graph)``).
"""

from __future__ import annotations

import time

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import PlannerError, Solution, check_size
from rhodec_mav.planners.best_response import BR_MAX_FLOATS, best_response_floats
from rhodec_mav.planners.jesp import JESP
from rhodec_mav.planners.maa_star import DEFAULT_MEMORY_MB, MAAStar
from rhodec_mav.planners.policy_graph import PolicyGraphSearch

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
            # past the exact search's limits the approximate answer is the answer: all of it
            budget = (min(budget, self.approx_share * float(deadline)) if representable
                      else float(deadline))
        if any(best_response_floats(model, i, horizon) <= BR_MAX_FLOATS
               for i in range(model.n_agents)):
            approx = JESP(seed=self.seed).solve(model, horizon, b0, deadline=budget)
        else:  # JESP could not improve on its starts: the policy-graph search from them
            approx = PolicyGraphSearch(seed=self.seed).solve(model, horizon, b0, deadline=budget)
        name = f"auto({approx.planner})"
        left = None if deadline is None else float(deadline) - (time.perf_counter() - start)
        stats_a = {f"approx_{k}": v for k, v in approx.stats.items()
                   if k in ("value_method", "bound", "best_start", "seconds")}
        stats_a.update(approx_value=approx.value, approx_bound=approx.upper_bound)
        exact_ok = representable and approx.stats.get("value_method") == "exact"
        if not exact_ok or (left is not None and left < MIN_EXACT_SECONDS):
            stats = dict(approx.stats, auto="approximate", seconds=time.perf_counter() - start)
            return Solution(approx.policy, approx.value, approx.upper_bound, stats,
                            approx.objective, name, horizon)
        exact = MAAStar(heuristic=self.heuristic, memory_mb=self.memory_mb)
        try:
            sol = exact.solve(model, horizon, b0, deadline=left,
                              incumbent=(approx.policy, approx.value))
        except PlannerError as exc:
            stats = dict(approx.stats, auto="approximate", exact_error=str(exc),
                         seconds=time.perf_counter() - start)
            return Solution(approx.policy, approx.value, approx.upper_bound, stats,
                            approx.objective, name, horizon)
        upper = max(sol.value, min(sol.upper_bound, approx.upper_bound))
        stats = dict(sol.stats, **stats_a,
                     auto="exact" if sol.stats.get("stopped") == "optimal" else "exact-search",
                     seconds=time.perf_counter() - start)
        return Solution(sol.policy, sol.value, upper, stats, sol.objective,
                        f"auto({approx.planner}+{sol.planner})", horizon)

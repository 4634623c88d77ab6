"""Planners: ``solve(planner, model, horizon, b0) -> Solution``.

The names load on first use (``import rhodec_mav.planners.bounds`` does not load the search).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "Planner": "rhodec_mav.planners.base",
    "PlannerError": "rhodec_mav.planners.base",
    "Solution": "rhodec_mav.planners.base",
    "solve": "rhodec_mav.planners.base",
    "BruteForce": "rhodec_mav.planners.brute_force",
    "MAAStar": "rhodec_mav.planners.maa_star",
    "JESP": "rhodec_mav.planners.jesp",
    "AutoPlanner": "rhodec_mav.planners.auto",
    "PolicyGraphSearch": "rhodec_mav.planners.policy_graph",
}

__all__ = [
    "JESP", "AutoPlanner", "BruteForce", "MAAStar", "Planner", "PlannerError",
    "PolicyGraphSearch", "Solution", "solve",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rhodec_mav.planners' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:
    from rhodec_mav.planners.auto import AutoPlanner
    from rhodec_mav.planners.base import Planner, PlannerError, Solution, solve
    from rhodec_mav.planners.brute_force import BruteForce
    from rhodec_mav.planners.jesp import JESP
    from rhodec_mav.planners.maa_star import MAAStar
    from rhodec_mav.planners.policy_graph import PolicyGraphSearch

"""Planners: ``solve(planner, model, horizon, b0) -> Solution``."""

from rhodec_mav.planners.auto import AutoPlanner
from rhodec_mav.planners.base import Planner, PlannerError, Solution, solve
from rhodec_mav.planners.brute_force import BruteForce
from rhodec_mav.planners.jesp import JESP
from rhodec_mav.planners.maa_star import MAAStar

__all__ = [
    "JESP", "AutoPlanner", "BruteForce", "MAAStar", "Planner", "PlannerError", "Solution",
    "solve",
]

"""The planners and MAA* heuristics by name, without importing them (start-up time).

``rhodec-gcs solve --help`` lists :data:`PLANNERS` and :data:`HEURISTICS` as its choices and
``solve`` builds the chosen planner with :func:`make_planner`; importing this module loads
nothing else (no numpy), and :func:`make_planner` imports only the chosen planner's module
(issue #18: ``solve`` imports only what it needs). ``tests/test_cli_lazy.py`` checks that
:data:`HEURISTICS` names the keys of :data:`rhodec_mav.planners.bounds.BOUNDS`, in order.
"""

from __future__ import annotations

#: Planner names (missions' ``planner.name``, ``solve --planner``).
PLANNERS = ("maa_star", "brute_force", "auto", "jesp", "policy_graph")
#: MAA*'s heuristics (the keys of :data:`rhodec_mav.planners.bounds.BOUNDS`); ``auto`` picks one.
HEURISTICS = ("mpomdp", "qbg", "mdp", "hybrid", "grid")


def make_planner(name: str, heuristic: str) -> object:
    """A fresh planner of one of :data:`PLANNERS`: ``MAAStar`` (with ``heuristic``),
    ``BruteForce``, ``JESP``, ``PolicyGraphSearch`` (policy graphs improved by sampled
    backups, for teams past JESP's best responses) or ``AutoPlanner`` (the approximate
    answer, then MAA* from it within the deadline); an unknown name is MAA*.

    Parameters
    ----------
    name
        One of :data:`PLANNERS`.
    heuristic
        MAA*'s bound: ``auto`` or one of :data:`HEURISTICS` (for ``maa_star`` and ``auto``).
    """
    if name == "brute_force":
        from rhodec_mav.planners.brute_force import BruteForce

        return BruteForce()
    if name == "auto":
        from rhodec_mav.planners.auto import AutoPlanner

        return AutoPlanner(heuristic=heuristic)
    if name == "jesp":
        from rhodec_mav.planners.jesp import JESP

        return JESP()
    if name == "policy_graph":
        from rhodec_mav.planners.policy_graph import PolicyGraphSearch

        return PolicyGraphSearch()
    from rhodec_mav.planners.maa_star import MAAStar

    return MAAStar(heuristic=heuristic)

"""Every planner of ``rhodec_mav.planners``, one contract (issue #18, "Must show" → Tests):

* the value a planner reports is ``evaluate()`` of the policy it returns (exact evaluation);
* value ≤ exact optimum ≤ reported upper bound for every answer, approximate (JESP, ``auto``
  past the exact search) or cut short (deadline, memory limit); value = optimum = bound for
  the exact planners run to the end;

on random small models (every objective, α, γ, g, sparse or dense, 2 and 3 agents) and on
the MAV domain (paper, final, each_step_and_final). The optimum comes from brute force where
it enumerates the joint policies, else from MAA* run to the end (tests/planners/test_maa_star.py
checks MAA* against brute force). ``test_every_planner_class_is_listed`` fails when a planner
class is added to the package without being added here.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

import rhodec_mav.planners as planners_pkg
from rhodec_mav.planners import JESP, AutoPlanner, BruteForce, MAAStar, PolicyGraphSearch, solve
from rhodec_mav.planners.brute_force import MAX_JOINT_POLICIES, count_local_policies
from rhodec_mav.policy import evaluate
from tests.conftest import random_model

#: Planners run to the end: optimal, upper bound = value.
EXACT = {
    "brute_force": BruteForce,
    "maa_star": MAAStar,
    "maa_star_mpomdp": lambda: MAAStar("mpomdp"),
    "maa_star_qbg": lambda: MAAStar("qbg"),
    "maa_star_grid": lambda: MAAStar("grid"),
    "maa_star_plain": lambda: MAAStar("mdp", clustering=False, incremental=False,
                                      two_stage=False, delayed=False),
    "auto": AutoPlanner,
}
#: Approximate planners, and exact ones cut short: (planner, deadline in seconds or None).
BOUNDED = {
    "jesp": (lambda: JESP(restarts=2), None),
    "jesp_one_start": (lambda: JESP(restarts=0, max_starts=1), None),
    "jesp_no_ladder": (lambda: JESP(restarts=1, ladder=False), None),
    "jesp_deadline": (lambda: JESP(seed=3), 0.05),
    "maa_star_deadline": (MAAStar, 0.002),
    "maa_star_memory": (lambda: MAAStar(memory_mb=1e-6), None),  # stops on most cases
    "auto_deadline": (lambda: AutoPlanner(approx_seconds=0.01), 0.03),
    "policy_graph": (lambda: PolicyGraphSearch(search_episodes=200, select_episodes=200), None),
    "policy_graph_deadline": (lambda: PolicyGraphSearch(seed=3), 0.05),
}

RANDOM_CASES = [
    # seed, agents, states, observations, horizon, alpha, objective, discount, g, sparse
    (10, 2, 2, 2, 3, 1.0, "paper", 1.0, "entropy", False),
    (11, 2, 3, 3, 3, 2.0, "final", 0.9, "entropy", True),
    (12, 2, 3, 3, 2, 0.5, "each_step_and_final", 1.0, "1-max", False),
    (13, 3, 2, 2, 2, 1.0, "paper", 1.0, "1-sum-squares", True),
    (14, 2, 2, 3, 3, 0.0, "paper", 0.9, "entropy", False),
    (15, 3, 3, 2, 2, 1.0, "final", 1.0, "entropy-e", False),
    (16, 2, 3, 3, 3, 1.0, "each_step_and_final", 1.0, "entropy", False),
]

MAV_CASES = [("paper", 2), ("paper", 3), ("final", 2), ("final", 3),
             ("each_step_and_final", 2), ("each_step_and_final", 3)]


@cache
def random_case(k: int):
    seed, n, S, Z, h, alpha, obj, disc, g, sparse = RANDOM_CASES[k]
    m = random_model(np.random.default_rng(seed), n_agents=n, n_states=S, n_obs=Z,
                     alpha=alpha, objective=obj, discount=disc, uncertainty=g, sparse=sparse)
    return m, h


@cache
def mav_case(k: int):
    from rhodec_mav.domains.mav_tracking import mav_tracking_model

    objective, h = MAV_CASES[k]
    return mav_tracking_model(objective=objective), h


def brute_force_fits(m, h) -> bool:
    return math.prod(count_local_policies(a, z, h) for a, z in
                     zip(m.n_actions, m.n_observations, strict=True)) <= MAX_JOINT_POLICIES


@cache
def reference(kind: str, k: int):
    """The optimal solution of a case: brute force's where it fits, else MAA*'s."""
    m, h = (random_case if kind == "random" else mav_case)(k)
    return solve(BruteForce() if brute_force_fits(m, h) else MAAStar(), m, h)


def optimum(kind: str, k: int) -> float:
    sol = reference(kind, k)
    assert sol.optimal
    return sol.value


def tol(v: float) -> float:
    return 1e-9 * max(1.0, abs(v))


def check(m, h, sol, opt, exact: bool) -> None:
    """The contract (module docstring) of one answer."""
    assert sol.policy.horizon == h and sol.horizon == h
    if sol.stats.get("fallback_value", "exact") == "exact" and not str(
            sol.stats.get("value_method", "exact")).startswith("monte-carlo"):
        assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=tol(sol.value))
    true_value = evaluate(m, sol.policy)
    assert true_value <= opt + tol(opt)
    assert opt <= sol.upper_bound + tol(opt)
    assert sol.gap >= -tol(opt)
    if exact:
        assert sol.value == pytest.approx(opt, abs=tol(opt))
        assert sol.upper_bound == pytest.approx(opt, abs=1e-7 * max(1.0, abs(opt)))
        assert sol.optimal


def planner_classes() -> set[type]:
    """Every class defined in a module of rhodec_mav/planners with a ``solve`` method (the
    :class:`~rhodec_mav.planners.base.Planner` protocol itself aside)."""
    import importlib
    import inspect
    import pkgutil
    from typing import Protocol

    found = set()
    for info in pkgutil.iter_modules(planners_pkg.__path__):
        module = importlib.import_module(f"rhodec_mav.planners.{info.name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if (cls.__module__ == module.__name__ and callable(getattr(cls, "solve", None))
                    and Protocol not in cls.__mro__):
                found.add(cls)
    return found


def test_every_planner_class_is_listed():
    classes = planner_classes()
    listed = {type(f()) for f in EXACT.values()} | {type(f()) for f, _ in BOUNDED.values()}
    assert classes <= listed, f"planners without a contract test: {classes - listed}"
    assert {BruteForce, MAAStar, JESP, AutoPlanner} <= classes


def fitting_pairs(names: list[str], n_cases: int, case) -> list[tuple[str, int]]:
    """(planner, case) pairs, brute force only where it enumerates every joint policy (the
    optimum of the others comes from MAA* run to the end there)."""
    return [(name, k) for name in names for k in range(n_cases)
            if name != "brute_force" or brute_force_fits(*case(k))]


@pytest.mark.parametrize(("name", "k"), fitting_pairs(list(EXACT), len(RANDOM_CASES), random_case))
def test_exact_planners_on_random_models(name, k):
    m, h = random_case(k)
    sol = reference("random", k) if name == "brute_force" else solve(EXACT[name](), m, h)
    check(m, h, sol, optimum("random", k), exact=True)


@pytest.mark.parametrize("k", range(len(RANDOM_CASES)))
@pytest.mark.parametrize("name", list(BOUNDED))
def test_approximate_and_cut_short_answers_on_random_models(name, k):
    m, h = random_case(k)
    make, deadline = BOUNDED[name]
    check(m, h, solve(make(), m, h, deadline=deadline), optimum("random", k), exact=False)


def test_the_memory_limit_does_cut_the_search_short():
    """The ``maa_star_memory`` configuration stops on these cases (deterministic: it counts
    floats, not seconds), so the tests above check answers of a stopped search."""
    make, _ = BOUNDED["maa_star_memory"]
    for k in (0, 1, 4, 6):
        m, h = random_case(k)
        assert solve(make(), m, h).stats["stopped"] == "memory"
    m, h = mav_case(1)
    assert solve(make(), m, h).stats["stopped"] == "memory"


def test_auto_past_the_exact_search_on_random_models(monkeypatch):
    from rhodec_mav.planners import base

    cases = (0, 1, 4, 6)
    optima = {k: optimum("random", k) for k in cases}  # before the limit (any test order)
    monkeypatch.setattr(base, "MAX_JOINT_HISTORIES", 2)  # MAA* cannot represent these now
    for k in cases:
        m, h = random_case(k)
        opt = optima[k]
        sol = solve(AutoPlanner(), m, h, deadline=30.0)
        assert sol.stats["auto"] == "approximate"
        check(m, h, sol, opt, exact=False)


@pytest.mark.parametrize(("name", "k"), fitting_pairs(
    ["brute_force", "maa_star", "maa_star_qbg", "auto"], len(MAV_CASES), mav_case))
def test_exact_planners_on_the_mav_domain(name, k):
    m, h = mav_case(k)
    sol = reference("mav", k) if name == "brute_force" else solve(EXACT[name](), m, h)
    check(m, h, sol, optimum("mav", k), exact=True)


@pytest.mark.parametrize("k", range(len(MAV_CASES)))
@pytest.mark.parametrize("name", ["jesp", "jesp_deadline", "policy_graph", "maa_star_deadline",
                                  "maa_star_memory"])
def test_approximate_and_cut_short_answers_on_the_mav_domain(name, k):
    m, h = mav_case(k)
    make, deadline = BOUNDED[name]
    check(m, h, solve(make(), m, h, deadline=deadline), optimum("mav", k), exact=False)


def test_the_heuristic_policies_are_below_every_bound_on_the_mav_domain():
    """The paper's heuristics (exactly valued) lie below the optimum, which lies below the
    upper bound of every cut-short MAA* answer at h = 4."""
    from rhodec_mav.domains.mav_tracking import mav_tracking_model
    from rhodec_mav.planners.baselines import HEURISTIC_POLICIES, heuristic_policy

    m, h = mav_tracking_model(), 4
    opt = solve(MAAStar(), m, h).value
    for name in HEURISTIC_POLICIES:
        assert evaluate(m, heuristic_policy(m, name, h)) <= opt + tol(opt)
    for deadline in (0.001, 0.01, 0.1):
        check(m, h, solve(MAAStar(), m, h, deadline=deadline), opt, exact=False)

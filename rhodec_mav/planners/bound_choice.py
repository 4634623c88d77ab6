"""``heuristic="auto"`` by predicted cost as well as tightness: cheap bound first, the exact
one only where the search stalls (issue #18).

Where ``auto`` takes the MPOMDP bound (h ≤ 3 for two agents, every h for more), the bound
backs up every distinct joint belief of the root's belief tree but the last level: ``n``
beliefs (:func:`~rhodec_mav.planners.bounds.count_backups`, made to count distinct beliefs
rather than the nominal tree), each by |A|·|Z| belief updates of |S| floats and the stage
rewards of the |A|·|Z| posteriors under every joint action, so the cost is predicted before
the search as

    floats = n · |A| · |Z| · |S| · (|A| + 1),   seconds ≈ floats · SECONDS_PER_FLOAT

(measured 2·10⁻⁹ … 2.5·10⁻⁸ s per float here on fire-fighting and GridSmall; MADP's
256-state, 36-joint-action, 64-joint-observation problem at h = 3 took 14.3 s with it).
Where that is more than ``CHEAP_FIRST_FLOATS`` (≈ 1 s), h ≥ 3, and the reward does not
depend on the belief (α = 0: the MDP bound is then QMDP, the bound MADP's GMAA*-ICE runs
with), the search first runs with the MDP bound — no backups — for at most ``CHEAP_SHARE``
of the predicted exact-bound time. If it proves optimality, that is the answer (the MDP bound
is admissible: still optimal). If it stalls, the MPOMDP-bound search runs from its best
policy as the first incumbent, so the attempt costs at most that share on top of the exact
bound's own cost. With α > 0 the MDP bound ignores the uncertainty term (g at point
beliefs), too loose to pay off: the choice is as before. Q_BG (h ≥ 4, two agents) is left
as it was: there the search, not the bound, dominates on every problem measured.

Q_BG's own cost is predicted too (:func:`qbg_root_floats`): each of its games enumerates
the rules β_1..β_{n−1} of all but the last agent, Π_{i<n} |A_i|^|Z_i| of them, at
rules·|Z|·|A| floats a game and |A| games per backed-up belief. Where the root's games alone
pass ``QBG_MAX_ROOT_FLOATS`` (every shared and published problem and the MAV domain are
below 10^6; MADP's 81-state Grid3x3corners at h = 4: 5^9 rules, 9.9·10^10 floats at the
root alone, where the search with QMDP takes 0.12 s), ``auto`` takes the MPOMDP
bound for this solve (``auto_bound``, ``stats["bound_choice"]`` then says so), and the
cheap-first rule above applies to it.

Both searches are exact, so values stay optimal; ``stats["bound_choice"]`` says what ran
(``exact`` = the previous choice directly, ``cheap`` = the MDP bound finished,
``cheap, then exact`` = escalated) and ``stats["predicted_bound_floats"]`` the prediction.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import Solution
from rhodec_mav.planners.bounds import count_backups
from rhodec_mav.planners.errors import DeadlineReached

#: Predicted exact-bound cost (floats of belief updates) above which the MDP bound goes first.
CHEAP_FIRST_FLOATS = 1 << 27
#: Seconds per float of belief update (calibrated on the 256-state problem, see above).
SECONDS_PER_FLOAT = 1e-8
#: The cheap search's budget: this share of the predicted exact-bound seconds.
CHEAP_SHARE = 0.5
#: ... and at least this many seconds.
CHEAP_MIN_SECONDS = 0.05
#: Predicted floats of the root's Q_BG games above which ``auto`` takes mpomdp (≈ 1 s).
QBG_MAX_ROOT_FLOATS = float(1 << 27)


def qbg_root_floats(model: RhoDecPOMDP) -> float:
    """Predicted floats of the Q_BG bound's Bayesian games at one belief — the root's, the
    least any search pays: |A| games of R · |Z| · |A| floats each, with R = Π_{i<n}
    |A_i|^|Z_i| the rules of agents 1..n−1 a game enumerates. Every backed-up belief of the
    search costs as much again, so where the root alone passes ``QBG_MAX_ROOT_FLOATS`` the
    bound cannot pay off against a search with the MPOMDP (or MDP) bound.

    Parameters
    ----------
    model : the search's model
    """
    rules = 1
    for a, z in zip(model.n_actions[:-1], model.n_observations[:-1], strict=True):
        rules *= a**z
    A, Z = model.n_joint_actions, model.n_joint_observations
    return float(A) * rules * Z * A


def predicted_bound_floats(
    model: RhoDecPOMDP, b0: np.ndarray, horizon: int, limit: int, stop_at: float | None = None
) -> tuple[int, float]:
    """``(n, floats)``: the distinct beliefs the MPOMDP bound backs up at the root (counted up
    to ``limit``; the nominal tree's size only where it stays under ``limit`` anyway) and
    their predicted cost n·|A|·|Z|·|S|·(|A| + 1) (module docstring)."""
    A, Z = model.n_joint_actions, model.n_joint_observations
    terminal = bool(model.alpha) and model.objective.terminal
    depth = max(0, horizon - 1 if terminal else horizon - 2)
    nominal = sum((A * Z) ** d for d in range(depth + 1))
    n = count_backups(model, b0, horizon, max(1, min(limit, nominal - 1)), stop_at)
    return n, float(n) * A * Z * model.n_states * (A + 1)


def solve_auto(
    planner: Any,
    model: RhoDecPOMDP,
    horizon: int,
    b0: np.ndarray,
    deadline: float | None,
    incumbent: tuple | None,
    limit: int,
) -> Solution:
    """MAA* with ``heuristic="auto"``: the MDP bound first where the exact one is predicted
    costly, then (if that search stalls) the previous choice from its best policy.

    Parameters
    ----------
    planner : the :class:`~rhodec_mav.planners.maa_star.MAAStar` (its ``_solve`` runs the
        search; the cheap one is ``type(planner)("mdp", …)`` with the same options)
    model, horizon, b0, deadline, incumbent : as :meth:`MAAStar.solve`
    limit : the backups counted at most (the planner's own ``auto`` limit)
    """
    start = time.perf_counter()
    planner.backups_hint = None
    choice = "exact"
    if (planner.heuristic_for(horizon, model.n_agents) == "qbg"
            and qbg_root_floats(model) > QBG_MAX_ROOT_FLOATS):
        planner.auto_bound, choice = "mpomdp", "mpomdp (qbg games too costly)"
    try:
        sol = _solve_auto(planner, model, horizon, b0, deadline, incumbent, limit, start)
    finally:
        planner.auto_bound = None
    if choice != "exact":
        sol.stats["bound_choice"] = f"{choice}, {sol.stats['bound_choice']}"
    return sol


def _solve_auto(
    planner: Any,
    model: RhoDecPOMDP,
    horizon: int,
    b0: np.ndarray,
    deadline: float | None,
    incumbent: tuple | None,
    limit: int,
    start: float,
) -> Solution:
    """:func:`solve_auto` once the bound's family is chosen: MDP first where the MPOMDP
    bound is predicted costly, then the choice itself (same parameters, ``start`` its clock)."""
    choice, floats = "exact", 0.0
    now = time.perf_counter()
    if deadline is not None:
        deadline = max(0.0, float(deadline) - (now - start))
    A, Z, S = model.n_joint_actions, model.n_joint_observations, model.n_states
    nominal = 1 + A * Z  # the root and its children: the tree's smallest part that counts
    if (horizon >= 3 and not model.alpha and nominal * A * Z * S * (A + 1) > CHEAP_FIRST_FLOATS
            and planner.heuristic_for(horizon, model.n_agents) == "mpomdp"):
        try:
            n, floats = predicted_bound_floats(
                model, b0, horizon, limit, None if deadline is None else now + float(deadline)
            )
            planner.backups_hint = (id(model), horizon, n)
        except DeadlineReached:
            floats = 0.0
    if floats > CHEAP_FIRST_FLOATS:
        budget = max(CHEAP_MIN_SECONDS, CHEAP_SHARE * floats * SECONDS_PER_FLOAT)
        if deadline is not None:
            budget = min(budget, CHEAP_SHARE * float(deadline))
        cheap = type(planner)(
            "mdp", clustering=planner.clustering, incremental=planner.incremental,
            two_stage=planner.two_stage, delayed=planner.delayed,
            lagrangian=planner.lagrangian, memory_mb=planner.memory_mb,
            max_children=planner.max_children, structured=planner.structured,
            blas_threads=None,  # the planner's own solve has set the BLAS pool
        )
        sol = cheap._solve(model, horizon, b0, budget, incumbent)
        if sol.stats.get("stopped") == "optimal":
            sol.stats.update(bound_choice="cheap", predicted_bound_floats=floats,
                             seconds=time.perf_counter() - start)
            planner.backups_hint = None
            return sol
        choice = "cheap, then exact"
        exact_value = "fallback" not in sol.stats and "incumbent" not in sol.stats
        if exact_value and (incumbent is None or sol.value > float(incumbent[1])):
            incumbent = (sol.policy, sol.value)  # the stalled search's best, valued exactly
        if deadline is not None:
            deadline = max(0.0, float(deadline) - (time.perf_counter() - now))
    try:
        sol = planner._solve(model, horizon, b0, deadline, incumbent)
    finally:
        planner.backups_hint = None
    sol.stats.update(bound_choice=choice, predicted_bound_floats=floats,
                     seconds=time.perf_counter() - start)
    return sol

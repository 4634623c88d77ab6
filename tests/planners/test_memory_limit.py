"""A solve that does not fit its memory limit stops with its anytime answer (issue #18).

The Q_BG bound of a model whose first agent has 5 actions and 9 observations enumerates
5^9 ≈ 2 M rules (a 703 MB one-hot table, then games of 2 M rules per belief): with a small
``memory_mb`` the search must end with ``stopped = "memory"``, a valid policy, its exact
value and an admissible bound — never a MemoryError.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from rhodec_mav.planners import MAAStar, solve
from rhodec_mav.planners.bounds import QBGBound
from rhodec_mav.planners.errors import SearchMemoryExceeded, check_floats, memory_budget
from rhodec_mav.policy import evaluate
from tests.conftest import random_model


def _wide_model():  # noqa: ANN202
    return random_model(np.random.default_rng(7), n_agents=2, n_states=3, n_actions=5, n_obs=9)


@pytest.mark.parametrize(("heuristic", "horizon"), [("qbg", 3), ("qbg", 4)])
def test_too_big_for_memory_mb_stops_with_a_valid_policy_and_bound(
    heuristic: str, horizon: int
) -> None:
    model = _wide_model()
    t0 = time.perf_counter()
    sol = solve(MAAStar(heuristic=heuristic, memory_mb=50), model, horizon=horizon)
    took = time.perf_counter() - t0
    assert sol.stats["stopped"] == "memory"
    assert took < 120  # bounded: refused before building the table, not after
    true_value = evaluate(model, sol.policy)
    if sol.stats.get("fallback_value", "exact") == "exact":
        assert true_value == pytest.approx(sol.value, abs=1e-9)
    assert np.isfinite(sol.upper_bound) and sol.upper_bound >= true_value - 1e-9
    assert sol.policy.horizon == horizon


def test_memory_stop_bound_is_admissible() -> None:
    model = _wide_model()
    stopped = solve(MAAStar(heuristic="qbg", memory_mb=50), model, horizon=3)
    optimal = solve(MAAStar(heuristic="mpomdp"), model, horizon=3)  # fits: no QBG table
    assert optimal.stats["stopped"] == "optimal"
    assert stopped.value <= optimal.value + 1e-9 <= stopped.upper_bound + 2e-9


def test_check_floats_follows_the_budget() -> None:
    check_floats(1e12, "anything")  # no running search: no limit
    with memory_budget(1.0):  # 1 MB = 125 000 floats
        check_floats(125_000, "fits")
        with pytest.raises(SearchMemoryExceeded, match="needs 1.6 MB"):
            check_floats(200_000, "an array")
    check_floats(1e12, "anything")


def test_qbg_rule_table_is_built_lazily_and_guarded() -> None:
    bound = QBGBound(_wide_model())  # cheap: nothing built yet
    with memory_budget(50.0), pytest.raises(SearchMemoryExceeded, match="rule table"):
        bound.value(np.full((1, 3), 1 / 3), 2)


def test_auto_does_not_take_qbg_where_its_games_cannot_pay_off() -> None:
    """5^9 rules a game: ``auto`` takes the MPOMDP bound at h = 4 (bound_choice.py) and its
    anytime answer is a valid policy, valued exactly, under an admissible bound."""
    model = _wide_model()
    sol = solve(MAAStar(memory_mb=50), model, horizon=4, deadline=1.0)
    assert sol.stats["bound_choice"].startswith("mpomdp (qbg games too costly)")
    assert sol.stats["heuristic"] in ("mpomdp", "mdp", "grid")
    true_value = evaluate(model, sol.policy)
    if sol.stats.get("fallback_value", "exact") == "exact":
        assert true_value == pytest.approx(sol.value, abs=1e-9)
    assert sol.upper_bound >= true_value - 1e-9


def test_qbg_games_stop_at_the_deadline_and_match_enumeration() -> None:
    """bg_max (planners/qbg_games.py) checks the deadline between chunks — a Q_BG bound
    with 5^9 rules a game no longer runs minutes past it — and equals the max over
    every pair of rules (agent 1's rule × agent 2's best response per observation)."""
    import itertools

    from rhodec_mav.planners.bounds import _rule_table
    from rhodec_mav.planners.errors import DeadlineReached
    from rhodec_mav.planners.qbg_games import bg_max

    model = random_model(np.random.default_rng(3), n_agents=2, n_states=2, n_actions=2, n_obs=2)
    X = _rule_table(model)
    Q = np.random.default_rng(4).normal(size=(3, 4, 4))  # 3 games, joint z = 4, joint a = 4
    with pytest.raises(DeadlineReached):
        bg_max(X, Q, 2, 2, stop_at=0.0)
    got = bg_max(X, Q, 2, 2)
    q = Q.reshape(3, 2, 2, 2, 2)  # [game, z1, z2, a1, a2]
    for g in range(3):
        best = max(
            sum(max(sum(q[g, z1, z2, b1[z1], a2] for z1 in range(2)) for a2 in range(2))
                for z2 in range(2))
            for b1 in itertools.product(range(2), repeat=2)
        )
        assert got[g] == pytest.approx(best)

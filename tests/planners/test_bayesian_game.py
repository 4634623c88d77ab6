"""The Bayesian-game solver: exactness, reparametrisation, warm starts, the lazy policy stream."""

import itertools

import numpy as np
import pytest

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.planners import maa_star as maa_module
from rhodec_mav.planners.bayesian_game import (
    BGPolicyStream,
    BGStats,
    one_sided_bound,
    policy_value,
    solve_bayesian_game,
    tighten_two_agent,
)
from rhodec_mav.planners.errors import DeadlineReached
from rhodec_mav.planners.two_stage import two_stage_payoff


def _all_policies(H1: int, H2: int, A1: int, A2: int):
    for b1 in itertools.product(range(A1), repeat=H1):
        for b2 in itertools.product(range(A2), repeat=H2):
            yield np.array(b1), np.array(b2)


def test_bayesian_game_solver_equals_enumeration():
    rng = np.random.default_rng(0)
    for _ in range(60):
        n = int(rng.integers(2, 4))
        H = tuple(int(x) for x in rng.integers(1, 4, size=n))
        A = tuple(int(x) for x in rng.integers(1, 4, size=n))
        if np.prod([a**h for a, h in zip(A, H, strict=True)]) > 3000:
            continue
        u = rng.normal(size=H + A)
        if rng.random() < 0.3:
            u[0] = 0.0  # a probability-zero type
        best = max(
            policy_value(u, tuple(np.array(p) for p in pol))
            for pol in itertools.product(
                *[list(itertools.product(range(a), repeat=h)) for a, h in zip(A, H, strict=True)]
            )
        )
        value, pol = solve_bayesian_game(u)
        assert value == pytest.approx(best, abs=1e-9)
        assert policy_value(u, pol) == pytest.approx(value, abs=1e-12)
        assert solve_bayesian_game(u, lower_bound=best + 1e-6) is None


def test_stream_yields_all_children_in_descending_order():
    rng = np.random.default_rng(2)
    u = rng.normal(size=(3, 2, 2, 3)).round(2)
    stream = BGPolicyStream(u)
    got = []
    while stream.peek() is not None:
        v, pol = stream.pop()
        assert policy_value(u, pol) == pytest.approx(v)
        got.append(v)
    assert len(got) == 2**3 * 3**2 and got == sorted(got, reverse=True)


def test_interrupted_bayesian_game_keeps_its_best_policy_so_far():
    rng = np.random.default_rng(5)
    u = rng.normal(size=(6, 6, 3, 3))
    stats = BGStats()
    with pytest.raises(DeadlineReached):
        solve_bayesian_game(u, stats=stats, stop_at=0.0)
    value, policy = stats.incumbent
    assert policy_value(u, policy) == pytest.approx(value)
    assert value <= solve_bayesian_game(u)[0] + 1e-12


def test_a_growing_branch_and_bound_frontier_stops_at_the_memory_limit():
    """The lazy children of one node can grow without bound inside a single peek (a 12×12
    game has 2^24 joint policies): the stream measures itself and stops at its limit."""
    from rhodec_mav.planners.bayesian_game import BGPolicyStream
    from rhodec_mav.planners.errors import SearchMemoryExceeded

    u = np.random.default_rng(8).normal(size=(12, 12, 2, 2))
    stream = BGPolicyStream(u, max_floats=2000)
    with pytest.raises(SearchMemoryExceeded):
        for _ in range(10_000):
            assert stream.peek() is not None
            stream.pop()
    assert stream.floats() > 2000
    unlimited = BGPolicyStream(u)
    assert unlimited.peek() == pytest.approx(solve_bayesian_game(u)[0])


def test_reparametrisation_keeps_every_policy_value_and_stays_a_bound():
    rng = np.random.default_rng(3)
    for trial in range(40):
        H1, H2 = (int(x) for x in rng.integers(1, 4, size=2))
        A1, A2 = (int(x) for x in rng.integers(2, 4, size=2))
        u = rng.normal(size=(H1, H2, A1, A2))
        if trial % 3 == 0:
            u *= rng.random((H1, H2, 1, 1)) < 0.6  # some joint types of probability zero
        w, dual = tighten_two_agent(u)
        values = [policy_value(u, p) for p in _all_policies(H1, H2, A1, A2)]
        for p, v in zip(_all_policies(H1, H2, A1, A2), values, strict=True):
            assert policy_value(w, p) == pytest.approx(v, abs=1e-12)
        best = max(values)
        assert dual == pytest.approx(one_sided_bound(w), abs=1e-12)
        assert best <= dual + 1e-12  # still an upper bound
        assert dual <= one_sided_bound(u) + 1e-12  # never looser than the plain bound


def test_reparametrisation_closes_a_game_the_plain_bound_cannot():
    # each agent is paid 1/4 for guessing the other's type, which it cannot see: the best
    # team gets 1/2 + 1/2, but either plain bound lets the branching agent pick a different
    # action per type of the other and says 3/2
    u = np.zeros((2, 2, 2, 2))
    for t1, t2, a1, a2 in itertools.product(range(2), repeat=4):
        u[t1, t2, a1, a2] = 0.25 * ((a1 == t2) + (a2 == t1))
    assert one_sided_bound(u) == pytest.approx(1.5)
    assert one_sided_bound(u.transpose(1, 0, 3, 2)) == pytest.approx(1.5)
    _, dual = tighten_two_agent(u)
    assert dual == pytest.approx(1.0, abs=1e-12)
    stats = BGStats()
    value, _ = solve_bayesian_game(u, stats=stats)
    assert value == pytest.approx(1.0)
    assert stats.tightened == 1 and stats.nodes == 0  # closed by the dual, no branching
    plain = BGStats()
    assert solve_bayesian_game(u, stats=plain, tighten=False)[0] == pytest.approx(1.0)
    assert plain.nodes > 0


def test_tightened_and_plain_solvers_agree_on_random_games():
    rng = np.random.default_rng(11)
    for _ in range(30):
        H1, H2 = (int(x) for x in rng.integers(2, 6, size=2))
        A1, A2 = (int(x) for x in rng.integers(2, 4, size=2))
        u = rng.normal(size=(H1, H2, A1, A2)) * rng.random((H1, H2, 1, 1))
        tight = solve_bayesian_game(u)
        plain = solve_bayesian_game(u, tighten=False)
        assert tight is not None and plain is not None
        assert tight[0] == pytest.approx(plain[0], abs=1e-12)
        assert policy_value(u, tight[1]) == pytest.approx(tight[0], abs=1e-12)
        assert solve_bayesian_game(u, lower_bound=plain[0] + 1e-9) is None


def test_mav_two_stage_game_is_closed_with_far_fewer_nodes():
    """A two-stage game of MAV final (h = 4, a node at stage 2): the reparametrised bound
    needs far less branching than the plain one, for the same value."""
    model = mav_tracking_model(objective="final")
    solver = maa_module.MAAStar(heuristic="mpomdp")
    bound = solver.bound_for(model, 4)
    captured = {}

    orig = maa_module.MAAStar._complete

    def capture(self, model, bound, node, h, gamma, best_value, bg_stats):
        if node.stage == h - 2:
            captured.setdefault("p", node.p)
        return orig(self, model, bound, node, h, gamma, best_value, bg_stats)

    maa_module.MAAStar._complete = capture
    try:
        solver.solve(model, 4, np.full(model.n_states, 1 / model.n_states), deadline=30)
    finally:
        maa_module.MAAStar._complete = orig
    u = two_stage_payoff(model, bound, captured["p"])
    tight, plain = BGStats(), BGStats()
    v_tight = solve_bayesian_game(u, stats=tight)
    v_plain = solve_bayesian_game(u, stats=plain, tighten=False)
    assert v_tight is not None and v_plain is not None
    assert v_tight[0] == pytest.approx(v_plain[0], abs=1e-12)
    assert tight.nodes * 10 <= plain.nodes


def test_any_warm_start_is_projected_and_keeps_the_game():
    """Multipliers of another game — or arbitrary ones, not summing to zero — are projected
    onto Σ_θ2 μ = 0 before use: every policy keeps its value and the dual stays a bound."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        H1, H2 = (int(x) for x in rng.integers(1, 4, size=2))
        A1, A2 = (int(x) for x in rng.integers(2, 4, size=2))
        u = rng.normal(size=(H1, H2, A1, A2))
        mu = rng.normal(size=(H1, H2, A1)) * 3.0
        w, dual = tighten_two_agent(u, mu=mu, sweeps=1)
        assert np.allclose(mu.sum(axis=1), 0.0)  # updated in place, still zero-sum
        values = [policy_value(u, p) for p in _all_policies(H1, H2, A1, A2)]
        for p, v in zip(_all_policies(H1, H2, A1, A2), values, strict=True):
            assert policy_value(w, p) == pytest.approx(v, abs=1e-9)
        assert max(values) <= dual + 1e-9
        assert dual <= one_sided_bound(u) + 1e-12  # a worse warm start is dropped


def test_warm_start_from_a_similar_game_tightens_faster_with_the_same_answers():
    rng = np.random.default_rng(8)
    H, A = 12, 3
    base = rng.normal(size=(H, H, A, A))
    games = [base + 0.05 * rng.normal(size=base.shape) for _ in range(8)]
    mu = np.zeros((H, H, A))
    tighten_two_agent(games[0], mu=mu)  # converged multipliers of the first game
    for u in games[1:]:
        _, cold = tighten_two_agent(u, sweeps=1)
        _, warm = tighten_two_agent(u, mu=mu.copy(), sweeps=1)
        assert warm < cold  # one sweep from a neighbour's optimum beats one from zero
    duals: dict = {}
    for u in games:
        cold = solve_bayesian_game(u)
        warm = solve_bayesian_game(u, warm=duals)
        assert cold is not None and warm is not None
        assert warm[0] == pytest.approx(cold[0], abs=1e-12)
        assert policy_value(u, warm[1]) == pytest.approx(warm[0], abs=1e-12)
    assert duals  # the multipliers were kept for the next game

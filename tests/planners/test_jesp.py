"""JESP, its exact best response, the auto planner and MAA*'s incumbent, on random models."""

import time

import numpy as np
import pytest

from rhodec_mav.planners import JESP, AutoPlanner, BruteForce, MAAStar, solve
from rhodec_mav.planners import jesp as jesp_module
from rhodec_mav.planners.best_response import best_response
from rhodec_mav.planners.brute_force import local_policies
from rhodec_mav.planners.closed_bounds import mutual_information_bound, root_backup_bound
from rhodec_mav.planners.jesp import certified_bound, random_joint_policy, tree_bound
from rhodec_mav.policy import JointPolicy, evaluate, evaluate_batch
from tests.conftest import naive_value, random_model

CASES = [
    # seed, agents, states, horizon, alpha, objective, discount, uncertainty, sparse
    (0, 2, 2, 3, 1.0, "paper", 1.0, "entropy", False),
    (1, 2, 3, 3, 2.0, "final", 0.9, "entropy", True),
    (2, 2, 3, 2, 0.5, "each_step_and_final", 1.0, "1-max", False),
    (3, 3, 2, 2, 1.0, "paper", 1.0, "1-sum-squares", True),
    (4, 2, 2, 3, 0.0, "paper", 0.9, "entropy", False),
    (5, 3, 3, 2, 1.0, "final", 1.0, "entropy-e", False),
    (6, 2, 4, 3, 1.0, "paper", 1.0, "entropy", True),
    (7, 2, 2, 3, 2.0, "each_step_and_final", 0.9, "entropy", False),
]


def make(case):
    seed, n, S, h, alpha, obj, disc, g, sparse = case
    m = random_model(np.random.default_rng(seed), n_agents=n, n_states=S, alpha=alpha,
                     objective=obj, discount=disc, uncertainty=g, sparse=sparse)
    return m, h


@pytest.mark.parametrize("case", CASES)
def test_best_response_is_the_best_local_policy(case):
    m, h = make(case)
    pol = random_joint_policy(m, h, np.random.default_rng(case[0] + 100))
    for i in range(m.n_agents):
        local, v = best_response(m, pol, i, m.b0)
        loc = list(pol.local)
        candidates = []
        for q in local_policies(m.n_actions[i], m.n_observations[i], h):
            loc[i] = q
            candidates.append(evaluate(m, JointPolicy(tuple(loc))))
        loc[i] = local
        assert v == pytest.approx(evaluate(m, JointPolicy(tuple(loc))), abs=1e-9)
        assert v == pytest.approx(max(candidates), abs=1e-9)


#: Best responses on the fast paths (entropy, dense T): 3 agents per step (the last stage's
#: masses never formed), 3 agents terminal, 2 agents per step with zero probabilities.
FAST_CASES = [
    (20, 3, 3, 3, 1.0, "paper", 1.0, "entropy", False),
    (21, 3, 2, 3, 1.5, "each_step_and_final", 0.9, "entropy", False),
    (22, 2, 3, 3, 1.0, "paper", 0.9, "entropy-e", False),
]


@pytest.mark.parametrize("case", FAST_CASES)
def test_best_response_fast_paths_are_the_best_local_policy(case):
    test_best_response_is_the_best_local_policy(case)


@pytest.mark.parametrize("case", CASES)
def test_approximate_value_below_optimum_below_bound(case):
    m, h = make(case)
    sol = solve(JESP(restarts=2), m, h)
    opt = solve(BruteForce(), m, h).value
    assert sol.stats["value_method"] == "exact"
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-12)
    assert sol.value <= opt + 1e-9
    assert opt <= sol.upper_bound + 1e-9
    assert sol.gap >= 0.0


@pytest.mark.parametrize("case", CASES[:4])
def test_tree_bound_is_admissible_at_every_depth(case):
    m, h = make(case)
    opt = solve(BruteForce(), m, h).value
    for floats in (1, 1 << 8, 1 << 12, 1 << 20):
        upper, name = certified_bound(m, h, m.b0, max_floats=floats)
        assert opt <= upper + 1e-9, name
    # a deadline already past: the best bound certified so far (the closed form, computed
    # first and never cut), still admissible, at every horizon (h = 1: the one-step optimum)
    for hh in range(1, h + 1):
        opt_h = solve(BruteForce(), m, hh).value
        upper, name = certified_bound(m, hh, m.b0, stop_at=time.perf_counter() - 1.0)
        closed = root_backup_bound(m, m.b0, hh)
        mi = mutual_information_bound(m, m.b0, hh)
        assert upper == pytest.approx(min(closed, closed if mi is None else mi), abs=1e-12)
        assert opt_h <= upper + 1e-9, name
        # the explicit one-backup tree equals the closed form from h = 2 on
        if hh > 1:
            assert tree_bound(m, m.b0, hh, 1, 0) == pytest.approx(closed, abs=1e-9)


@pytest.mark.parametrize("case", CASES[:5])
def test_auto_is_exact_and_its_value_is_evaluate(case):
    m, h = make(case)
    sol = solve(AutoPlanner(), m, h)
    opt = solve(MAAStar(), m, h).value
    assert sol.value == pytest.approx(opt, abs=1e-9)
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-9)
    assert sol.optimal and sol.stats["auto"] == "exact"


def test_maa_star_keeps_an_optimal_incumbent():
    m, h = make(CASES[0])
    best = solve(BruteForce(), m, h)
    sol = MAAStar().solve(m, h, m.b0, incumbent=(best.policy, best.value))
    assert sol.value == pytest.approx(best.value, abs=1e-12)
    assert sol.upper_bound == pytest.approx(best.value, abs=1e-9)
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-9)


def test_maa_star_improves_a_poor_incumbent():
    m, h = make(CASES[1])
    poor = random_joint_policy(m, h, np.random.default_rng(0))
    opt = solve(BruteForce(), m, h).value
    sol = MAAStar().solve(m, h, m.b0, incumbent=(poor, evaluate(m, poor)))
    assert sol.value == pytest.approx(opt, abs=1e-9)
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-9)


def test_monte_carlo_value_past_the_exact_limit(monkeypatch):
    m, h = make(CASES[0])
    monkeypatch.setattr(jesp_module, "EXACT_EVAL_HISTORIES", 1)
    # no best response (its tree DP would value the answer exactly): the starts, by MC
    sol = solve(JESP(restarts=0, episodes=4000, max_floats=1), m, h)
    assert sol.stats["value_method"].startswith("monte-carlo")
    half = float(sol.stats["value_ci95"])
    assert half > 0
    assert abs(sol.value - evaluate(m, sol.policy)) <= 2.5 * half


def test_jesp_on_the_mav_domain_starts_from_the_heuristics():
    from rhodec_mav.domains.mav_tracking import mav_tracking_model
    from rhodec_mav.planners.baselines import HEURISTIC_POLICIES, heuristic_policy

    m = mav_tracking_model()
    sol = solve(JESP(restarts=0), m, 2)
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-12)
    for name in HEURISTIC_POLICIES:
        assert sol.value >= evaluate(m, heuristic_policy(m, name, 2)) - 1e-12
    assert sol.value >= solve(MAAStar(), m, 2).value - 1e-9  # optimal at h = 2 here


@pytest.mark.parametrize("name", ["auto", "jesp", "policy_graph"])
def test_mission_planner_auto_and_jesp(name):
    from rhodec_mav.mission import parse_mission
    from rhodec_mav.planners import PolicyGraphSearch

    cls = {"auto": AutoPlanner, "jesp": JESP, "policy_graph": PolicyGraphSearch}[name]
    text = (
        '[mission]\nname = "t"\nhorizon = 2\ncommunication_period = 2\n'
        f'[planner]\nname = "{name}"\n[domain]\nkind = "mav_tracking"\n'
    )
    mission = parse_mission(text)
    planner = mission.planner()
    assert isinstance(planner, cls)
    sol = solve(planner, mission.model, mission.horizon)
    assert sol.value == pytest.approx(evaluate(mission.model, sol.policy), abs=1e-12)
    assert sol.value <= sol.upper_bound + 1e-12


@pytest.mark.parametrize("name", ["jesp", "auto", "policy_graph"])
def test_cli_solve_planner_choice(name, capsys):
    import json

    from rhodec_mav.cli.main import main
    from tests.conftest import REPO

    mission = str(REPO / "missions" / "two_mav_tracking.toml")
    rc = main(["solve", mission, "--planner", name, "--horizon", "2", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["planner"].startswith("auto" if name == "auto" else name)
    assert out["value"] <= out["upper_bound"] + 1e-12
    if name == "policy_graph":  # approximate: at most the optimum, at least the best start
        assert -5.267424 - 0.3 <= out["value"] <= -5.267424 + 1e-6
    else:
        assert out["value"] == pytest.approx(-5.267424, abs=1e-6)  # the h = 2 optimum


def test_auto_answers_alone_past_the_exact_search(monkeypatch):
    from rhodec_mav.planners import base

    m, h = make(CASES[0])
    opt = solve(BruteForce(), m, h).value
    monkeypatch.setattr(base, "MAX_JOINT_HISTORIES", 2)  # MAA* cannot represent h = 3 now
    sol = solve(AutoPlanner(), m, h, deadline=30.0)
    assert sol.stats["auto"] == "approximate" and sol.planner == "auto(jesp)"
    assert sol.value == pytest.approx(evaluate(m, sol.policy), abs=1e-12)
    assert sol.value <= opt + 1e-9 <= sol.upper_bound + 2e-9


@pytest.mark.parametrize("case", CASES)
def test_exact_values_equal_the_naive_recursion(case):
    """JESP's exact valuations (evaluate_batch: the entropy terms from the stage before, the
    terminal one in blocks) = the naive recursion, on every case (3 agents, nats, 1-max,
    sparse, discount)."""
    m, h = make(case)
    rng = np.random.default_rng(case[0] + 7)
    pols = [random_joint_policy(m, h, rng) for _ in range(3)]
    for ev, p in zip(evaluate_batch(m, pols, m.b0), pols, strict=True):
        assert ev.value == pytest.approx(naive_value(m, p), abs=1e-10)


def test_exactness_is_refused_where_the_terminal_term_would_cost_2_32_successors():
    """8 MAVs on 4 locations, h = 2, final (once a 32 GiB buffer): valued by Monte Carlo."""
    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions
    from rhodec_mav.planners.jesp import exact_evaluation_fits

    big = mav_tracking_model(mav_positions=spread_positions(8, 4), n_locations=4,
                             objective="final")
    assert not exact_evaluation_fits(big, 2)
    small = mav_tracking_model(objective="final")
    assert exact_evaluation_fits(small, 5)  # 2 MAVs, h5: 16^4 histories × 16 = 2^20


def test_an_exact_valuation_predicted_past_the_deadline_is_made_by_monte_carlo(monkeypatch):
    """value_of under a deadline: exact only where its predicted time ends before the
    deadline (or ``exact_by``); else Monte Carlo, whose interval is reported."""
    m, h = make(CASES[0])
    pi = random_joint_policy(m, h, np.random.default_rng(1))
    exact = evaluate(m, pi)
    v, how = jesp_module.value_of(m, pi, m.b0, 50, 0, time.perf_counter() + 60)
    assert how["value_method"] == "exact" and v == pytest.approx(exact, abs=1e-12)
    monkeypatch.setattr(jesp_module, "EXACT_EVAL_SECONDS_PER_UNIT", 1.0)  # 32 units: 32 s
    v, how = jesp_module.value_of(m, pi, m.b0, 50, 0, time.perf_counter() + 10)
    assert how["value_method"].startswith("monte-carlo") and "value_ci95" in how
    v, how = jesp_module.value_of(m, pi, m.b0, 50, 0, time.perf_counter() + 60,
                                  exact_by=time.perf_counter() + 1e6)
    assert how["value_method"] == "exact"
    v, how = jesp_module.value_of(m, pi, m.b0, 50, 0)  # no deadline: exact
    assert how["value_method"] == "exact"


def test_ladder_start_is_the_prepended_shorter_answer():
    """prepend_stage: stage 0 = π'`s, then π' restarted after the first observation."""
    from rhodec_mav.planners.horizon_ladder import prepend_stage

    m, h = make(CASES[0])
    short = random_joint_policy(m, h - 1, np.random.default_rng(3))
    long = prepend_stage(short)
    assert long.horizon == h
    for i, lp in enumerate(long.local):
        no = lp.n_observations
        assert lp.rules[0][0] == short.local[i].rules[0][0]
        for t in range(1, h):
            for hist in range(no**t):
                assert lp.rules[t][hist] == short.local[i].rules[t - 1][hist % no ** (t - 1)]
    sol = solve(JESP(restarts=0), m, h)
    assert sol.stats["best_start"].startswith("ladder") or sol.stats["starts"] >= 1


def test_mutual_information_bound_is_admissible():
    """The mutual-information floor is below the exact expected entropy at every (a, s), and
    its closed-form bound lies between the optimum (brute force) and the plain closed form:
    random factored models (final / each_step_and_final) and the MAV domain, 2 MAVs h2–h3."""
    from rhodec_mav.belief import predict_all
    from rhodec_mav.domains.mav_tracking import mav_tracking_model
    from rhodec_mav.planners.closed_bounds import mutual_information_floor
    from tests.test_factored import random_factored

    rng = np.random.default_rng(3)
    for k in range(4):
        n = 2 + k % 2
        m = random_factored(rng, n_agents=n, n_obs=(2, 3, 2), alpha=1.0 + k % 2,
                            objective=("final", "each_step_and_final")[k % 2])
        J = predict_all(m, np.eye(m.n_states))  # [s, a, z, s']
        eta = J.sum(axis=-1)
        exact = (eta * m.uncertainty(J / eta[..., None])).sum(axis=-1).T  # [a, s]
        assert np.all(mutual_information_floor(m, np.asarray(m.T)) <= exact + 1e-12)
        for h in (1, 2):  # (h3 on the MAV model below: 1 M joint policies here)
            opt = solve(BruteForce(), m, h).value
            mi = mutual_information_bound(m, m.b0, h)
            assert mi is not None and opt <= mi + 1e-9 <= root_backup_bound(m, m.b0, h) + 2e-9
    m = mav_tracking_model(objective="final")
    for h, opt in ((2, solve(BruteForce(), m, 2).value), (3, -1.957951094)):  # h3: MAA*
        mi = mutual_information_bound(m, m.b0, h)
        assert mi is not None and opt <= mi + 1e-9 < root_backup_bound(m, m.b0, h)
        assert certified_bound(m, h, m.b0)[0] <= mi + 1e-12
    assert mutual_information_bound(mav_tracking_model(objective="paper"), m.b0, 3) is None

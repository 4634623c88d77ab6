"""The Lagrangian tightening of the two-step-delayed payoff (delayed_payoff.py)."""

import itertools

import numpy as np
import pytest

from rhodec_mav.planners import MAAStar, solve
from rhodec_mav.planners import delayed_payoff as delayed_module
from rhodec_mav.planners import maa_star as maa_module
from rhodec_mav.planners.bayesian_game import solve_bayesian_game
from rhodec_mav.planners.bounds import make_bound
from rhodec_mav.planners.delayed_payoff import delayed_payoff, lagrangian_delayed_payoff
from rhodec_mav.planners.search_nodes import rules_key
from rhodec_mav.planners.two_stage import two_stage_payoff
from rhodec_mav.policy import propagate
from tests.conftest import random_model


def _children_exact_and_bounds(m, p, u0, ul):
    """Per child δ = (δ^1, δ^2) of the node ``p`` (three stages to go): its exact best
    completion (the child's two-stage game, solved exactly) and both tables' F."""
    H1, H2, _ = p.shape
    A1, A2 = m.n_actions
    P = p.reshape(H1 * H2, -1)
    r = P @ m.R
    if m.objective.per_step:  # this stage's −α g(b) term, mass-weighted
        r = r - m.alpha * m.uncertainty.mass_weighted(P)[:, None]
    out = []
    for d1 in itertools.product(range(A1), repeat=H1):
        for d2 in itertools.product(range(A2), repeat=H2):
            acts = np.array(d1)[:, None] * A2 + np.array(d2)[None, :]
            flat = acts.reshape(-1)
            rows = np.arange(flat.size)
            child = propagate(m, p[None], acts[None])[0]
            later, _ = solve_bayesian_game(two_stage_payoff(m, make_bound("mpomdp", m), child))
            exact = float(r[rows, flat].sum()) + m.discount * later
            out.append((exact, float(u0[rows, flat].sum()), float(ul[rows, flat].sum())))
    return np.array(out)


@pytest.mark.parametrize("objective", ["paper", "final"])
def test_tightened_payoff_stays_above_every_childs_best_completion(objective):
    """For any λ the table is admissible: each child's F is at least its best completion.
    The best child's F never rises, and on some nodes it falls strictly (it does work)."""
    tightened = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        m = random_model(rng, n_states=3, alpha=1.0, objective=objective)
        p = rng.dirichlet(np.ones(3), size=(3, 3)) * rng.random((3, 3, 1))
        p[0, 2] = 0.0  # a joint history of probability zero
        p /= p.sum()
        bound = make_bound("mpomdp", m)
        u0 = delayed_payoff(m, bound, p.reshape(-1, 3), 3)
        ul, info = lagrangian_delayed_payoff(m, bound, p, -np.inf, steps=40)
        rows = _children_exact_and_bounds(m, p, u0, ul)
        exact, f0, fl = rows.T
        assert np.all(f0 >= exact - 1e-9)
        assert np.all(fl >= exact - 1e-9)  # still admissible
        assert fl.max() <= f0.max() + 1e-12
        assert info["bound"] == pytest.approx(fl.max(), abs=1e-9)
        assert info["target"] <= exact.max() + 1e-9  # a real completion's value
        tightened += fl.max() < f0.max() - 1e-6
    assert tightened >= 2


def test_search_with_rescored_nodes_keeps_the_optimum_and_takes_no_child_twice(monkeypatch):
    """MAA* re-scoring nodes (delayed payoff, Lagrangian three stages from the end) after
    their first child, with the Lagrangian run to every step, finds the same optimum at
    h = 4 as the search without the delayed payoff; no node yields the same child twice."""
    monkeypatch.setattr(delayed_module, "LAGRANGE_GAP", 0.0)
    monkeypatch.setattr(maa_module, "UPGRADE_AFTER", 1)
    taken: dict[bytes, list[bytes]] = {}
    real = maa_module.MAAStar._materialise

    def record(self, model, node, gamma):  # noqa: ANN001, ANN202
        child = real(self, model, node, gamma)
        last = tuple(r[-1] for r in child.rules)
        active = self._active_histories(node.p)
        parent = b"/".join(np.asarray(r).tobytes() for rs in node.rules for r in rs)
        taken.setdefault(parent, []).append(rules_key(last, active))
        return child

    monkeypatch.setattr(maa_module.MAAStar, "_materialise", record)
    rescored = lagrange = 0
    for seed in range(6):
        m = random_model(np.random.default_rng(40 + seed), n_states=3, alpha=1.0, objective="final")
        plain = solve(MAAStar("mpomdp", delayed=False), m, 4)
        taken.clear()
        tight = solve(MAAStar("mpomdp"), m, 4)
        assert plain.optimal and tight.optimal
        assert tight.value == pytest.approx(plain.value, abs=1e-9)
        for keys in taken.values():
            assert len(keys) == len(set(keys))
        rescored += tight.stats.get("rescored", 0)
        lagrange += tight.stats.get("lagrange_nodes", 0)
    assert rescored >= 3 and lagrange >= 1


def test_a_passed_deadline_interrupts_the_tightening():
    from rhodec_mav.planners.errors import DeadlineReached

    rng = np.random.default_rng(2)
    m = random_model(rng, n_states=3, alpha=1.0, objective="final")
    p = rng.dirichlet(np.ones(3), size=(2, 2))
    with pytest.raises(DeadlineReached):
        lagrangian_delayed_payoff(m, make_bound("mpomdp", m), p, -np.inf, stop_at=0.0)


def test_mav_final_h4_with_every_node_rescored_keeps_its_optimum(monkeypatch):
    """The MAV domain under `final`, h = 4, re-scoring each node after its first child (the
    stage-1 nodes take the Lagrangian table): the known optimum, proven."""
    from rhodec_mav.domains.mav_tracking import mav_tracking_model

    monkeypatch.setattr(maa_module, "UPGRADE_AFTER", 1)
    sol = solve(MAAStar("qbg"), mav_tracking_model(objective="final"), 4)
    assert sol.optimal and sol.value == pytest.approx(-1.895471892, abs=1e-8)
    assert sol.stats["rescored"] >= 1 and sol.stats["lagrange_nodes"] >= 1

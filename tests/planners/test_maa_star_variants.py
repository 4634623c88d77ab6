"""Every MAA* variant (bound, clustering, expansion) finds the same optimum; the auto bound."""

import numpy as np
import pytest

from rhodec_mav.domains.benchmarks import benchmark_model
from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.planners import BruteForce, MAAStar, solve
from rhodec_mav.planners import maa_star as maa_module
from rhodec_mav.policy import evaluate
from tests.conftest import random_model

VARIANTS = [
    dict(heuristic="mpomdp"),
    dict(heuristic="qbg"),
    dict(heuristic="hybrid"),
    dict(heuristic="mdp"),
    dict(heuristic="qbg", clustering=False),
    dict(heuristic="mpomdp", incremental=False),
    dict(heuristic="auto"),
]


@pytest.mark.parametrize(
    "problem, discount, horizon, value",
    [
        ("dectiger", 1.0, 4, 4.802755156249994),
        ("broadcastChannel", 1.0, 4, 3.89),
        ("recycling", 0.9, 4, 11.72642),
        ("GridSmall", 1.0, 3, 1.550444),
    ],
)
@pytest.mark.parametrize(
    "variant", VARIANTS, ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items())
)
def test_every_variant_finds_the_published_value(
    problem, discount, horizon, value, variant
):
    model = benchmark_model(problem, discount=discount)
    sol = solve(MAAStar(**variant), model, horizon)
    assert sol.value == pytest.approx(value, abs=1e-6)
    assert evaluate(model, sol.policy) == pytest.approx(sol.value, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(
    "problem, horizon, value",
    [
        ("dectiger", 5, 7.026450983203114),
        ("dectiger", 6, 10.381625),
        ("broadcastChannel", 10, 9.29),
        ("recycling", 7, 22.63374),
        ("GridSmall", 5, 2.9704960768),
    ],
)
def test_longer_horizons_with_qbg(problem, horizon, value):
    model = benchmark_model(problem, discount=1.0)
    assert solve(MAAStar("qbg"), model, horizon).value == pytest.approx(value, abs=1e-6)


@pytest.mark.parametrize(
    "objective, horizon", [("paper", 4), ("final", 3), ("each_step_and_final", 3)]
)
def test_mav_all_variants_agree(objective, horizon):
    m = mav_tracking_model(objective=objective)
    values = {name: solve(MAAStar(name), m, horizon).value for name in ("mpomdp", "qbg", "hybrid")}
    values["no-cluster"] = solve(MAAStar("qbg", clustering=False), m, horizon).value
    assert max(values.values()) - min(values.values()) < 1e-9, values


def test_auto_switches_to_the_grid_bound_when_the_exact_bound_is_too_big(monkeypatch):
    m = random_model(np.random.default_rng(11), n_states=3, alpha=1.0, objective="final")
    optimum = solve(BruteForce(), m, 3).value
    monkeypatch.setattr(maa_module, "AUTO_EXACT_BACKUPS", 2)
    sol = solve(MAAStar(), m, 3, deadline=60)
    assert sol.stats["heuristic"] == "grid"
    assert sol.value == pytest.approx(optimum, abs=1e-9) and sol.optimal
    # without a deadline two agents keep the exact bound up to the larger budget
    assert solve(MAAStar(), m, 3).stats["heuristic"] == "mpomdp"
    monkeypatch.setattr(maa_module, "AUTO_EXACT_BACKUPS_UNTIMED", 2)
    assert solve(MAAStar(), m, 3).stats["heuristic"] == "grid"
    monkeypatch.setattr(maa_module, "AUTO_EXACT_BACKUPS", 1 << 20)
    assert solve(MAAStar(), m, 3, deadline=60).stats["heuristic"] == "mpomdp"

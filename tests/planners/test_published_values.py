"""Published optimal values (rhodec_mav/domains/benchmark_values.tsv) reproduced to 1e-6.

The models are the generated benchmarks of rhodec_mav.domains.benchmarks (equal to the MADP
files entry by entry: tests/test_benchmark_domains.py), so this runs in any clone.
"""

import pytest

from rhodec_mav.domains.benchmarks import benchmark_model, benchmark_values
from rhodec_mav.planners import MAAStar, solve

CI_POINTS = {
    ("dectiger", 2),
    ("dectiger", 3),
    ("dectiger", 4),
    ("broadcastChannel", 2),
    ("broadcastChannel", 3),
    ("broadcastChannel", 4),
    ("broadcastChannel", 5),
    ("recycling", 2),
    ("recycling", 3),
    ("recycling", 4),
    ("GridSmall", 1),
    ("GridSmall", 2),
    ("2generals", 2),
    ("prisoners", 2),
}


SLOW_POINTS = {("recycling", 5)}


def rows():
    out = []
    for r in benchmark_values():
        key = (r.problem, r.horizon)
        if key in CI_POINTS or key in SLOW_POINTS:
            marks = [pytest.mark.slow] if key in SLOW_POINTS else []
            out.append(
                pytest.param(
                    r.problem,
                    r.discount,
                    r.horizon,
                    r.value,
                    marks=marks,
                    id=f"{r.problem}-d{r.discount:g}-h{r.horizon}",
                )
            )
    return out


@pytest.mark.parametrize("problem, discount, horizon, value", rows())
@pytest.mark.parametrize("heuristic", ["mpomdp", "mdp"])
def test_published_optimal_value(problem, discount, horizon, value, heuristic):
    model = benchmark_model(problem, discount=discount)
    sol = solve(MAAStar(heuristic), model, horizon)
    assert sol.value == pytest.approx(value, abs=1e-6)


def test_every_ci_point_is_in_the_table():
    ids = {(p.values[0], p.values[2]) for p in rows()}
    assert CI_POINTS | SLOW_POINTS <= ids

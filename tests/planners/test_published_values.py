"""Published optimal values (shared/problems/optimal_values.tsv) reproduced to 1e-6."""

import csv

import pytest

from rhodec_mav.domains.dpomdp import read_dpomdp
from rhodec_mav.planners import MAAStar, solve
from tests.conftest import PROBLEMS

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
    with open(PROBLEMS / "optimal_values.tsv", newline="") as fh:
        lines = [line for line in fh if line.strip() and not line.startswith("#")]
    out = []
    for r in csv.DictReader(lines, delimiter="\t"):
        key = (r["problem"], int(r["horizon"]))
        if key in CI_POINTS or key in SLOW_POINTS:
            marks = [pytest.mark.slow] if key in SLOW_POINTS else []
            out.append(
                pytest.param(
                    r["problem"],
                    float(r["discount"]),
                    int(r["horizon"]),
                    float(r["value"]),
                    marks=marks,
                    id=f"{r['problem']}-d{r['discount']}-h{r['horizon']}",
                )
            )
    return out


@pytest.mark.parametrize("problem, discount, horizon, value", rows())
@pytest.mark.parametrize("heuristic", ["mpomdp", "mdp"])
def test_published_optimal_value(problems_dir, problem, discount, horizon, value, heuristic):
    model = read_dpomdp(problems_dir / f"{problem}.dpomdp", discount=discount)
    sol = solve(MAAStar(heuristic), model, horizon)
    assert sol.value == pytest.approx(value, abs=1e-6)


def test_every_ci_point_is_in_the_table():
    ids = {(p.values[0], p.values[2]) for p in rows()}
    assert CI_POINTS | SLOW_POINTS <= ids

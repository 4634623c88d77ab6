"""The benchmark domains built in code (rhodec_mav.domains.benchmarks).

Where the MADP problem folder (``../shared/problems``) is present, each generated model must
equal its ``.dpomdp`` file entry by entry; the rest runs in any clone.
"""

from __future__ import annotations

import numpy as np
import pytest

from rhodec_mav.domains.benchmarks import (
    BENCHMARKS,
    benchmark_model,
    benchmark_names,
    benchmark_values,
    is_benchmark,
)
from rhodec_mav.domains.dpomdp import dumps_dpomdp, parse_dpomdp, read_dpomdp
from rhodec_mav.model import ModelError, model_hash
from tests.conftest import PROBLEMS

needs_problems = pytest.mark.skipif(
    not (PROBLEMS / "dectiger.dpomdp").exists(),
    reason=f"MADP problem files not found at {PROBLEMS} (shared/ beside the repo)",
)


@needs_problems
@pytest.mark.parametrize("name", list(BENCHMARKS))
def test_generated_model_equals_the_madp_file_entry_by_entry(name):
    gen = benchmark_model(name)
    ref = read_dpomdp(PROBLEMS / f"{name}.dpomdp")
    assert gen.name == ref.name == name
    assert gen.discount == ref.discount
    assert gen.n_actions == ref.n_actions and gen.n_observations == ref.n_observations
    assert gen.state_names == ref.state_names
    assert gen.action_names == ref.action_names
    assert gen.observation_names == ref.observation_names
    for what in ("T", "O", "R", "b0"):
        a, b = getattr(gen, what), getattr(ref, what)
        assert a.shape == b.shape, what
        differ = np.argwhere(a != b)
        assert differ.size == 0, f"{name}: {what}{differ[0].tolist()} = {a[tuple(differ[0])]!r}"
    assert model_hash(gen) == model_hash(ref)


@needs_problems
def test_the_value_table_is_the_shared_one():
    shared = (PROBLEMS / "optimal_values.tsv").read_text().splitlines()
    ours = [(v.problem, v.discount, v.horizon, v.value) for v in benchmark_values()]
    rows = [line.split("\t") for line in shared if line.strip() and not line.startswith("#")]
    assert ours == [(p, float(d), int(h), float(v)) for p, d, h, v in rows[1:]]


def test_every_tabled_problem_is_a_benchmark():
    values = benchmark_values()
    assert len(values) >= 30
    assert {v.problem for v in values} == set(benchmark_names())


def test_names_are_case_insensitive_and_have_aliases():
    assert benchmark_model("DecTiger").name == "dectiger"
    assert benchmark_model("meeting").name == "GridSmall"
    assert is_benchmark("broadcast") and not is_benchmark("nosuch")
    with pytest.raises(ModelError, match="unknown benchmark 'nosuch'; known: dectiger"):
        benchmark_model("nosuch")
    assert benchmark_model("recycling", discount=1.0).discount == 1.0


@pytest.mark.parametrize("name", list(BENCHMARKS))
def test_generated_models_round_trip_through_dpomdp(name):
    model = benchmark_model(name)
    back = parse_dpomdp(dumps_dpomdp(model), name).to_model(name=name)
    for what in ("T", "O", "R", "b0"):
        assert np.array_equal(getattr(model, what), getattr(back, what)), what
    assert back.discount == model.discount

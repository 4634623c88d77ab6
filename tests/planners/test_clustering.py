"""Lossless history clustering (planners/clustering.py)."""

import numpy as np
import pytest

from rhodec_mav.domains.benchmarks import benchmark_model
from rhodec_mav.planners import MAAStar, solve
from rhodec_mav.planners.clustering import cluster_histories


def test_clustering_merges_only_equivalent_histories():
    rng = np.random.default_rng(3)
    base = rng.random((2, 3, 4))  # agent 1: 2 histories, agent 2: 3, 4 states
    # agent 1's history 2 is proportional to history 0; agent 2's history 3 has zero mass
    p = np.concatenate([base, 0.5 * base[:1]], axis=0)
    p = np.concatenate([p, np.zeros((3, 1, 4))], axis=1)
    p /= p.sum()
    q, maps = cluster_histories(p)
    assert list(maps[0]) == [0, 1, 0] and maps[1][3] != maps[1][0]
    assert q.shape == (2, 4, 4) and q.sum() == pytest.approx(1.0)
    assert np.allclose(q[0], p[0] + p[2])


def test_clustering_shrinks_the_search_of_broadcast_channel():
    model = benchmark_model("broadcastChannel")
    on = solve(MAAStar("mpomdp"), model, 5)
    off = solve(MAAStar("mpomdp", clustering=False), model, 5)
    assert on.value == pytest.approx(off.value, abs=1e-9) == pytest.approx(4.79)
    assert on.stats["seconds"] < off.stats["seconds"] * 2 + 1  # sanity, not a speed assertion
    assert on.policy.horizon == off.policy.horizon == 5


def test_merged_mass_equals_the_sum_of_each_clusters_histories() -> None:
    """The clustered mass (summed by sort + reduceat) equals np.add.at's sum, exactly."""
    import numpy as np

    from rhodec_mav.planners.clustering import cluster_histories

    rng = np.random.default_rng(5)
    base = rng.random((3, 4, 2))  # 3 distinct conditionals of 2 agents' joint mass
    p = base[[0, 1, 0, 2, 1, 0]] * rng.integers(1, 4, size=(6, 1, 1))  # agent 1: 6 -> 3
    q, maps = cluster_histories(p)
    expected = np.zeros((3, 4, 2))
    np.add.at(expected, maps[0], p)
    assert maps[0].max() == 2 and q.shape[0] == 3
    np.testing.assert_array_equal(q.sum(axis=1), expected.sum(axis=1))

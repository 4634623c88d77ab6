"""The admissible bounds (planners/bounds.py): order, admissibility, the grid, the backup count."""


import numpy as np
import pytest

from rhodec_mav.domains.benchmarks import benchmark_model
from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.planners import BruteForce, solve
from rhodec_mav.planners.bounds import (
    BOUNDS,
    FreudenthalGrid,
    GridBound,
    MDPBound,
    MPOMDPBound,
    QBGBound,
    count_backups,
    grid_vertices,
    make_bound,
)
from tests.conftest import random_model


@pytest.mark.parametrize("objective", ["paper", "final", "each_step_and_final"])
def test_mpomdp_bound_is_tighter_than_mdp_and_both_admissible(objective):
    rng = np.random.default_rng(3)
    m = random_model(rng, n_states=3, alpha=1.0, objective=objective)
    opt = solve(BruteForce(), m, 2).value
    mp = MPOMDPBound(m).value(m.b0[None], 2)[0]
    md = MDPBound(m).value(m.b0[None], 2)[0]
    assert opt - 1e-9 <= mp <= md + 1e-9


def test_bounds_are_ordered_and_admissible():
    """exact ≤ Q_BG ≤ MPOMDP ≤ hybrid ≤ MDP at the root, on random models."""
    for seed in range(6):
        m = random_model(
            np.random.default_rng(seed),
            n_states=3,
            alpha=1.0,
            objective=["paper", "final", "each_step_and_final"][seed % 3],
        )
        opt = solve(BruteForce(), m, 3).value
        b = m.b0[None]
        v = {name: make_bound(name, m).value(b, 3)[0] for name in BOUNDS}
        assert opt - 1e-9 <= v["qbg"] <= v["mpomdp"] + 1e-9
        assert v["mpomdp"] <= v["hybrid"] + 1e-9 <= v["mdp"] + 2e-9


def test_qbg_equals_mpomdp_for_a_single_agent():
    m = random_model(np.random.default_rng(1), n_agents=1, n_states=3, alpha=0.5)
    b = m.b0[None]
    assert QBGBound(m).value(b, 3)[0] == pytest.approx(MPOMDPBound(m).value(b, 3)[0])


@pytest.mark.parametrize("n_states, r", [(2, 5), (3, 4), (5, 3), (8, 2)])
def test_freudenthal_weights_reconstruct_the_belief(n_states, r):
    grid = FreudenthalGrid(n_states, r)
    assert grid.size == len(grid_vertices(n_states, r))
    rng = np.random.default_rng(n_states)
    b = rng.dirichlet(np.ones(n_states) * 0.5, size=200)
    b = np.vstack([b, grid.beliefs[:5], np.eye(n_states)])  # vertices and corners too
    idx, lam = grid.weights(b)
    assert np.all(lam >= -1e-12) and np.allclose(lam.sum(axis=1), 1.0)
    assert np.allclose((lam[..., None] * grid.beliefs[idx]).sum(axis=1), b, atol=1e-12)
    # every vertex has entries that are multiples of 1/r
    assert np.allclose(grid.beliefs * r, np.rint(grid.beliefs * r))
    # interpolation is exact on linear functions and above convex ones (Jensen)
    w = rng.normal(size=n_states)
    assert np.allclose(grid.interpolate(grid.beliefs @ w, b), b @ w)
    neg_entropy = lambda x: (x * np.log(np.where(x > 0, x, 1))).sum(axis=-1)  # noqa: E731
    assert np.all(grid.interpolate(neg_entropy(grid.beliefs), b) >= neg_entropy(b) - 1e-12)


def test_grid_bound_lies_between_the_mpomdp_and_mdp_bounds():
    """Admissible (≥ the centralized value) yet tighter than revealing the state."""
    for seed in range(6):
        m = random_model(
            np.random.default_rng(seed),
            n_states=3,
            alpha=1.0,
            objective=["paper", "final", "each_step_and_final"][seed % 3],
            discount=[1.0, 0.9][seed % 2],
        )
        b = np.vstack([m.b0, np.random.default_rng(seed).dirichlet(np.ones(3), size=20)])
        for k in (2, 3, 4):
            exact = MPOMDPBound(m).value(b, k)
            for depth in (0, 1):
                grid = GridBound(m, depth=depth, resolution=4).value(b, k)
                assert np.all(grid >= exact - 1e-9), (seed, k, depth)
                assert np.all(grid <= MDPBound(m).value(b, k) + 1e-9), (seed, k, depth)
        assert GridBound(m, depth=2).value(b, 2) == pytest.approx(MPOMDPBound(m).value(b, 2))


def test_finer_grids_tighten_the_mav_bound():
    m = mav_tracking_model(objective="final")
    b = m.b0[None]
    exact = MPOMDPBound(m).value(b, 3)[0]
    coarse, fine = (GridBound(m, depth=1, resolution=r).value(b, 3)[0] for r in (2, 6))
    assert exact - 1e-9 <= fine < coarse


@pytest.mark.parametrize("objective, horizon", [("paper", 4), ("final", 4), ("final", 3)])
def test_backup_count_predicts_the_exact_bounds_work(objective, horizon):
    """count_backups (auto's probe) says whether the mpomdp bound's root backups pass a limit,
    and gives their number when they do not — by the unmerged tree size when that fits, by
    counting distinct beliefs (merged as the memo merges them) otherwise."""

    for m in (
        mav_tracking_model(objective=objective),
        benchmark_model("dectiger"),
    ):
        bound = MPOMDPBound(m)
        bound.stage_payoff(m.b0[None], horizon)
        depth = horizon - 1 if m.alpha and m.objective.terminal else horizon - 2
        unmerged = sum((m.n_joint_actions * m.n_joint_observations) ** d for d in range(depth + 1))
        for limit in (3, 10, 100, 5000, 300_000):
            n = count_backups(m, m.b0, horizon, limit)
            assert (n > limit) == (bound.backups > limit), (limit, n, bound.backups)
            if bound.backups <= limit < unmerged:
                assert n == bound.backups


def test_grid_weights_reconstruct_the_belief_without_the_vertex_tensor() -> None:
    """FreudenthalGrid.weights hashes the simplex's vertices from [N, S] running sums (no
    [N, S, S] tensor: 2025 states would need 32 MB per belief): Σ_k λ_k v^k = b, the
    vertices on the grid, for resolutions 1..3."""
    from rhodec_mav.planners.bounds import FreudenthalGrid

    rng = np.random.default_rng(7)
    for S, r in ((5, 3), (12, 2), (60, 1)):
        grid = FreudenthalGrid(S, r)
        B = rng.dirichlet(np.full(S, 0.5), size=50)
        idx, lam = grid.weights(B)
        np.testing.assert_allclose(np.einsum("nk,nks->ns", lam, grid.beliefs[idx]), B,
                                   atol=1e-12)
        np.testing.assert_allclose(lam.sum(axis=1), 1.0, atol=1e-12)

"""Factored observation models (issue #18, point 1): O[a, s', z] = Π_i O_i[a, s', z_i].

The factored model must be the joint one: entry by entry on random factorable models and on the
MAV domain, and through every algorithm — belief updates, the bounds, the planners' values and
the Monte-Carlo returns agree with the joint model's to 1e-12. A ``.dpomdp`` file whose O
factors is stored factored; one whose O does not stays joint.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rhodec_mav import belief
from rhodec_mav.domains.dpomdp import dumps_dpomdp, parse_dpomdp
from rhodec_mav.domains.mav_tracking import (
    CAMERA,
    RADAR,
    TABLE_I,
    mav_tracking_model,
    sensor_distribution,
    sensor_sigma,
    spread_positions,
)
from rhodec_mav.factored import factor_joint, joint_from_factors
from rhodec_mav.model import (
    ModelError,
    RhoDecPOMDP,
    factor_observations,
    model_hash,
    shannon_entropy,
)
from rhodec_mav.planners import JESP, BruteForce, MAAStar, solve
from rhodec_mav.planners.bounds import BOUNDS, make_bound
from rhodec_mav.policy import evaluate_batch, simulate
from rhodec_mav.sparse import SparseTransitions
from tests.conftest import random_model

TOL = 1e-12


def random_factored(
    rng: np.random.Generator, n_agents: int = 2, n_states: int = 3, n_actions: int = 2,
    n_obs: tuple[int, ...] = (2, 3), alpha: float = 1.0, objective: str = "paper",
) -> RhoDecPOMDP:
    """A random model whose observations are independent given (s', a)."""
    A = n_actions**n_agents

    def dist(shape: tuple[int, ...]) -> np.ndarray:
        x = rng.random(shape) ** 2 + 1e-3
        return x / x.sum(axis=-1, keepdims=True)

    return RhoDecPOMDP(
        T=dist((A, n_states, n_states)), O=None,
        O_factors=tuple(dist((A, n_states, z)) for z in n_obs[:n_agents]),
        R=rng.normal(size=(n_states, A)).round(3), b0=dist((n_states,)),
        n_actions=(n_actions,) * n_agents, n_observations=tuple(n_obs[:n_agents]),
        alpha=alpha, uncertainty=shannon_entropy(), objective=objective, name="factored",
    )


def joint_twin(model: RhoDecPOMDP) -> RhoDecPOMDP:
    """The same model with its joint O stored (the product of the factors)."""
    twin = model.replace(O=np.array(model.O))
    assert not twin.factored
    return twin


@pytest.mark.parametrize("seed", range(4))
def test_factored_model_equals_joint_entry_by_entry(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 2 + seed % 2
    m = random_factored(rng, n_agents=n, n_obs=(2, 3, 2))
    assert m.factored and "O" not in m.__dict__ and "_TO" not in m.__dict__
    O = np.ones((m.n_joint_actions, m.n_states, m.n_joint_observations))  # noqa: E741
    for z in range(m.n_joint_observations):
        for i, zi in enumerate(m.individual_observations(z)):
            O[:, :, z] *= m.O_factors[i][:, :, zi]
    assert np.max(np.abs(m.O - O)) <= TOL
    twin = joint_twin(m)
    assert np.max(np.abs(m.TO - twin.TO)) <= TOL
    # detection recovers factors whose product is the joint O
    back = factor_observations(twin)
    assert back.factored and model_hash(back) == model_hash(twin) == model_hash(m)
    assert np.max(np.abs(back.O - twin.O)) <= TOL
    for a in range(m.n_joint_actions):
        for z in range(m.n_joint_observations):
            zs = m.individual_observations(z)
            assert np.max(np.abs(m.observation_likelihood(a, zs) - twin.O[a, :, z])) <= TOL


def _reference_mav_O(n: int, L: int) -> np.ndarray:  # noqa: N802
    """The MAV domain's joint O[a, s', z] built directly from design.md §3."""
    pos = spread_positions(n, L) if n != 2 else (0.0, float(L - 1))
    A, S = 2**n, 2 * L
    O = np.zeros((A, S, L**n))  # noqa: E741
    for a in range(A):
        acts = np.unravel_index(a, (2,) * n)
        radars = sum(1 for x in acts if x == RADAR)
        for s in range(S):
            status, loc = divmod(s, L)
            joint = np.ones(1)
            for i, act in enumerate(acts):
                mode = "camera" if act == CAMERA else (
                    "radar_interference" if radars >= 2 else "radar")
                d0, s0 = TABLE_I[mode][status]
                p = sensor_distribution(L, loc, sensor_sigma(s0, abs(loc - pos[i]), d0))
                joint = np.multiply.outer(joint, p).reshape(-1)
            O[a, s] = joint
    return O


@pytest.mark.parametrize(("n", "L"), [(2, 4), (3, 4), (2, 5)])
def test_mav_domain_factored_equals_joint(n: int, L: int) -> None:
    pos = None if n == 2 else spread_positions(n, L)
    m = mav_tracking_model(n_locations=L, mav_positions=pos)
    assert m.factored
    ref = _reference_mav_O(n, L)
    assert np.array_equal(m.O, ref)  # bit for bit: the same products in the same order


def test_eight_mavs_on_eight_locations_build_factored_and_guard_the_joint_O() -> None:
    m = mav_tracking_model(n_locations=8, mav_positions=spread_positions(8, 8))
    assert m.factored and m.n_joint_observations == 8**8
    assert m.nbytes < 8 << 20  # T and the factors: 2.6 MB (the joint O alone: 550 GB)
    with pytest.raises(ModelError, match="factored"):
        _ = m.O
    with pytest.raises(ModelError, match="factored"):
        _ = m.TO
    # a belief update from the factors alone
    z = m.joint_observation((1,) * 8)
    post, eta = belief.update(m, m.b0, 0, z)
    assert post.shape == (16,) and abs(post.sum() - 1.0) < 1e-12 and eta > 0
    assert len(model_hash(m)) == 64


@pytest.mark.parametrize("seed", range(3))
def test_belief_updates_identical(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    m = random_factored(rng, n_agents=2 + seed % 2, n_obs=(3, 2, 2))
    j = joint_twin(m)
    B = rng.dirichlet(np.ones(m.n_states), size=5)
    assert np.max(np.abs(belief.predict_all(m, B) - belief.predict_all(j, B))) <= TOL
    acts = rng.integers(0, m.n_joint_actions, 5)
    zs = rng.integers(0, m.n_joint_observations, 5)
    for a in (0, acts):
        assert np.max(np.abs(belief.predict_joint(m, B, a) - belief.predict_joint(j, B, a))) <= TOL
        pf, ef = belief.update(m, B, a, zs)
        pj, ej = belief.update(j, B, a, zs)
        assert np.max(np.abs(pf - pj)) <= TOL and np.max(np.abs(ef - ej)) <= TOL
    for a in range(m.n_joint_actions):
        got = belief.successor_mass(m, B, a)
        assert np.max(np.abs(got - belief.successor_mass(j, B, a))) <= TOL
    bf, pf1 = belief.filter_history(m, m.b0, [1, 2], [3, 0])
    bj, pj1 = belief.filter_history(j, j.b0, [1, 2], [3, 0])
    assert np.max(np.abs(bf - bj)) <= TOL and abs(pf1 - pj1) <= TOL


@pytest.mark.parametrize("objective", ["paper", "final"])
def test_bounds_identical(objective: str) -> None:
    rng = np.random.default_rng(3)
    m = random_factored(rng, objective=objective)
    j = joint_twin(m)
    B = rng.dirichlet(np.ones(m.n_states), size=4)
    P = B * rng.random((4, 1))
    for name in BOUNDS:
        bf, bj = make_bound(name, m), make_bound(name, j)
        for k in (1, 2, 3):
            assert np.max(np.abs(bf.value(B, k) - bj.value(B, k))) <= TOL, name
            assert np.max(np.abs(bf.stage_payoff(P, k) - bj.stage_payoff(P, k))) <= TOL, name


@pytest.mark.parametrize("objective", ["paper", "final"])
def test_planner_values_identical(objective: str) -> None:
    rng = np.random.default_rng(7)
    m = random_factored(rng, objective=objective, n_obs=(2, 2))
    j = joint_twin(m)
    for h in (1, 2, 3):
        for planner in (MAAStar(), MAAStar(heuristic="mdp"), JESP()):
            vf = solve(planner, m, h).value
            vj = solve(planner, j, h).value
            assert abs(vf - vj) <= TOL, (planner.name, h)
    bf = solve(BruteForce(), m, 2)
    bj = solve(BruteForce(), j, 2)
    assert abs(bf.value - bj.value) <= TOL
    ef = evaluate_batch(m, [bf.policy, bj.policy])
    ej = evaluate_batch(j, [bf.policy, bj.policy])
    assert all(abs(a.value - b.value) <= TOL for a, b in zip(ef, ej, strict=True))
    rf = simulate(m, bf.policy, 50, seed=3)
    rj = simulate(j, bf.policy, 50, seed=3)
    assert np.max(np.abs(rf - rj)) <= 1e-9  # same draws, beliefs equal to rounding


def test_mav_domain_planner_values_identical() -> None:
    m = mav_tracking_model()
    j = joint_twin(m)
    for h in (1, 2, 3):
        assert abs(solve(MAAStar(), m, h).value - solve(MAAStar(), j, h).value) <= TOL
    assert abs(solve(MAAStar(), m, 3).value - (-7.159871)) < 1e-6


def test_dpomdp_factored_detected_and_joint_kept() -> None:
    rng = np.random.default_rng(5)
    fac = random_factored(rng, alpha=0.0)
    text = dumps_dpomdp(joint_twin(fac))
    got = parse_dpomdp(text, "factored.dpomdp").to_model()
    assert got.factored
    assert np.max(np.abs(got.O - fac.O)) <= TOL
    assert model_hash(got) == model_hash(parse_dpomdp(text).to_model(factor=False))
    # correlated observations (the agents see the same coin): the joint O is kept
    joint = random_model(rng, n_states=3, n_obs=2)
    O = np.array(joint.O)  # noqa: E741
    O[:, :, :] = [0.45, 0.05, 0.05, 0.45]
    corr = joint.replace(O=O)
    assert factor_joint(corr.O, corr.n_observations) is None
    back = parse_dpomdp(dumps_dpomdp(corr), "joint.dpomdp").to_model()
    assert not back.factored and np.array_equal(back.O, corr.O)
    # a joint O off a product by more than 1e-12 is not factored
    near = np.array(joint_from_factors(fac.O_factors))
    near[0, 0, :2] += (1e-9, -1e-9)
    assert factor_joint(near, fac.n_observations) is None


def test_replace_keeps_factors_and_hash() -> None:
    m = mav_tracking_model()
    h = model_hash(m)
    b = np.full(m.n_states, 1.0 / m.n_states)
    r = m.replace(b0=b, alpha=0.5)
    assert r.factored and "O" not in r.__dict__ and model_hash(r) == h
    joint = m.replace(O=np.array(m.O))
    assert not joint.factored and model_hash(joint) == h
    assert math.isclose(solve(MAAStar(), r, 2).value, solve(MAAStar(), joint.replace(
        b0=b, alpha=0.5), 2).value, abs_tol=TOL)


def test_eight_mavs_solve_at_horizon_three() -> None:
    m = mav_tracking_model(n_locations=8, mav_positions=spread_positions(8, 8))
    sol = solve(JESP(episodes=40), m, 3, deadline=1.0)
    assert sol.stats["value_method"].startswith("monte-carlo")
    assert math.isfinite(sol.value) and sol.value <= sol.upper_bound


# ---- sparse transitions -------------------------------------------------------------------


def sparse_twin(model: RhoDecPOMDP) -> RhoDecPOMDP:
    """The same model with T stored sparse (CSR)."""
    twin = model.replace(T_sparse=SparseTransitions.from_dense(np.array(model.T)))
    assert twin.T_sparse is not None and "T" not in twin.__dict__
    return twin


def test_sparse_transitions_equal_dense() -> None:
    rng = np.random.default_rng(11)
    m = random_model(rng, n_states=5, sparse=True)
    sp = SparseTransitions.from_dense(np.array(m.T))
    assert np.array_equal(sp.dense(), m.T)
    B = rng.dirichlet(np.ones(5), size=(3, 4))
    U = rng.normal(size=5)
    assert np.max(np.abs(sp.left_all(B) - np.einsum("...s,ast->...at", B, m.T))) <= TOL
    acts = rng.integers(0, m.n_joint_actions, (3, 4))
    assert np.max(np.abs(sp.left_each(B, acts) - np.einsum("...s,...st->...t", B, m.T[acts]))
                  ) <= TOL
    for a in range(m.n_joint_actions):
        assert np.max(np.abs(sp.left(B, a) - B @ m.T[a])) <= TOL
        for s in range(5):
            assert np.array_equal(sp.row(a, s), m.T[a, s])
    assert np.max(np.abs(sp.expect(U) - np.einsum("ast,t->sa", m.T, U))) <= TOL
    bad = np.array(m.T)
    bad[0, 0] *= 0.5
    with pytest.raises(ModelError, match="sums to"):
        m.replace(T_sparse=SparseTransitions.from_dense(bad))


@pytest.mark.parametrize("factored", [False, True])
def test_sparse_model_values_identical(factored: bool) -> None:
    rng = np.random.default_rng(12)
    m = random_factored(rng, n_obs=(2, 2)) if factored else random_model(
        rng, n_states=4, alpha=1.0, sparse=True)
    s = sparse_twin(m)
    assert model_hash(s) == model_hash(m) and s.factored == factored
    B = rng.dirichlet(np.ones(m.n_states), size=6)
    assert np.max(np.abs(belief.predict_all(s, B) - belief.predict_all(m, B))) <= TOL
    for name in ("mpomdp", "mdp", "hybrid"):
        assert np.max(np.abs(make_bound(name, s).value(B, 3) - make_bound(name, m).value(B, 3))
                      ) <= TOL
    for h in (2, 3):
        assert abs(solve(MAAStar(), s, h).value - solve(MAAStar(), m, h).value) <= TOL
        assert abs(solve(JESP(), s, h).value - solve(JESP(), m, h).value) <= TOL
    pol = solve(MAAStar(), m, 3).policy
    assert np.max(np.abs(simulate(s, pol, 30, seed=2) - simulate(m, pol, 30, seed=2))) <= 1e-9


def test_big_teams_store_sparse_transitions() -> None:
    m = mav_tracking_model(n_locations=8, mav_positions=spread_positions(8, 8))
    assert m.T_sparse is not None and "T" not in m.__dict__
    assert m.T_sparse.nnz == 256 * 16 * 3  # stay or move to either ring neighbour
    small = mav_tracking_model()
    assert small.T_sparse is None  # below SPARSE_T_MIN_ENTRIES: dense, as before


@pytest.mark.parametrize("seed", range(6))
def test_ground_station_period_belief_identical(seed: int) -> None:
    """The ground station's belief with missing agents and undelivered observations."""
    from rhodec_mav.policy import LocalPolicy
    from rhodec_mav.runtime.joint_belief import period_belief

    rng = np.random.default_rng(40 + seed)
    n = 2 + seed % 2
    m = random_factored(rng, n_agents=n, n_obs=(2, 3, 2))
    j = joint_twin(m)
    L = 1 + seed % 3
    policies, histories = [], []
    for i in range(n):
        zi = m.n_observations[i]
        policies.append(LocalPolicy(tuple(rng.integers(0, 2, size=zi**t) for t in range(3)), zi))
        kind = ("missing", "partial", "known")[(seed + i) % 3]
        if kind == "missing":
            histories.append(None)
            continue
        h = [(int(rng.integers(2)), int(rng.integers(zi))) for _ in range(L)]
        if kind == "partial":
            k = int(rng.integers(L))
            h[k] = (h[k][0], None)
        histories.append(h)
    got = period_belief(m, m.b0, policies, histories, L)
    want = period_belief(j, j.b0, policies, histories, L)
    assert abs(got.probability - want.probability) <= TOL
    assert np.max(np.abs(got.belief - want.belief)) <= TOL
    assert "_TO" not in m.__dict__


def test_hashes_stream_the_dense_tensors() -> None:
    from rhodec_mav.runtime.world_check import world_hash

    rng = np.random.default_rng(21)
    m = random_factored(rng, n_states=4)
    dense = joint_twin(m)
    both = sparse_twin(m)
    assert model_hash(both) == model_hash(dense)
    assert world_hash(both) == world_hash(dense) == world_hash(m)
    assert "O" not in both.__dict__ and "T" not in both.__dict__

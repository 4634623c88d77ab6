"""Exact marginalisation over missing histories against brute-force enumeration."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rhodec_mav.belief import ZeroProbabilityHistory, filter_history
from rhodec_mav.policy import LocalPolicy
from rhodec_mav.runtime.joint_belief import period_belief, step_belief
from tests.conftest import random_model


def brute(model, b, policies, histories, L):
    """Σ over every completion of the unknown observations of P(history) b_L (filter_history)."""
    n = model.n_agents
    slots = [(i, j) for i in range(n) for j in range(L)
             if histories[i] is None or histories[i][j][1] is None]
    num = np.zeros(model.n_states)
    total = 0.0
    for fill in itertools.product(*(range(model.n_observations[i]) for i, _ in slots)):
        obs = [[None] * L for _ in range(n)]
        for i in range(n):
            if histories[i] is not None:
                for j in range(L):
                    obs[i][j] = histories[i][j][1]
        for (i, j), z in zip(slots, fill, strict=True):
            obs[i][j] = z
        acts = []
        for j in range(L):
            a = []
            for i in range(n):
                if histories[i] is None:
                    h = LocalPolicy.history_index(obs[i][:j], model.n_observations[i])
                    a.append(int(policies[i].rules[j][h]))
                else:
                    a.append(histories[i][j][0])
            acts.append(model.joint_action(a))
        zs = [model.joint_observation([obs[i][j] for i in range(n)]) for j in range(L)]
        try:
            bb, p = filter_history(model, b, acts, zs)
        except ZeroProbabilityHistory:
            continue
        num += bb * p
        total += p
    return num / total, total


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 3), st.integers(2, 3),
       st.lists(st.sampled_from(["known", "missing", "partial"]), min_size=2, max_size=3))
def test_marginal_equals_brute_force(seed, L, n_obs, kinds):
    rng = np.random.default_rng(seed)
    n = len(kinds)
    model = random_model(rng, n_agents=n, n_states=3, n_actions=2, n_obs=n_obs)
    policies, histories = [], []
    for kind in kinds:
        pol = LocalPolicy(tuple(rng.integers(0, 2, size=n_obs**t) for t in range(3)), n_obs)
        policies.append(pol)
        if kind == "missing":
            histories.append(None)
        else:
            h = [(int(rng.integers(2)), int(rng.integers(n_obs))) for _ in range(L)]
            if kind == "partial":
                j = int(rng.integers(L))
                h[j] = (h[j][0], None)
            histories.append(h)
    want, p = brute(model, model.b0, policies, histories, L)
    got = period_belief(model, model.b0, policies, histories, L)
    assert got.probability == pytest.approx(p, rel=1e-10, abs=1e-15)
    np.testing.assert_allclose(got.belief, want, atol=1e-12)
    assert got.missing == tuple(i for i, k in enumerate(kinds) if k == "missing")


def test_complete_histories_use_the_filter_bit_for_bit():
    rng = np.random.default_rng(3)
    model = random_model(rng, n_states=4, n_obs=3)
    hist = [[(int(rng.integers(2)), int(rng.integers(3))) for _ in range(3)] for _ in range(2)]
    acts = [model.joint_action([hist[0][j][0], hist[1][j][0]]) for j in range(3)]
    zs = [model.joint_observation([hist[0][j][1], hist[1][j][1]]) for j in range(3)]
    want, p = filter_history(model, model.b0, acts, zs)
    got = period_belief(model, model.b0, [None, None], hist)
    assert got.exact_filter and np.array_equal(got.belief, want) and got.probability == p


def test_every_history_missing_is_the_prediction_under_the_policies():
    rng = np.random.default_rng(4)
    model = random_model(rng, n_states=3)
    pols = [LocalPolicy(tuple(np.zeros(2**t, dtype=int) for t in range(2)), 2)] * 2
    got = period_belief(model, model.b0, pols, [None, None], 2)
    want = model.b0 @ model.T[0] @ model.T[0]
    np.testing.assert_allclose(got.belief, want, atol=1e-12)
    assert got.probability == pytest.approx(1.0)


def test_step_belief_sums_out_unknown_observations():
    rng = np.random.default_rng(5)
    model = random_model(rng, n_states=3)
    b, p = step_belief(model, model.b0, [1, 0], [None, None])
    np.testing.assert_allclose(b, model.b0 @ model.T[model.joint_action([1, 0])], atol=1e-12)
    assert p == pytest.approx(1.0)


def test_errors_and_impossible_observations():
    rng = np.random.default_rng(6)
    model = random_model(rng)
    with pytest.raises(ValueError):
        period_belief(model, model.b0, [None, None], [None, [(0, 0)]], 1)
    with pytest.raises(ValueError):
        period_belief(model, model.b0, [None, None], [[(0, 0)], [(0, 0), (0, 1)]])
    from rhodec_mav.model import RhoDecPOMDP

    O = np.zeros((1, 2, 4))  # noqa: E741
    O[:, :, 0] = 1.0  # the joint observation is always (0, 0)
    certain = RhoDecPOMDP(T=np.full((1, 2, 2), 0.5), O=O, R=np.zeros((2, 1)),
                          b0=np.array([0.5, 0.5]), n_actions=(1, 1), n_observations=(2, 2))
    pol = LocalPolicy((np.zeros(1, dtype=int),), 2)
    with pytest.raises(ZeroProbabilityHistory):
        period_belief(certain, certain.b0, [pol, pol], [[(0, 1)], None], 1)
    with pytest.raises(ZeroProbabilityHistory):
        period_belief(certain, certain.b0, [pol, pol], [[(0, 1)], [(0, 0)]], 1)

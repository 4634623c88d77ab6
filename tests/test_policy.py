import math

import numpy as np
import pytest

from rhodec_mav.policy import (
    JointPolicy,
    LocalPolicy,
    PolicyError,
    constant_policy,
    evaluate,
    evaluate_batch,
    simulate,
)
from tests.conftest import naive_value, random_model


def random_policy(model, horizon, rng):
    return JointPolicy(
        tuple(
            LocalPolicy(tuple(rng.integers(0, na, size=no**t) for t in range(horizon)), no)
            for na, no in zip(model.n_actions, model.n_observations, strict=True)
        )
    )


@pytest.mark.parametrize("objective", ["paper", "final", "each_step_and_final"])
@pytest.mark.parametrize("n_agents, horizon", [(2, 1), (2, 3), (3, 2)])
def test_exact_evaluation_matches_naive_recursion(objective, n_agents, horizon):
    rng = np.random.default_rng(10 + horizon + n_agents)
    m = random_model(
        rng,
        n_agents=n_agents,
        n_states=3,
        alpha=0.7,
        objective=objective,
        discount=0.9,
        sparse=True,
    )
    for _ in range(5):
        pi = random_policy(m, horizon, rng)
        assert evaluate(m, pi) == pytest.approx(naive_value(m, pi), abs=1e-10)


def test_batch_equals_single_and_parts_add_up():
    rng = np.random.default_rng(5)
    m = random_model(rng, n_states=3, alpha=1.3)
    pis = [random_policy(m, 3, rng) for _ in range(7)]
    batch = evaluate_batch(m, pis)
    for pi, ev in zip(pis, batch, strict=True):
        assert ev.value == pytest.approx(evaluate(m, pi))
        assert ev.value == pytest.approx(ev.reward - m.alpha * ev.uncertainty)


@pytest.mark.parametrize("g", ["entropy", "entropy-e", "1-max"])
@pytest.mark.parametrize("per_group", [1, 2])
@pytest.mark.parametrize("objective", ["final", "each_step_and_final", "paper"])
def test_a_small_memory_budget_groups_policies_and_blocks_the_terminal_term(
    monkeypatch, objective, per_group, g
):
    """With room for one or two policies' mass at a time and 9 · per_group successor rows
    per block (the terminal term's blocks mix the histories of both policies of a group,
    by joint action), every value still equals the naive recursion, both for the entropy
    (its identity, ``belief.successor_entropy``) and for another g (the successor masses)
    (issue #18: 2 MAVs on 8 locations, h = 4, final, once asked for 10 GiB at once)."""
    import rhodec_mav.policy as policy_module

    rng = np.random.default_rng(17)
    m = random_model(rng, n_states=3, n_obs=3, alpha=0.9, objective=objective, uncertainty=g)
    pis = [random_policy(m, 3, rng) for _ in range(5)]
    want = [naive_value(m, pi) for pi in pis]
    per_policy = m.n_states * m.n_joint_observations ** 2
    monkeypatch.setattr(policy_module, "EVAL_CHUNK_FLOATS", per_group * per_policy)
    sizes = []
    spied = "successor_mass" if g == "1-max" else "successor_entropy"
    real = getattr(policy_module, spied)

    def spy(model, M, a, *rest):
        if np.ndim(M) == 2 and M.shape[1] == m.n_states:
            sizes.append(M.shape[0])
        return real(model, M, a, *rest)

    monkeypatch.setattr(policy_module, spied, spy)
    got = [ev.value for ev in evaluate_batch(m, pis)]
    assert got == pytest.approx(want, abs=1e-10)
    if m.objective.terminal:
        # terminal blocks: EVAL_CHUNK_FLOATS // (Z·S) = 9 · per_group rows of the group's
        # 81 · per_group stage-2 histories, or // (Z + S) = 20 · per_group by the identity
        # (π and η only); one of the 4 joint actions has at least 21 · per_group of them
        Z, S = m.n_joint_observations, m.n_states
        rows = per_group * per_policy // (Z * S if g == "1-max" else Z + S)
        assert sizes and max(sizes) == rows


def test_monte_carlo_agrees_with_exact_value_at_1e_minus_4():
    rng = np.random.default_rng(6)
    m = random_model(rng, n_states=3, alpha=1.0, objective="each_step_and_final")
    pi = random_policy(m, 3, rng)
    exact = evaluate(m, pi)
    returns = simulate(m, pi, episodes=4000, seed=11)
    se = returns.std(ddof=1) / math.sqrt(len(returns))
    z_crit = 3.8906  # two-sided normal quantile for significance 1e-4
    assert abs(returns.mean() - exact) < z_crit * se, (returns.mean(), exact, se)
    # and the test has power: a clearly different value is rejected
    assert abs(returns.mean() - (exact + 10 * se)) > z_crit * se


def test_json_round_trip_and_strict_decoder():
    rng = np.random.default_rng(7)
    m = random_model(rng, n_obs=3)
    pi = random_policy(m, 3, rng)
    back = JointPolicy.from_json(pi.to_json(m))
    assert back == pi and evaluate(m, back) == evaluate(m, pi)
    d = pi.to_dict()
    for field, value, msg in [
        ("schema_version", 99, "schema_version"),
        ("schema", "other", "schema"),
        ("agents", [], "agents"),
        ("horizon", 7, "horizon"),
    ]:
        bad = dict(d, **{field: value})
        with pytest.raises(PolicyError, match=msg):
            JointPolicy.from_dict(bad)
    with pytest.raises(PolicyError, match="not JSON"):
        JointPolicy.from_json("{oops", "p.json")
    bad_rules = dict(d, agents=[{"n_observations": 3, "rules": [[0], [0, 1]]}] * 2, horizon=2)
    with pytest.raises(PolicyError, match="stage 1 has 2 entries"):
        JointPolicy.from_dict(bad_rules)


def test_policy_lookup_render_and_fit_checks():
    rng = np.random.default_rng(8)
    m = random_model(rng)
    pi = constant_policy(m, 2, (1, 0))
    assert pi.actions([[1], [0]]) == (1, 0)
    text = pi.render(m)
    assert "agent 1:" in text and "t=1 (z1) -> a1" in text
    with pytest.raises(PolicyError):
        pi.actions([[0, 0], [0, 0]])
    m3 = random_model(rng, n_actions=3)
    bad = JointPolicy(tuple(LocalPolicy((np.array([2]),), 2) for _ in range(2)))
    bad.check_fits(m3)
    with pytest.raises(PolicyError, match="action out of range"):
        bad.check_fits(m)

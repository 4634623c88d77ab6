"""The class-reveal bound (planners/reveal_bound.py): admissible against brute force, MAA*'s
optima and the exact centralized (MPOMDP) value, on random factored and joint models and on
the MAV domain."""

from __future__ import annotations

import numpy as np
import pytest

from rhodec_mav.planners import BruteForce, solve
from rhodec_mav.planners.bounds import make_bound
from rhodec_mav.planners.closed_bounds import mutual_information_bound, root_backup_bound
from rhodec_mav.planners.jesp import certified_bound
from rhodec_mav.planners.reveal_bound import (
    chebyshev_grid,
    class_information_floor,
    class_reveal_bound,
    default_pairs,
    last_stage_best,
    pair_divergences,
    reveal_bound_in_time,
    state_information_floor,
)
from tests.test_factored import joint_twin, random_factored


def _mpomdp(model, h: int) -> float:
    return float(make_bound("mpomdp", model).value(np.asarray(model.b0)[None], h)[0])


@pytest.mark.parametrize("seed", range(4))
def test_reveal_bound_is_above_the_centralized_value(seed: int) -> None:
    """Random factored models (4 states, members mixed by T), every objective: the bound is
    ≥ the exact MPOMDP value (it relaxes the MPOMDP) ≥ the decentralized optimum (brute
    force), for h = 1..3 (brute force to h2), on a random pairing too; the joint-O twin (one
    factor: one split, the exact information) is between them; nested grids (17 ⊂ 33)
    only tighten it."""
    rng = np.random.default_rng(40 + seed)
    objective = ("final", "each_step_and_final", "paper", "final")[seed]
    m = random_factored(rng, n_agents=2, n_states=4, n_obs=(2, 3), alpha=1.0 + seed % 2,
                        objective=objective)
    perm = rng.permutation(4).reshape(2, 2)
    for h in (1, 2, 3):
        central = _mpomdp(m, h)
        coarse = class_reveal_bound(m, m.b0, h, grid_points=17)
        fine = class_reveal_bound(m, m.b0, h, grid_points=33)
        assert coarse is not None and fine is not None
        assert central <= fine + 1e-9 <= coarse + 2e-9
        other = class_reveal_bound(m, m.b0, h, pairs=perm, grid_points=17)
        assert other is not None and central <= other + 1e-9
        twin = class_reveal_bound(joint_twin(m), m.b0, h, grid_points=17)
        assert twin is not None and central <= twin + 1e-9 <= coarse + 2e-9
        if h <= 2:
            assert solve(BruteForce(), m, h).value <= central + 1e-9


def test_information_floors_are_below_the_exact_expected_entropy() -> None:
    """E_z H(S'|z) ≥ state floor and E_z H(C|z, M) ≥ class floor, exactly enumerated, at
    random predictions of a random factored model with 3 agents."""
    from rhodec_mav.factored import joint_from_factors

    rng = np.random.default_rng(7)
    m = random_factored(rng, n_agents=3, n_states=6, n_obs=(2, 3, 2), objective="final")
    fac = list(m.O_factors)
    pairs = default_pairs(m)
    O = joint_from_factors(fac)  # [A, S', Z]
    P = rng.dirichlet(np.full(6, 0.4), size=(m.n_joint_actions, 5))  # [A, K, S']
    J = P[..., None] * O[:, None]  # [A, K, S', Z]
    eta = J.sum(2)
    post = J / eta[:, :, None]
    exact = (eta * m.uncertainty(np.moveaxis(post, 2, -1))).sum(-1)
    DS = pair_divergences(fac, np.arange(6)[:, None])[:, 0]
    assert np.all(state_information_floor(m, P, fac, DS) <= exact + 1e-12)
    exact_c = 0.0
    for k in (0, 1):
        Jm = J[:, :, pairs[:, k]]  # [A, K, C, Z]
        em = Jm.sum(2)
        exact_c = exact_c + (em * m.uncertainty(np.moveaxis(Jm / em[:, :, None], 2, -1))).sum(-1)
    D = pair_divergences(fac, pairs)
    assert np.all(class_information_floor(m, P, pairs, fac, D) <= exact_c + 1e-12)


def test_reveal_bound_on_the_mav_domain() -> None:
    """2 MAVs (paper and final) against the optima (brute force h2, MAA* h3), 4 MAVs paper h3
    (MAA*'s −5.981658624); exact at h1 (4 MAVs final); certified_bound never above it or
    the other closed forms; a past deadline gives None."""
    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions

    m = mav_tracking_model(objective="final")
    for h, opt in ((2, solve(BruteForce(), m, 2).value), (3, -1.957951094)):
        rv = class_reveal_bound(m, m.b0, h, grid_points=33)
        assert rv is not None and opt <= _mpomdp(m, h) + 1e-9 <= rv + 2e-9
        cb = certified_bound(m, h, m.b0)[0]  # the smallest of all, never above the others
        assert opt <= cb + 1e-9 and cb <= min(rv, mutual_information_bound(m, m.b0, h),
                                             root_backup_bound(m, m.b0, h)) + 1e-12
    p = mav_tracking_model(objective="paper")
    assert -7.159870519 <= class_reveal_bound(p, p.b0, 3, grid_points=33)
    m4 = mav_tracking_model(mav_positions=spread_positions(4, 4), objective="paper")
    rv4 = class_reveal_bound(m4, m4.b0, 3, grid_points=33)
    assert rv4 is not None and -5.981658624 <= rv4
    # h = 1, final: nothing is announced and the group holds every agent (4^4 ≤ 4096 joint
    # observations): the bound is the exact centralized value
    f4 = mav_tracking_model(mav_positions=spread_positions(4, 4), objective="final")
    assert class_reveal_bound(f4, f4.b0, 1, grid_points=9) == pytest.approx(
        _mpomdp(f4, 1), abs=1e-9)
    got = reveal_bound_in_time(m4, m4.b0, 3)
    assert got is not None and certified_bound(m4, 3, m4.b0)[0] <= got[0] + 1e-12
    assert reveal_bound_in_time(m4, m4.b0, 3, stop_at=0.0) is None


def _every_pair(m, q, announced, P, pairs, fac, D, DS, group) -> np.ndarray:
    """The last stage's max over actions with every pair's group terms computed."""
    fc = class_information_floor(m, P, pairs, fac, D, group).T
    fs = state_information_floor(m, P, fac, DS, group).T
    return (q + m.discount * np.minimum(announced - m.alpha * fc, -m.alpha * fs)).max(1)


@pytest.mark.parametrize("case", ["random", "mav"])
def test_the_last_stage_computes_group_terms_only_where_they_can_win(case, monkeypatch) -> None:
    """last_stage_best equals the max over every (belief, action) pair computed with its
    group terms, on a random 3-agent factored model (27 joint actions) and on 6 MAVs on 4
    locations (64), while computing the group terms of fewer pairs than there are."""
    import rhodec_mav.planners.reveal_bound as rb

    rng = np.random.default_rng(5)
    if case == "random":
        m = random_factored(rng, n_agents=3, n_states=6, n_actions=3, n_obs=(3, 2, 3),
                            objective="final", alpha=1.5)
        group = 12
    else:
        from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions

        m = mav_tracking_model(mav_positions=spread_positions(6, 4), objective="final")
        group = 512
    fac, pairs = list(m.O_factors), default_pairs(m)
    B = rng.dirichlet(np.full(m.n_states, 0.3), size=40)  # [N, S]
    P = np.einsum("ns,ast->ant", B, np.asarray(m.T))  # [A, N, S']
    q = np.array(m.stage_reward(B, belief_term=False, normalised=True))  # [N, A]
    announced = -rng.random(q.shape) * 2.0
    D = pair_divergences(fac, pairs)
    DS = pair_divergences(fac, np.arange(m.n_states)[:, None])[:, 0]
    full = _every_pair(m, q, announced, P, pairs, fac, D, DS, group)
    cheap = _every_pair(m, q, announced, P, pairs, fac, D, DS, 0)
    assert np.all(full <= cheap + 1e-12) and np.any(full < cheap - 1e-6)  # groups matter
    computed = []
    original = rb.class_information_floor

    def counting(model, Pa, *args, **kwargs):
        if args[3] != 0:  # a call with group terms: its pairs
            computed.append(Pa.shape[0] * Pa.shape[1])
        return original(model, Pa, *args, **kwargs)

    monkeypatch.setattr(rb, "class_information_floor", counting)
    got = last_stage_best(m, q, m.discount, announced, P, pairs, fac, D, DS, group, group)
    assert got == pytest.approx(full, abs=1e-9)
    assert 0 < sum(computed) < q.size
    # anytime: a refinement stopped at once keeps the values without group terms
    computed.clear()
    early = last_stage_best(m, q, m.discount, announced, P, pairs, fac, D, DS, group, group,
                            refine_until=0.0)
    assert computed == [] and np.array_equal(early, cheap)


def test_a_stopped_refinement_gives_a_looser_admissible_bound() -> None:
    """class_reveal_bound with its last stage's refinement stopped at once equals the bound
    without group terms: above the full one, which is above the exact MPOMDP value (4 MAVs on
    4 locations, final, h2: its 4^4 joint observations fit one group)."""
    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions

    m = mav_tracking_model(mav_positions=spread_positions(4, 4), objective="final")
    full = class_reveal_bound(m, m.b0, 2, grid_points=9)
    stopped = class_reveal_bound(m, m.b0, 2, grid_points=9, refine_until=0.0)
    plain = class_reveal_bound(m, m.b0, 2, grid_points=9, group_observations=0,
                               class_group_observations=0)
    assert full is not None and stopped is not None
    assert stopped == pytest.approx(plain, abs=1e-12)
    assert _mpomdp(m, 2) <= full + 1e-9 < stopped - 1e-6


def test_chebyshev_grids_are_nested() -> None:
    g17, g33 = chebyshev_grid(17), chebyshev_grid(33)
    assert g17[0] == 0.0 and g33[-1] == 1.0
    np.testing.assert_allclose(g33[::2], g17, atol=1e-15)


def test_group_information_bounds_the_exact_information() -> None:
    """I(C; Z) ≤ group_information, equal when the group holds every agent; priors 1e-14
    apart sharing one group term (``digits``) stay above it by their margin."""
    from rhodec_mav.factored import joint_from_factors
    from rhodec_mav.planners.reveal_bound import group_information

    rng = np.random.default_rng(11)
    A, C = 2, 4
    factors = [rng.dirichlet(np.ones(z), size=(A, C)) for z in (2, 3, 2)]
    p = rng.dirichlet(np.ones(C), size=(A, 3))
    p = np.concatenate([p, np.abs(p + rng.normal(scale=1e-14, size=p.shape))], axis=1)
    p /= p.sum(-1, keepdims=True)

    def info(fs: list[np.ndarray]) -> np.ndarray:
        F = joint_from_factors(fs)  # [A, C, Z]
        Zm = np.matmul(p, F)
        hz = -(Zm * np.log(Zm)).sum(-1)
        return hz - np.matmul(p, (-(F * np.log(F)).sum(-1))[:, :, None])[..., 0]

    per_agent = np.stack([info([F]) for F in factors], axis=-1)
    exact = info(factors)
    full = group_information(p, factors, per_agent, max_observations=12)
    pairwise = group_information(p, factors, per_agent, max_observations=6)
    assert full is not None and pairwise is not None
    assert np.all(exact <= full + 1e-12) and np.all(full <= exact + 1e-9)
    assert np.all(exact <= pairwise + 1e-12) and np.all(pairwise <= per_agent.sum(-1) + 1e-12)
    shared = group_information(p, factors, per_agent, max_observations=12, digits=12)
    assert shared is not None and np.all(exact <= shared) and np.all(shared <= exact + 1e-9)


def test_the_deadline_reaches_the_last_stages_group_terms(monkeypatch) -> None:
    """The group terms (most of the bound's time at 8 MAVs) look at the clock once per joint
    action: a check that raises stops ``group_information`` there. In ``class_reveal_bound``
    the last stage's refinement looks at its own instant (``refine_until``, before
    ``stop_at``): a clock that passes both once the group terms start stops the refinement in
    its first piece; at h = 2 the next stage then ends the bound with DeadlineReached, at
    h = 1 (nothing after it) the bound is returned, looser: the one without group terms."""
    from types import SimpleNamespace

    from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions
    from rhodec_mav.planners import reveal_bound as rb
    from rhodec_mav.planners.errors import DeadlineReached

    rng = np.random.default_rng(3)
    A, C = 3, 4
    factors = [rng.dirichlet(np.ones(z), size=(A, C)) for z in (2, 3, 2)]
    p = rng.dirichlet(np.ones(C), size=(A, 2))
    calls: list[int] = []

    def check() -> None:
        calls.append(1)
        if len(calls) == 2:
            raise DeadlineReached

    with pytest.raises(DeadlineReached):
        rb.group_information(p, factors, np.zeros((A, 2, 3)), max_observations=12, check=check)
    assert len(calls) == 2  # stopped at the second joint action, not after all three

    f4 = mav_tracking_model(mav_positions=spread_positions(4, 4), objective="final")
    late = {"now": False}
    real = rb.group_information

    pieces: list[int] = []

    def spy(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        assert kwargs.get("check") is not None
        late["now"] = True  # the clock passes the deadline from here on
        pieces.append(1)
        return real(*args, **kwargs)

    plain = rb.class_reveal_bound(f4, f4.b0, 1, grid_points=9, group_observations=0,
                                  class_group_observations=0)
    full = rb.class_reveal_bound(f4, f4.b0, 1, grid_points=9)
    monkeypatch.setattr(rb, "group_information", spy)
    monkeypatch.setattr(rb, "time", SimpleNamespace(
        perf_counter=lambda: 1e9 if late["now"] else 0.0))
    with pytest.raises(DeadlineReached):
        rb.class_reveal_bound(f4, f4.b0, 2, grid_points=9, stop_at=1.0)
    assert pieces == [1]  # stopped in the first piece's first joint action
    late["now"], pieces[:] = False, []
    late_h1 = rb.class_reveal_bound(f4, f4.b0, 1, grid_points=9, stop_at=1.0)
    assert pieces == [1] and late_h1 == pytest.approx(plain, abs=1e-12)
    assert full is not None and full < late_h1 - 1e-6
    monkeypatch.undo()
    assert rb.class_reveal_bound(f4, f4.b0, 2, grid_points=9, stop_at=None) is not None

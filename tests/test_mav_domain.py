import numpy as np
import pytest

from rhodec_mav.domains.mav_tracking import (
    MAVTrackingParams,
    mav_tracking_model,
    sensor_distribution,
    spread_positions,
    transition_matrix,
)
from rhodec_mav.model import ModelError
from rhodec_mav.planners import MAAStar, solve
from rhodec_mav.planners.baselines import (
    HEURISTIC_POLICIES,
    heuristic_actions,
    heuristic_policy,
    random_policy_value,
)
from rhodec_mav.policy import JointPolicy, LocalPolicy, evaluate, simulate

# design.md §3: optimal values from a uniform b0 under the `paper` objective
DESIGN_VALUES = {
    ("ring", 1): -3.000000,
    ("ring", 2): -5.267424,
    ("ring", 3): -7.159871,
    ("line", 1): -3.000000,
    ("line", 2): -5.267424,
    ("line", 3): -7.087850,
}


@pytest.mark.parametrize("heuristic", ["mpomdp", "mdp"])
@pytest.mark.parametrize("topology, horizon", sorted(DESIGN_VALUES))
def test_design_values(topology, horizon, heuristic):
    m = mav_tracking_model(topology=topology)
    sol = solve(MAAStar(heuristic), m, horizon)
    assert sol.value == pytest.approx(DESIGN_VALUES[topology, horizon], abs=1e-6)
    assert evaluate(m, sol.policy) == pytest.approx(sol.value, abs=1e-12)
    assert sol.optimal and sol.objective == "paper"


def test_tensors_follow_the_paper():
    m = mav_tracking_model()
    assert (m.n_states, m.n_actions, m.n_observations) == (8, (2, 2), (4, 4))
    # ring: l1 and l4 neighbours; neutral stays 0.85, hostile 0.6
    M = transition_matrix(4, 0.85, "ring")
    assert M[0, 0] == 0.85 and M[0, 3] == pytest.approx(0.075) and M[0, 1] == pytest.approx(0.075)
    L = transition_matrix(4, 0.6, "line")
    assert L[0, 0] == pytest.approx(0.8) and L[0, 3] == 0.0
    assert np.allclose(m.T[0, 4:, 4:], transition_matrix(4, 0.6, "ring")) and np.all(
        m.T[0, :4, 4:] == 0
    )
    # camera of MAV 1 on a neutral target at l1: sigma 0.3 at distance 0
    O = m.O.reshape(4, 8, 4, 4)
    assert np.allclose(O[0, 0].sum(axis=1), sensor_distribution(4, 0, 0.3))
    # MAV 2's radar (hostile, l2: distance 2) alone vs with interference
    sig = 0.45 * 2 ** (2 / 1.0)
    assert np.allclose(O[1, 5].sum(axis=0), sensor_distribution(4, 1, sig))
    sig_i = 1.2 * 2 ** (2 / 1.5)
    assert np.allclose(O[3, 5].sum(axis=0), sensor_distribution(4, 1, sig_i))
    # observations independent given s' and a
    assert np.allclose(O[3, 5], np.outer(O[3, 5].sum(axis=1), O[3, 5].sum(axis=0)))
    # rewards: radar -0.1 each; hostile at distance 0 -1, distance 1 -0.1
    assert m.R[0, 2] == pytest.approx(-0.1)  # neutral l1, MAV1 radar
    assert m.R[4, 2] == pytest.approx(-1.1)  # hostile l1, MAV1 radar (distance 0)
    assert m.R[5, 2] == pytest.approx(-0.2)  # hostile l2, MAV1 radar (distance 1)
    assert m.R[4, 3] == pytest.approx(-1.2)  # both radar, hostile l1 (MAV 2 at distance 3)


def test_parameters_are_configurable_and_checked():
    m = mav_tracking_model(n_locations=5, mav_positions=(0, 2, 4), alpha=0.5, uncertainty="1-max")
    assert m.n_agents == 3 and m.n_states == 10 and m.alpha == 0.5 and m.uncertainty.name == "1-max"
    assert spread_positions(4) == (0.0, 1.0, 2.0, 3.0)
    assert spread_positions(3) == (0.0, 2.0, 3.0)
    with pytest.raises(ModelError, match=r"mav_positions\[1\] = 1.5: expected the index"):
        mav_tracking_model(mav_positions=(0, 1.5))
    with pytest.raises(ModelError, match="topology"):
        mav_tracking_model(topology="torus")
    with pytest.raises(ModelError, match="domain.p_sty: unknown parameter"):
        MAVTrackingParams.from_mapping({"p_sty": [0.8, 0.6]})
    with pytest.raises(ModelError, match="domain.radar_cost: expected a number"):
        MAVTrackingParams.from_mapping({"radar_cost": "cheap"})


def test_heuristic_policies_and_random():
    m = mav_tracking_model()
    assert heuristic_actions(m, "cameras_only", 5) == (0, 0)
    assert heuristic_actions(m, "fixed_roles_cr", 1) == (0, 1)
    assert heuristic_actions(m, "fixed_roles_rc", 0) == (1, 0)
    assert [heuristic_actions(m, "turn_taking_cr", t) for t in range(3)] == [(0, 1), (1, 0), (0, 1)]
    assert heuristic_actions(m, "turn_taking_rc", 0) == (1, 0)
    opt = solve(MAAStar(), m, 3).value
    for name in HEURISTIC_POLICIES:
        assert evaluate(m, heuristic_policy(m, name, 3)) <= opt + 1e-12
    # random: the exact value equals the mean over uniformly random deterministic trees
    rng = np.random.default_rng(0)
    vals = [
        evaluate(
            m,
            JointPolicy(
                tuple(
                    LocalPolicy(tuple(rng.integers(0, 2, size=4**t) for t in range(2)), 4)
                    for _ in range(2)
                )
            ),
        )
        for _ in range(3000)
    ]
    se = np.std(vals) / np.sqrt(len(vals))
    assert abs(np.mean(vals) - random_policy_value(m, 2)) < 4 * se
    assert random_policy_value(m, 3) < opt


def test_optimal_policy_simulates_to_its_value():
    m = mav_tracking_model()
    sol = solve(MAAStar(), m, 3)
    r = simulate(m, sol.policy, 3000, seed=1)
    assert abs(r.mean() - sol.value) < 3.89 * r.std(ddof=1) / np.sqrt(len(r))

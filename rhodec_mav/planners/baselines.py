"""Baseline policies: the paper's five heuristic policies (Section V-B) and random.

For a model whose agents have actions named ``camera`` and ``radar`` (the MAV domain):

* ``cameras_only``:   every MAV uses its camera at every step;
* ``fixed_roles_cr``: MAV 1 camera / MAV 2 radar at every step (n MAVs: odd-numbered MAVs
  camera, even-numbered radar); ``fixed_roles_rc`` the reverse;
* ``turn_taking_cr``: MAV 1 camera / MAV 2 radar at step 0, swapped every step;
  ``turn_taking_rc`` the reverse.

``start_step`` shifts the turn-taking phase, so a heuristic applied from absolute step k of a
mission continues its pattern. ``random_policy_value`` is the exact value of choosing a uniformly
random action per agent per step, by the recursion over the joint belief tree

    W_0(b) = −α[terminal] g(b),
    W_k(b) = (1/|A|) Σ_a [ Σ_s R(s,a) b(s) − α[per-step] g(b) + γ Σ_z η(z|b,a) W_{k−1}(τ(b,a,z)) ].
"""

from __future__ import annotations

import numpy as np

from rhodec_mav.belief import predict_all
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.base import PlannerError
from rhodec_mav.policy import JointPolicy, open_loop_policy

HEURISTIC_POLICIES = (
    "cameras_only",
    "fixed_roles_cr",
    "fixed_roles_rc",
    "turn_taking_cr",
    "turn_taking_rc",
)
#: Pairs reported together in the paper's Table II.
POOLED = {
    "fixed_roles": ("fixed_roles_cr", "fixed_roles_rc"),
    "turn_taking": ("turn_taking_cr", "turn_taking_rc"),
}


def _action(model: RhoDecPOMDP, agent: int, name: str) -> int:
    names = model.action_names[agent] if model.action_names else ()
    if name not in names:
        raise PlannerError(
            f"heuristic policies need agent {agent + 1} to have an action named {name!r} "
            f"(it has: {', '.join(names)})"
        )
    return names.index(name)


def heuristic_actions(model: RhoDecPOMDP, name: str, step: int) -> tuple[int, ...]:
    """The individual actions of heuristic ``name`` at absolute step ``step``."""
    n = model.n_agents
    cam = [_action(model, i, "camera") for i in range(n)]
    rad = [_action(model, i, "radar") for i in range(n)]
    if name == "cameras_only":
        return tuple(cam)
    if name in ("fixed_roles_cr", "fixed_roles_rc", "turn_taking_cr", "turn_taking_rc"):
        first_camera = name.endswith("_cr")
        if name.startswith("turn_taking") and step % 2 == 1:
            first_camera = not first_camera
        return tuple(cam[i] if ((i % 2 == 0) == first_camera) else rad[i] for i in range(n))
    raise PlannerError(
        f"unknown heuristic policy {name!r} (known: {', '.join(HEURISTIC_POLICIES)})"
    )


def heuristic_policy(
    model: RhoDecPOMDP, name: str, horizon: int, start_step: int = 0
) -> JointPolicy:
    """Heuristic ``name`` as a joint policy of ``horizon`` stages (open loop)."""
    return open_loop_policy(
        model, [heuristic_actions(model, name, start_step + t) for t in range(horizon)]
    )


def random_policy_value(model: RhoDecPOMDP, horizon: int, b0: np.ndarray | None = None) -> float:
    """Exact value of uniformly random actions (module docstring recursion)."""
    b = np.atleast_2d(model.b0 if b0 is None else np.asarray(b0, dtype=float))
    return float(_random_value(model, b, horizon)[0])


def _random_value(model: RhoDecPOMDP, B: np.ndarray, k: int) -> np.ndarray:
    term = bool(model.alpha) and model.objective.terminal
    if k == 0:
        return -model.belief_cost(B, normalised=True) if term else np.zeros(B.shape[0])
    q = model.stage_reward(B, normalised=True).mean(axis=1)  # E_a ρ(b, a), a uniform
    if k > 1 or term:
        J = predict_all(model, B)  # [N, A, Z, S]
        eta = J.sum(axis=-1)
        ok = eta > 0
        vals = np.zeros_like(eta)
        vals[ok] = eta[ok] * _random_value(model, J[ok] / eta[ok][:, None], k - 1)
        q = q + model.discount * vals.sum(axis=-1).mean(axis=1)
    return q

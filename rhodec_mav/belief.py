"""Exact Bayesian filtering of joint beliefs (the paper's Eq. 2), batched over many beliefs.

τ(b, a, z)(s') = O[a, s', z] Σ_s T[a, s, s'] b(s) / η(z | b, a)
η(z | b, a)    = Σ_{s'} O[a, s', z] Σ_s T[a, s, s'] b(s)

A history of probability zero (η = 0) has no posterior: :func:`update` reports it instead of
dividing by zero.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rhodec_mav.model import RhoDecPOMDP


class ZeroProbabilityHistory(ValueError):
    """An observation of probability zero was conditioned on."""


def predict_joint(
    model: RhoDecPOMDP, beliefs: np.ndarray, joint_action: int | np.ndarray
) -> np.ndarray:
    """Unnormalised successor mass P(z, s' | b, a).

    ``beliefs[..., s]`` with ``joint_action`` an int or an int array of shape
    ``beliefs.shape[:-1]``.
    Returns ``J[..., z, s']``; ``J.sum(-1)`` is η(z | b, a) and ``J / η`` is τ(b, a, z).
    """
    beliefs = np.asarray(beliefs, dtype=float)
    TO = model.TO  # [a, s, z, s']
    if np.ndim(joint_action) == 0:
        return np.einsum("...s,szt->...zt", beliefs, TO[int(joint_action)])
    return np.einsum("...s,...szt->...zt", beliefs, TO[np.asarray(joint_action)])


def predict_all(model: RhoDecPOMDP, beliefs: np.ndarray) -> np.ndarray:
    """P(z, s' | b, a) for every joint action: ``beliefs[n, s]`` → ``J[n, a, z, s']``."""
    beliefs = np.atleast_2d(np.asarray(beliefs, dtype=float))
    A, S, Z = model.n_joint_actions, model.n_states, model.n_joint_observations
    flat = model.TO.transpose(1, 0, 2, 3).reshape(S, A * Z * S)
    return (beliefs @ flat).reshape(beliefs.shape[0], A, Z, S)


def observation_probability(
    model: RhoDecPOMDP, beliefs: np.ndarray, joint_action: int | np.ndarray
) -> np.ndarray:
    """η(z | b, a) for beliefs ``B[..., s]``: returns ``eta[..., z]``."""
    return predict_joint(model, beliefs, joint_action).sum(axis=-1)


def normalise(joint: np.ndarray, tiny: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Split unnormalised mass ``J[..., s]`` into (posterior[..., s], mass[...]).

    Rows with mass ≤ ``tiny`` get an all-zero posterior (there is no posterior to report).
    """
    mass = joint.sum(axis=-1)
    ok = mass > tiny
    safe = np.where(ok, mass, 1.0)
    post = np.where(ok[..., None], joint / safe[..., None], 0.0)
    return post, mass


def update(
    model: RhoDecPOMDP,
    beliefs: np.ndarray,
    joint_action: int | np.ndarray,
    joint_observation: int | np.ndarray,
    *,
    strict: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """τ(b, a, z) for a batch: returns (posteriors[..., s'], eta[...]).

    With ``strict`` (default) an observation of probability zero raises
    :class:`ZeroProbabilityHistory`; otherwise its posterior row is all zeros and ``eta`` is 0.
    """
    J = predict_joint(model, beliefs, joint_action)  # [..., z, s']
    z = np.asarray(joint_observation)
    if z.ndim == 0:
        Jz = J[..., int(z), :]
    else:
        Jz = np.take_along_axis(J, z[..., None, None], axis=-2)[..., 0, :]
    post, eta = normalise(Jz)
    if strict and np.any(eta <= 0.0):
        raise ZeroProbabilityHistory(
            "observation has probability zero under the belief and action given; "
            "the history is impossible under the model"
        )
    return post, eta


def filter_history(
    model: RhoDecPOMDP,
    b0: np.ndarray,
    joint_actions: Sequence[int],
    joint_observations: Sequence[int],
) -> tuple[np.ndarray, float]:
    """τ(θ_t, b0) for one joint history (a_0, z_1, …, a_{t−1}, z_t) (the paper's Eq. 3).

    Returns (b_t[s], P(z_1..z_t | b0, a_0..a_{t−1})). Raises :class:`ZeroProbabilityHistory` if the
    history is impossible.
    """
    if len(joint_actions) != len(joint_observations):
        raise ValueError("a history needs one observation per action")
    b = np.asarray(b0, dtype=float)
    prob = 1.0
    for t, (a, z) in enumerate(zip(joint_actions, joint_observations, strict=True)):
        try:
            b, eta = update(model, b, int(a), int(z))
        except ZeroProbabilityHistory:
            raise ZeroProbabilityHistory(
                f"joint history has probability zero at step {t + 1} "
                f"(joint action {a}, joint observation {z})"
            ) from None
        prob *= float(eta)
    return b, prob

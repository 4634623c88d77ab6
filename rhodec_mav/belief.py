"""Exact Bayesian filtering of joint beliefs (the paper's Eq. 2), batched over many beliefs.

τ(b, a, z)(s') = O[a, s', z] Σ_s T[a, s, s'] b(s) / η(z | b, a)
η(z | b, a)    = Σ_{s'} O[a, s', z] Σ_s T[a, s, s'] b(s)

A history of probability zero (η = 0) has no posterior: :func:`update` reports it instead of
dividing by zero.

A factored model (``model.factored``: O[a, s', z] = Π_i O_i[a, s', z_i]) is filtered from
its factors: P(s' | b, a) = Σ_s b(s) T[a, s, s'] first, then J[z, s'] = P(s') Π_i O_i[a, s', z_i]
(:func:`rhodec_mav.factored.expand_observations`) — neither the joint O nor the kernel
TO[a, s, z, s'] is built, and the |S|-fold contraction runs over |S'| columns, not |Z|·|S'|.
A joint model is filtered with the kernel TO exactly as before. The batched predictions
(:func:`predict_joint`, :func:`predict_all`, :func:`successor_mass`) of a *small* factored
model use the kernel too (``model.joint_kernel_pays``: at most 2^20 entries, dense T): one
matrix product with it is 1.7–3.5× faster there than the factored outer products.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rhodec_mav.factored import expand_observations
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
    if not model.joint_kernel_pays:
        if np.ndim(joint_action) == 0:
            a = int(joint_action)
            P = model.transition_left(beliefs, a)  # [..., s']
            return expand_observations(P, [F[a] for F in model.factors_zt])
        acts = np.asarray(joint_action)
        P = model.transition_left(beliefs, acts)
        return expand_observations(P, [F[acts] for F in model.factors_zt])
    TO = model.TO  # [a, s, z, s']
    if np.ndim(joint_action) == 0:
        return np.einsum("...s,szt->...zt", beliefs, TO[int(joint_action)])
    return np.einsum("...s,...szt->...zt", beliefs, TO[np.asarray(joint_action)])


def predict_all(model: RhoDecPOMDP, beliefs: np.ndarray) -> np.ndarray:
    """P(z, s' | b, a) for every joint action: ``beliefs[n, s]`` → ``J[n, a, z, s']``."""
    beliefs = np.atleast_2d(np.asarray(beliefs, dtype=float))
    A, S, Z = model.n_joint_actions, model.n_states, model.n_joint_observations
    if not model.joint_kernel_pays:
        P = model.transition_left(beliefs)  # [n, a, s']
        return expand_observations(P, model.factors_zt)
    flat = model.TO.transpose(1, 0, 2, 3).reshape(S, A * Z * S)
    return (beliefs @ flat).reshape(beliefs.shape[0], A, Z, S)


def successor_mass(model: RhoDecPOMDP, masses: np.ndarray, joint_action: int) -> np.ndarray:
    """P(θz, s') rows for masses ``M[..., s]`` under one joint action: ``[..., Z·S']``.

    Row-wise J[z, s'] = Σ_s M[s] T[a, s, s'] O[a, s', z], flattened (z major, s' minor),
    the layout of ``M @ TO[a].reshape(S, Z·S)`` (which a joint model still uses).
    """
    a = int(joint_action)
    if not model.joint_kernel_pays:
        P = model.transition_left(masses, a)
        J = expand_observations(P, [F[a] for F in model.factors_zt])
        return J.reshape(*J.shape[:-2], -1)
    S, Z = model.n_states, model.n_joint_observations
    return masses @ model.TO[a].reshape(S, Z * S)


def observation_table(model: RhoDecPOMDP, joint_action: int) -> np.ndarray:
    """O_a[s', z] of one joint action (from the factors of a factored model; |S|·|Z|)."""
    a = int(joint_action)
    if model.factored:
        ones = np.ones(model.n_states)
        return expand_observations(ones, [F[a] for F in model.factors_zt]).T.copy()
    return np.asarray(model.O[a], dtype=float)


def successor_entropy(
    model: RhoDecPOMDP,
    masses: np.ndarray,
    joint_action: int,
    table: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Σ_z η_z H(J_z / η_z) in nats of each mass row's successors, without forming them.

    For a row m[s] and joint action a, π = m·T[a] (the prediction, [S']) and the successor
    for joint observation z is J_z = π ⊙ O_a[:, z], with η_z = π·O_a[:, z]. So

        Σ_z η_z H(J_z/η_z) = Σ_z η_z ln η_z − Σ_{z,s'} J ln J
                           = Σ_z η_z ln η_z − (π ln π)·o_a − π·c_a,

    o_a[s'] = Σ_z O_a[s', z] (1 up to rounding) and c_a[s'] = Σ_z O_a ln O_a: one [S', Z]
    product and |S| + |Z| logarithms a row instead of the |Z|·|S| of J (0 ln 0 = 0).

    Parameters
    ----------
    model, masses, joint_action:
        The problem, mass rows ``masses[r, s]`` and one joint action a; returns ``[r]``.
    table:
        (O_a, c_a, o_a) of :func:`successor_entropy_table` when the caller has it.
    """
    from rhodec_mav.uncertainty import xlogx

    a = int(joint_action)
    O_a, c_a, o_a = successor_entropy_table(model, a) if table is None else table  # noqa: N806
    pi = model.transition_left(np.asarray(masses, dtype=float), a)  # [r, S']
    return xlogx(pi @ O_a).sum(axis=1) - xlogx(pi) @ o_a - pi @ c_a


def successor_entropy_table(
    model: RhoDecPOMDP, joint_action: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(O_a[s', z], c_a[s'] = Σ_z O_a ln O_a, o_a[s'] = Σ_z O_a) for
    :func:`successor_entropy`."""
    from rhodec_mav.uncertainty import xlogx

    O_a = observation_table(model, joint_action)  # noqa: N806
    return O_a, xlogx(O_a).sum(axis=1), O_a.sum(axis=1)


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
    z = np.asarray(joint_observation)
    if model.factored:
        Jz = _observed_mass(model, np.asarray(beliefs, dtype=float), joint_action, z)
    else:
        J = predict_joint(model, beliefs, joint_action)  # [..., z, s']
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


def _observed_mass(
    model: RhoDecPOMDP, beliefs: np.ndarray, joint_action: int | np.ndarray, z: np.ndarray
) -> np.ndarray:
    """P(z, s' | b, a) for the observed joint z only (factored model): [..., s']."""
    acts = np.asarray(joint_action)
    P = model.transition_left(beliefs, int(acts) if acts.ndim == 0 else acts)
    parts = np.unravel_index(z, model.n_observations)
    for F, zi in zip(model.O_factors or (), parts, strict=True):
        P = P * F[acts, :, zi]  # advanced indices first: [..., s']
    return P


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

"""Factored observation models: per-agent tensors O_i[a, s', z_i] (design.md §2).

When the agents' observations are conditionally independent given the next state and the
joint action,

    O[a, s', z] = Π_i O_i[a, s', z_i],      z = ravel(z_1, …, z_n) (last agent fastest),

the model stores the n factors (Σ_i |Z_i| entries per (a, s') instead of Π_i |Z_i|) and the
hot paths (belief update, bounds, Bayesian games, policy evaluation) multiply them in on the
fly. This module holds the array-level pieces (no model import, layer 0):

* :func:`factor_joint` — detect numerically whether a joint ``O[a, s', z]`` factors, and
  return its factors (the marginals) when Π_i O_i reproduces it to ``tol`` (1e-12) entry by
  entry;
* :func:`joint_from_factors` — the joint tensor of factors (left-to-right outer products,
  the order the MAV domain has always built its joint O with, so the bytes are the same);
* :func:`expand_observations` — P[..., a, s'] ⊗ factors → J[..., a, z, s'] without the
  joint O;
* :func:`likelihood` — O[a, s', z] for one joint observation, a vector over s'.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: Largest gap |O − Π_i O_i| accepted by :func:`factor_joint`.
FACTOR_TOLERANCE = 1e-12


def factor_joint(
    O: np.ndarray, n_observations: Sequence[int], tol: float = FACTOR_TOLERANCE  # noqa: E741
) -> tuple[np.ndarray, ...] | None:
    """The factors O_i[a, s', z_i] of a joint ``O[a, s', z]``, or None if it does not factor.

    Parameters
    ----------
    O
        ``O[a, s', z]`` with z the flat joint observation (last agent fastest).
    n_observations
        |Z_i| per agent; Π_i |Z_i| = O.shape[2].
    tol
        The product of the marginals must equal O to within ``tol`` in every entry.

    The candidate factors are the marginals O_i[a, s', z_i] = Σ_{z_{−i}} O[a, s', z]; if O
    factors at all, these are its factors (each row of O is a distribution). One agent: the
    joint tensor is its own factor.
    """
    sizes = tuple(int(z) for z in n_observations)
    A, S, Z = O.shape
    if math.prod(sizes) != Z:
        raise ValueError(f"O has {Z} joint observations, the agents {sizes}")
    full = O.reshape(A, S, *sizes)
    n = len(sizes)
    factors = []
    for i in range(n):
        axes = tuple(2 + j for j in range(n) if j != i)
        factors.append(full.sum(axis=axes) if axes else full.copy())
    prod = joint_from_factors(factors)
    if not np.all(np.abs(prod - O) <= tol):
        return None
    return tuple(np.ascontiguousarray(f) for f in factors)


def joint_from_factors(factors: Sequence[np.ndarray]) -> np.ndarray:
    """O[a, s', z] = Π_i O_i[a, s', z_i] from ``factors[i][a, s', z_i]``.

    The product is formed left to right, ((O_1 ⊗ O_2) ⊗ O_3) …, flattened last agent fastest.
    Accepts leading batch axes of any shape (``factors[i][..., z_i]``).
    """
    out = np.asarray(factors[0], dtype=float)
    for f in factors[1:]:
        out = (out[..., :, None] * np.asarray(f, dtype=float)[..., None, :]).reshape(
            *out.shape[:-1], -1
        )
    return out


def factors_t(factors: Sequence[np.ndarray]) -> tuple[np.ndarray, ...]:
    """The factors transposed to ``F_i[a, z_i, s']`` (contiguous), the layout
    :func:`expand_observations` multiplies with."""
    return tuple(np.ascontiguousarray(np.swapaxes(f, -1, -2)) for f in factors)


def expand_observations(P: np.ndarray, factors_zt: Sequence[np.ndarray]) -> np.ndarray:
    """J[..., z, s'] = P[..., s'] · Π_i O_i[a, s', z_i], never forming the joint O.

    Parameters
    ----------
    P
        Predicted masses ``P[..., s']`` whose leading axes end with what the factors'
        leading axes broadcast against (``[N, A, S']`` with factors ``[A, Z_i, S']``, or
        ``[N, S']`` with the factors of one action ``[Z_i, S']``).
    factors_zt
        ``F_i[..., z_i, s']`` (see :func:`factors_t`), broadcastable to P's leading axes.

    Returns ``J[..., Z, S']`` with Z the flat joint observation (last agent fastest):
    ``J.sum(-1)`` is η(z | b, a), ``J / η`` the posterior τ(b, a, z). Work and memory are
    those of J itself (no |S|-fold contraction as with the joint kernel T·O).
    """
    out = P[..., None, :]  # [..., 1, S']
    for F in factors_zt:
        # [..., Zprev, S'] x [..., Z_i, S'] -> [..., Zprev, Z_i, S']
        out = out[..., :, None, :] * F[..., None, :, :]
        out = out.reshape(*out.shape[:-3], -1, out.shape[-1])
    return out


def likelihood(factors: Sequence[np.ndarray], a: int, z: Sequence[int]) -> np.ndarray:
    """O[a, :, z] = Π_i O_i[a, :, z_i] for one joint action and individual observations."""
    out = np.array(factors[0][a, :, int(z[0])], dtype=float)
    for f, zi in zip(factors[1:], z[1:], strict=True):
        out = out * f[a, :, int(zi)]
    return out

"""Uncertainty functions g, the objective setting, and the model's error type (design.md §2).

ρ(b, a) = Σ_s R(s, a) b(s) − α g(b) with g: Δ(S) → R≥0 concave, evaluated row-wise on beliefs
``B[..., s]`` (last axis the state): Shannon entropy (bits by default), 1 − max_s b(s),
1 − Σ_s b(s)², or any user callable. :class:`Objective` says which g terms enter the value.
Re-exported by :mod:`rhodec_mav.model`, where the rest of the model lives.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np


class ModelError(ValueError):
    """A model tensor or parameter is invalid; the message names the tensor and the index."""


class Objective(StrEnum):
    """Which uncertainty terms enter the value (design.md §2)."""

    PAPER = "paper"
    FINAL = "final"
    EACH_STEP_AND_FINAL = "each_step_and_final"

    @property
    def per_step(self) -> bool:
        """True if −α g(b_t) is charged at every stage t < h."""
        return self is not Objective.FINAL

    @property
    def terminal(self) -> bool:
        """True if −α g(b_h) is charged after the last action."""
        return self is not Objective.PAPER

    @classmethod
    def parse(cls, value: str | Objective) -> Objective:
        if isinstance(value, Objective):
            return value
        try:
            return cls(value)
        except ValueError:
            allowed = ", ".join(o.value for o in cls)
            raise ModelError(f"objective {value!r} is not one of: {allowed}") from None


@dataclass(frozen=True)
class Uncertainty:
    """An uncertainty function g: Δ(S) → R≥0, concave, evaluated row-wise.

    ``fn(B)`` takes beliefs ``B[..., s]`` (last axis the state) and returns ``g[...]``.
    """

    name: str
    fn: Callable[[np.ndarray], np.ndarray] = field(compare=False)
    #: Optional fast G(J) = η·g(J/η) of unnormalised mass J (η = Σ_s J); see :meth:`mass_weighted`.
    mass_fn: Callable[[np.ndarray], np.ndarray] | None = field(default=None, compare=False)
    #: The log base when g is the Shannon entropy −Σ_s b(s) log_base b(s) (planners use its
    #: decomposition over state classes, :mod:`rhodec_mav.planners.structured`); else None.
    entropy_base: float | None = field(default=None, compare=False)

    def __call__(self, beliefs: np.ndarray) -> np.ndarray:
        return np.asarray(self.fn(np.asarray(beliefs, dtype=float)), dtype=float)

    def mass_weighted(self, mass: np.ndarray) -> np.ndarray:
        """G(J) = η g(J/η) for unnormalised mass ``J[..., s]`` (0 where η = 0).

        This is the expected-uncertainty term P(θ)·g(b_θ) computed without normalising.
        """
        mass = np.asarray(mass, dtype=float)
        if self.mass_fn is not None:
            return self.mass_fn(mass)
        eta = mass.sum(axis=-1)
        ok = eta > 0.0
        b = mass / np.where(ok, eta, 1.0)[..., None]
        return np.where(ok, eta * self(b), 0.0)


#: Smallest positive normal float: :func:`xlogx` evaluates x ln x as x·ln(max(x, TINY)).
TINY = float(np.finfo(float).tiny)


def xlogx(x: np.ndarray) -> np.ndarray:
    """x ln x elementwise for x ≥ 0, 0 at x = 0, as x·ln(max(x, TINY)): one pass, no mask
    (off by < 10⁻³⁰⁵ for a subnormal x). A negative x — rounding, −10⁻¹⁷ — gives
    x·ln(TINY) ≈ −708·x, not 0. NaN stays NaN."""
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)  # an array also for a 0-d x (np.maximum would return a scalar)
    np.maximum(x, TINY, out=out)
    np.log(out, out=out)
    out *= x
    return out


def shannon_entropy(base: float = 2.0) -> Uncertainty:
    """H(b) = −Σ_s b(s) log_base b(s), with 0 log 0 = 0. Bits by default."""
    if not base > 1.0:
        raise ModelError(f"entropy base must be > 1, got {base}")
    log_base = math.log(base)

    def entropy(beliefs: np.ndarray) -> np.ndarray:
        return -xlogx(beliefs).sum(axis=-1) / log_base

    def mass_entropy(mass: np.ndarray) -> np.ndarray:
        # η H(J/η) = −Σ_s J_s ln J_s + η ln η  (in units of log base)
        return (xlogx(mass.sum(axis=-1)) - xlogx(mass).sum(axis=-1)) / log_base

    name = "entropy" if base == 2.0 else f"entropy(base={base:g})"
    return Uncertainty(name, entropy, mass_entropy, entropy_base=float(base))


def one_minus_max() -> Uncertainty:
    """g(b) = 1 − max_s b(s)."""
    return Uncertainty(
        "1-max",
        lambda beliefs: 1.0 - beliefs.max(axis=-1),
        lambda mass: mass.sum(axis=-1) - mass.max(axis=-1),
    )


def one_minus_sum_squares() -> Uncertainty:
    """g(b) = 1 − Σ_s b(s)² (the Gini impurity)."""
    return Uncertainty("1-sum-squares", lambda beliefs: 1.0 - (beliefs * beliefs).sum(axis=-1))


def custom_uncertainty(fn: Callable[[np.ndarray], np.ndarray], name: str = "custom") -> Uncertainty:
    """Wrap a user callable ``fn(B[..., s]) -> g[...]`` (must be non-negative and concave).

    A callable that only accepts one belief vector is vectorised with ``np.apply_along_axis``.
    """

    def batched(beliefs: np.ndarray) -> np.ndarray:
        try:
            out = np.asarray(fn(beliefs), dtype=float)
            if out.shape == beliefs.shape[:-1]:
                return out
        except Exception:  # noqa: BLE001 - fall back to per-row evaluation
            pass
        if beliefs.ndim == 1:
            return np.asarray(fn(beliefs), dtype=float)
        return np.apply_along_axis(lambda row: float(fn(row)), -1, beliefs)

    return Uncertainty(name, batched)


UNCERTAINTY_FUNCTIONS: dict[str, Callable[[], Uncertainty]] = {
    "entropy": shannon_entropy,
    "1-max": one_minus_max,
    "1-sum-squares": one_minus_sum_squares,
}


def uncertainty_by_name(name: str, base: float = 2.0) -> Uncertainty:
    """Look up a built-in uncertainty function: ``entropy`` (with ``base``), ``1-max``,
    ``1-sum-squares``."""
    if name == "entropy":
        return shannon_entropy(base)
    if name in UNCERTAINTY_FUNCTIONS:
        return UNCERTAINTY_FUNCTIONS[name]()
    raise ModelError(
        f"uncertainty function {name!r} is not one of: {', '.join(UNCERTAINTY_FUNCTIONS)}"
    )

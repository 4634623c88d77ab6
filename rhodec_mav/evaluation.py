"""The results of :func:`rhodec_mav.policy.evaluate_batch` and
:func:`~rhodec_mav.policy.simulate_episodes` (also importable from :mod:`rhodec_mav.policy`),
in their own module so that a solve, which needs neither, does not create them at start-up."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rhodec_mav.model import Objective


@dataclass(frozen=True)
class Evaluation:
    """V(π) and its parts: ``value = reward − alpha·uncertainty`` (discounted as in the model)."""

    value: float
    reward: float
    uncertainty: float
    objective: Objective


@dataclass(frozen=True)
class SampledEpisode:
    """One sampled run: ``states[t]`` (t = 0..h), ``actions[t]``, ``observations[t]`` (t = 1..h
    stored at index t−1) and the realised return Σ_t γ^t ρ-terms with the true joint belief."""

    states: tuple[int, ...]
    actions: tuple[tuple[int, ...], ...]
    observations: tuple[tuple[int, ...], ...]
    total: float

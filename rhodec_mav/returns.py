"""An episode's total reward under an objective (design.md §2), from its per-step terms.

With T steps, e_t = Σ_s R(s, a_t) b_t(s) the expected state reward, u_t = g(b_t) the
uncertainty (t = 0..T), α the uncertainty weight and γ the discount:

    total = Σ_{t<T} γ^t e_t − α Σ_{t<T} γ^t u_t   (if the objective has per-step terms)
                            − α γ^T u_T          (if it has the final term)

The in-process simulator (``experiments.simulate.SimulatedEpisode.total``) and the running system's
summary (``runtime.summary.episode_total``) both call :func:`objective_total`, so the two
totals are one formula.
"""

from __future__ import annotations

import numpy as np

from rhodec_mav.model import Objective


def objective_total(expected_reward: np.ndarray, uncertainty: np.ndarray, alpha: float,
                    discount: float, objective: Objective | str) -> float:
    """The total above.

    Parameters
    ----------
    expected_reward : e_t, shape (T,)
    uncertainty : u_t = g(b_t), shape (T + 1,) (u_T is used only by the final term)
    alpha : α, the weight of the uncertainty terms
    discount : γ
    objective : ``paper`` (per-step terms), ``final`` (final term) or
        ``each_step_and_final`` (both)
    """
    objective = Objective.parse(objective)
    T = len(expected_reward)
    w = discount ** np.arange(T)
    total = float(np.dot(w, expected_reward))
    if objective.per_step:
        total -= alpha * float(np.dot(w, uncertainty[:T]))
    if objective.terminal:
        total -= alpha * discount**T * float(uncertainty[T])
    return total

"""Upper bounds that never enumerate joint observations (for models with huge |Z|).

With a factored model of a big team (8 MAVs on 8 locations: |Z| = 8^8) even one exact
centralized backup at b0, Σ_z η(z | b0, a) V̂(τ(b0, a, z)), touches |A|·|Z|·|S| floats. With
leaves that are *linear* in the belief — the MDP bound V̂_k(b) = Σ_s b(s) U_k(s)
(:class:`~rhodec_mav.planners.bounds.MDPBound`) — the sum over z collapses:

    Σ_z η(z|b,a) Σ_{s'} τ(b,a,z)(s') U(s') = Σ_{s'} P(s' | b, a) U(s'),
    P(s' | b, a) = Σ_s b(s) T[a, s, s'],

so the bound "one exact backup at b0 over MDP leaves" is

    V̂_h(b0) = max_a [ Σ_s R(s,a) b0(s) − α·[per-step]·g(b0)
                       + γ Σ_s b0(s) Σ_{s'} T[a,s,s'] U_{h−1}(s') ]

at the cost of the MDP bound. It is admissible (an exact backup of an upper bound) and never
above the plain MDP bound at b0 (g(b0) ≥ Σ_s b0(s) g(e_s), and the max over a is taken after
the expectation over s). With a terminal term and h = 1 the leaf U_0(s) = −α g(e_s) is the
linear upper bound of −α g(τ) by concavity, still admissible.
"""

from __future__ import annotations

import numpy as np

from rhodec_mav.model import RhoDecPOMDP


def root_backup_bound(model: RhoDecPOMDP, b0: np.ndarray, horizon: int) -> float:
    """V̂_h(b0): one exact centralized backup at ``b0[s]`` over the MDP bound's leaves,
    computed without joint observations (module docstring).

    Parameters
    ----------
    model
        any model (joint or factored); only T[a, s, s'], R[s, a] and g are used.
    b0
        the belief ``b0[s]``.
    horizon
        steps to go h ≥ 1.
    """
    from rhodec_mav.planners.bounds import MDPBound

    b = np.asarray(b0, dtype=float)
    per_step = bool(model.alpha) and model.objective.per_step
    q = model.stage_reward(b[None], belief_term=per_step, normalised=True)[0]  # [A]
    U = MDPBound(model).U(horizon - 1)  # [S]
    q = q + model.discount * (b @ model.expected_next(U))
    return float(q.max())

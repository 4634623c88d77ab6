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


#: Largest |A|·|S|·|S'|·max_i |Z_i| the mutual-information leaves are formed for.
MI_MAX_ENTRIES = 1 << 24


def mutual_information_floor(model: RhoDecPOMDP, P: np.ndarray) -> np.ndarray:
    """L[a, k] ≤ E_z g(τ) for the predicted beliefs ``P[a, k, s']`` (P(s') after joint action
    a, row k) when g is the Shannon entropy and the agents' observations are independent
    given (s', a) (a factored model):

        E_z H(S' | z) = H(S') − I(S'; Z) ≥ H(S') − Σ_i I(S'; Z_i),
        I(S'; Z_i) = H(Σ_{s'} P(s') O_i[a, s', ·]) − Σ_{s'} P(s') H(O_i[a, s', ·]),

    because I(S'; Z_1..Z_n) ≤ Σ_i I(S'; Z_i) when H(Z | S') = Σ_i H(Z_i | S') (conditional
    independence) and H(Z) ≤ Σ_i H(Z_i); clipped at 0. In g's units (its log base).

    Parameters
    ----------
    model
        a factored model (``O_factors``, each ``O_i[a, s', z_i]``) with Shannon-entropy g.
    P
        predicted beliefs ``[A, K, S']`` (rows sum to 1).
    """
    g = model.uncertainty
    floor = g(P)  # H(S') [A, K]
    for F in model.O_factors or ():
        Zm = np.matmul(P, F)  # P(z_i) = Σ_{s'} P[a, k, s'] O_i[a, s', z_i]: [A, K, Z_i]
        floor = floor - (g(Zm) - np.matmul(P, g(F)[:, :, None])[:, :, 0])
    return np.maximum(floor, 0.0)


def mutual_information_bound(model: RhoDecPOMDP, b0: np.ndarray, horizon: int) -> float | None:
    """An admissible bound for terminal objectives (``final``, ``each_step_and_final``) with
    g = Shannon entropy on factored models, without joint observations: the closed form of
    :func:`root_backup_bound` over the **hybrid(1)** leaves of a mutual-information floor —

        U_1(s) = max_a [ r(e_s, a) − γ α L(a, s) ],   L(a, s) = :func:`mutual_information_floor`
                 of the point prediction T[a, s, ·] (≤ E_z H(τ(e_s, a, z))),

    so U_1(s) ≥ V_1^centralized(e_s); MDP backups U_k of it for the steps before (the state
    revealed at stage h − 1: admissible like the hybrid bound) and one exact backup at b0 in
    closed form (linear leaves: the sum over z collapses). For h = 1 the floor is applied to
    the prediction b0·T[a] directly: V̂_1 = max_a [ρ(b0, a) − γ α L_{b0}(a)]. Never above the
    plain closed form (L ≥ 0). None where it does not apply (no terminal term, another g, a
    joint observation model, or |A|·|S|²·max|Z_i| > ``MI_MAX_ENTRIES``).

    Parameters
    ----------
    model : the ρDec-POMDP
    b0 : the belief ``b0[s]``
    horizon : steps to go h ≥ 1
    """
    from rhodec_mav.planners.bounds import MDPBound

    A, S = model.n_joint_actions, model.n_states
    if (not (model.alpha and model.objective.terminal) or model.uncertainty.entropy_base is None
            or not model.factored or A * S * S * max(model.n_observations) > MI_MAX_ENTRIES):
        return None
    sp = model.T_sparse
    T = sp.dense() if sp is not None else np.asarray(model.T)  # [A, S, S']
    b = np.asarray(b0, dtype=float)
    gamma, alpha = model.discount, model.alpha
    per_step = bool(model.alpha) and model.objective.per_step
    q = model.stage_reward(b[None], belief_term=per_step, normalised=True)[0]  # [A]
    if horizon == 1:
        P = np.einsum("s,ast->at", b, T)[:, None, :]  # [A, 1, S']
        return float((q - gamma * alpha * mutual_information_floor(model, P)[:, 0]).max())
    mdp = MDPBound(model)
    # r(e_s, a) − γ α L(a, s), maximised over a: the leaf one step before the end
    U1 = (mdp._point_reward - gamma * alpha * mutual_information_floor(model, T)).max(axis=0)
    U = MDPBound(model, start=U1).U(horizon - 2) if horizon > 2 else U1
    return float((q + gamma * (b @ model.expected_next(U))).max())

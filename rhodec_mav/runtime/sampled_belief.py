"""The period belief when the missing histories do not collapse into classes: a seeded,
unbiased particle estimate (issue #18).

:func:`.class_belief.class_mass` sums the missing agents' histories θ^M out exactly, but its
class tensor grows as Π_m C_m over the missing agents whose rules react to what they observe
(8 MAVs on 8 locations, a 3-step period: up to 8 classes each at stage 1, so seven missing
reactive MAVs — a radio outage — need 8^7·16 floats); past its limit it raises
:class:`.class_belief.PredictionTooLarge`. A ground station must still close the period, so
:func:`.step_resolution.close_period_belief` then estimates the same quantity,

    m(s) = Σ_{θ^M} p(θ^M, s)      (notation of :mod:`.class_belief`),

by sequential importance sampling. Particle k carries one missing history θ^M_k and the
exact mass vector w_k[s] = p(θ^M_k, s) / q(θ^M_k), q the probability with which θ^M_k was
drawn. One step j, with a_k the joint action of the known agents' logged actions and the
missing agents' rules δ_j^m(θ^m_k):

    P_k[s'] = Σ_s w_k[s] T[a_k, s, s'] Π_{i∈K, z_i known} O_i[a_k, s', z_i],
    s'_k ~ P_k / |P_k|,  z^m_k ~ O_m[a_k, s'_k, ·] (m ∈ M, independently),
    q_k = Σ_{s'} (P_k[s'] / |P_k|) Π_m O_m[a_k, s', z^m_k],
    w_k ← P_k ⊙ Π_m O_m[a_k, ·, z^m_k] / q_k,   θ^m_k ← θ^m_k z^m_k.

E_q[w_k after the step] = Σ_{z^M} P_k ⊙ Π_m O_m[·, z^m] — the exact recursion — so the mean
over particles is an unbiased estimate of m(s), and |w_k| stays the probability of the known
observations along θ^M_k (the importance weight). The estimate is a function of the inputs and
the seed only, so the mission log's replay recomputes it bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.policy import LocalPolicy

#: Particles of the estimate (the belief of 8 MAVs on 8 locations has 16 states).
PARTICLES = 4096


def sampled_mass(
    model: RhoDecPOMDP, b: np.ndarray, policies: Sequence[LocalPolicy | None],
    histories: Sequence[Sequence[tuple[int, int | None]] | None], L: int,
    particles: int = PARTICLES, seed: int = 0,
) -> np.ndarray:
    """An unbiased estimate of Σ_{θ^M} p(θ^M, s) after L steps from ``b`` (module
    docstring): unnormalised, its sum estimates the probability of the known observations.

    Parameters
    ----------
    model : a factored model (``O_factors``)
    b : b_{t₀}[s]
    policies : agent i's local policy from t₀ (read where its history is missing; stage j
        maps the history index of its j observations, oldest digit first)
    histories : agent i's L known steps (action, observation or None = undelivered), or
        None (missing)
    L : the steps of the period
    particles : K, the number of sampled missing histories
    seed : the generator's seed (the estimate is deterministic in it)
    """
    if not model.factored:
        raise ValueError("sampled_mass needs a factored model")
    if particles < 1:
        raise ValueError(f"particles must be ≥ 1, got {particles}")
    n, S = model.n_agents, model.n_states
    Zs = model.n_observations
    missing = [i for i in range(n) if histories[i] is None]
    rng = np.random.default_rng(seed)
    F = model.factors_zt  # F_i[a, z_i, s']
    K = int(particles)
    w = np.tile(np.asarray(b, dtype=float), (K, 1))
    hidx = {m: np.zeros(K, dtype=np.int64) for m in missing}
    for j in range(L):
        acts = [np.full(K, int(histories[i][j][0]), dtype=np.int64)  # type: ignore[index]
                if histories[i] is not None else
                np.asarray(policies[i].rules[j])[hidx[i]]  # type: ignore[union-attr]
                for i in range(n)]
        a = np.ravel_multi_index(tuple(acts), model.n_actions)
        P = model.transition_left(w, a)
        for i in range(n):
            if histories[i] is not None:
                zi = histories[i][j][1]  # type: ignore[index]
                if zi is not None:
                    P = P * F[i][a, int(zi)]
        total = P.sum(axis=1)
        alive = total > 0.0
        if not missing:
            w = P
            continue
        cond = np.where(alive[:, None], P / np.where(alive, total, 1.0)[:, None], 1.0 / S)
        s_next = (cond.cumsum(axis=1) < rng.random(K)[:, None]).sum(axis=1).clip(0, S - 1)
        like = np.ones((K, S))
        for m in missing:
            probs = F[m][a, :, s_next]  # [K, Z_m]: P(z_m | s'_k, a_k)
            u = rng.random(K)[:, None]
            z = (probs.cumsum(axis=1) < u * probs.sum(axis=1, keepdims=True)).sum(axis=1)
            z = z.clip(0, Zs[m] - 1)
            like *= F[m][a, z]
            hidx[m] = hidx[m] * Zs[m] + z
        q = (cond * like).sum(axis=1)
        ok = alive & (q > 0.0)
        w = np.where(ok[:, None], P * like / np.where(ok, q, 1.0)[:, None], 0.0)
    return w.mean(axis=0)  # type: ignore[no-any-return]

"""The Q_BG bound's Bayesian games, solved by enumerating the rules of agents 1..n−1
(vectorised over all beliefs), in chunks that stay within the search's memory budget and
that stop at its deadline (issue #18: MADP's Grid3x3corners has 5^9 rules a game, several
seconds each; a deadline must not wait for all of them).
"""

from __future__ import annotations

import time

import numpy as np

from rhodec_mav.planners.errors import DeadlineReached, budget_floats, check_floats

#: Floats of the Q_BG [rows, rules, Z_n, A_n] intermediate computed together at most (256 MB).
BG_CHUNK_FLOATS = 1 << 25


def bg_max(
    X: np.ndarray, Q: np.ndarray, n_obs_last: int, n_act_last: int,
    stop_at: float | None = None,
) -> np.ndarray:
    """``Q[..., z, a']`` (joint z, a') → the decentralised max over the rules, shape ``[...]``:

        W = max_r Σ_{z_n} max_{a_n} Σ_{z_f} Σ_{a_f} X[r, z_f, a_f] · Q[z_f, z_n, a_f, a_n],

    with ``X[r, z_f, a_f]`` the one-hot table of the joint rules r of agents 1..n−1
    (``z_f``, ``a_f`` their joint observation and action; agent n best-responds per z_n).

    Parameters
    ----------
    X : the rule table [rules, Z_f, A_f]
    Q : payoffs [..., Z, A] in the model's joint order (z = (z_f, z_n), a = (a_f, a_n))
    n_obs_last, n_act_last : |Z_n|, |A_n|
    stop_at : ``time.perf_counter()`` deadline, checked between chunks (DeadlineReached)
    """
    lead = Q.shape[:-2]
    R_, Zf, Af = X.shape
    q = Q.reshape(-1, Zf, n_obs_last, Af, n_act_last)
    per_row = R_ * n_obs_last * n_act_last
    check_floats(float(per_row), "one Q_BG game's payoffs")
    step = max(1, int(min(budget_floats() / 2, BG_CHUNK_FLOATS) // per_row))
    out = np.empty(q.shape[0])
    for c in range(0, q.shape[0], step):
        if stop_at is not None and time.perf_counter() > stop_at:
            raise DeadlineReached
        t = np.einsum("rza,mzyab->mryb", X, q[c : c + step], optimize=True)
        out[c : c + step] = t.max(axis=3).sum(axis=2).max(axis=1)
    return out.reshape(lead)

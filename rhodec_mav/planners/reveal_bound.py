"""An upper bound that reveals a *class* of the state at the intermediate stages (issue #18).

The states are paired, s_{c,m} for classes c = 0..C−1 and members m ∈ {0, 1} (default: the
MAV domain's s = status·L + l, class = location l, member = status — ``pairs[c] = (c,
c + S/2)``). The **relaxed problem**: the team shares every observation (the MPOMDP), and at
every stage 1 ≤ t ≤ h − 1 the class c_t of s_t is announced to it as well (not at t = h).
Its value is ≥ the MPOMDP value ≥ the decentralized optimum: every policy of the original
problem runs unchanged in it, its expected rewards R(s, a) are the same, and its belief terms
−α g(b_t) (g concave) can only grow in expectation when b_t conditions on more (E_y g(b|y) ≤
g(b) for a concave g). In the relaxed problem the belief at 1 ≤ t ≤ h − 1 lives on one class,
β(c, π) = (1 − π)·e_{s_{c,0}} + π·e_{s_{c,1}}, and the value function V_k(c, π) (k steps to go)
is convex in π (a POMDP value with convex stage rewards). It is computed by dynamic
programming on a grid 0 = π_0 < … < π_{G−1} = 1 in π with **mean-preserving splits**:

* every belief π between π_j and π_{j+1} is split into the two grid points with linear
  weights; for a convex V this can only raise Σ mass·V (Jensen), so the grid values are upper
  bounds of the relaxed V at the grid points;
* the observation of the class c' is processed agent by agent: for agent i, z_i the
  unnormalised pair (x_0, x_1) ↦ (x_0 O_i[a, s_{c',0}, z_i], x_1 O_i[a, s_{c',1}, z_i]) (the
  factors of a factored model; a joint O is one factor), a split after each agent. The
  expected value of the remaining agents' updates is the perspective of a convex function at
  a linear function of π, hence convex in π, so every split is a mean-preserving spread that
  can only raise the value: backwards, W_{n+1} = V̂_{k−1}(c', ·) and
  W_i(π_j) = Σ_{z_i} μ_{ij}(z_i) · interp(W_{i+1}, π'_{ij}(z_i)),
  μ = (1 − π_j) λ_0 + π_j λ_1, π' = π_j λ_1 / μ (λ_m = O_i[a, s_{c',m}, z_i]);
* V̂_k(c, π_j) = max_a [ r(β, a) + γ Σ_{c'} m_{c'} · interp(W_1[a, c'], π_{0,c'}) + term ],
  with (m_{c'}, π_{0,c'}) the mass and member posterior of the prediction P = β T[a] on c';
  the root (k = h) uses b0 itself (not revealed).

**The last stage** (no announcement at t = h). For g = Shannon entropy the continuation of
(β, a) at k = 1 is −α E_z H(S'|z) for the prediction P = β T[a], bounded from above by the
smaller of two admissible terms:

1. *announce c_h too*: −α E H(M | C, Z) by the splits above (V̂_0(c, π) = −α g(β(c, π))),
   minus α times a lower bound of E H(C | Z) ≥ E H(C | Z, M) = Σ_m P(m) H(C | Z, M = m)
   (H(S|Z) = H(C|Z) + H(M|C, Z), conditioning lowers entropy), each H(C | Z, M = m) at least
   max(0, H(p) − Î) for p = P(C | M = m);
2. *no announcement*: −α max(0, H(P) − Î) for the states themselves;

with Î the smallest of three upper bounds on the information I(X; Z) of the observations
(independent given x) about X = C given m, resp. X = S':

* Î_KL = −Σ_x p_x log Σ_{x'} p_{x'} e^{−D_{xx'}}, D_{xx'} = Σ_i KL(O_i[a, x] ‖ O_i[a, x']):
  the pairwise-KL bound on a mixture of products (Kolchinsky & Tracey 2017: E_{f_x} log
  Σ_{x'} p_{x'} f_{x'} ≥ log Σ_{x'} p_{x'} e^{E_{f_x} log f_{x'}}, log-sum-exp being convex);
* Σ_i I_p(X; Z_i) (H(Z) ≤ Σ_i H(Z_i), H(Z | X) additive);
* I_p(X; Z_G) + Σ_{i∉G} I_p(X; Z_i) with G the most informative agents at that prior while
  Π_{i∈G} |Z_i| ≤ ``GROUP_MAX_OBSERVATIONS`` — Z_G enumerated exactly
  (:func:`group_information`; with every agent in G it is the exact information, so h = 1
  gives the exact centralized value on small teams).

For other g (concave) and objectives the announcement at t = h is kept (term 1 without the
class part; 0 for objectives without a terminal term). No joint observation of the whole team
is ever formed: the cost is A·C·G·(C'·Σ_i |Z_i| + S) per stage plus A·C·G·|Z_G|·|supp P| for
the group terms — computed only for the (belief, action) pairs where they can change the
max (:func:`last_stage_best`; 8 MAVs on 8 locations, G = 65: 6 721 of 133 120 pairs,
4.4–5.0 s).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.errors import DeadlineReached

#: Grid points in π (Chebyshev-spaced: dense near 0 and 1, where −h(π) curves most).
REVEAL_GRID_POINTS = 257
#: Largest A·C·G·C' (values of one stage's prediction step) the bound is computed for.
REVEAL_MAX_ENTRIES = 1 << 26


def default_pairs(model: RhoDecPOMDP) -> np.ndarray | None:
    """``pairs[c] = (c, c + S/2)`` (the MAV domain: location c neutral / hostile); None for
    an odd number of states. Any pairing gives an admissible bound; this one is tight where
    the announced half (the location) is what the observations reveal best."""
    S = model.n_states
    if S % 2:
        return None
    c = np.arange(S // 2)
    return np.stack([c, c + S // 2], axis=1)


def chebyshev_grid(points: int) -> np.ndarray:
    """π_j = (1 − cos(π j / (G − 1))) / 2, j = 0..G−1 (exactly 0 and 1 at the ends)."""
    j = np.arange(points, dtype=float)
    grid = 0.5 * (1.0 - np.cos(np.pi * j / (points - 1)))
    grid[0], grid[-1] = 0.0, 1.0
    return grid


def interp_last(grid: np.ndarray, W: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``W[..., G]`` (values at ``grid``) at ``x[..., K]`` → [..., K]
    (the split of a mass at x into its two grid neighbours); x is clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    j = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, len(grid) - 2)
    lo, hi = grid[j], grid[j + 1]
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    w_lo = np.take_along_axis(W, j, axis=-1)
    w_hi = np.take_along_axis(W, j + 1, axis=-1)
    return (1.0 - t) * w_lo + t * w_hi


def observation_values(
    grid: np.ndarray, V: np.ndarray, F0: list[np.ndarray], F1: list[np.ndarray]
) -> np.ndarray:
    """W_1[a, c', j] (module docstring): the split-by-split expected value of announcing c'
    after observing every agent, from a mass 1 at π_j on class c'.

    Parameters
    ----------
    grid : π_j [G]
    V : next-stage grid values V̂[c', j] [C, G]
    F0, F1 : per agent, λ_m[a, c', z_i] = O_i[a, s_{c',m}, z_i]
    """
    W = np.broadcast_to(V[None], (F0[0].shape[0], *V.shape)).copy()  # [A, C, G]
    g = grid[None, None, :, None]
    for l0, l1 in zip(reversed(F0), reversed(F1), strict=True):
        mu = (1.0 - g) * l0[:, :, None, :] + g * l1[:, :, None, :]  # [A, C, G, Z]
        with np.errstate(invalid="ignore", divide="ignore"):
            post = np.where(mu > 0, g * l1[:, :, None, :] / mu, 0.0)
        A, C, G, Z = post.shape
        vals = interp_last(grid, W, post.reshape(A, C, G * Z)).reshape(A, C, G, Z)
        W = (mu * vals).sum(axis=-1)
    return W


def class_information_floor(
    model: RhoDecPOMDP, P: np.ndarray, pairs: np.ndarray, factors: list[np.ndarray],
    D: np.ndarray, group_observations: int | None = None,
    check: Callable[[], None] | None = None,
) -> np.ndarray:
    """Lower bound of E_z H(C | Z, M) (g's units) for predictions ``P[a, k, s']`` (module
    docstring: the pairwise-KL and per-agent bounds of each member's class information).

    Parameters
    ----------
    P : predicted beliefs [A, K, S'] (rows sum to 1)
    pairs : [C, 2] state of (class, member)
    factors : the observation factors O_i[a, s', z_i]
    D : D[a, m, c, c'] = Σ_i KL(O_i[a, s_{c,m}] ‖ O_i[a, s_{c',m}]) in nats
    group_observations : the group size limit of :func:`group_information` (default
        ``GROUP_MAX_OBSERVATIONS``; 0: no group term, the pairwise-KL and per-agent bounds
        alone)
    check : called between pieces of work (raises to stop: the deadline), or None
    """
    base = model.uncertainty.entropy_base or math.e
    out = np.zeros(P.shape[:2])
    E = np.exp(-D)  # [A, 2, C, C]
    for m in (0, 1):
        Pm = P[:, :, pairs[:, m]]  # [A, K, C]
        w = Pm.sum(axis=-1)  # P(M = m)
        with np.errstate(invalid="ignore", divide="ignore"):
            p = np.where(w[..., None] > 0, Pm / w[..., None], 0.0)
            H = -(np.where(p > 0, p * np.log(p), 0.0)).sum(axis=-1)
            mix = np.matmul(p, np.swapaxes(E[:, m], -1, -2))  # Σ_{c'} p_{c'} e^{−D_{cc'}}
            kl_info = -(np.where(p > 0, p * np.log(np.maximum(mix, 1e-300)), 0.0)).sum(-1)
        per_agent = []
        for F in factors:
            Fm = F[:, pairs[:, m], :]  # [A, C, Z]
            Zm = np.matmul(p, Fm)  # [A, K, Z]
            with np.errstate(invalid="ignore", divide="ignore"):
                hz = -(np.where(Zm > 0, Zm * np.log(Zm), 0.0)).sum(-1)
                hzc = -(np.where(Fm > 0, Fm * np.log(Fm), 0.0)).sum(-1)  # [A, C]
            per_agent.append(hz - np.matmul(p, hzc[:, :, None])[..., 0])
        agent_info = np.sum(per_agent, axis=0)
        info = np.minimum(kl_info, agent_info)
        group = None if group_observations == 0 or len(factors) < 2 else group_information(
            p, [F[:, pairs[:, m], :] for F in factors], np.stack(per_agent, axis=-1),
            group_observations, digits=GROUP_ROUND_DIGITS, check=check)
        if group is not None:
            info = np.minimum(info, group)
        out += w * np.maximum(H - info, 0.0)
    return out / math.log(base)


def state_information_floor(
    model: RhoDecPOMDP, P: np.ndarray, factors: list[np.ndarray], DS: np.ndarray | None,
    group_observations: int | None = None, check: Callable[[], None] | None = None,
) -> np.ndarray:
    """Lower bound of E_z H(S' | z) (g's units) for predictions ``P[a, k, s']`` without any
    announcement: max(0, H(P) − min(Î_KL, Σ_i I_P(S'; Z_i), I_group)), the module
    docstring's information bounds applied to the states themselves (``DS[a, s, s']`` the
    per-state Σ_i KL in nats; I_group of :func:`group_information` with
    ``group_observations``, none with 0; ``check`` as there)."""
    base = model.uncertainty.entropy_base or math.e
    with np.errstate(invalid="ignore", divide="ignore"):
        H = -(np.where(P > 0, P * np.log(P), 0.0)).sum(-1)
        per_agent = []
        for F in factors:  # I(S'; Z_i) = H(Z_i) − Σ_{s'} P(s') H(O_i[a, s', ·])
            Zm = np.matmul(P, F)
            hz = -(np.where(Zm > 0, Zm * np.log(Zm), 0.0)).sum(-1)
            hzs = -(np.where(F > 0, F * np.log(F), 0.0)).sum(-1)  # [A, S']
            per_agent.append(hz - np.matmul(P, hzs[:, :, None])[..., 0])
    agent_info = np.sum(per_agent, axis=0)
    if group_observations != 0 and len(factors) > 1:
        group = group_information(P, factors, np.stack(per_agent, axis=-1), group_observations,
                                  check=check)
        if group is not None:
            agent_info = np.minimum(agent_info, group)
    mi = np.maximum(H - agent_info, 0.0) / math.log(base)
    if DS is None:
        return mi
    with np.errstate(invalid="ignore", divide="ignore"):
        mix = np.matmul(P, np.swapaxes(np.exp(-DS), -1, -2))
        kl_info = -(np.where(P > 0, P * np.log(np.maximum(mix, 1e-300)), 0.0)).sum(-1)
    return np.maximum(mi, np.maximum(H - kl_info, 0.0) / math.log(base))


#: Most joint observations of the agents a group bound enumerates (:func:`group_information`).
GROUP_MAX_OBSERVATIONS = 1 << 12
#: Most (prior, class in its support, group observation) products :func:`group_information`
#: forms.
GROUP_MAX_ENTRIES = 1 << 34
#: The class floor's priors equal to this many decimals share one group term (plus a margin;
#: P(C | M = m) does not depend on π where T keeps the member, as in the MAV domain).
GROUP_ROUND_DIGITS = 12
#: Floats of one block of group observation masses P(z_G) (rows × |Z_G|).
GROUP_CHUNK_FLOATS = 1 << 22


def group_information(
    p: np.ndarray, factors: list[np.ndarray], per_agent: np.ndarray,
    max_observations: int | None = None, digits: int | None = None,
    check: Callable[[], None] | None = None,
) -> np.ndarray | None:
    """I[a, k] ≥ I(C; Z) (nats) for priors ``p[a, k, c]`` and likelihoods
    ``factors[i][a, c, z_i]`` independent given c: the exact information of a group G of the
    most informative agents (largest I(C; Z_i), the longest prefix of that order with
    Π_{i∈G} |Z_i| ≤ ``max_observations``, default ``GROUP_MAX_OBSERVATIONS``) plus the
    others' own, I(C; Z) ≤ I(C; Z_G) + Σ_{i∉G} I(C; Z_i) (conditional independence:
    H(Z) ≤ H(Z_G) + Σ_{i∉G} H(Z_i), H(Z | C) additive). Priors of one support and group are
    done in one matrix product. With ``digits``, priors equal to that many decimals share the
    group term of the first of them plus a continuity margin (TV distance δ ≤ |C|·10^−digits:
    |I_p(C; Z_G) − I_q(C; Z_G)| ≤ δ log|Z_G| + h(δ) by Fannes–Audenaert on H(Z_G), plus
    2δ log|Z_G| for H(Z_G | C) = Σ_c p_c H(F_c)), so the result stays an upper bound. None
    when more than ``GROUP_MAX_ENTRIES`` products would be formed.

    Parameters
    ----------
    p : priors [A, K, C]
    factors : per agent [A, C, Z_i]
    per_agent : I(C; Z_i) [A, K, n] at those priors (nats)
    max_observations : the group's Π_{i∈G} |Z_i| limit
    digits : share the group term between priors equal to this many decimals (None: never)
    check : called once per joint action (raises to stop: the deadline), or None
    """
    from rhodec_mav.factored import joint_from_factors

    A, K, C = p.shape
    sizes = np.array([F.shape[-1] for F in factors])
    limit = GROUP_MAX_OBSERVATIONS if max_observations is None else int(max_observations)
    sup_all = p > 0
    order = np.argsort(-per_agent, axis=-1, kind="stable")  # [A, K, n]
    fits = np.cumprod(sizes[order], axis=-1) <= limit
    member = np.zeros(order.shape, dtype=bool)
    np.put_along_axis(member, order, fits, axis=-1)  # member[a, k, i]: agent i in k's group
    ok = sup_all.any(-1) & (member.sum(-1) >= 2)  # [A, K]
    # representatives: every row, or one per bucket of rows equal to ``digits`` decimals
    reps: list[tuple[np.ndarray, np.ndarray]] = []  # per a: (rep rows, bucket of each ok row)
    for a in range(A):
        rows = np.flatnonzero(ok[a])
        if digits is None or len(rows) == 0:
            reps.append((rows, np.arange(len(rows))))
            continue
        _, first, inv = np.unique(np.round(p[a, rows], digits), axis=0, return_index=True,
                                  return_inverse=True)
        reps.append((rows[first], inv.reshape(-1)))
    products = sum(int(sup_all[a, r].sum()) for a, (r, _) in enumerate(reps))
    if products * min(limit, int(np.prod(sizes))) > GROUP_MAX_ENTRIES:
        return None
    delta = 0.0 if digits is None else min(0.5, C * 10.0 ** -digits)
    out = per_agent.sum(-1).copy()
    for a in range(A):
        if check is not None:
            check()
        rep_rows, bucket = reps[a]
        if len(rep_rows) == 0:
            continue
        group_term = np.zeros(len(rep_rows))  # I(C; Z_G) (+ margin) of each representative
        keys = np.concatenate([sup_all[a, rep_rows], member[a, rep_rows]], axis=1)
        uniq, inv = np.unique(keys, axis=0, return_inverse=True)
        for u, key in enumerate(uniq):
            sup, chosen = key[:C], np.flatnonzero(key[C:])
            js = np.flatnonzero(inv.reshape(-1) == u)
            Fg = joint_from_factors([factors[i][a][sup] for i in chosen])  # [C_sup, Z_G]
            hzc = -(Fg * np.log(np.maximum(Fg, 1e-300))).sum(-1)
            step = max(1, GROUP_CHUNK_FLOATS // Fg.shape[1])
            for c0 in range(0, len(js), step):
                jj = js[c0:c0 + step]
                Q = p[a][np.ix_(rep_rows[jj], np.flatnonzero(sup))]  # [B, C_sup]
                Zg = Q @ Fg
                hz = -(Zg * np.log(np.maximum(Zg, 1e-300))).sum(-1)  # 0·log 0 = 0
                group_term[jj] = hz - Q @ hzc
            if delta > 0:
                size = float(np.prod(sizes[chosen]))
                group_term[js] += 3 * delta * math.log(size) - delta * math.log(delta) - (
                    1 - delta) * math.log1p(-delta)
        rows = np.flatnonzero(ok[a])
        rep_of = rep_rows[bucket]  # each ok row's representative (its group too)
        rest = per_agent[a, rows].sum(-1) - (per_agent[a, rows] * member[a, rep_of]).sum(-1)
        out[a, rows] = np.minimum(out[a, rows], group_term[bucket] + rest)
    return out


def pair_divergences(factors: list[np.ndarray], pairs: np.ndarray) -> np.ndarray:
    """D[a, m, c, c'] = Σ_i KL(O_i[a, s_{c,m}, ·] ‖ O_i[a, s_{c',m}, ·]) (nats, +inf where the
    second has a zero the first has not) for ``pairs[c, m]`` (M members per class: 2 for
    the pairs, 1 for the states themselves)."""
    A = factors[0].shape[0]
    C, M = pairs.shape
    D = np.zeros((A, M, C, C))
    for F in factors:
        for m in range(M):
            Fm = F[:, pairs[:, m], :]  # [A, C, Z]
            p, q = Fm[:, :, None, :], Fm[:, None, :, :]
            with np.errstate(invalid="ignore", divide="ignore"):
                t = np.where(p > 0, p * (np.log(p) - np.log(q)), 0.0)
            D[:, m] += t.sum(axis=-1)
    return D


def last_stage_best(
    model: RhoDecPOMDP, q: np.ndarray, gamma: float, announced: np.ndarray, P: np.ndarray,
    pairs: np.ndarray, factors: list[np.ndarray], D: np.ndarray, DS: np.ndarray,
    group_observations: int | None, class_group_observations: int | None,
    check: Callable[[], None] | None = None, refine_until: float | None = None,
) -> np.ndarray:
    """V[n] = max_a [q[n, a] + γ·min(announced[n, a] − α·F_C[a, n], −α·F_S[a, n])], the
    last stage of :func:`class_reveal_bound` (module docstring: F_C the class floor of
    announcing c_h too, F_S the state floor of no announcement), with the floors' group terms
    computed only where they can change the max.

    Without the group terms the floors are smaller (Î larger), so those values U[n, a] are
    upper bounds of the ones with them. Lazily, per row: the group terms of the row's best
    U are computed and replace it, until the best U of every row is one with its group
    terms; every other U of the row is then ≤ it, and so is that pair's value with the group
    terms. The max is that of computing every pair (up to rounding and the class floor's
    shared-prior margin, and tighter where the group terms of every pair at once would pass
    ``GROUP_MAX_ENTRIES`` but one piece's do not; at 8 MAVs on 8 locations 5 % of the pairs
    are refined at G = 65, 2 % at G = 17). Every U stays an upper bound of its pair's value,
    so the refinement is anytime: past ``refine_until`` it stops (after the piece in
    progress: one joint action's rows) and the max of U is returned, admissible and only
    looser. Without a possible group term (one factor, or both limits 0) U is returned.

    Parameters
    ----------
    q : stage rewards r(β_n, a) [N, A]
    gamma : the discount γ
    announced : Σ_{c'} m_{c'} interp(W_1[a, c'], ·), the announced continuation [N, A]
    P : predictions P[a, n, s'] [A, N, S']
    pairs, factors, D, DS : as in :func:`class_reveal_bound` (``D[a, m, c, c']``,
        ``DS[a, s, s']``)
    group_observations, class_group_observations : the group limits of the two floors
    check : called in the pass without group terms (raises to stop: the deadline), or None
    refine_until : a ``time.perf_counter()`` instant past which no more group terms are
        computed (None: all that can change the max); the refinement looks only at it, so a
        refinement that runs late loosens the bound instead of losing it
    """
    alpha = model.alpha

    def refine_check() -> None:
        if refine_until is not None and time.perf_counter() > refine_until:
            raise _RefinementStopped

    def values(a: int, rows: np.ndarray | slice, group: int | None,
               cgroup: int | None) -> np.ndarray:
        sl = slice(None) if a < 0 else slice(a, a + 1)
        Pa, fa = P[sl, rows], [F[sl] for F in factors]
        piece = check if a < 0 else refine_check
        fc = class_information_floor(model, Pa, pairs, fa, D[sl], cgroup, piece).T
        fs = state_information_floor(model, Pa, fa, DS[sl], group, piece).T
        cols = slice(None) if a < 0 else slice(a, a + 1)
        return q[rows, cols] + gamma * np.minimum(announced[rows, cols] - alpha * fc,
                                                  -alpha * fs)

    U = values(-1, slice(None), 0, 0)  # [N, A], no group terms
    if len(factors) < 2 or group_observations == class_group_observations == 0:
        return U.max(axis=1)  # no group term to refine with
    N, A = U.shape
    final = np.zeros(U.shape, dtype=bool)  # U[n, a] has its group terms
    every = np.arange(N)
    try:
        for _ in range(A):  # a row's best becomes final at most A times
            best = U.argmax(axis=1)
            todo = ~final[every, best]
            if not todo.any():
                break
            for a in np.unique(best[todo]):
                refine_check()
                rows = np.flatnonzero(todo & (best == a))
                U[rows, a] = np.minimum(U[rows, a], values(
                    int(a), rows, group_observations, class_group_observations)[:, 0])
                final[rows, a] = True
    except _RefinementStopped:
        pass  # the pairs not refined keep their larger values without group terms
    return U.max(axis=1)


class _RefinementStopped(Exception):
    """The last stage's refinement reached ``refine_until`` (:func:`last_stage_best`)."""


def class_reveal_bound(
    model: RhoDecPOMDP, b0: np.ndarray, horizon: int, pairs: np.ndarray | None = None,
    grid_points: int = REVEAL_GRID_POINTS, stop_at: float | None = None,
    group_observations: int | None = None, class_group_observations: int | None = None,
    refine_until: float | None = None,
) -> float | None:
    """The admissible bound of the module docstring at ``b0`` for ``horizon`` steps; None
    where it does not apply (odd |S| without ``pairs``, or A·C·G·C > ``REVEAL_MAX_ENTRIES``).

    Parameters
    ----------
    model : the ρDec-POMDP (factored or joint O)
    b0 : the belief ``b0[s]``
    horizon : steps to go h ≥ 1
    pairs : ``pairs[c] = (s_{c,0}, s_{c,1})``, every state exactly once (default
        :func:`default_pairs`)
    grid_points : G ≥ 2
    stop_at : a ``time.perf_counter()`` instant; past it DeadlineReached is raised
    group_observations : the last stage's group limit (:func:`group_information`) of the
        no-announcement term
    class_group_observations : the same for the class term (default: ``group_observations``;
        its priors P(C | M = m) are few where T keeps the member, so it can be larger)
    refine_until : where the last stage's group terms stop (:func:`last_stage_best`; the
        bound stays admissible, only looser); default: with a ``stop_at``,
        ``REVEAL_TIME_SAFETY`` times the predicted seconds of the other stages before it (at
        it for h = 1)
    """
    if class_group_observations is None:
        class_group_observations = group_observations
    pairs = default_pairs(model) if pairs is None else np.asarray(pairs, dtype=int)
    if pairs is None:
        return None
    S, A = model.n_states, model.n_joint_actions
    if sorted(pairs.reshape(-1).tolist()) != list(range(S)):
        raise ValueError("pairs must list every state exactly once")
    C, G = len(pairs), int(grid_points)
    if A * C * G * C > REVEAL_MAX_ENTRIES:
        return None

    def check() -> None:
        if stop_at is not None and time.perf_counter() > stop_at:
            raise DeadlineReached

    if refine_until is None and stop_at is not None:
        refine_until = stop_at - REVEAL_TIME_SAFETY * stage_seconds(model, horizon - 1, G)

    sp = model.T_sparse
    T = sp.dense() if sp is not None else np.asarray(model.T)  # [A, S, S']
    factors = list(model.O_factors) if model.factored else [np.asarray(model.O)]
    F0 = [F[:, pairs[:, 0], :] for F in factors]  # λ_0[a, c', z_i]
    F1 = [F[:, pairs[:, 1], :] for F in factors]
    gamma, alpha = model.discount, model.alpha
    terminal = bool(alpha) and model.objective.terminal
    per_step = bool(alpha) and model.objective.per_step
    entropy = terminal and model.uncertainty.entropy_base is not None
    D = pair_divergences(factors, pairs) if entropy else None
    # the per-state pairwise divergences: D_S[a, s, s'] (one "pair" holding every state)
    DS = pair_divergences(factors, np.arange(S)[:, None])[:, 0] if entropy else None
    grid = chebyshev_grid(G)
    # the grid beliefs β(c, π_j): [C·G, S]
    B = np.zeros((C, G, S))
    B[np.arange(C), :, pairs[:, 0]] = 1.0 - grid
    B[np.arange(C), :, pairs[:, 1]] += grid
    B = B.reshape(C * G, S)

    def backup(beliefs: np.ndarray, V: np.ndarray, k: int) -> np.ndarray:
        """max_a [r + γ Σ_{c'} m interp(W) + last-stage term] for ``beliefs[N, S]``."""
        check()
        W = observation_values(grid, V, F0, F1)  # [A, C', G]
        check()
        q = np.array(model.stage_reward(beliefs, belief_term=per_step, normalised=True))
        P = np.einsum("ns,ast->ant", beliefs, T)  # [A, N, S']
        mass = P[:, :, pairs[:, 0]] + P[:, :, pairs[:, 1]]  # [A, N, C']
        with np.errstate(invalid="ignore", divide="ignore"):
            post = np.where(mass > 0, P[:, :, pairs[:, 1]] / mass, 0.0)
        # interp(W[a, c'], post[a, n, c']) for every (a, n, c')
        Wt = np.swapaxes(W, 1, 2)  # [A, G, C']
        vals = np.zeros_like(post)
        for c in range(C):
            vals[:, :, c] = interp_last(grid, np.broadcast_to(
                Wt[:, :, c][:, None, :], (A, post.shape[1], G)), post[:, :, c:c + 1])[..., 0]
        fut = (mass * vals).sum(axis=-1).T  # [N, A]
        if k == 1 and entropy:
            assert D is not None and DS is not None
            return last_stage_best(model, q, gamma, fut, P, pairs, factors, D, DS,
                                   group_observations, class_group_observations, check,
                                   refine_until)
        return (q + gamma * fut).max(axis=1)

    V = -model.belief_cost(B, normalised=True).reshape(C, G) if terminal else np.zeros((C, G))
    for k in range(1, horizon):
        V = backup(B, V, k).reshape(C, G)
    return float(backup(np.asarray(b0, dtype=float)[None], V, horizon)[0])


#: Predicted seconds per unit A·C·G·S·(Σ_i |Z_i| + S) of one stage of
#: :func:`class_reveal_bound` without the group terms (measured 3–7e-9 at 4–8 MAVs on 4 and
#: 8 locations, h3, G = 3–65: 8 MAVs on 8 locations, G = 65, 2.0 s).
REVEAL_SECONDS_PER_UNIT = 6e-9
#: Predicted seconds of the bound's fixed work (its set-up, the pairwise divergences).
REVEAL_SECONDS_FIXED = 0.01
#: Predicted seconds per refinement piece of the last stage (:func:`last_stage_best`: one
#: joint action's rows with their group terms), plus per joint observation of its two
#: groups (measured 2.2–2.8 ms at |Z_G| = 512, 2.9–4 ms at 4096, 5.8–8.4 ms at 4096/32768).
GROUP_SECONDS_PER_CALL = 2.5e-3
GROUP_SECONDS_PER_OBSERVATION = 1.2e-7
#: Under a deadline a level is tried only if this many times its predicted seconds without
#: the refinement are left, plus the refinement's (which stops itself in time: it is
#: anytime).
REVEAL_TIME_SAFETY = 3.0
#: Most predicted seconds of the bound when there is no deadline.
REVEAL_NO_DEADLINE_SECONDS = 60.0
#: (grid points G, group observations of the no-announcement term, of the class term) tried,
#: finest first: the first predicted to end before the deadline is used. At 8 MAVs on 8
#: locations, final, h3 (``benchmarks/bound8.py``): −0.6122, −0.6071, −0.5754, −0.5373,
#: −0.5126, −0.4708, −0.3567 (closed form −0.2476) in 4.4–5.0 s … 0.3–0.4 s.
REVEAL_LEVELS = ((65, 1 << 12, 1 << 15), (33, 1 << 12, 1 << 15), (17, 1 << 12, 1 << 12),
                 (9, 1 << 12, 1 << 12), (17, 1 << 9, 1 << 9), (9, 1 << 9, 1 << 9),
                 (3, 1 << 9, 1 << 9))


def stage_seconds(model: RhoDecPOMDP, stages: int, grid_points: int) -> float:
    """Predicted seconds of ``stages`` backups of :func:`class_reveal_bound` without the last
    stage's group terms (``REVEAL_SECONDS_PER_UNIT`` per A·C·G·S·(Σ_i |Z_i| + S))."""
    S, A = model.n_states, model.n_joint_actions
    units = A * (S // 2) * grid_points * S * (sum(model.n_observations) + S)
    return max(0, stages) * units * REVEAL_SECONDS_PER_UNIT


def reveal_costs(
    model: RhoDecPOMDP, horizon: int, grid_points: int, group_observations: int | None = None,
    class_group_observations: int | None = None,
) -> tuple[float, float]:
    """Predicted seconds of :func:`class_reveal_bound`: (its stages without the group terms
    and its fixed work, the last stage's refinement with them). The refinement's pieces
    (:func:`last_stage_best`) are predicted as min(2A, A + N, 2N + 40), N = C·G grid
    beliefs (measured 13–400, at most 1.7·A), at ``GROUP_SECONDS_PER_CALL`` plus
    ``GROUP_SECONDS_PER_OBSERVATION`` per joint observation of the two groups each; 0
    without a terminal entropy term or a group term (a joint O, both limits 0)."""
    limit = GROUP_MAX_OBSERVATIONS if group_observations is None else group_observations
    climit = limit if class_group_observations is None else class_group_observations
    stages = stage_seconds(model, horizon, grid_points) + REVEAL_SECONDS_FIXED
    if not (model.alpha and model.objective.terminal and model.uncertainty.entropy_base):
        return stages, 0.0  # no last-stage entropy floors
    if not model.factored or len(model.n_observations) < 2 or limit == climit == 0:
        return stages, 0.0  # one factor: no group term to refine with
    joint = math.prod(model.n_observations)
    N, A = (model.n_states // 2) * grid_points, model.n_joint_actions
    pieces = min(2 * A, A + N, 2 * N + 40)
    per_piece = GROUP_SECONDS_PER_CALL + GROUP_SECONDS_PER_OBSERVATION * (
        min(limit, joint) + min(climit, joint))
    return stages, pieces * per_piece


#: A level of ``REVEAL_LEVELS``: (grid points G, group observations of the no-announcement
#: term, of the class term).
Level = tuple[int, int, int]


def reveal_level_within(
    model: RhoDecPOMDP, horizon: int, seconds: float | None,
    levels: Sequence[Level] | None = None,
) -> int:
    """The index in ``levels`` (default ``REVEAL_LEVELS``, finest first) of the first level
    whose predicted seconds (:func:`reveal_costs`: its stages times ``REVEAL_TIME_SAFETY``,
    plus the anytime refinement) are at most ``seconds`` (None: predicted within
    ``REVEAL_NO_DEADLINE_SECONDS`` in all); ``len(levels)`` when none is.

    Parameters
    ----------
    model : the ρDec-POMDP
    horizon : steps to go h ≥ 1
    seconds : the time the bound may take, or None (no deadline)
    levels : the levels to choose from, finest first (default ``REVEAL_LEVELS``, read at
        call time)
    """
    levels = REVEAL_LEVELS if levels is None else levels
    for k, (G, group, cgroup) in enumerate(levels):
        stages, refine = reveal_costs(model, horizon, G, group, cgroup)
        if (stages + refine <= REVEAL_NO_DEADLINE_SECONDS if seconds is None
                else REVEAL_TIME_SAFETY * stages + refine <= seconds):
            return k
    return len(levels)


def reveal_bound_in_time(
    model: RhoDecPOMDP, b0: np.ndarray, horizon: int, stop_at: float | None = None,
    levels: Sequence[Level] | None = None,
) -> tuple[float, int] | None:
    """:func:`class_reveal_bound` at the finest level of ``levels`` (default
    ``REVEAL_LEVELS``) predicted to end before ``stop_at`` (:func:`reveal_level_within`;
    without a deadline: within ``REVEAL_NO_DEADLINE_SECONDS``), and its grid size; None
    where it does not apply, no level is predicted to fit, or the clock cut its stages (a
    refinement cut by its own instant, :func:`class_reveal_bound`'s ``refine_until``, only
    loosens it).

    Parameters
    ----------
    model : the ρDec-POMDP
    b0 : the belief ``b0[s]``
    horizon : steps to go h ≥ 1
    stop_at : a ``time.perf_counter()`` instant, or None
    levels : the levels tried, finest first (default ``REVEAL_LEVELS``; a caller that has
        already computed one passes only the finer ones)
    """
    levels = REVEAL_LEVELS if levels is None else levels
    k = reveal_level_within(model, horizon,
                            None if stop_at is None else stop_at - time.perf_counter(), levels)
    if k == len(levels):
        return None
    G, group, cgroup = levels[k]
    try:
        value = class_reveal_bound(model, b0, horizon, grid_points=G, stop_at=stop_at,
                                   group_observations=group, class_group_observations=cgroup)
    except DeadlineReached:
        return None
    return None if value is None else (value, G)

"""The period belief of a big team, missing histories summed out by classes (issue #18).

:func:`.joint_belief.period_belief` and :func:`.epoch_planning.predicted_belief` need

    b̄(s) ∝ Σ_{θ^M} p(θ^M, s),
    p_{j+1}(θ^M z^M, s') = Σ_s p_j(θ^M, s) T[a_j, s, s'] Π_{i∈K} O_i[a_j, s', z_i]
                                               Π_{m∈M} O_m[a_j, s', z_m],

with a_j the joint action of the known agents' logged actions and the missing agents' rules
δ_j^m(θ^m) (the notation of :mod:`.joint_belief`). Enumerating θ^M costs Π_m |Z_m|^j entries —
8^16 for 8 missing MAVs with 8 observations over a 3-step period. But θ^m enters only through
the actions it still selects: two histories of agent m at stage j whose remaining decision
rules agree (δ_{j'}^m(θ z') = δ_{j'}^m(θ' z') for every j' ∈ j..L−1 and every continuation
z') lead to the same joint actions for every continuation, so their masses can be added
without changing any later term, nor the marginal. The mass is kept over these **classes**:

    p_j[c_1, …, c_k, s],   c_m = the class of θ^m (the distinct remaining-rule subtrees),

and one step is, for every combination of the missing agents' actions u (the classes that
select it, a mask), P = (p_j · mask_u) T[a] (over s), the known agents' observed factors
O_i[a, s', z_i] multiplied in (an undelivered one sums to 1 and is left out), and per
missing agent the class map of its children (c, z) → c' applied as

    R_m^a[c, c', s'] = Σ_{z : class(c·|Z_m| + z) = c'} O_m[a, s', z]

(one einsum per agent). After the last stage every history is one class, and p is the
marginal mass over s. The arithmetic is that of the enumeration, regrouped: the result equals
it to rounding (tests/runtime/test_class_belief.py checks 1e-12 against the joint kernel).
Factored models only (the factors O_m are what makes the per-agent map possible).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.policy import LocalPolicy

#: Largest class tensor Π_m C_m · |S| (floats) one step may hold.
MAX_CLASS_ENTRIES = 1 << 22


class PredictionTooLarge(ValueError):
    """The missing agents' histories do not collapse into few enough classes."""


def _classes(rules: Sequence[np.ndarray], reps: np.ndarray, Z: int, j: int, L: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """(class of each child (c, z) as ``cmap[c·Z + z]``, a representative history per new
    class) at stage j + 1: children are equal when their rules of stages j+1..L−1 agree on
    every continuation; after the last stage (j = L − 1) all children are one class."""
    children = (reps[:, None] * Z + np.arange(Z)[None, :]).reshape(-1)
    if j + 1 >= L:
        return np.zeros(len(children), dtype=np.int64), children[:1]
    parts = [np.asarray(rules[jj])[(children[:, None] * Z ** (jj - j - 1)
                                    + np.arange(Z ** (jj - j - 1))[None, :])]
             for jj in range(j + 1, L)]
    sig = np.concatenate(parts, axis=1)
    _, first, inverse = np.unique(sig, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # classes numbered by first appearance (deterministic)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse.reshape(-1)], children[first[order]]


def class_mass(
    model: RhoDecPOMDP, b: np.ndarray, policies: Sequence[LocalPolicy | None],
    histories: Sequence[Sequence[tuple[int, int | None]] | None], L: int,
) -> np.ndarray:
    """Σ_{θ^M} p(θ^M, s) after L steps from ``b`` (unnormalised: its sum is the probability of
    the known observations; module docstring). Raises :class:`PredictionTooLarge` when a
    step's class tensor would exceed :data:`MAX_CLASS_ENTRIES` floats.

    Parameters
    ----------
    model : a factored model (``O_factors``)
    b : b_{t₀}[s]
    policies : agent i's local policy from t₀ (read only where its history is missing; at
        least L stages, stage j mapping the history index of its j observations)
    histories : agent i's L known steps (action, observation or None = undelivered), or None
        (missing)
    L : the steps of the period
    """
    if not model.factored:
        raise ValueError("class_mass needs a factored model")
    S, n = model.n_states, model.n_agents
    Zs = model.n_observations
    missing = [i for i in range(n) if histories[i] is None]
    k = len(missing)
    rules = {m: policies[m].rules for m in missing}  # type: ignore[union-attr]
    reps = {m: np.zeros(1, dtype=np.int64) for m in missing}
    p = np.asarray(b, dtype=float).reshape((1,) * k + (S,))
    F = model.factors_zt  # F_i[a, z_i, s']
    for j in range(L):
        acts = {m: np.asarray(rules[m][j])[reps[m]] for m in missing}
        cmaps, new_reps = {}, {}
        for m in missing:
            cmaps[m], new_reps[m] = _classes(rules[m], reps[m], Zs[m], j, L)
        new_shape = tuple(len(new_reps[m]) for m in missing) + (S,)
        if int(np.prod(new_shape)) > MAX_CLASS_ENTRIES or p.size > MAX_CLASS_ENTRIES:
            raise PredictionTooLarge(
                f"{k} missing agents: {new_shape[:-1]} history classes at stage {j + 1}")
        out = np.zeros(new_shape)
        known = [(i, histories[i][j]) for i in range(n) if histories[i] is not None]  # type: ignore[index]
        for u in itertools.product(*(np.unique(acts[m]) for m in missing)):
            q = p
            for pos, (m, um) in enumerate(zip(missing, u, strict=True)):
                mask = (acts[m] == um).astype(float)
                q = q * mask.reshape([-1 if x == pos else 1 for x in range(k)] + [1])
            if not q.any():
                continue
            ind = [0] * n
            for i, (ai, _) in known:
                ind[i] = int(ai)
            for m, um in zip(missing, u, strict=True):
                ind[m] = int(um)
            a = model.joint_action(ind)
            P = model.transition_left(q.reshape(-1, S), a).reshape(q.shape)
            for i, (_, zi) in known:
                if zi is not None:
                    P = P * F[i][a, int(zi)]
            for pos, m in enumerate(missing):
                C, Cn, Z = len(reps[m]), len(new_reps[m]), Zs[m]
                R = np.zeros((C, Cn, S))
                cm = cmaps[m].reshape(C, Z)
                for z in range(Z):  # R[c, cmap(c, z), s'] += O_m[a, s', z]
                    np.add.at(R, (np.arange(C), cm[:, z]), F[m][a, z][None, :])
                P = np.moveaxis(np.einsum("...cs,cds->...ds", np.moveaxis(P, pos, -2), R),
                                -2, pos)
            out += P
        p, reps = out, new_reps
    return p.reshape(-1, S).sum(axis=0)

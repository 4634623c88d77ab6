"""How many distinct beliefs the exact (mpomdp / qbg) bound would back up at the root of a
search (:func:`count_backups`) and the bounds' belief memo :class:`BeliefMemo` (both
re-exported by :mod:`.bounds`): ``heuristic="auto"`` takes
the grid bound, and :mod:`.bound_choice` the cheap MDP bound first, past a limit."""

from __future__ import annotations

import time

import numpy as np

from rhodec_mav.belief import predict_all
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.errors import DeadlineReached

#: Floats of one level's posterior beliefs (N·|S|) :func:`count_backups` keeps at most
#: (512 MB).
COUNT_MAX_FLOATS = 1 << 26


class BeliefMemo:
    """Values of beliefs, looked up in bulk by a 64-bit hash of the rounded belief.

    Beliefs are rounded to multiples of 2^-44 (≈ 6e-14) and hashed by a fixed random linear
    form (wrapping int64 arithmetic) followed by a mixing step; entries live in a few sorted
    runs (merged when there are many), so a lookup of N beliefs is a vectorised search. Two
    distinct beliefs collide with probability ≈ 2^-64 per pair.
    """

    def __init__(self, n_states: int) -> None:
        i = np.arange(1, n_states + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
        self._mult = ((i ^ i >> np.uint64(29)) * np.uint64(0xBF58476D1CE4E5B9)).view(np.int64) | 1
        self._runs: list[tuple[np.ndarray, np.ndarray]] = []
        self.size = 0

    def keys(self, beliefs: np.ndarray) -> np.ndarray:
        q = np.rint(beliefs * float(2**44)).astype(np.int64)
        with np.errstate(over="ignore"):
            k = (q * self._mult).sum(axis=1)
            k ^= k >> np.int64(31)
            k *= np.int64(0x7FB5D329728EA185 - 2**63)
            k ^= k >> np.int64(27)
        return k

    def lookup(self, keys: np.ndarray, width: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(values[N, width], found[N]) for ``keys``; missing rows are zero."""
        vals = np.zeros((keys.size, width))
        found = np.zeros(keys.size, dtype=bool)
        for rk, rv in self._runs:
            idx = np.searchsorted(rk, keys)
            idx[idx == rk.size] = 0
            hit = (rk[idx] == keys) & ~found
            vals[hit] = rv[idx[hit]]
            found |= hit
        return vals, found

    def insert(self, keys: np.ndarray, vals: np.ndarray) -> None:
        order = np.argsort(keys, kind="stable")
        self._runs.append((keys[order], vals[order]))
        self.size += keys.size
        if len(self._runs) > 6:
            k = np.concatenate([r[0] for r in self._runs])
            v = np.concatenate([r[1] for r in self._runs])
            k, first = np.unique(k, return_index=True)
            self._runs = [(k, v[first])]
            self.size = k.size

    def clear(self) -> None:
        self._runs = []
        self.size = 0


#: Floats of successor mass J[n, A, Z, S'] computed together at most: bounds the memory of
#: one expansion level and the time between two deadline checks (≈ 8 MB, ~10 ms).
CHUNK_FLOATS = 1 << 20


def count_backups(
    model: RhoDecPOMDP, b0: np.ndarray, horizon: int, limit: int, stop_at: float | None = None
) -> int:
    """Distinct beliefs the exact (mpomdp/qbg) bound backs up for the root of a horizon-h
    search: those at depths 0..h−1 of the belief tree under every joint action (0..h−2 when
    there is no terminal term — the last step needs no expansion). Counted level by level
    (distinct per level, as the per-k memo stores them), in chunks; stops as soon as the count
    passes ``limit`` and returns it, so the probe itself costs at most ≈ limit belief updates
    of |A|·|Z| successors each. When the rest of the tree fits the limit even without merging
    equal beliefs, that (larger) size is returned without building it.

    The posteriors of the level being expanded are kept (|S| floats each): past
    :data:`COUNT_MAX_FLOATS` of them the count stops and returns ``limit + 1`` ("more than
    ``limit``": an exact bound over that many beliefs does not pay; 2025 states at h = 6
    kept 7 GB before this cap).

    Parameters
    ----------
    model, b0, horizon
        The search's model, root belief and horizon.
    limit
        Count at most this far.
    stop_at
        ``time.perf_counter()`` deadline (DeadlineReached past it).
    """
    terminal = bool(model.alpha) and model.objective.terminal
    depth = horizon - 1 if terminal else horizon - 2
    branching = model.n_joint_actions * model.n_joint_observations
    nominal = sum(branching**d for d in range(max(0, depth) + 1))
    if nominal <= limit:  # the whole tree, without merging equal beliefs, fits
        return nominal
    memo = BeliefMemo(model.n_states)
    level = np.asarray(b0, dtype=float).reshape(1, -1)
    total, stored = 1, 0
    S = model.n_states
    step = max(1, CHUNK_FLOATS // (model.n_joint_actions * model.n_joint_observations * S))
    for d in range(max(0, depth)):
        rest = sum(level.shape[0] * branching**j for j in range(1, depth - d + 1))
        if total + rest <= limit:  # the rest of the tree fits even without merging
            return total + rest
        keys: list[np.ndarray] = []
        nxt: list[np.ndarray] = []
        distinct, pending = 0, 0  # distinct at the last count; keys added since (≥ new distinct)
        for c in range(0, level.shape[0], step):
            if stop_at is not None and time.perf_counter() > stop_at:
                raise DeadlineReached
            J = predict_all(model, level[c : c + step]).reshape(-1, S)
            eta = J.sum(axis=1)
            ok = eta > 1e-300
            post = J[ok] / eta[ok][:, None]
            k, first = np.unique(memo.keys(post), return_index=True)
            keys.append(k)
            nxt.append(post[first])
            stored += post[first].size
            if stored > COUNT_MAX_FLOATS:  # the level's beliefs alone pass the memory cap
                return limit + 1
            pending += k.size
            if total + distinct + pending > limit:  # maybe past the limit: count exactly
                x = np.sort(np.concatenate(keys))
                distinct, pending = 1 + int(np.count_nonzero(x[1:] != x[:-1])), 0
                if total + distinct > limit:
                    return total + distinct
                if stop_at is not None and time.perf_counter() > stop_at:
                    raise DeadlineReached
        k_all, first = np.unique(np.concatenate(keys), return_index=True)
        level = np.concatenate(nxt)[first]
        total += int(k_all.size)
        if total > limit:
            return total
    return total

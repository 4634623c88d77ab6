"""Belief costs of every successor of mass rows without forming the successors, per joint
observation, as JESP's best response needs them (g = Shannon entropy).

With π = m·T[a] the prediction of a mass row m[s] under joint action a and O_a[s', z] the
joint observation probabilities, the successor for joint observation z is J_z = π ⊙ O_a[:, z]
and (the identity of :mod:`~rhodec_mav.planners.structured`; 0 ln 0 = 0)

    η_z = π·O_a[:, z],   Σ_{s'} J_z ln J_z = (π ln π)·O_a[:, z] + π·(O_a ln O_a)[:, z],
    G(J_z) = η_z g(J_z/η_z) = (η_z ln η_z − Σ_{s'} J_z ln J_z) / ln base,

so Σ_z G(J_z) of a row costs two products with [|S|, |Z|] tables, |S| + |Z| logarithms, and
the linear part can be summed over rows before the products (:class:`SuccessorCosts`). The
exact policy values use the same identity, summed over z
(:func:`~rhodec_mav.belief.successor_entropy` in :func:`~rhodec_mav.policy.evaluate_batch`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from rhodec_mav.belief import observation_table
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.planners.errors import DeadlineReached
from rhodec_mav.uncertainty import TINY, xlogx

#: Rows × |Z| per chunk of :class:`SuccessorCosts` (its temporaries; deadline checks between).
COST_CHUNK_FLOATS = 1 << 16
#: Rows × |Z| of one block of rows of :meth:`SuccessorCosts.by_observation` (32 MB buffers).
ROW_BLOCK_FLOATS = 1 << 22
#: Floats of O_a tables :meth:`SuccessorCosts.tables` keeps (256 MB; emptied when full).
TABLE_CACHE_FLOATS = 1 << 25


class SuccessorCosts:
    """α·Σ G(J_z) of the successors of mass rows, summed as the best response needs
    (module docstring's identity; g must be the Shannon entropy).

    Parameters
    ----------
    model : the problem; :meth:`of` returns None unless ``model.uncertainty.entropy_base``
        is set
    """

    def __init__(self, model: RhoDecPOMDP) -> None:
        base = model.uncertainty.entropy_base
        if base is None:
            raise ValueError("SuccessorCosts needs g = Shannon entropy")
        self.model = model
        self.scale = float(model.alpha) / math.log(base)
        self._tables: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @classmethod
    def of(cls, model: RhoDecPOMDP) -> SuccessorCosts | None:
        return None if model.uncertainty.entropy_base is None else cls(model)

    def tables(self, a: int) -> tuple[np.ndarray, np.ndarray]:
        """(O_a[s', z], (O_a ln O_a)[s', z]) of joint action ``a``, built once."""
        got = self._tables.get(a)
        if got is None:
            O_a = observation_table(self.model, a)  # noqa: N806
            if len(self._tables) * 2 * O_a.size >= TABLE_CACHE_FLOATS:
                self._tables.clear()  # big teams: |S|·|Z| per action, many actions
            got = (O_a, xlogx(O_a))
            self._tables[a] = got
        return got

    def by_observation(
        self, M: np.ndarray, joint: np.ndarray, stop_at: float | None = None
    ) -> np.ndarray:
        """``M[N, R, S]`` rows under joint actions ``joint[R]`` → ``C[N, Z]``: C[n, z] =
        Σ_r α·G(J_z) of row (n, r)'s successor for joint observation z. The linear part
        (π ln π)·O_a + π·(O_a ln O_a) is summed over r before the products; only η_z ln η_z
        needs every row (in cache-sized chunks, into reused buffers)."""
        N, R, S = M.shape
        Z = self.model.n_joint_observations
        out = np.zeros((N, Z))
        width = max(Z, S)
        for a in np.unique(joint):
            O_a, olo = self.tables(int(a))  # noqa: N806
            rows_a = np.flatnonzero(joint == a)
            # rows in blocks of at most ROW_BLOCK_FLOATS / |Z| (the sum over r is split; only
            # big teams have more); a block of all R rows reads M as it is
            per = max(1, ROW_BLOCK_FLOATS // width)
            for b in range(0, rows_a.size, per):
                rows = rows_a[b : b + per]
                k = len(rows)
                ones = np.ones(k)
                step = max(1, COST_CHUNK_FLOATS // max(1, k * width))
                eta_buf = np.empty((min(step, N) * k, Z))
                log_buf = np.empty_like(eta_buf)
                for c in range(0, N, step):
                    if stop_at is not None and time.perf_counter() > stop_at:
                        raise DeadlineReached
                    blk = M[c : c + step] if k == R else M[c : c + step][:, rows]
                    n = blk.shape[0]
                    pi = self.model.transition_left(blk.reshape(-1, S), int(a))  # [n·k, S']
                    eta, lg = eta_buf[: n * k], log_buf[: n * k]
                    np.matmul(pi, O_a, out=eta)
                    np.maximum(eta, TINY, out=lg)
                    np.log(lg, out=lg)
                    lg *= eta
                    g = np.matmul(ones, lg.reshape(n, k, Z))  # Σ_r η ln η, [n, Z]
                    pi3 = pi.reshape(n, k, S)
                    g -= np.matmul(ones, xlogx(pi).reshape(n, k, S)) @ O_a
                    g -= np.matmul(ones, pi3) @ olo
                    out[c : c + step] += g
        return self.scale * out

    def by_own_observation(
        self, M: np.ndarray, joint: np.ndarray, agent: int, stop_at: float | None = None
    ) -> np.ndarray:
        """As :meth:`by_observation`, summed over the other agents' observations:
        ``[N, Z_i]`` (the children (n, a^i, z^i) of the best response's tree)."""
        n_obs = self.model.n_observations
        C = self.by_observation(M, joint, stop_at).reshape(M.shape[0], *n_obs)
        others = tuple(1 + j for j in range(len(n_obs)) if j != agent)
        return C.sum(axis=others) if others else C

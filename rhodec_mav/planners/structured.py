"""An exact shortcut for the entropy of every successor of a belief (the bounds' terminal
level), without forming the successors.

With g the Shannon entropy (``Uncertainty.entropy_base`` set), π_a = b·T[a] the prediction
(π_a[s'] = Σ_s b(s) T[a, s, s']) and J_{a,z}[s'] = π_a[s'] O[a, s', z] the unnormalised
successor of b under joint action a and joint observation z:

    η(z|b,a)          = Σ_{s'} π_a[s'] O[a,s',z],
    Σ_{s'} J ln J      = Σ_{s'} (π_a ln π_a)[s'] O[a,s',z] + Σ_{s'} π_a[s'] (O ln O)[a,s',z],
    G(J_{a,z}) = η g(J/η) = (η ln η − Σ_{s'} J ln J) / ln base,

an identity (0 ln 0 = 0; ln(π O) = ln π + ln O wherever π O > 0), so the values are the
same as the generic computation's up to rounding. When T[a] is the same for every a (the
sector-tracking model: the target's motion does not depend on where the sensors look), π is
one product b·T, and the z-sum of the linear part goes into the matrices
(Σ_z Σ_{s'} J ln J = (π ln π)·Σ_z O[a] + π·Σ_z (O ln O)[a]):

    W_0(b)[a] = −(α / ln base) [ Σ_z η ln η − (π ln π)·Σ_z O[a] − π·Σ_z (O ln O)[a] ],

|S| + |A|·|Z| logarithms per belief instead of |A|·|Z|·|S| (125 against 2 500 for the sector
model's 25 states, 25 joint actions and 4 joint observations). Otherwise π_a is one product
per action.

Used by the MAA* option ``structured`` (default on) in the exact bounds
(:class:`StructuredMPOMDPBound`, :class:`StructuredQBGBound`) whenever the objective has a
terminal term (``final``, ``each_step_and_final``):

* level 0, W_0(b)[a] = −α Σ_z G(J_{a,z}), as above;
* level 1 (MPOMDP only), W_1(b)[a] = Σ_z η V_1(τ(b,a,z)) straight from the unnormalised
  successors J (every term of V_1 is 1-homogeneous), without normalising or memoising the
  |A|·|Z| successors of each belief — for an h = 3 root the 10⁴ beliefs × 100 successors
  that were ~all of the solve (issue #14's profile).
"""

from __future__ import annotations

import math
import time

import numpy as np

from rhodec_mav.belief import predict_all
from rhodec_mav.model import MAX_JOINT_ENTRIES, RhoDecPOMDP
from rhodec_mav.planners.bounds import MPOMDPBound, QBGBound
from rhodec_mav.planners.errors import DeadlineReached
from rhodec_mav.uncertainty import xlogx

#: Successor masses η (rows × |A|·|Z|) per chunk of the level-one shortcut: small enough for
#: the chunk's temporaries to stay in cache (measured fastest around 10⁴ floats), and the
#: deadline is checked between chunks.
LEVEL_CHUNK_FLOATS = 1 << 14

class SuccessorEntropy:
    """α·G(J_{a,z}) of every successor of a batch of beliefs (module docstring).

    Parameters
    ----------
    model
        The model; its uncertainty must be the Shannon entropy (``entropy_base`` set). Its
        tensors are read once, at construction.
    """

    def __init__(self, model: RhoDecPOMDP) -> None:
        base = model.uncertainty.entropy_base
        if base is None:
            raise ValueError("the successor-entropy shortcut needs g = Shannon entropy")
        self.scale = float(model.alpha) / math.log(base)
        sp = model.T_sparse
        # a CSR T whose dense form passes MAX_JOINT_ENTRIES stays CSR: π by transition_left
        self.sparse_model = model if (
            sp is not None and "T" not in model.__dict__
            and math.prod(sp.shape) > MAX_JOINT_ENTRIES) else None
        T = None if self.sparse_model is not None else model.T  # [A, S, S']
        O = model.O  # [A, S', Z]  # noqa: E741
        A, S, Z = O.shape
        self.shape = (A, Z)
        self.shared_T = T[0] if T is not None and bool(np.all(T == T[0:1])) else None
        olo = xlogx(O)
        if self.shared_T is not None:
            # O_zf[s', z·|A| + a] (z-major: the z-sum is one product with ``sum_z``)
            self.O_zf = O.transpose(1, 2, 0).reshape(S, Z * A)
            self.sum_z = np.kron(np.ones((Z, 1)), np.eye(A))  # [Z·A, A]
            self.o_sum = O.sum(axis=2).T.copy()  # Σ_z O[a, s', z] (= 1), [S', A]
            self.olo_sum = olo.sum(axis=2).T.copy()  # Σ_z (O ln O)[a, s', z], [S', A]
        self.T, self.O, self.OlogO = T, O, olo

    @classmethod
    def of(cls, model: RhoDecPOMDP) -> SuccessorEntropy | None:
        """The shortcut for ``model``, or None when g is not the Shannon entropy."""
        return None if model.uncertainty.entropy_base is None else cls(model)

    def successor_costs(self, beliefs: np.ndarray) -> np.ndarray:
        """α·G(J_{a,z}) = α η(z|b,a) g(τ(b,a,z)) for ``beliefs[N, S]`` → ``[N, A, Z]``."""
        if self.sparse_model is not None:
            pi = self.sparse_model.transition_left(beliefs).transpose(1, 0, 2)  # [A, N, S']
        else:
            pi = np.einsum("ns,ast->ant", beliefs, self.T)  # [A, N, S']
        eta = np.matmul(pi, self.O)  # [A, N, Z]
        jlogj = np.matmul(xlogx(pi), self.O) + np.matmul(pi, self.OlogO)
        return (self.scale * (xlogx(eta) - jlogj)).transpose(1, 0, 2)

    def terminal_future(self, beliefs: np.ndarray) -> np.ndarray:
        """W_0(b)[a] = −α Σ_z η(z|b,a) g(τ(b,a,z)) for ``beliefs[N, S]`` → ``[N, A]``.

        With a shared T: Σ_z Σ_{s'} J ln J = (π ln π)·Σ_z O + π·Σ_z O ln O, so the z-sum of the
        linear part is taken in the matrices; only η needs all (a, z)."""
        if self.shared_T is None:
            return -self.successor_costs(beliefs).sum(axis=-1)
        pi = beliefs @ self.shared_T  # [N, S']
        eta_log = xlogx(pi @ self.O_zf) @ self.sum_z  # Σ_z η ln η, [N, A]
        jlogj = xlogx(pi) @ self.o_sum + pi @ self.olo_sum
        return -self.scale * (eta_log - jlogj)


class _StructuredTerminal(MPOMDPBound):
    """The exact terminal level W_0 by :class:`SuccessorEntropy` (same values)."""

    def __init__(self, model: RhoDecPOMDP, shortcut: SuccessorEntropy | None = None) -> None:
        super().__init__(model)
        self.shortcut = shortcut if shortcut is not None else SuccessorEntropy.of(model)

    def _future_direct(self, beliefs: np.ndarray, k: int) -> np.ndarray:
        if self.terminal and self.shortcut is not None:
            if k == 0:
                return self.shortcut.terminal_future(beliefs)
            if k == 1 and type(self)._level_one is not None:
                return self._level_one(beliefs)
        return super()._future_direct(beliefs, k)

    def stage_payoff(self, p: np.ndarray, k: int) -> np.ndarray:
        """With one step to go and a terminal term, u[θ, a] = Σ_s p R − α[per-step] G(p) +
        γ W_0(p)[a] straight from the masses ``p[N, s]`` (W_0 is 1-homogeneous), without
        normalising or memoising them; otherwise the bound's own."""
        if k == 1 and self.terminal and self.shortcut is not None:
            m = self.model
            return m.stage_reward(p, belief_term=self.per_step) + m.discount * self._w0(p)
        return super().stage_payoff(p, k)

    def _w0(self, p: np.ndarray) -> np.ndarray:
        """W_0 of the rows of ``p[N, s]`` (any masses), in chunks, checking the deadline."""
        sc = self.shortcut
        assert sc is not None
        out = np.empty((p.shape[0], self.model.n_joint_actions))
        step = max(1, LEVEL_CHUNK_FLOATS // (sc.shape[0] * sc.shape[1]))
        for c in range(0, p.shape[0], step):
            if self.stop_at is not None and time.perf_counter() > self.stop_at:
                raise DeadlineReached
            out[c : c + step] = sc.terminal_future(p[c : c + step])
        return out

    def _level_one(self, beliefs: np.ndarray) -> np.ndarray:
        """W_1(b)[a] = Σ_z η V_1(τ(b,a,z)) for ``beliefs[N, S]`` → ``[N, A]``, from the
        unnormalised successors J = J_{a,z} without normalising or memoising them: every term
        of V_1 is 1-homogeneous, so

            η V_1(J/η) = max_a' [ J·R[:, a'] − α[per-step] G(J) + γ W_0(J)[a'] ],

        G(J) by :meth:`SuccessorEntropy.successor_costs` of b and W_0(J) by
        :meth:`SuccessorEntropy.terminal_future` of J (rows of mass 0 give 0)."""
        m, sc = self.model, self.shortcut
        assert sc is not None
        N, S, A, Z = beliefs.shape[0], m.n_states, m.n_joint_actions, m.n_joint_observations
        J = predict_all(m, beliefs).reshape(N * A * Z, S)
        q = J @ m.R + m.discount * self._w0(J)  # [N·A·Z, A']
        if self.per_step:
            q -= sc.successor_costs(beliefs).reshape(-1, 1)
        return q.max(axis=1).reshape(N, A, Z).sum(axis=2)


class StructuredMPOMDPBound(_StructuredTerminal):
    """:class:`~rhodec_mav.planners.bounds.MPOMDPBound` with the successor-entropy shortcut."""

    name = "mpomdp"


class StructuredQBGBound(_StructuredTerminal, QBGBound):
    """:class:`~rhodec_mav.planners.bounds.QBGBound` with the successor-entropy shortcut
    (its level one is a Bayesian game, not a max: the generic level-one code is kept)."""

    name = "qbg"
    _level_one = None  # type: ignore[assignment]


#: The structured version of each bound that has one, by name.
STRUCTURED_BOUNDS: dict[str, type[_StructuredTerminal]] = {
    "mpomdp": StructuredMPOMDPBound,
    "qbg": StructuredQBGBound,
}

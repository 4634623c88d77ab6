"""The ρDec-POMDP model: tensors, uncertainty functions and the belief-dependent reward ρ.

A finite ρDec-POMDP ⟨I, S, {A_i}, {Z_i}, T, O, ρ, b0⟩ (Lauri et al., ICRA 2017, Def. 4) with
ρ(b, a) = Σ_s R(s, a) b(s) − α g(b), g a non-negative concave uncertainty function.
With α = 0 it is the standard Dec-POMDP of Oliehoek et al.

Index conventions (every tensor, everywhere in the package):

* Joint actions and joint observations are flat indices with the **last agent fastest**
  (``np.ravel_multi_index(individual, sizes)``), the MADP toolbox convention, so ``.dpomdp``
  files load unchanged.
* ``T[a, s, s']  = P(s' | s, a)``            shape (|A|, |S|, |S|)
* ``O[a, s', z]  = P(z | s', a)``            shape (|A|, |S|, |Z|)
* ``O_factors[i][a, s', z_i]`` = P(z_i | s', a) when the agents' observations are
  independent given (s', a): O = Π_i O_i (:mod:`rhodec_mav.factored`); the joint O is then
  not stored (``model.O`` materialises it on demand, within ``MAX_JOINT_ENTRIES``)
* ``R[s, a]``     state-action reward        shape (|S|, |A|)
* ``b0[s]``       initial joint belief       shape (|S|,)

Objectives (design.md §2), with b_t the joint belief after joint history θ_t and γ the discount:

* ``paper``:               V = Σ_{t<h} γ^t E[R(s_t, a_t)] − α Σ_{t<h} γ^t E[g(b_t)]
* ``final``:               V = Σ_{t<h} γ^t E[R(s_t, a_t)] − α γ^h E[g(b_h)]
* ``each_step_and_final``: ``paper`` − α γ^h E[g(b_h)]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from rhodec_mav.factored import factor_joint, factors_t, joint_from_factors
from rhodec_mav.sparse import SparseTransitions
from rhodec_mav.uncertainty import (  # noqa: F401 - re-exported: the model's public names
    UNCERTAINTY_FUNCTIONS,
    ModelError,
    Objective,
    Uncertainty,
    custom_uncertainty,
    one_minus_max,
    one_minus_sum_squares,
    shannon_entropy,
    uncertainty_by_name,
)

#: Tolerance on probability rows: |Σ − 1| above it is an error; below it the row is kept.
PROBABILITY_TOLERANCE = 1e-5
#: A dense T[a, s, s'] of at least this many entries is stored sparse (``T_sparse``, CSR in
#: numpy) when that takes fewer bytes; smaller models keep the dense T.
SPARSE_T_MIN_ENTRIES = 1 << 15
#: Most entries a lazily materialised joint tensor (O of a factored model, and the kernel
#: TO) may have; asking for a bigger one is a ModelError naming the size.
MAX_JOINT_ENTRIES = 1 << 25
#: A factored model's joint kernel TO of at most this many entries (8 MiB) is built and used
#: for batched predictions (:attr:`RhoDecPOMDP.joint_kernel_pays`).
SMALL_KERNEL_ENTRIES = 1 << 20


def _names(given: Sequence[str] | None, count: int, prefix: str, what: str) -> tuple[str, ...]:
    if given is None:
        return tuple(f"{prefix}{k}" for k in range(count))
    names = tuple(str(x) for x in given)
    if len(names) != count:
        raise ModelError(f"{what}: {len(names)} names given for {count} entries")
    return names


@dataclass(frozen=True, eq=False)
class RhoDecPOMDP:
    """A finite ρDec-POMDP with n ≥ 2 agents (n = 1 is accepted as a POMDP).

    Tensors (validated and stored read-only as float64):
        T[a, s, s'] = P(s' | s, a); O[a, s', z] = P(z | s', a); R[s, a]; b0[s].
    A factored model is given ``O=None`` and ``O_factors[i][a, s', z_i]`` = P(z_i | s', a)
    (O = Π_i O_i): it stores only the factors; ``model.O`` and ``model.TO`` are then built
    on first use (ModelError past ``MAX_JOINT_ENTRIES``), and the package's hot paths never
    ask for them (:attr:`factored`, :mod:`rhodec_mav.belief`).
    Transitions may be given, or are stored when that is smaller (``SPARSE_T_MIN_ENTRIES``),
    as ``T_sparse`` (:class:`~rhodec_mav.sparse.SparseTransitions`, ``T=None``); ``model.T``
    is then built on first use, and the hot paths use :meth:`transition_left`,
    :meth:`expected_next` and :meth:`transition_row` instead.
    ``n_actions[i]`` = |A_i|, ``n_observations[i]`` = |Z_i|; joint indices last agent fastest.
    ``alpha`` and ``uncertainty`` define ρ(b, a) = Σ_s R(s,a) b(s) − α g(b);
    ``objective`` which g terms enter the value (module docstring).
    """

    T: np.ndarray | None = field(repr=False)
    O: np.ndarray | None = field(repr=False)  # noqa: E741 - the paper's name
    R: np.ndarray
    b0: np.ndarray
    n_actions: tuple[int, ...]
    n_observations: tuple[int, ...]
    discount: float = 1.0
    alpha: float = 0.0
    uncertainty: Uncertainty = field(default_factory=shannon_entropy)
    objective: Objective = Objective.PAPER
    name: str = "model"
    state_names: tuple[str, ...] | None = None
    action_names: tuple[tuple[str, ...], ...] | None = None
    observation_names: tuple[tuple[str, ...], ...] | None = None
    O_factors: tuple[np.ndarray, ...] | None = field(default=None, repr=False)
    T_sparse: SparseTransitions | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        n_actions = tuple(int(x) for x in self.n_actions)
        n_obs = tuple(int(x) for x in self.n_observations)
        if len(n_actions) < 1 or len(n_actions) != len(n_obs):
            raise ModelError(
                f"n_actions has {len(n_actions)} agents but n_observations has {len(n_obs)}"
            )
        for i, (na, no) in enumerate(zip(n_actions, n_obs, strict=True)):
            if na < 1 or no < 1:
                raise ModelError(f"agent {i} needs ≥ 1 action and ≥ 1 observation, got {na}, {no}")
        set_(self, "n_actions", n_actions)
        set_(self, "n_observations", n_obs)
        set_(self, "objective", Objective.parse(self.objective))
        A, Z = math.prod(n_actions), math.prod(n_obs)

        def as_array(x: object, what: str) -> np.ndarray:
            arr = np.array(x, dtype=float)
            if not np.all(np.isfinite(arr)):
                bad = tuple(int(k) for k in np.argwhere(~np.isfinite(arr))[0])
                raise ModelError(f"{what}{list(bad)} is {arr[bad]}, expected a finite number")
            return arr

        sparse_T = self.T_sparse
        if sparse_T is not None:
            if not isinstance(sparse_T, SparseTransitions):
                raise ModelError("T_sparse must be a rhodec_mav.sparse.SparseTransitions")
            T = None
            Sshape = sparse_T.shape
        elif self.T is None:
            raise ModelError("give the transitions: T[a, s, s'] or T_sparse")
        else:
            T = as_array(self.T, "T")
            Sshape = T.shape
        factors = None
        if self.O_factors is not None:
            factors = tuple(as_array(f, f"O_factors[{i}]") for i, f in enumerate(self.O_factors))
            O = None  # noqa: E741 - the factors are the model; a joint O given is ignored
        elif self.O is None:
            raise ModelError("give the observation model: O[a, s', z] or O_factors")
        else:
            O = as_array(self.O, "O")  # noqa: E741
        R = as_array(self.R, "R")
        b0 = as_array(self.b0, "b0")
        if len(Sshape) != 3 or Sshape[0] != A or Sshape[1] != Sshape[2]:
            raise ModelError(f"T has shape {Sshape}, expected (|A|={A}, |S|, |S|) as T[a, s, s']")
        S = Sshape[1]
        if factors is not None:
            if len(factors) != len(n_obs):
                raise ModelError(f"O_factors has {len(factors)} factors for {len(n_obs)} agents")
            for i, f in enumerate(factors):
                if f.shape != (A, S, n_obs[i]):
                    raise ModelError(
                        f"O_factors[{i}] has shape {f.shape}, expected (|A|={A}, |S|={S}, "
                        f"|Z_{i}|={n_obs[i]}) as O_i[a, s', z_i]"
                    )
                check_distribution(f, f"O_factors[{i}]", ("a", "s'"))
        elif O.shape != (A, S, Z):
            raise ModelError(
                f"O has shape {O.shape}, expected (|A|={A}, |S|={S}, |Z|={Z}) as O[a, s', z]"
            )
        if R.shape != (S, A):
            raise ModelError(f"R has shape {R.shape}, expected (|S|={S}, |A|={A}) as R[s, a]")
        if b0.shape != (S,):
            raise ModelError(f"b0 has shape {b0.shape}, expected (|S|={S},)")
        if T is not None:
            check_distribution(T, "T", ("a", "s"))
        else:
            assert sparse_T is not None
            _check_sparse(sparse_T)
        if O is not None:
            check_distribution(O, "O", ("a", "s'"))
        check_distribution(b0, "b0", ())
        if not (0.0 < float(self.discount) <= 1.0):
            raise ModelError(f"discount must be in (0, 1], got {self.discount}")
        if not (math.isfinite(float(self.alpha)) and float(self.alpha) >= 0.0):
            raise ModelError(f"alpha must be a finite number ≥ 0, got {self.alpha}")
        if not isinstance(self.uncertainty, Uncertainty):
            set_(self, "uncertainty", custom_uncertainty(self.uncertainty))  # type: ignore[arg-type]
        if T is not None and A * S * S >= SPARSE_T_MIN_ENTRIES:
            candidate = SparseTransitions.from_dense(T)
            if candidate.nbytes < T.nbytes:
                sparse_T, T = candidate, None
        for arr in (R, b0, *((O,) if factors is None else ()), *(() if T is None else (T,))):
            arr.setflags(write=False)
        if T is None:
            object.__delattr__(self, "T")  # built on first use (__getattr__)
            set_(self, "T_sparse", sparse_T)
        else:
            set_(self, "T", T)
        if factors is None:
            set_(self, "O", O)
        else:
            # not stored: __getattr__ materialises O on first use (the hot paths never do).
            # The factors are held once, as F_i[a, z_i, s'] (contiguous, the layout the
            # filter multiplies with); O_factors[i][a, s', z_i] are views of them.
            object.__delattr__(self, "O")
            zt = factors_t(factors)
            for f in zt:
                f.setflags(write=False)
            set_(self, "_factors_zt", zt)
            set_(self, "O_factors", tuple(np.swapaxes(f, -1, -2) for f in zt))
        set_(self, "R", R)
        set_(self, "b0", b0)
        set_(self, "discount", float(self.discount))
        set_(self, "alpha", float(self.alpha))
        set_(self, "state_names", _names(self.state_names, S, "s", "state_names"))
        if self.action_names is None:
            set_(self, "action_names", tuple(_names(None, k, "a", "") for k in n_actions))
        else:
            set_(
                self,
                "action_names",
                tuple(
                    _names(names, k, "a", f"action_names[{i}]")
                    for i, (names, k) in enumerate(zip(self.action_names, n_actions, strict=True))
                ),
            )
        if self.observation_names is None:
            set_(self, "observation_names", tuple(_names(None, k, "z", "") for k in n_obs))
        else:
            set_(
                self,
                "observation_names",
                tuple(
                    _names(names, k, "z", f"observation_names[{i}]")
                    for i, (names, k) in enumerate(zip(self.observation_names, n_obs, strict=True))
                ),
            )
        # TO[a, s, z, s'], the joint filter's kernel, is built on first use (__getattr__)

    def __getattr__(self, name: str) -> object:
        """Lazily materialised joint tensors: ``O`` of a factored model, and ``_TO``."""
        d = self.__dict__
        if name == "O" and d.get("O_factors") is not None:
            fs = d["O_factors"]
            self._joint_size_check(
                "O[a, s', z]", fs[0].shape[0] * fs[0].shape[1] * math.prod(f.shape[2] for f in fs)
            )
            O = joint_from_factors(fs)  # noqa: E741
            O.setflags(write=False)
            object.__setattr__(self, "O", O)
            return O
        if name == "T" and d.get("T_sparse") is not None:
            sp = d["T_sparse"]
            self._joint_size_check("dense T[a, s, s']", math.prod(sp.shape))
            T = sp.dense()
            T.setflags(write=False)
            object.__setattr__(self, "T", T)
            return T
        if name == "_TO" and "R" in d:
            T, O = self.T, self.O  # noqa: E741
            # T[a, s, s'] O[a, s', z] -> TO[a, s, z, s'] = P(s', z | s, a)
            TO = np.einsum("ast,atz->aszt", T, O)
            TO.setflags(write=False)
            object.__setattr__(self, "_TO", TO)
            return TO
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _joint_size_check(self, what: str, entries: int) -> None:
        if entries > MAX_JOINT_ENTRIES:
            raise ModelError(
                f"{self.name}: the joint {what} would have {entries:.4g} entries, more than "
                f"{MAX_JOINT_ENTRIES}; this model is factored (O_factors) — use the factors"
            )

    # ---- sizes -------------------------------------------------------------------------
    @property
    def n_agents(self) -> int:
        return len(self.n_actions)

    @property
    def n_states(self) -> int:
        return int(self.R.shape[0])

    @property
    def n_joint_actions(self) -> int:
        return int(self.R.shape[1])

    # ---- transitions (dense or sparse) -------------------------------------------------
    def transition_left(self, beliefs: np.ndarray, joint_action: int | np.ndarray | None = None
                        ) -> np.ndarray:
        """P(s' | b, a) = Σ_s b(s) T[a, s, s'] for (unnormalised) beliefs ``B[..., s]``.

        ``joint_action`` None: every joint action, ``P[..., a, s']``; an int: ``P[..., s']``;
        an int array broadcastable to ``B.shape[:-1]``: one action per row, ``P[..., s']``.
        Sparse T (``T_sparse``) is used as such, the dense T never built.
        """
        B = np.asarray(beliefs, dtype=float)
        sp = self.T_sparse
        if joint_action is None:
            if sp is not None:
                return sp.left_all(B)
            flat = self.__dict__.get("_flat_T")
            if flat is None:
                S = self.n_states
                flat = np.ascontiguousarray(self.T.transpose(1, 0, 2).reshape(S, -1))
                flat.setflags(write=False)
                object.__setattr__(self, "_flat_T", flat)
            return (B @ flat).reshape(*B.shape[:-1], self.n_joint_actions, self.n_states)
        if np.ndim(joint_action) == 0:
            a = int(joint_action)  # type: ignore[arg-type]
            return sp.left(B, a) if sp is not None else B @ self.T[a]
        acts = np.asarray(joint_action)
        if sp is not None:
            return sp.left_each(B, acts)
        return np.einsum("...s,...st->...t", B, self.T[acts])

    def expected_next(self, values: np.ndarray, *, by_action: bool = False) -> np.ndarray:
        """Q[s, a] = Σ_{s'} T[a, s, s'] U[s'] for state values ``U[s']`` (``by_action``:
        as ``Q[a, s]``, summed in the same order as ``einsum("ast,t->as")``)."""
        if self.T_sparse is not None:
            q = self.T_sparse.expect(values)
            return np.ascontiguousarray(q.T) if by_action else q
        if by_action:
            return np.einsum("ast,t->as", self.T, values)
        return np.einsum("ast,t->sa", self.T, values)

    def transition_row(self, joint_action: int, state: int) -> np.ndarray:
        """T[a, s, :] (dense vector over s')."""
        if self.T_sparse is not None:
            return self.T_sparse.row(joint_action, state)
        return self.T[int(joint_action), int(state)]  # type: ignore[index,no-any-return]

    @property
    def n_joint_observations(self) -> int:
        return math.prod(self.n_observations)

    @property
    def factored(self) -> bool:
        """True if the observation model is stored per agent (``O_factors``)."""
        return self.O_factors is not None

    @property
    def joint_kernel_pays(self) -> bool:
        """True if the batched predictions (:func:`rhodec_mav.belief.predict_all`,
        ``predict_joint``, ``successor_mass``) should use the joint kernel TO[a, s, z, s']:
        always for a joint model; for a factored one with a dense T while the kernel has at
        most :data:`SMALL_KERNEL_ENTRIES` entries — one BLAS product with it beats the
        factored outer products on small models (the filter's τ keeps the factors)."""
        if not self.factored:
            return True
        if getattr(self, "T_sparse", None) is not None and "T" not in self.__dict__:
            return False
        S = self.n_states
        return self.n_joint_actions * S * self.n_joint_observations * S <= SMALL_KERNEL_ENTRIES

    @property
    def factors_zt(self) -> tuple[np.ndarray, ...]:
        """The factors as ``F_i[a, z_i, s']`` (contiguous; factored models only)."""
        return self._factors_zt  # type: ignore[attr-defined,no-any-return]

    @property
    def TO(self) -> np.ndarray:  # noqa: N802 - tensor name
        """TO[a, s, z, s'] = T[a, s, s'] · O[a, s', z] = P(s', z | s, a), built on first use."""
        if "_TO" not in self.__dict__:
            S = self.n_states
            self._joint_size_check("kernel TO[a, s, z, s']",
                                   self.n_joint_actions * S * self.n_joint_observations * S)
        return self._TO  # type: ignore[attr-defined,no-any-return]

    def observation_likelihood(self, joint_action: int, observations: Sequence[int]) -> np.ndarray:
        """O[a, :, z] over s' for joint action ``a`` and individual observations z_1..z_n."""
        a = int(joint_action)
        if not self.factored:
            return self.O[a, :, self.joint_observation(observations)]  # type: ignore[index]
        fs = self.O_factors
        assert fs is not None
        out = np.array(fs[0][a, :, int(observations[0])], dtype=float)
        for f, z in zip(fs[1:], observations[1:], strict=True):
            out = out * f[a, :, int(z)]
        return out

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays the model holds now (T, O or its factors, R, b0, and the
        joint kernel TO / joint O if they have been materialised)."""
        d = self.__dict__
        arrays = [self.R, self.b0, *d.get("_factors_zt", ())]
        arrays += [d[k] for k in ("T", "O", "_TO", "_flat_T") if k in d]
        sp = self.T_sparse
        return int(sum(a.nbytes for a in arrays)) + (0 if sp is None else sp.nbytes)

    # ---- joint index helpers -----------------------------------------------------------
    def joint_action(self, actions: Sequence[int]) -> int:
        """Flat joint action index of individual actions (last agent fastest)."""
        return int(np.ravel_multi_index(tuple(int(a) for a in actions), self.n_actions))

    def individual_actions(self, joint: int) -> tuple[int, ...]:
        return tuple(int(x) for x in np.unravel_index(int(joint), self.n_actions))

    def joint_observation(self, observations: Sequence[int]) -> int:
        return int(np.ravel_multi_index(tuple(int(z) for z in observations), self.n_observations))

    def individual_observations(self, joint: int) -> tuple[int, ...]:
        return tuple(int(x) for x in np.unravel_index(int(joint), self.n_observations))

    # ---- reward ------------------------------------------------------------------------
    def g(self, beliefs: np.ndarray) -> np.ndarray:
        """Uncertainty g(b) of beliefs ``B[..., s]``."""
        return self.uncertainty(beliefs)

    def rho(self, beliefs: np.ndarray, joint_action: int | np.ndarray) -> np.ndarray:
        """ρ(b, a) = Σ_s R(s, a) b(s) − α g(b) for beliefs ``B[..., s]`` and joint actions."""
        return self.stage_reward(beliefs, joint_action, belief_term=True, normalised=True)

    def belief_cost(self, beliefs: np.ndarray, *, normalised: bool = False) -> np.ndarray:
        """The belief term of ρ weighted by mass: α·m·g(β/m) for unnormalised beliefs.

        Parameters
        ----------
        beliefs
            ``β[..., s]`` (last axis the state), mass m = Σ_s β(s) per row; a row of mass 0
            costs 0. P(θ)·g(b_θ) of a joint history θ is the row β = P(θ, ·).
        normalised
            The rows already sum to 1 (m = 1): α·g(β) is evaluated directly, without the
            mass division (the same value up to rounding).

        Returns ``[...]``. α·m·g(β/m) is 1-homogeneous in β, so a sum over histories of it is
        the expected belief cost E[α g(b_θ)].
        """
        beliefs = np.asarray(beliefs, dtype=float)
        g = self.g(beliefs) if normalised else self.uncertainty.mass_weighted(beliefs)
        return self.alpha * g

    def stage_reward(
        self,
        beliefs: np.ndarray,
        actions: int | np.ndarray | None = None,
        *,
        belief_term: bool | None = None,
        normalised: bool = False,
    ) -> np.ndarray:
        """The stage reward weighted by mass, r(β, a) = Σ_s R(s, a) β(s) − α·m·g(β/m).

        For a normalised belief (m = 1) this is ρ(b, a); for the mass β = P(θ, ·) of a joint
        history it is P(θ)·ρ(b_θ, a), the history's contribution to the expected stage reward
        (1-homogeneous in β: rows of mass 0 give 0).

        Parameters
        ----------
        beliefs
            ``β[..., s]``, unnormalised beliefs of any batch shape (last axis the state).
        actions
            None: every joint action, returning ``r[..., a]`` (joint index last agent
            fastest, as in ``R[s, a]``). Otherwise flat joint actions broadcastable to
            ``β.shape[:-1]``, returning ``r[...]`` for those actions.
        belief_term
            Whether −α·m·g(β/m) is charged; default: when the objective charges it at every
            stage (``objective.per_step``). Nothing is charged when α = 0.
        normalised
            The rows already sum to 1: g(β) is evaluated without the mass division (see
            :meth:`belief_cost`).
        """
        beliefs = np.asarray(beliefs, dtype=float)
        if actions is None:
            r = beliefs @ self.R
        else:
            r = np.einsum("...s,...s->...", beliefs, self.R.T[np.asarray(actions)])
        charge = self.objective.per_step if belief_term is None else belief_term
        if not (charge and self.alpha):
            return r
        cost = self.belief_cost(beliefs, normalised=normalised)
        return r - (cost[..., None] if actions is None else cost)

    # ---- variants ----------------------------------------------------------------------
    def replace(self, **changes: object) -> RhoDecPOMDP:
        """A copy with some fields changed (re-validated), e.g. ``model.replace(b0=b)``.

        A factored model stays factored (its joint O is not built) unless ``O`` is given; an
        ``O`` given drops the factors (and ``O_factors`` given drops the joint O)."""
        kept = {"T", "T_sparse", "O", "O_factors", "R", "n_actions",
                "n_observations"}.isdisjoint(changes)
        if "T" in changes and "T_sparse" not in changes:
            changes["T_sparse"] = None
        elif "T_sparse" in changes and "T" not in changes:
            changes["T"] = None
        elif self.T_sparse is not None and "T" not in changes:
            changes["T"] = None
        if "O" in changes and "O_factors" not in changes:
            changes["O_factors"] = None
        elif self.factored and "O" not in changes:
            changes["O"] = None
        elif "O_factors" in changes and "O" not in changes:
            changes["O"] = None
        init = {f.name: self.__dict__.get(f.name) for f in dataclasses.fields(self) if f.init}
        init.update(changes)
        out = RhoDecPOMDP(**init)  # type: ignore[arg-type]
        if kept:  # same T, O, R: the hash and the joint tensors already built carry over
            for key in ("_hash", "T", "O", "_TO", "_flat_T"):
                if key in self.__dict__ and key not in out.__dict__:
                    object.__setattr__(out, key, self.__dict__[key])
        return out

    def describe(self) -> str:
        return (
            f"{self.name}: {self.n_agents} agents, {self.n_states} states, actions "
            f"{'x'.join(map(str, self.n_actions))}, observations "
            f"{'x'.join(map(str, self.n_observations))}, discount {self.discount:g}, "
            f"alpha {self.alpha:g}, g {self.uncertainty.name}, objective {self.objective.value}"
        )


def model_hash(model: RhoDecPOMDP) -> str:
    """A stable fingerprint of the model's dynamics and rewards (hex SHA-256).

    Hashes the agent sizes ``n_actions``, ``n_observations`` and the bytes of ``T``, ``O`` and
    ``R`` (float64, little-endian, C order): two models built alike on any machine hash alike.
    The settings a command can override (``b0``, ``discount``, ``alpha``, ``uncertainty``,
    ``objective``) and the names are not part of it: a policy file records them beside it.

    A factored model hashes the joint O it stands for (one joint action at a time, never
    whole): its hash is the joint model's; past ``MAX_JOINT_ENTRIES`` joint entries, its
    factors (another stable fingerprint). :func:`factor_observations` keeps the hash.
    """
    cached = model.__dict__.get("_hash")
    if cached is not None:
        return str(cached)
    import json  # (on first use; no OpenSSL for a small model: start-up time, issue #18)

    from rhodec_mav.digest import sha256
    A, S, Z = model.n_joint_actions, model.n_states, model.n_joint_observations
    h = sha256(8 * A * S * (S + Z + 1))  # the bytes of T, O and R
    h.update(json.dumps([list(model.n_actions), list(model.n_observations)]).encode())
    for key in ("T", "O", "R"):
        for chunk in tensor_bytes(model, key):
            h.update(chunk)
    digest = h.hexdigest()
    object.__setattr__(model, "_hash", digest)
    return digest


def tensor_bytes(model: RhoDecPOMDP, key: str) -> Iterator[bytes]:
    """The hashing stream of tensor ``key`` (``T``, ``O``, ``R`` or ``b0``): ``json(shape)``
    then its float64 little-endian C-order bytes, as if the dense tensor were at hand.

    A sparse T or a factored O is streamed one joint action at a time (never built whole),
    so the stream is the dense tensor's; a factored O past ``MAX_JOINT_ENTRIES`` joint entries
    streams ``b"factored"`` and its factors instead.
    """
    import json
    A, S, Z = model.n_joint_actions, model.n_states, model.n_joint_observations
    d = model.__dict__
    if key == "T" and model.T_sparse is not None and "T" not in d:
        sp = model.T_sparse
        yield json.dumps([A, S, S]).encode()
        for a in range(A):
            part = np.zeros((S, S))
            lo, hi = int(sp.indptr[a * S]), int(sp.indptr[(a + 1) * S])
            rows = np.repeat(np.arange(S), np.diff(sp.indptr[a * S:(a + 1) * S + 1]))
            part[rows, sp.indices[lo:hi]] = sp.data[lo:hi]
            yield np.ascontiguousarray(part, dtype="<f8").tobytes()
        return
    if key == "O" and model.factored and "O" not in d:
        fs = model.O_factors
        assert fs is not None
        if A * S * Z <= MAX_JOINT_ENTRIES:
            yield json.dumps([A, S, Z]).encode()
            for a in range(A):
                part = joint_from_factors([f[a] for f in fs])
                yield np.ascontiguousarray(part, dtype="<f8").tobytes()
        else:
            yield b"factored"
            for f in fs:
                yield json.dumps(list(f.shape)).encode()
                yield np.ascontiguousarray(f, dtype="<f8").tobytes()
        return
    arr = np.asarray(getattr(model, key), dtype=float)
    yield json.dumps(list(arr.shape)).encode()
    yield np.ascontiguousarray(arr, dtype="<f8").tobytes()


def factor_observations(
    model: RhoDecPOMDP, tol: float = 1e-12, *, keep_joint: bool = True
) -> RhoDecPOMDP:
    """The model with its observations stored per agent if its joint O factors (to ``tol``
    in every entry, :func:`~rhodec_mav.factored.factor_joint`), else the model itself.

    The factored model keeps the joint model's :func:`model_hash`. With ``keep_joint`` (default)
    it also keeps the joint O it was given as its ``model.O`` (read as given, bit for bit; the
    product of the factors may differ in the last bits); the hot paths use the factors either
    way, and the kernel TO is not built. ``keep_joint=False`` drops it (``model.O`` is then the
    product). One agent, or a model already factored, is returned unchanged.
    """
    if model.factored or model.n_agents < 2:
        return model
    factors = factor_joint(model.O, model.n_observations, tol)  # type: ignore[arg-type]
    if factors is None:
        return model
    digest = model_hash(model)
    out = model.replace(O_factors=factors)
    object.__setattr__(out, "_hash", digest)
    if keep_joint:
        object.__setattr__(out, "O", model.O)
    return out


def _check_sparse(sp: SparseTransitions) -> None:
    """Raise ModelError unless every row of a sparse T is a distribution."""
    if not np.all(np.isfinite(sp.data)):
        raise ModelError("T_sparse has an entry that is not a finite number")
    if np.any(sp.data < 0.0):
        raise ModelError(f"T_sparse has a negative entry ({float(sp.data.min()):g})")
    if np.any(np.diff(sp.indptr) == 0):
        r = int(np.flatnonzero(np.diff(sp.indptr) == 0)[0])
        raise ModelError(f"T[a={r // sp.shape[1]}, s={r % sp.shape[1]}, :] has no entries")
    check_distribution(sp.row_sums()[..., None] * np.array([1.0]), "T", ("a", "s"))


def check_distribution(P: np.ndarray, what: str, axes: tuple[str, ...]) -> None:
    """Raise ModelError unless every row along the last axis of ``P`` is a distribution.

    ``axes`` names the leading indices for the message, e.g. ("a", "s") for T[a, s, :].
    """
    if np.any(P < 0.0):
        idx = tuple(int(k) for k in np.argwhere(P < 0.0)[0])
        raise ModelError(f"{what}[{', '.join(map(str, idx))}] = {P[idx]:g} is negative")
    sums = P.sum(axis=-1)
    bad = np.abs(sums - 1.0) > PROBABILITY_TOLERANCE
    if np.any(bad):
        idx = tuple(int(k) for k in np.argwhere(bad)[0]) if sums.ndim else ()
        where = ", ".join(f"{n}={k}" for n, k in zip(axes, idx, strict=True))
        row = f"{what}[{where}, :]" if where else what
        raise ModelError(
            f"{row} sums to {float(sums[idx]):.10g}, expected 1 "
            f"(tolerance {PROBABILITY_TOLERANCE:g})"
        )


def belief_from(
    values: Sequence[float] | np.ndarray, n_states: int, what: str = "belief"
) -> np.ndarray:
    """Validate a user-supplied belief vector of length ``n_states``."""
    b = np.array(values, dtype=float).reshape(-1)
    if b.shape != (n_states,):
        raise ModelError(f"{what} has {b.size} entries, expected {n_states} (one per state)")
    if not np.all(np.isfinite(b)):
        raise ModelError(f"{what}: NaN and infinity are not probabilities")
    check_distribution(b, what, ())
    return b

"""The ``.dpomdp`` format's vocabulary (the grammar is in :mod:`.dpomdp`): header keys,
token patterns, size limits, :class:`DPOMDPError` and the parse result :class:`ParsedDPOMDP`
(with its validation into a model, :meth:`ParsedDPOMDP.to_model`). Re-exported by
:mod:`.dpomdp`."""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rhodec_mav import model as model_mod
from rhodec_mav.model import (
    PROBABILITY_TOLERANCE,
    ModelError,
    RhoDecPOMDP,
    check_distribution,
    factor_observations,
)
from rhodec_mav.sparse import SparseTransitions, sparse_nbytes

HEADER_KEYS = ("agents", "discount", "values", "states", "start", "actions", "observations")
_HEADER_ORDER = ", ".join(HEADER_KEYS)
_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?\Z")
_INDEX = re.compile(r"\d+\Z")
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_-]*\Z")
_KEY = re.compile(r"([A-Za-z]+)(?:[ \t]+([A-Za-z]+))?[ \t]*:")
_MAX_LISTED_NAMES = 12
#: A row whose stored entries sum to within ``PROBABILITY_TOLERANCE - SUM_MARGIN`` of 1
#: passes the dense check too, whatever the order of the additions (their rounding
#: differs by at most ~2·|S|·ε·Σ|p| ≤ 3e-11 for |S| ≤ 100 000); closer rows are checked on
#: the dense T (:func:`transitions_valid`).
SUM_MARGIN = 1e-9


#: Largest number of agents, states, actions or observations a file may declare.
MAX_COUNT = 100_000
#: Largest number of entries of T and O together (8 bytes each): bounds memory and parse time.
MAX_TENSOR_ENTRIES = 1 << 25


class DPOMDPError(ValueError):
    """A malformed ``.dpomdp`` file: the message is ``"{source}:{line}: {what}"``.

    ``line`` is the 1-based physical line, or None for whole-model problems (then the
    message is ``"{source}: {what}"``).
    """

    def __init__(self, source: str, line: int | None, what: str) -> None:
        self.source = source
        self.line = line
        self.what = what
        super().__init__(f"{source}:{line}: {what}" if line is not None else f"{source}: {what}")


class _OutOfRange(DPOMDPError):
    """A numeric index beyond its range (skipped with a warning when ``strict=False``)."""


def _is_number(token: str) -> bool:
    return _NUMBER.match(token) is not None


def _listing(names: Sequence[str]) -> str:
    if len(names) <= _MAX_LISTED_NAMES:
        return ", ".join(names)
    return ", ".join(names[:_MAX_LISTED_NAMES]) + f", ... ({len(names)} names)"


@dataclass(eq=False)
class ParsedDPOMDP:
    """The content of a ``.dpomdp`` file, before probability validation.

    Tensors (float64, joint indices last agent fastest):
        ``T[a, s, s']``, ``O[a, s', z]``, ``R[s, a]`` (the reward: already negated for
        ``values: cost`` and already reduced by expectation over s', z), ``b0[s]``.
    ``reward_outcome[(s, a)][s', z]`` keeps the file's R(s, a, s', z) (reward sign) for the
    pairs whose reward depended on the end-state or the joint observation.

    The reader gives T in CSR when every ``T`` entry of a big file set one cell
    (:mod:`.dpomdp_sparse_t`): ``T_sparse`` (rows a·|S| + s, explicit zeros kept) and
    ``T=None``; ``parsed.T`` is then its dense form, built on first access (and kept), and
    :meth:`to_model` never builds it for a model that stores T sparse.
    """

    source: str
    agent_names: tuple[str, ...]
    discount: float
    values: str
    state_names: tuple[str, ...]
    action_names: tuple[tuple[str, ...], ...]
    observation_names: tuple[tuple[str, ...], ...]
    n_actions: tuple[int, ...]
    n_observations: tuple[int, ...]
    T: np.ndarray | None
    O: np.ndarray  # noqa: E741 - the paper's name
    R: np.ndarray
    b0: np.ndarray
    reward_outcome: Mapping[tuple[int, int], np.ndarray] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    # Where things were last set, for located validation errors (0 = never set).
    T_lines: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), int), repr=False)
    O_lines: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), int), repr=False)
    start_line: int = field(default=0, repr=False)
    discount_line: int = field(default=0, repr=False)
    last_line: int = field(default=0, repr=False)
    T_sparse: SparseTransitions | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.T is None:
            if self.T_sparse is None:
                raise ValueError("give the transitions: T[a, s, s'] or T_sparse")
            del self.__dict__["T"]  # built on first access (__getattr__)

    def __getattr__(self, name: str) -> Any:
        """``T``: the dense form of ``T_sparse``, built on first access and kept."""
        sp = self.__dict__.get("T_sparse")
        if name == "T" and sp is not None:
            T = sp.dense()
            self.__dict__["T"] = T
            return T
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def T_shape(self) -> tuple[int, ...]:  # noqa: N802 - tensor name
        """The shape (|A|, |S|, |S|) of T (without building a dense T)."""
        if self.T_sparse is not None:
            return tuple(self.T_sparse.shape)
        assert self.T is not None
        return tuple(self.T.shape)

    @property
    def n_agents(self) -> int:
        return len(self.n_actions)

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def default_name(self) -> str:
        """The file stem of ``source`` (``"dpomdp"`` for ``"<string>"``-like sources)."""
        if self.source.startswith("<"):
            return "dpomdp"
        return Path(self.source).stem

    def joint_action_label(self, a: int) -> str:
        idx = np.unravel_index(int(a), self.n_actions)
        return " ".join(self.action_names[i][int(k)] for i, k in enumerate(idx))

    def _check_rows(self, P: np.ndarray, what: str, lines: np.ndarray, inner: str) -> None:
        try:
            check_distribution(P, what, ("a", inner))
        except ModelError as exc:
            bad = (P < 0.0).any(axis=-1) | (np.abs(P.sum(axis=-1) - 1.0) > PROBABILITY_TOLERANCE)
            a, s = (int(k) for k in np.argwhere(bad)[0])
            self._row_error(exc, a, s, lines, inner)

    def _check_sparse_rows(self, sp: SparseTransitions) -> None:
        """:meth:`_check_rows` of T on its CSR (no dense T): the first negative entry
        T[a, s, s'] in (a, s, s') order, else the first row (a, s) whose sum is off by
        more than ``PROBABILITY_TOLERANCE``; the same messages."""
        A, S, _ = sp.shape
        rows = np.repeat(np.arange(A * S), np.diff(sp.indptr))
        neg = np.flatnonzero(sp.data < 0.0)
        if len(neg):
            k = int(neg[0])
            r = int(rows[k])
            exc = ModelError(f"T[{r // S}, {r % S}, {int(sp.indices[k])}] = "
                             f"{float(sp.data[k]):g} is negative")
            self._row_error(exc, r // S, r % S, self.T_lines, "s")
        sums = np.bincount(rows, weights=sp.data, minlength=A * S)
        bad = np.flatnonzero(np.abs(sums - 1.0) > PROBABILITY_TOLERANCE)
        if len(bad):
            r = int(bad[0])
            exc = ModelError(f"T[a={r // S}, s={r % S}, :] sums to {float(sums[r]):.10g}, "
                             f"expected 1 (tolerance {PROBABILITY_TOLERANCE:g})")
            self._row_error(exc, r // S, r % S, self.T_lines, "s")

    def _row_error(self, exc: ModelError, a: int, s: int, lines: np.ndarray, inner: str
                   ) -> None:
        """Raise the located DPOMDPError for the invalid row (a, ``inner`` = s)."""
        where = (
            f"(joint action {a} = '{self.joint_action_label(a)}', "
            f"{inner} = {s} = '{self.state_names[s]}')"
        )
        line = int(lines[a, s])
        if line == 0:
            raise DPOMDPError(
                self.source,
                self.last_line,
                f"{exc} {where}: no entry of the file sets this row",
            ) from None
        raise DPOMDPError(self.source, line, f"{exc} {where}; this line set it last") from None

    def to_model(
        self,
        *,
        name: str | None = None,
        alpha: float = 0.0,
        discount: float | None = None,
        factor: bool = True,
        **kwargs: Any,
    ) -> RhoDecPOMDP:
        """Validate and build the :class:`RhoDecPOMDP` (``discount`` overrides the file's).

        With ``factor`` (default) a joint O that factors over the agents to 1e-12 in every
        entry is stored per agent (:func:`~rhodec_mav.model.factor_observations`; the model
        keeps the joint model's hash); otherwise, or if it does not factor, it stays joint.

        ``kwargs`` go to :class:`RhoDecPOMDP` (``uncertainty``, ``objective``). Raises
        :class:`DPOMDPError` located at the line that last set an invalid row.
        """
        if discount is None:
            discount = self.discount
            if not 0.0 < discount <= 1.0:
                raise DPOMDPError(
                    self.source, self.discount_line, f"discount must be in (0, 1], got {discount:g}"
                )
        sp, transitions = self.T_sparse, None
        if self.T_lines.shape == self.T_shape[:2]:
            if (sp is not None and not transitions_valid(sp)
                    and sp.shape[0] * sp.shape[1] * sp.shape[2] > MAX_TENSOR_ENTRIES):
                self._check_sparse_rows(sp)  # (its dense T is more than the reader accepts)
            if sp is None or not transitions_valid(sp):  # (the dense check: its message)
                self._check_rows(self.T, "T", self.T_lines, "s")
            if sp is not None:  # a valid CSR T: the model's, or its dense form
                transitions = model_transitions(sp, lambda: self.T, model_mod.SPARSE_T_MIN_ENTRIES)
        if self.O_lines.shape == self.O.shape[:2]:
            self._check_rows(self.O, "O", self.O_lines, "s'")
        try:
            check_distribution(self.b0, "b0 (start)", ())
        except ModelError as exc:
            raise DPOMDPError(self.source, self.start_line or None, str(exc)) from None
        try:
            model = RhoDecPOMDP(
                **(transitions or {"T": self.T}),  # type: ignore[arg-type]
                O=self.O,
                R=self.R,
                b0=self.b0,
                n_actions=self.n_actions,
                n_observations=self.n_observations,
                discount=discount,
                alpha=alpha,
                name=self.default_name if name is None else name,
                state_names=self.state_names,
                action_names=self.action_names,
                observation_names=self.observation_names,
                **kwargs,
            )
        except ModelError as exc:
            raise DPOMDPError(self.source, None, str(exc)) from exc
        # observations independent given (s', a), exactly to 1e-12: stored per agent
        return factor_observations(model) if factor else model


def transitions_valid(sp: SparseTransitions) -> bool:
    """Whether every row T[a, s, ·] of ``sp`` surely passes the dense check
    (:func:`rhodec_mav.model.check_distribution`: no negative entry, |Σ − 1| ≤
    ``PROBABILITY_TOLERANCE``), by its stored entries: finite, none negative and each row's
    sum within ``SUM_MARGIN`` inside the tolerance. False means: check the dense T (the
    message and the located line are its)."""
    data = sp.data
    if not bool(np.isfinite(data).all()) or bool((data < 0.0).any()):
        return False
    A, S, _ = sp.shape
    sums = np.bincount(np.repeat(np.arange(A * S), np.diff(sp.indptr)), weights=data,
                       minlength=A * S)
    return bool((np.abs(sums - 1.0) <= PROBABILITY_TOLERANCE - SUM_MARGIN).all())


def model_transitions(sp: SparseTransitions, dense: Callable[[], np.ndarray],
                      min_entries: int) -> dict[str, object]:
    """The transitions the model stores for a valid ``sp``, as keyword arguments of
    :class:`~rhodec_mav.model.RhoDecPOMDP`: ``T_sparse`` (its non-zero entries, as
    :meth:`SparseTransitions.from_dense` of the dense T) when the model would store the
    dense T so (|A|·|S|² ≥ ``min_entries`` and the CSR takes fewer bytes), else ``T`` =
    ``dense()``.

    Parameters
    ----------
    sp
        T[a, s, s'] in CSR over rows a·|S| + s (explicit zeros allowed).
    dense
        Gives the dense T (called only when it is the model's).
    min_entries
        ``rhodec_mav.model.SPARSE_T_MIN_ENTRIES``.
    """
    A, S, S2 = sp.shape
    nz = sp.data != 0.0  # (as np.nonzero: -0.0 is a zero)
    nnz = int(np.count_nonzero(nz))
    if A * S * S2 < min_entries or sparse_nbytes(nnz, A * S) >= 8 * A * S * S2:
        return {"T": dense(), "T_sparse": None}
    if nnz < len(nz):
        rows = np.repeat(np.arange(A * S), np.diff(sp.indptr))
        counts = np.bincount(rows[nz], minlength=A * S)
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        sp = SparseTransitions(sp.shape, indptr, sp.indices[nz], sp.data[nz])
        for arr in (sp.indptr, sp.indices, sp.data):
            arr.setflags(write=False)
    return {"T": None, "T_sparse": sp}

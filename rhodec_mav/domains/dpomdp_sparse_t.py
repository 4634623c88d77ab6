"""The transitions of a ``.dpomdp`` file as they are read: kept sparse while every ``T``
entry sets one cell, dense (as before) from the first entry that sets more.

MADP's big files (Mars, the sparse fire-fighting layout) give T[a, s, s'] as one scalar
line ``T: a : s : s' : p`` per non-zero entry: a few entries per row of |S|. Filling a dense
(|A|, |S|, |S|) array for them (19 MB for Mars: its page faults alone are a quarter of the
read) and converting it back to CSR in the model is avoidable. :class:`TransitionEntries`
keeps each one-cell assignment as its flat cell index

    c = (a·|S| + s)·|S| + s'          (row-major T[a, s, s']: CSR row r = a·|S| + s)

and value, in file order; ``T_lines[a, s]`` (the line that last set a row, for located
errors) is updated at once, exactly as the dense assignment does. Any other ``T`` entry
(a ``*`` or subset field, ``uniform`` / ``identity``, a row or a matrix), or more kept
entries than :data:`MAX_SHARE` of the cells, *materialises* the dense T: the kept
assignments are applied in file order (the last one of a cell wins) and reading goes on
exactly as before. A model of fewer than :data:`MIN_ENTRIES` cells is dense from the start.

Sizes (:func:`check_sizes`, called after the header): only what is dense counts against
``dpomdp_format.MAX_TENSOR_ENTRIES`` (8 bytes each) — O[a, s', z] (|A|·|S|·|Z|) always, and
T (|A|·|S|²) only when it is materialised. A file whose dense T would pass the limit is read
while every T entry sets one cell; the first entry that needs the dense T (or the kept entry
past T's budget ``MAX_TENSOR_ENTRIES`` − |A|·|S|·|Z|: the kept count stays bounded) is
refused there, with a one-line :class:`DPOMDPError` naming its line.

At the end (:meth:`TransitionEntries.result`) the dense T, or the CSR
:class:`~rhodec_mav.sparse.SparseTransitions` of the kept assignments: for each cell its
last value (last wins, as the dense assignment), explicit zeros kept (so its dense form is
the dense reader's T bit for bit, ``-0.0`` included), rows r = a·|S| + s in order, columns
s' increasing within a row. :func:`.dpomdp_format.transitions_valid` checks its rows
without a dense T and :func:`.dpomdp_format.model_transitions` gives what the model stores.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rhodec_mav.domains import dpomdp_format
from rhodec_mav.domains.dpomdp_bulk import assign_scalars, last_wins
from rhodec_mav.domains.dpomdp_format import DPOMDPError
from rhodec_mav.sparse import SparseTransitions

#: Models with fewer cells |A|·|S|² are read into a dense T from the start (the model keeps
#: a dense T below ``rhodec_mav.model.SPARSE_T_MIN_ENTRIES`` = 2^15 anyway). Module
#: constant: the tests set it to 0.
MIN_ENTRIES = 1 << 15
#: More kept one-cell assignments than this share of the cells: the dense T is cheaper.
MAX_SHARE = 0.5


def assign_entry(
    P: np.ndarray,  # noqa: N803 - tensor name
    lines: np.ndarray,
    idx: Sequence[Sequence[int]],
    value: float | np.ndarray,
    line: int,
) -> None:
    """One general ``T`` / ``O`` entry into the dense ``P[a, s, ·]``: ``idx`` the index
    lists of its fields (one: a matrix for every listed a; two: a row; three: cells),
    ``lines[a, s]`` = ``line`` for every row it touches."""
    if len(idx) == 1:  # matrix form: value is (S, S|Z)
        P[list(idx[0])] = value
        lines[list(idx[0])] = line
        return
    aa, ss = idx[0], idx[1]
    if len(idx) == 3:
        tt = idx[2]
        if len(aa) == 1 and len(ss) == 1 and len(tt) == 1:
            P[aa[0], ss[0], tt[0]] = value
            lines[aa[0], ss[0]] = line
            return
        P[np.ix_(aa, ss, tt)] = value
    else:  # row form
        P[np.ix_(aa, ss)] = value
    lines[np.ix_(aa, ss)] = line


def check_sizes(A: int, S: int, Z: int, source: str, line: int) -> int:  # noqa: N803
    """Refuse a header whose dense part cannot be read; return T's dense budget.

    Parameters
    ----------
    A, S, Z
        |A| (joint actions), |S|, |Z| (joint observations).
    source, line
        For the error: the file and the header line (``observations:``).

    The dense O[a, s', z] has |A|·|S|·|Z| entries; a model of fewer than
    :data:`MIN_ENTRIES` T cells also has its dense T[a, s, s'] from the start (|A|·|S|²).
    Their sum must be at most ``MAX_TENSOR_ENTRIES`` (else DPOMDPError at ``line``). The
    return value is the most entries a dense T may have (``MAX_TENSOR_ENTRIES`` −
    |A|·|S|·|Z|): :class:`TransitionEntries` refuses to materialise a bigger one.
    """
    limit = dpomdp_format.MAX_TENSOR_ENTRIES
    t_cells = A * S * S
    dense = A * S * Z + (t_cells if t_cells < MIN_ENTRIES else 0)
    if dense > limit:
        raise DPOMDPError(source, line, f"the model needs |A|·|S|·|Z| = {A * S * Z} observation "
                          f"probabilities ({A} joint actions, {S} states, {Z} joint "
                          f"observations), more than this reader accepts ({limit})")
    return limit - A * S * Z


class TransitionEntries:
    """The ``T`` assignments of a file being read (module docstring).

    Parameters
    ----------
    n_actions, n_states
        |A| (joint) and |S|: T is T[a, s, s'] of shape (|A|, |S|, |S|).
    lines
        ``T_lines[a, s]`` (int64, (|A|, |S|)), updated in place by every assignment.
    dense_limit
        The most entries the dense T may have (:func:`check_sizes`; None: no limit).
    source
        The file's name, for errors.
    """

    def __init__(self, n_actions: int, n_states: int, lines: np.ndarray,
                 dense_limit: int | None = None, source: str = "<string>") -> None:
        self.shape = (n_actions, n_states, n_states)
        self.lines = lines
        self.size = n_actions * n_states * n_states
        self.dense_fits = dense_limit is None or self.size <= dense_limit
        self.cap = self.size if dense_limit is None else dense_limit  # most kept entries
        self.source = source
        self.dense: np.ndarray | None = None if self.size >= MIN_ENTRIES else np.zeros(self.shape)
        self._cells: list[np.ndarray] = []
        self._values: list[np.ndarray] = []
        self._kept = 0

    def materialise(self, line: int = 0) -> np.ndarray:
        """The dense T[a, s, s'] with the kept assignments applied (last wins); reading
        goes on into it. DPOMDPError at ``line`` (the entry that needs it) when the dense T
        would pass the limit."""
        if self.dense is None and not self.dense_fits:
            A, S, _ = self.shape
            raise DPOMDPError(
                self.source, line,
                f"this T entry needs the dense T[a, s, s'] ({A} joint actions x {S}² states "
                f"= {self.size} probabilities, more than this reader accepts "
                f"({dpomdp_format.MAX_TENSOR_ENTRIES}) with O); only one-cell entries "
                "'T: a : s : s' : p' are read sparse")
        if self.dense is None:
            self.dense = np.zeros(self.shape)
            if self._cells:
                cells, values = self._joined()
                keep = last_wins(cells)
                self.dense.reshape(-1)[cells[keep]] = values[keep]
            self._cells, self._values = [], []
        return self.dense

    def add(self, ids: np.ndarray | tuple[np.ndarray, ...], values: np.ndarray,
            line_nos: np.ndarray, rows: np.ndarray | None = None) -> None:
        """Queued single-line entries (ids (a, s, s'); s' = -1 - j: the row-form entry of
        ``rows[j]``), in file order, as :func:`.dpomdp_bulk.assign_scalars`."""
        a, s, t = ids
        if self.dense is None and rows is not None and len(t) and int(t.min()) < 0:
            self.materialise(int(line_nos[int(np.argmax(t < 0))]))
        if self.dense is None and not self.dense_fits:
            self._bound(len(t), line_nos)
        elif self.dense is None and self._kept + len(t) > MAX_SHARE * self.size:
            self.materialise()
        if self.dense is not None:
            assign_scalars(self.dense, self.lines, ids, values, line_nos, rows)
            return
        if not len(t):
            return
        _, S, _ = self.shape
        row = np.asarray(a, dtype=np.int64) * S + s
        self._cells.append(row * S + t)
        self._values.append(np.asarray(values, dtype=float))
        self._kept += len(t)
        # as assign_scalars: in file order, the last line number of a row is its largest
        np.maximum.at(self.lines.reshape(-1), row, line_nos)

    def assign(self, idx: Sequence[Sequence[int]], value: float | np.ndarray, line: int
               ) -> None:
        """One general entry (:func:`assign_entry`): kept if it sets one cell, else the
        dense T is materialised first."""
        if self.dense is None and len(idx) == 3 and all(len(k) == 1 for k in idx) \
                and np.ndim(value) == 0:
            self._bound(1, np.array([line]))
            (a,), (s,), (t,) = idx
            _, S, _ = self.shape
            self._cells.append(np.array([(a * S + s) * S + t], dtype=np.int64))
            self._values.append(np.array([value], dtype=float))
            self._kept += 1
            self.lines[a, s] = line
            return
        assign_entry(self.materialise(line), self.lines, idx, value, line)

    def _bound(self, n: int, line_nos: np.ndarray) -> None:
        """DPOMDPError at the entry past T's budget (``dense_limit`` ≤
        ``MAX_TENSOR_ENTRIES``) of kept entries, when the dense T does not fit (the kept
        entries are then all there is: their count stays bounded)."""
        cap = self.cap
        if self.dense_fits or self._kept + n <= cap:
            return
        raise DPOMDPError(
            self.source, int(line_nos[max(0, cap - self._kept)]),
            f"more than {cap} one-cell T entries (the dense T of {self.size} probabilities "
            "is more than this reader accepts); refused")

    def _joined(self) -> tuple[np.ndarray, np.ndarray]:
        if len(self._cells) == 1:
            return self._cells[0], self._values[0]
        return np.concatenate(self._cells), np.concatenate(self._values)

    def result(self) -> np.ndarray | SparseTransitions:
        """The dense T if materialised, else the CSR of the kept assignments (last wins,
        explicit zeros kept; module docstring)."""
        if self.dense is not None:
            return self.dense
        A, S, _ = self.shape
        if self._cells:
            cells, values = self._joined()
        else:
            cells, values = np.zeros(0, dtype=np.int64), np.zeros(0)
        if len(cells) > 1 and not bool((cells[1:] > cells[:-1]).all()):
            order = np.argsort(cells, kind="stable")  # ties in file order: the last wins
            cells = cells[order]
            last = np.append(cells[1:] != cells[:-1], True)
            cells, values = cells[last], values[order[last]]
        rows = cells // S
        indptr = np.searchsorted(rows, np.arange(A * S + 1)).astype(np.int64)
        out = SparseTransitions(self.shape, indptr, (cells - rows * S).astype(np.int32),
                                np.array(values, dtype=float))
        for arr in (out.indptr, out.indices, out.data):
            arr.setflags(write=False)
        out._cache["flat"] = cells  # (SparseTransitions.flat_indices)
        return out

"""Sparse transition tensors in plain numpy (no scipy: it is not a base dependency).

``SparseTransitions`` holds T[a, s, s'] as compressed rows over the flat row index a·|S| + s
(CSR): ``indptr[r]..indptr[r+1]`` delimit row r's entries, ``indices`` their s', ``data`` the
probabilities. Every row of a valid T is a distribution, so no row is empty. The operations the
hot paths need, each the dense formula it replaces:

* :meth:`left` — P[..., s'] = Σ_s B[..., s] T[a, s, s'] for one joint action (``B @ T[a]``);
* :meth:`left_all` — P[n, a, s'] for every joint action (``B @ T`` over all a);
* :meth:`expect` — Q[s, a] = Σ_{s'} T[a, s, s'] U[s'] (``einsum("ast,t->sa", T, U)``);
* :meth:`row` — T[a, s, :] as a dense vector;
* :meth:`dense` — the full tensor.

Sums run over the stored entries only, so results equal the dense ones up to the order of the
additions (last bits).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Bytes per stored entry (float64 value + int32 column).
ENTRY_BYTES = 12


def sparse_nbytes(nnz: int, rows: int) -> int:
    """Bytes of a CSR tensor with ``nnz`` entries over ``rows`` rows."""
    return ENTRY_BYTES * nnz + 8 * (rows + 1)


@dataclass(frozen=True, eq=False)
class SparseTransitions:
    """T[a, s, s'] in CSR over rows r = a·|S| + s (module docstring).

    Parameters
    ----------
    shape
        (|A|, |S|, |S|).
    indptr
        int64, length |A|·|S| + 1.
    indices
        int32 column (s') of each entry.
    data
        float64 probability of each entry.
    """

    shape: tuple[int, int, int]
    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray
    _cache: dict[str, object] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dense(cls, T: np.ndarray) -> SparseTransitions:  # noqa: N803 - tensor name
        """The nonzero entries of a dense ``T[a, s, s']``."""
        A, S, S2 = T.shape
        flat = T.reshape(A * S, S2)
        rows, cols = np.nonzero(flat)
        counts = np.bincount(rows, minlength=A * S)
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        out = cls((A, S, S2), indptr, cols.astype(np.int32), flat[rows, cols].astype(float))
        for arr in (out.indptr, out.indices, out.data):
            arr.setflags(write=False)
        return out

    @property
    def nnz(self) -> int:
        return int(self.data.size)

    @property
    def nbytes(self) -> int:
        return int(self.indptr.nbytes + self.indices.nbytes + self.data.nbytes)

    def dense(self) -> np.ndarray:
        """The dense T[a, s, s']."""
        A, S, S2 = self.shape
        out = np.zeros((A * S, S2))
        out[self._rows(), self.indices] = self.data
        return out.reshape(A, S, S2)

    def row_sums(self) -> np.ndarray:
        """Σ_{s'} T[a, s, s'] as ``[a, s]``."""
        A, S, _ = self.shape
        return np.add.reduceat(self.data, self.indptr[:-1]).reshape(A, S)

    def _rows(self) -> np.ndarray:
        rows = self._cache.get("rows")
        if rows is None:
            A, S, _ = self.shape
            rows = np.repeat(np.arange(A * S), np.diff(self.indptr))
            self._cache["rows"] = rows
        return rows  # type: ignore[return-value]

    def flat_indices(self) -> np.ndarray:
        """(a·|S| + s)·|S| + s' of each entry (int64), cached."""
        flat = self._cache.get("flat")
        if flat is None:
            flat = self._rows() * self.shape[2] + self.indices
            self._cache["flat"] = flat
        return flat  # type: ignore[return-value]

    def values_at(self, flat: np.ndarray) -> np.ndarray:
        """T at the flat indices ``flat`` (as ``dense().reshape(-1)[flat]``: 0.0 where no
        entry is stored). Needs the entries in increasing flat order (rows in order, columns
        increasing within each, as :meth:`from_dense` builds them)."""
        keys = self.flat_indices()
        flat = np.asarray(flat, dtype=np.int64)
        if not keys.size:
            return np.zeros(flat.shape)
        pos = np.minimum(np.searchsorted(keys, flat), keys.size - 1)
        return np.where(keys[pos] == flat, self.data[pos], 0.0)

    def row(self, a: int, s: int) -> np.ndarray:
        """T[a, s, :] (dense)."""
        r = int(a) * self.shape[1] + int(s)
        out = np.zeros(self.shape[2])
        lo, hi = self.indptr[r], self.indptr[r + 1]
        out[self.indices[lo:hi]] = self.data[lo:hi]
        return out

    def _by_column(self, a: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Entries of action ``a`` (all actions: None) sorted by output column: (source state
        s, value, output column key, start of each non-empty key's run)."""
        key = f"col{a}"
        hit = self._cache.get(key)
        if hit is None:
            A, S, S2 = self.shape
            if a is None:
                lo, hi = 0, self.nnz
            else:
                lo, hi = int(self.indptr[a * S]), int(self.indptr[(a + 1) * S])
            rows = self._rows()[lo:hi]
            src = rows % S
            out_key = self.indices[lo:hi].astype(np.int64)
            if a is None:
                out_key = (rows // S) * S2 + out_key  # column of [a, s'] flattened
            order = np.argsort(out_key, kind="stable")
            sk = out_key[order]
            starts = np.flatnonzero(np.concatenate([[True], sk[1:] != sk[:-1]]))
            hit = (src[order], self.data[lo:hi][order], sk[starts], starts)
            self._cache[key] = hit
        return hit  # type: ignore[return-value]

    def _gather(self, B: np.ndarray, a: int | None, width: int) -> np.ndarray:
        src, val, cols, starts = self._by_column(a)
        out = np.zeros((*B.shape[:-1], width))
        if src.size:
            contrib = B[..., src] * val
            out[..., cols] = np.add.reduceat(contrib, starts, axis=-1)
        return out

    def left(self, B: np.ndarray, a: int) -> np.ndarray:
        """P[..., s'] = Σ_s B[..., s] T[a, s, s'] (``B @ T[a]``)."""
        return self._gather(np.asarray(B, dtype=float), int(a), self.shape[2])

    def left_all(self, B: np.ndarray) -> np.ndarray:
        """P[..., a, s'] = Σ_s B[..., s] T[a, s, s'] for every joint action."""
        A, _, S2 = self.shape
        B = np.asarray(B, dtype=float)
        return self._gather(B, None, A * S2).reshape(*B.shape[:-1], A, S2)

    def left_each(self, B: np.ndarray, acts: np.ndarray) -> np.ndarray:
        """P[..., s'] = Σ_s B[..., s] T[acts[...], s, s'] (one action per row)."""
        B = np.asarray(B, dtype=float)
        acts = np.broadcast_to(np.asarray(acts), B.shape[:-1])
        out = np.zeros((*B.shape[:-1], self.shape[2]))
        for a in np.unique(acts, return_index=True)[0]:  # (plain unique loads numpy.ma)
            rows = acts == a
            out[rows] = self.left(B[rows], int(a))
        return out

    def expect(self, U: np.ndarray) -> np.ndarray:
        """Q[s, a] = Σ_{s'} T[a, s, s'] U[s'] (``einsum("ast,t->sa", T, U)``)."""
        A, S, _ = self.shape
        vals = self.data * np.asarray(U, dtype=float)[self.indices]
        return np.add.reduceat(vals, self.indptr[:-1]).reshape(A, S).T

"""Vectorised parts of the ``.dpomdp`` reader (:mod:`rhodec_mav.domains.dpomdp`).

Single-line entries ``T: a : s : s' : p``, ``O: a : s' : z : p`` and ``R: a : s : s' : z : r``
are the bulk of big files (MADP writes one ``R`` line per (a, s, s')). The reader queues them
and applies them here in one NumPy operation per batch, instead of one indexing operation per
entry.

Semantics kept exactly (module docstring of :mod:`rhodec_mav.domains.dpomdp`): later entries
override earlier ones; an ``R`` entry is a record (a, s, x, y, r) where x = s' and y = z, -1
meaning "every". For one (s, a) the reward block B(s', z) starts at the value b of the last
record with x = y = -1 (0 if none), records before it are void, and each later record
overwrites its cells. The model keeps the expectation

    R(s, a) = Σ_{s', z} T[a, s, s'] O[a, s', z] B(s', z)
            = b · m(a, s) + Σ_records (r − b) · w(record),

with m(a, s) = Σ_{s', z} T O and w the probability of the record's cells (after removing
cells that a later record overwrites). A block that is constant is that constant exactly.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from rhodec_mav.domains import dpomdp_format
from rhodec_mav.domains.dpomdp_format import DPOMDPError, _is_number
from rhodec_mav.sparse import SparseTransitions

#: A character that cannot occur in a number of the format.
_NOT_NUMERIC = re.compile(r"[^0-9eE+\-.\s]")


def floats(tokens: list[str]) -> np.ndarray | None:
    """The tokens as float64, or None when one of them is not a ``.dpomdp`` NUMBER.

    Within the characters ``0-9 e E + - .`` Python's ``float`` accepts exactly the format's
    NUMBER grammar, so one character scan plus ``float`` replaces a regex per token.
    """
    if _NOT_NUMERIC.search(" ".join(tokens)):
        return None
    try:
        return np.array([float(t) for t in tokens], dtype=float)
    except ValueError:
        return None


def last_wins(keys: np.ndarray) -> np.ndarray:
    """Positions of the last occurrence of each distinct key, in increasing order."""
    if len(keys) < 2 or bool((keys[1:] > keys[:-1]).all()):
        return np.arange(len(keys))  # increasing: every key occurs once (files in order)
    if bool((keys[1:] >= keys[:-1]).all()):  # sorted: the last of each run
        return np.append(np.flatnonzero(keys[1:] != keys[:-1]), len(keys) - 1)
    ordered = np.sort(keys)
    if bool((ordered[1:] != ordered[:-1]).all()):
        return np.arange(len(keys))  # distinct
    rev = keys[::-1]
    _, first = np.unique(rev, return_index=True)
    return np.sort(len(keys) - 1 - first)


def assign_scalars(
    P: np.ndarray,
    lines: np.ndarray,
    idx: tuple[np.ndarray, np.ndarray, np.ndarray] | np.ndarray,
    values: np.ndarray,
    line_nos: np.ndarray,
    rows: np.ndarray | None = None,
) -> None:
    """``P[a, s, t] = v`` for queued entries in file order (last wins); ``lines[a, s]``
    becomes the line of the last entry that touched the row. An entry with t = -1 - j is a
    row-form entry: ``P[a, s, :] = rows[j]`` (its value is not used)."""
    a, s, t = idx
    if rows is not None and len(t) and int(t.min()) < 0:
        whole = t < 0
        if bool(whole.all()):  # rows only: the last row of each (a, s) wins
            cells = a * P.shape[1] + s
            keep = last_wins(cells)
            P.reshape(-1, P.shape[2])[cells[keep]] = rows[-1 - t[keep]]
            lines.reshape(-1)[cells[keep]] = line_nos[keep]
            return
        n = P.shape[2]  # rows among scalars: each row as its n scalars, in file order
        count = np.where(whole, n, 1)
        rep = np.repeat(np.arange(len(t)), count)
        col = np.arange(len(rep)) - (np.cumsum(count) - count)[rep]
        row = whole[rep]
        j = np.where(whole, -1 - t, 0)[rep]
        values = np.where(row, rows[j, np.minimum(col, n - 1)], values[rep])
        a, s, t, line_nos = a[rep], s[rep], np.where(row, col, t[rep]), line_nos[rep]
    flat = np.ravel_multi_index((a, s, t), P.shape)
    n = len(flat)
    if n > 1 and int(flat[-1]) - int(flat[0]) == n - 1 and bool((flat[1:] > flat[:-1]).all()):
        P.reshape(-1)[int(flat[0]) : int(flat[-1]) + 1] = values  # one run of cells, in order
    elif n > 1 and _increasing((s * P.shape[0] + a) * P.shape[2] + t):
        P.reshape(-1)[flat] = values  # sorted by (s, a, t) (Mars' file): every cell once
    else:
        keep = last_wins(flat)
        P.reshape(-1)[flat[keep]] = values[keep]
    # entries come in file order, after every entry applied before: the last line number of
    # a row is its largest
    np.maximum.at(lines.reshape(-1), np.ravel_multi_index((a, s), lines.shape), line_nos)


def _increasing(keys: np.ndarray) -> bool:
    """Whether the keys are strictly increasing (so distinct)."""
    return bool((keys[1:] > keys[:-1]).all())


class RewardRecords:
    """The ``R`` entries of a file, in file order, as records (a, s, x, y, r)."""

    def __init__(self) -> None:
        self._chunks: list[tuple[np.ndarray, ...]] = []
        self.a: list[int] = []
        self.s: list[int] = []
        self.x: list[int] = []
        self.y: list[int] = []
        self.r: list[float] = []

    def add_block(
        self, a: np.ndarray, s: np.ndarray, x: np.ndarray, y: np.ndarray, r: np.ndarray
    ) -> None:
        """Append records given as arrays (broadcast together), after the queued scalars."""
        self._flush_lists()
        cols = (a, s, x, y, r)
        if not all(isinstance(v, np.ndarray) and v.ndim == 1 and len(v) == len(a)
                   for v in cols):  # (the bulk entries' columns are kept as they are)
            cols = tuple(np.ravel(v).copy() for v in np.broadcast_arrays(*cols))
        self._chunks.append(tuple(cols[:4]) + (np.asarray(cols[4], dtype=float),))

    def add_entry(self, idx: list[tuple[int, ...]], value: float | np.ndarray, S: int, Z: int
                  ) -> None:
        """Queue the records of one general ``R`` entry: ``idx`` the index lists of a, s and
        (scalar form) s', z or (row form) s' — -1 stands for every s' / every z; S = |S|,
        Z = |Z| (joint)."""
        aa, ss = np.array(idx[0]), np.array(idx[1])
        if len(idx) == 4:  # scalar: -1 stands for every s' / every z
            xx = np.array([-1]) if len(idx[2]) == S else np.array(idx[2])
            yy = np.array([-1]) if len(idx[3]) == Z else np.array(idx[3])
            a, s, x, y = np.ix_(aa, ss, xx, yy)
            self.add_block(a, s, x, y, np.asarray(value, dtype=float))
            return
        block = np.asarray(value, dtype=float)
        if len(idx) == 3:  # row over z for the listed s'
            xx = np.array(idx[2])
            a, s, x, y = np.ix_(aa, ss, xx, np.arange(Z))
            self.add_block(a, s, x, y, block.reshape(1, 1, 1, Z))
        else:  # matrix s' x z
            a, s, x, y = np.ix_(aa, ss, np.arange(S), np.arange(Z))
            self.add_block(a, s, x, y, block.reshape(1, 1, S, Z))

    def _flush_lists(self) -> None:
        if self.a:
            self._chunks.append(
                (
                    np.array(self.a, dtype=np.int64),
                    np.array(self.s, dtype=np.int64),
                    np.array(self.x, dtype=np.int64),
                    np.array(self.y, dtype=np.int64),
                    np.array(self.r, dtype=float),
                )
            )
            self.a, self.s, self.x, self.y, self.r = [], [], [], [], []

    def arrays(self) -> tuple[np.ndarray, ...]:
        self._flush_lists()
        if not self._chunks:
            e = np.zeros(0, dtype=np.int64)
            return e, e, e, e, np.zeros(0)
        if len(self._chunks) == 1:
            return self._chunks[0]
        return tuple(np.concatenate([c[k] for c in self._chunks]) for k in range(5))


class OutcomeBlocks(Mapping[tuple[int, int], np.ndarray]):
    """``{(s, a): B(s', z)}`` for the pairs whose reward depends on s' or z, built on access.

    Blocks are (|S|, |Z|) arrays; ``sign`` is −1 for ``values: cost`` files.
    """

    def __init__(
        self,
        keys: list[tuple[int, int]],
        base: dict[tuple[int, int], float],
        records: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]],
        shape: tuple[int, int],
        sign: float,
    ) -> None:
        self._keys = keys
        self._base = base
        self._records = records
        self._shape = shape
        self._sign = sign

    def __getitem__(self, key: tuple[int, int]) -> np.ndarray:
        if key not in self._base:
            raise KeyError(key)
        block = np.full(self._shape, self._base[key])
        x, y, r = self._records[key]
        for xi, yi, ri in zip(x.tolist(), y.tolist(), r.tolist(), strict=True):
            block[(slice(None) if xi < 0 else xi), (slice(None) if yi < 0 else yi)] = ri
        return self._sign * block if self._sign != 1.0 else block

    def __iter__(self) -> Iterator[tuple[int, int]]:
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)


def reduce_rewards(
    records: RewardRecords, T: np.ndarray | SparseTransitions,
    O: np.ndarray,  # noqa: E741 - the paper's name
) -> tuple[np.ndarray, dict[tuple[int, int], tuple[float, tuple[np.ndarray, ...]]]]:
    """R[s, a] from the records (module docstring), and the outcome-dependent pairs.

    ``T[a, s, s']`` dense or in CSR (:mod:`.dpomdp_sparse_t`: entries in flat order): the
    same sums either way (a CSR T is made dense only for the records :func:`_rows_only`
    does not cover). Returns ``(R, detail)`` with ``detail[(s, a)] = (b, (x, y, r))`` for
    the pairs whose block is not constant (records deduplicated, in an order where none
    overlaps another).
    """
    A, S, Z = O.shape
    R = np.zeros((S, A))
    a, s, x, y, r = records.arrays()
    if len(a) == 0:
        return R, {}
    if bool((y < 0).all()) and bool((x >= 0).all()):
        got = _rows_only(a, s, x, r, T, O)
        if got is not None:
            return got
    n = len(a)
    seq = np.arange(n)
    pair = s * A + a
    full = (x < 0) & (y < 0)
    base = np.zeros(S * A)
    full_seq = np.full(S * A, -1, dtype=np.int64)
    if full.any():
        fi = np.flatnonzero(full)
        keep = fi[last_wins(pair[fi])]
        base[pair[keep]] = r[keep]
        full_seq[pair[keep]] = seq[keep]
    R.reshape(-1)[:] = base
    if full_seq.max() >= 0:  # records before a pair's last plain entry are void
        live = ~full & (seq > full_seq[pair])
        if not live.any():
            return R, {}
        a, s, x, y, r, pair = (v[live] for v in (a, s, x, y, r, pair))
    if isinstance(T, SparseTransitions) and T.shape[0] * T.shape[1] * T.shape[2] <= \
            dpomdp_format.MAX_TENSOR_ENTRIES:
        T = T.dense()  # (the dense sums, as before; a bigger T stays CSR: _sparse_weights)
    kind = np.where(x < 0, 2, np.where(y < 0, 1, 0))  # 0 cell, 1 row (all z), 2 column
    # pairs with several kinds: expand their rows and columns into cells
    kinds_of_pair = np.zeros((S * A, 3), dtype=bool)
    kinds_of_pair[pair, kind] = True
    mixed = kinds_of_pair.sum(axis=1) > 1
    if mixed.any():
        m = mixed[pair]
        keep_a = [a[~m]], [s[~m]], [x[~m]], [y[~m]], [r[~m]], [kind[~m]]
        order: list[np.ndarray] = [np.flatnonzero(~m)]
        for k, width in ((0, 1), (1, Z), (2, S)):
            sel = np.flatnonzero(m & (kind == k))
            if len(sel) == 0:
                continue
            rep = np.repeat(sel, width)
            fill = np.tile(np.arange(width), len(sel))
            xs = x[rep] if k != 2 else fill
            ys = y[rep] if k != 1 else fill
            extra = (a[rep], s[rep], xs, ys, r[rep], np.zeros_like(rep))
            for lst, val in zip(keep_a, extra, strict=True):
                lst.append(val)
            order.append(rep)
        pos = np.concatenate(order)
        ordering = np.argsort(pos, kind="stable")  # back to file order
        a, s, x, y, r, kind = (np.concatenate(v)[ordering] for v in keep_a)
        pair = s * A + a
    key = (pair * 3 + kind) * ((S + 1) * (Z + 1)) + (x + 1) * (Z + 1) + (y + 1)
    keep = last_wins(key)
    if len(keep) < len(key):  # drop the overwritten records
        a, s, x, y, r, kind, pair = (v[keep] for v in (a, s, x, y, r, kind, pair))
    b = base[pair]
    osum = O.sum(axis=2)  # (A, S')
    if isinstance(T, SparseTransitions):
        w, mass = _sparse_weights(T, O, osum, a, s, x, y, kind)
    else:
        w = np.empty(len(a))
        c = kind == 0
        w[c] = T[a[c], s[c], x[c]] * O[a[c], x[c], y[c]]
        c = kind == 1
        w[c] = T[a[c], s[c], x[c]] * osum[a[c], x[c]]
        c = kind == 2
        if c.any():
            w[c] = np.einsum("ij,ij->i", T[a[c], s[c], :], O[a[c], :, y[c]])
        mass = np.einsum("ast,at->as", T, osum)  # (A, S)
    count = np.bincount(pair, minlength=S * A)
    touched = np.flatnonzero(count)
    total = np.bincount(pair, weights=(r - b) * w, minlength=S * A)
    ta, ts = touched % A, touched // A
    value = base[touched] * mass[ta, ts] + total[touched]
    # constant blocks: every record equal to the base, or one value covering every cell
    r0 = np.zeros(S * A)
    r0[pair] = r  # one record's value per pair
    differs = np.bincount(pair, weights=(r != r0[pair]), minlength=S * A)
    cells = np.array([S * Z, S, Z])
    pair_kind = np.zeros(S * A, dtype=np.int64)
    pair_kind[pair] = kind
    same = differs[touched] == 0
    covers = count[touched] == cells[pair_kind[touched]]
    const_value = np.where(r0[touched] == base[touched], base[touched], r0[touched])
    constant = same & ((r0[touched] == base[touched]) | covers)
    R[ts, ta] = np.where(constant, const_value, value)
    detail: dict[tuple[int, int], tuple[float, tuple[np.ndarray, ...]]] = {}
    varying = touched[~constant]
    if len(varying):
        order = np.argsort(pair, kind="stable")
        sp = pair[order]
        starts = np.searchsorted(sp, varying, side="left")
        ends = np.searchsorted(sp, varying, side="right")
        for p_, lo, hi in zip(varying.tolist(), starts.tolist(), ends.tolist(), strict=True):
            sel = order[lo:hi]
            detail[(p_ // A, p_ % A)] = (float(base[p_]), (x[sel], y[sel], r[sel]))
    return R, detail


def _sparse_weights(
    T: SparseTransitions, O: np.ndarray, osum: np.ndarray,  # noqa: E741, N803
    a: np.ndarray, s: np.ndarray, x: np.ndarray, y: np.ndarray, kind: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reduce_rewards`' record weights and masses from a CSR T (never dense):

        w = T[a, s, x] O[a, x, y]                (kind 0, a cell),
        w = T[a, s, x] Σ_z O[a, x, z]            (kind 1, a row: every z),
        w = Σ_{s'} T[a, s, s'] O[a, s', y]       (kind 2, a column: every s'),
        m[a, s] = Σ_{s'} T[a, s, s'] Σ_z O[a, s', z],

    summed over the stored entries only (equal to the dense sums up to rounding).

    Parameters
    ----------
    T
        T[a, s, s'] in CSR (rows a·|S| + s).
    O, osum
        O[a, s', z] and Σ_z O[a, s', z] as ``[a, s']``.
    a, s, x, y, kind
        The records (x = s', y = z; -1 where ``kind`` says "every").
    """
    A, S, _ = T.shape
    w = np.zeros(len(a))
    cell = kind != 2
    flat = (a[cell] * S + s[cell]) * S + x[cell]
    tv = T.values_at(flat)
    w[cell] = tv * np.where(kind[cell] == 0, O[a[cell], x[cell], np.maximum(y[cell], 0)],
                            osum[a[cell], x[cell]])
    col = np.flatnonzero(kind == 2)
    if len(col):
        r = a[col] * S + s[col]
        lo, counts = T.indptr[r], T.indptr[r + 1] - T.indptr[r]
        rep = np.repeat(np.arange(len(col)), counts)
        e = lo[rep] + (np.arange(len(rep)) - np.repeat(np.cumsum(counts) - counts, counts))
        terms = T.data[e] * O[a[col][rep], T.indices[e], y[col][rep]]
        w[col] = np.bincount(rep, weights=terms, minlength=len(col))
    rows = np.repeat(np.arange(A * S), np.diff(T.indptr))
    mass = np.bincount(rows, weights=T.data * osum[rows // S, T.indices],
                       minlength=A * S).reshape(A, S)
    return w, mass


def _rows_only(
    a: np.ndarray, s: np.ndarray, x: np.ndarray, r: np.ndarray,
    T: np.ndarray | SparseTransitions, O: np.ndarray,  # noqa: E741 - the paper's name
) -> tuple[np.ndarray, dict[tuple[int, int], tuple[float, tuple[np.ndarray, ...]]]] | None:
    """:func:`reduce_rewards` when every record is a row ``R: a : s : s' : * : r`` (MADP's
    layout), each (a, s, s') once, sorted by (a, s): the same result in fewer passes (no
    base, nothing overwritten: R(s, a) = Σ_{s'} T[a, s, s'] (Σ_z O[a, s', z]) r, or r
    itself when every s' has the same r); None when the records are not so."""
    A, S, Z = O.shape
    osum = O.sum(axis=2)  # (A, S')
    if len(a) == A * S * S and a[0] == 0 and a[-1] == A - 1 and _in_grid_order(a, s, x, A, S):
        return _grid(r.reshape(A, S, S), T, osum)
    row = a * S + s  # (a, s) in file order
    cell = row * S + x
    if len(cell) > 1 and not bool((cell[1:] > cell[:-1]).all()):
        return None
    w = (T.values_at(cell) if isinstance(T, SparseTransitions) else T.reshape(-1)[cell]
         ) * osum.reshape(-1)[a * S + x]
    w *= r
    total = np.bincount(row, weights=w, minlength=A * S)
    bounds = np.searchsorted(row, np.arange(A * S + 1))
    count = np.diff(bounds)
    touched = np.flatnonzero(count)
    first = r[bounds[touched]]
    same = np.bincount(row, weights=(r != np.repeat(first, count[touched])),
                       minlength=A * S)[touched] == 0
    constant = same & ((first == 0.0) | (count[touched] == S))
    ta, ts = touched // S, touched % S
    R = np.zeros((S, A))
    R[ts, ta] = np.where(constant, first, total[touched])
    detail: dict[tuple[int, int], tuple[float, tuple[np.ndarray, ...]]] = {}
    y = np.full(len(x), -1, dtype=x.dtype)
    for t, lo, hi in zip(touched[~constant].tolist(), bounds[touched[~constant]].tolist(),
                         bounds[touched[~constant] + 1].tolist(), strict=True):
        detail[(t % S, t // S)] = (0.0, (x[lo:hi], y[lo:hi], r[lo:hi]))
    return R, detail


def _in_grid_order(a: np.ndarray, s: np.ndarray, x: np.ndarray, A: int, S: int) -> bool:
    """Whether the records (a, s, s') of an A·S·S list are every (a, s, s') once, in order:
    a[i, ·, ·] = i, s[·, j, ·] = j, x[·, ·, k] = k over the (A, S, S) grid (no cell index
    array)."""
    return (bool((a.reshape(A, S * S) == np.arange(A)[:, None]).all())
            and bool((s.reshape(A, S, S) == np.arange(S)[:, None]).all())
            and bool((x.reshape(A * S, S) == np.arange(S)).all()))


def _grid(r: np.ndarray, T: np.ndarray | SparseTransitions, osum: np.ndarray
          ) -> tuple[np.ndarray, dict[tuple[int, int], tuple[float, tuple[np.ndarray, ...]]]]:
    """:func:`_rows_only` for records r[a, s, s'] covering every (a, s, s') in order: the
    same sums (sequential over s', as ``np.bincount``) over the arrays' shapes; over the
    non-zero T[a, s, s'] only when they are few and every r and Σ_z O is finite (a zero
    term changes at most the sign of a zero partial sum, and the sums start at +0.0)."""
    A, S, _ = r.shape
    if isinstance(T, SparseTransitions):  # its non-zero entries, in flat order
        keep = T.data != 0.0
        nz, tv = T.flat_indices()[keep], T.data[keep]
        size = r.size
    else:
        nz = np.flatnonzero(T)
        tv, size = T.reshape(-1)[nz], T.size
    if 2 * len(nz) < size and bool(np.isfinite(osum).all()) and bool(np.isfinite(r).all()):
        w = tv * osum.reshape(-1)[nz // (S * S) * S + nz % S]
        w *= r.reshape(-1)[nz]
        total = np.bincount(nz // S, weights=w, minlength=A * S).reshape(A, S)
    else:
        if isinstance(T, SparseTransitions):
            T = T.dense()
        w = T * osum[:, None, :]
        w *= r
        np.cumsum(w, axis=2, out=w)
        total = w[:, :, -1] + 0.0  # (bincount's sums start at +0.0)
    first = r[:, :, 0]
    constant = (r == first[:, :, None]).all(axis=2)
    R = np.where(constant, np.where(first == 0.0, 0.0, first), total).T.copy()
    x = np.arange(S)
    y = np.full(S, -1)
    va, vs = np.nonzero(~constant)
    detail = {
        (s_, a_): (0.0, (x, y, r[a_, s_])) for a_, s_ in zip(va.tolist(), vs.tolist(), strict=True)
    }
    return R, detail


def quick_field(parser: Any, kind: str, text: str) -> int | None:
    """The index of a field of a scalar entry in its common forms — a state name or index
    (kind ``s``), one name or index per agent or a joint index (``a`` / ``z``: joint
    indices last agent fastest) — or None: every other text (``*``, a subset, an error)
    takes the general path of the ``parser`` (a :class:`.dpomdp_parser._Parser` past its
    header). The same index as that path, without its message-building (a name is never
    an index: names start with a letter)."""
    if kind == "s":
        k = parser.state_index.get(text)
        if k is None and text.isascii() and text.isdigit() and int(text) < len(parser.states):
            return int(text)
        return k
    sizes, lookup = ((parser.n_actions, parser.action_index) if kind == "a"
                     else (parser.n_obs, parser.obs_index))
    tokens = text.split()
    if len(tokens) != len(sizes):
        if (len(tokens) == 1 and tokens[0].isascii() and tokens[0].isdigit()
                and int(tokens[0]) < math.prod(sizes)):
            return int(tokens[0])
        return None
    flat = 0
    for tok, size, names in zip(tokens, sizes, lookup, strict=True):
        k = names.get(tok)
        if k is None:
            if not (tok.isascii() and tok.isdigit()) or int(tok) >= size:
                return None
            k = int(tok)
        flat = flat * size + k
    return flat


#: The first character of a NUMBER.
_NUMBER_START = frozenset("0123456789+-.")
#: Field kinds of the single-line scalar entries.
SCALAR_KINDS = {"T": ("a", "s", "s"), "O": ("a", "s", "z"), "R": ("a", "s", "s", "z")}
#: A field that is a strict subset or invalid: the entry takes the general path.
GENERAL = -9


class ScalarEntries:
    """The single-line scalar entries of a file body, found and indexed in bulk.

    ``body`` is the list of (line number, text) after the header; ``resolve(kind, text)``
    maps one field to k ≥ 0, −1 (every item) or :data:`GENERAL`. An entry is *fast* when
    it is ``T: a : s : s' : p`` / ``O: a : s' : z : p`` with single items, or
    ``R: a : s : x : y : r`` with single a, s and x, y single or ``*``, and its value starts
    like a number. Fast entries are applied by the parser in file order, interleaved with
    the general entries (:meth:`take`).
    """

    def __init__(
        self, body: list[tuple[int, str]], resolve, source: str, value_names: Mapping[str, str]  # noqa: ANN001
    ) -> None:
        self.body, self.source, self.value_names = body, source, value_names
        parts = [text.split(":") for _, text in body]
        n = len(parts)
        self.fast = np.zeros(n, dtype=bool)
        self.index: dict[str, np.ndarray] = {}
        self.ids: dict[str, np.ndarray] = {}
        self.values: dict[str, list[str]] = {}
        self.done: dict[str, int] = {}
        caches: dict[str, dict[str, int]] = {"a": {}, "s": {}, "z": {}}
        shape = {(key, len(kinds) + 2): key for key, kinds in SCALAR_KINDS.items()}
        heads = [shape.get((p[0].rstrip(), len(p))) for p in parts]
        where: dict[str | None, list[int]] = {key: [] for key in SCALAR_KINDS}
        for i, h in enumerate(heads):
            if h is not None:
                where[h].append(i)
        for key, kinds in SCALAR_KINDS.items():
            cand = where[key]
            rows = [parts[i] for i in cand]
            values = [p[-1].strip() for p in rows]
            ok = np.array([v[:1] in _NUMBER_START for v in values], dtype=bool)
            cols = []
            for f, kind in enumerate(kinds, 1):
                cache = caches[kind]
                col = [p[f] for p in rows]
                for text in set(col).difference(cache):
                    cache[text] = resolve(kind, text)
                cols.append(np.array([cache[x] for x in col], dtype=np.int64).reshape(-1))
            ids = np.stack(cols) if cols and len(cand) else np.zeros((len(kinds), 0), np.int64)
            if key == "R":
                ok &= (ids[0] >= 0) & (ids[1] >= 0) & (ids[2] >= -1) & (ids[3] >= -1)
            else:
                ok &= (ids >= 0).all(axis=0)
            keep = np.flatnonzero(ok)
            self.index[key] = np.asarray(cand, dtype=np.int64)[keep]
            self.ids[key] = ids[:, keep]
            self.values[key] = [values[k] for k in keep.tolist()]
            self.done[key] = 0
            self.fast[self.index[key]] = True
        self._general = np.flatnonzero(~self.fast)

    def next_general(self, i: int) -> int:
        """The first body index ≥ i that is not a fast entry (len(body) if none)."""
        k = int(np.searchsorted(self._general, i))
        return int(self._general[k]) if k < len(self._general) else len(self.fast)

    def take(self, key: str, upto: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The not yet applied fast ``key`` entries before body index ``upto``:
        (ids (k, n), values, line numbers); a value that is not a number raises
        :class:`DPOMDPError` at the first such entry."""
        lo = self.done[key]
        hi = int(np.searchsorted(self.index[key], upto))
        self.done[key] = max(lo, hi)
        values, where = self.values[key][lo:hi], self.index[key][lo:hi]
        v = floats(values) if values else np.zeros(0)
        if v is None:
            for tok, b in zip(values, where.tolist(), strict=True):
                if not _is_number(tok):
                    no, text = self.body[b]
                    raise DPOMDPError(
                        self.source, no,
                        f"{text!r}: the {self.value_names[key]}: {tok!r} is not a number",
                    )
        assert v is not None
        nos = np.array([self.body[b][0] for b in where.tolist()], dtype=np.int64)
        return self.ids[key][:, lo:hi], v, nos

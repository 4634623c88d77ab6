"""Lines of numbers converted once per distinct text, for the line-template scan of
:mod:`.dpomdp_fastscan`.

Matrix files repeat their rows: the 432-state fire-fighting file in the matrix layout has
3 889 rows of 432 numbers and 182 distinct ones (a deterministic transition is a row of
zeros with one 1.0). :class:`DistinctLines` keys each line by its bytes (a dict of the line
texts), converts the distinct lines only — joined by newlines, with
:class:`.dpomdp_numbers.NumberLines` — and hands every physical line the numbers of its
text: the same numbers, the same ``valid`` verdict (it depends on a line's bytes only).
This is the numpy path's; the compiled kernels copy a repeated row themselves
(``_dpomdp_kernels.c``, ``number_lines``).
"""

from __future__ import annotations

import numpy as np

from rhodec_mav.domains.dpomdp_numbers import NumberLines

#: Lines sampled to decide whether the lines repeat (:func:`repeats`).
SAMPLE = 64


def repeats(data: bytes, starts: np.ndarray, ends: np.ndarray, rows: np.ndarray) -> bool:
    """Whether :data:`SAMPLE` lines spread over ``rows`` (at least that many) hold a
    repeated text."""
    if len(rows) < SAMPLE:
        return False
    pick = rows[:: len(rows) // SAMPLE][:SAMPLE]
    texts = {data[a:b] for a, b in zip(starts[pick].tolist(), ends[pick].tolist(), strict=True)}
    return len(texts) < len(pick)


class DistinctLines:
    """The interface of :class:`.dpomdp_numbers.NumberLines` (``ok``, ``valid``,
    :meth:`row`, :meth:`block`, :meth:`counts`, :meth:`rows_of`, by physical line index
    r = line number − 1) for the non-empty lines ``rows``, each distinct text converted
    once by a :class:`.dpomdp_numbers.NumberLines` over the distinct texts. ``ok``
    as NumberLines over ``rows``: at least ``min_bytes`` bytes in all, and convertible."""

    def __init__(self, data: bytes, starts: np.ndarray, ends: np.ndarray, rows: np.ndarray,
                 min_bytes: int) -> None:
        self.ok = len(rows) > 0 and int((ends[rows] - starts[rows]).sum()) >= min_bytes
        if not self.ok:
            return
        texts = [data[a:b] for a, b in zip(starts[rows].tolist(), ends[rows].tolist(),
                                           strict=True)]
        index = {t: i for i, t in enumerate(dict.fromkeys(texts))}  # (in code order)
        code = np.fromiter(map(index.__getitem__, texts), dtype=np.int64, count=len(rows))
        joined = b"\n".join(index) + b"\n"
        lens = np.fromiter(map(len, index), dtype=np.int64, count=len(index))
        ends_d = np.cumsum(lens + 1) - 1
        inner = NumberLines(joined, np.frombuffer(joined, dtype=np.uint8), ends_d - lens,
                            ends_d, np.arange(len(index)), 0)
        self.ok = inner.ok
        if not self.ok:
            return
        self.inner = inner
        self.code = np.full(len(ends) + 1, -1, dtype=np.int64)  # by physical line index
        self.code[rows] = code
        self.valid = np.zeros(len(ends) + 1, dtype=bool)
        self.valid[rows] = inner.valid[code]

    def row(self, no: int) -> np.ndarray | None:
        """The numbers of physical line ``no`` if it was converted, else None."""
        if not self.valid[no - 1]:
            return None
        return self.inner.row(int(self.code[no - 1]) + 1)

    def counts(self, r: np.ndarray) -> np.ndarray:
        """The number of tokens of the lines r (-1 for a line not among the rows)."""
        c = self.code[r]
        return np.where(c >= 0, self.inner.counts(np.maximum(c, 0)), -1)

    def rows_of(self, r: np.ndarray, cols: int) -> np.ndarray:
        """The (len(r), cols) numbers of the valid lines r of ``cols`` numbers each."""
        c = self.code[r]
        distinct, inverse = np.unique(c, return_inverse=True)
        return self.inner.rows_of(distinct, cols)[inverse]

    def block(self, nos: list[int], cols: int) -> np.ndarray | None:
        """The (len(nos), cols) matrix of the lines ``nos`` when each was converted and has
        ``cols`` numbers, else None."""
        r = np.array(nos, dtype=np.int64) - 1
        if not self.valid[r].all():
            return None
        c, off = self.code[r], self.inner.off
        first = off[c]
        if not bool((off[c + 1] - first == cols).all()):
            return None
        if len(r) * cols <= 1 << 16:  # small: one gather
            return self.inner.values[first[:, None] + np.arange(cols)]
        return self.rows_of(r, cols)

"""Lines of numbers converted in bulk (the rows of ``T: a :`` / ``O: a :`` matrices and of
row-form entries): :class:`NumberLines`, each distinct token text converted once, the most
frequent token compared in one pass (:func:`_common_token`). Used by
:mod:`.dpomdp_fastscan` (directly, or once per distinct line text through
:class:`.dpomdp_lines.DistinctLines`).

:class:`CompiledNumberLines` gives the same answers by the compiled helper
(C, one pass over the bytes of the lines, :mod:`.dpomdp_kernels`) when the install built
it; else the numpy path reads the lines."""

from __future__ import annotations

from collections import Counter

import numpy as np

from rhodec_mav.domains import dpomdp_kernels
from rhodec_mav.domains.dpomdp_keys import _LOW, _WIDE, _Collision, _Words, short_keys
from rhodec_mav.domains.dpomdp_scan import _NUMBER_BYTES

#: ``bytes.translate`` table of :class:`NumberLines`: blanks 0, NUMBER characters 1,
#: ``\n`` 2, anything else 3 (odd: part of a token; the line is not converted).
_CLASS = bytes(0 if c in b" \t" else 1 if c in _NUMBER_BYTES else 2 if c == 10 else 3
               for c in range(256))




def _common_token(data: bytes, ts: np.ndarray, tlen: np.ndarray) -> str | None:
    """The token of at most 8 bytes that makes half of 128 tokens spread over the text, if
    it is a NUMBER (by the translate check and ``float``), else None."""
    step = max(1, len(ts) // 128)
    k = len(ts[::step])
    if not k:
        return None
    counts = Counter(data[a : a + b] for a, b in zip(ts[::step].tolist(), tlen[::step].tolist(),
                                                       strict=True) if b <= 8)
    if not counts:
        return None
    top, count = counts.most_common(1)[0]
    if 2 * count < k or top.translate(None, _NUMBER_BYTES):
        return None
    try:
        float(top)
    except ValueError:
        return None
    return top.decode("ascii")


class NumberLines:
    """Bulk conversion of the lines of numbers among the lines ``rows`` (line r holds the
    bytes [starts[r], ends[r]), ends[r] its ``\\n``); ``ok`` False when there is too little
    to convert.

    A line qualifies when its bytes are NUMBER characters and blanks only and each of its
    blank-separated tokens (``str.split``) is a number by Python's ``float``, as the
    line-by-line reader's ``floats``; each distinct token text is converted once (tokens of
    at most 8 bytes keyed by one word, longer ones by :func:`text_keys`)."""

    def __init__(self, data: bytes, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                 rows: np.ndarray, min_bytes: int = 1 << 16) -> None:
        n = len(buf)
        rows = rows[ends[rows] > starts[rows]]
        self.ok = len(rows) > 0 and int((ends[rows] - starts[rows]).sum()) >= min_bytes
        if not self.ok:
            return
        lo, hi = int(starts[rows[0]]), int(ends[rows[-1]]) + 1
        cls = np.frombuffer(data[lo:hi].translate(_CLASS), dtype=np.uint8)
        # every line in [lo, hi) outside ``rows`` has a ':' (a scalar entry): class 3
        valid = np.zeros(len(ends) + 1, dtype=bool)  # by line index
        valid[rows] = True
        bad = np.flatnonzero(cls == 3)
        if len(bad):
            valid[np.searchsorted(ends, bad + lo)] = False
        solid = (cls & 1).view(bool)
        edge = np.empty(len(cls) + 1, dtype=bool)
        edge[0], edge[-1] = solid[0], solid[-1]
        np.not_equal(solid[1:], solid[:-1], out=edge[1:-1])
        bounds = np.flatnonzero(edge).reshape(-1, 2)  # (start, end) of each token
        ts, tlen = bounds[:, 0] + lo, bounds[:, 1] - bounds[:, 0]
        del bounds, edge, solid
        words = _Words(data)
        wide = np.flatnonzero(tlen > _WIDE)
        if len(wide):
            valid[np.searchsorted(ends, ts[wide])] = False
            tlen[wide] = _WIDE
        common = _common_token(data, ts, tlen)
        if common is None:
            values, rest = np.empty(len(ts)), np.arange(len(ts))
        else:  # the most frequent token ("0.0" of sparse matrices) compared in one pass
            top = common.encode("ascii")
            hit = (words[ts] & _LOW[len(top)]) == np.uint64(int.from_bytes(top, "little"))
            hit &= tlen == len(top)
            values, rest = np.full(len(ts), float(common)), np.flatnonzero(~hit)
        if len(rest):
            rts, rlen = ts[rest], tlen[rest]
            try:
                codes, rep = short_keys(words, rts, rlen)
            except _Collision:
                self.ok = False
                return
            table = np.zeros(len(rep))
            good = np.ones(len(rep), dtype=bool)
            for c, (a, k) in enumerate(zip(rts[rep].tolist(), rlen[rep].tolist(), strict=True)):
                try:
                    table[c] = float(data[a : a + k])
                except ValueError:
                    good[c] = False
            if not good.all():
                valid[np.searchsorted(ends, rts[~good[codes]])] = False
            values[rest] = table[codes]
        self.values = values
        self.valid = valid
        # tokens of line r: values[off[r] : off[r + 1]] (lines outside [lo, hi): none)
        self.off = np.searchsorted(ts, np.append(starts, n))

    def row(self, no: int) -> np.ndarray | None:
        """The numbers of physical line ``no`` if it was converted, else None."""
        if not self.valid[no - 1]:
            return None
        return self.values[self.off[no - 1] : self.off[no]]

    def counts(self, r: np.ndarray) -> np.ndarray:
        """The number of tokens of the lines of index r."""
        return self.off[r + 1] - self.off[r]

    def rows_of(self, r: np.ndarray, cols: int) -> np.ndarray:
        """The (len(r), cols) numbers of the valid lines r of ``cols`` numbers each (one
        slice when their numbers are one run: nothing converted between)."""
        first = self.off[r]
        if len(r) and int(self.off[r[-1] + 1]) - int(first[0]) == len(r) * cols:
            return self.values[int(first[0]) : int(first[0]) + len(r) * cols].reshape(-1, cols)
        return self.values[first[:, None] + np.arange(cols)]

    def block(self, nos: list[int] | range, cols: int) -> np.ndarray | None:
        """The (len(nos), cols) matrix of the lines ``nos`` (increasing) when each was
        converted and has ``cols`` numbers, else None."""
        if isinstance(nos, range):  # consecutive lines: slices
            a, b = nos.start - 1, nos.stop - 1
            off = self.off[a : b + 1]
            if not (self.valid[a:b].all() and (np.diff(off) == cols).all()):
                return None
            return self.values[int(off[0]) : int(off[-1])].reshape(b - a, cols)
        r = np.array(nos, dtype=np.int64) - 1
        first, last = self.off[r], self.off[r + 1]
        if not (self.valid[r].all() and ((last - first) == cols).all()
                and (first[1:] == last[:-1]).all()):
            return None
        return self.values[first[0] : last[-1]].reshape(len(nos), cols)


class CompiledNumberLines:
    """:class:`NumberLines`'s interface (``ok``, ``valid``, :meth:`row`, :meth:`counts`,
    :meth:`rows_of`, :meth:`block`, by physical line index r = line number − 1) by the
    compiled helper: the lines ``rows`` converted in one pass in C, each token to
    ``float(token)`` bit for bit (``_dpomdp_kernels.c``). A line is valid as in
    NumberLines (blanks and NUMBER characters only, every token a number); a line
    outside ``rows`` or not valid has no tokens here (NumberLines counts the tokens of
    such lines, but no caller reads the count of a line that is not valid).

    Parameters
    ----------
    data : the text; line r is ``data[starts[r] : ends[r]]``, ``ends[r]`` its ``\\n``
    starts, ends : int64 arrays, one entry per line
    rows : increasing int64 line indices to convert
    min_bytes : ``ok`` is False when the non-empty ``rows`` hold fewer bytes (as NumberLines)
    """

    def __init__(self, data: bytes, starts: np.ndarray, ends: np.ndarray, rows: np.ndarray,
                 min_bytes: int = 1 << 16) -> None:
        rows = rows[ends[rows] > starts[rows]]
        kernels = dpomdp_kernels.KERNELS
        self.ok = (kernels is not None and len(rows) > 0
                   and int((ends[rows] - starts[rows]).sum()) >= min_bytes)
        if not self.ok:
            return
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        values, counts, valid = kernels.number_lines(
            data, np.ascontiguousarray(starts, dtype=np.int64),
            np.ascontiguousarray(ends, dtype=np.int64), rows)
        self.values = np.frombuffer(values, dtype=np.float64)
        per_line = np.zeros(len(ends) + 1, dtype=np.int64)
        per_line[rows] = np.frombuffer(counts, dtype=np.int64)
        # tokens of line r: values[off[r] : off[r + 1]]
        self.off = np.zeros(len(ends) + 2, dtype=np.int64)
        np.cumsum(per_line, out=self.off[1:])
        self.valid = np.zeros(len(ends) + 1, dtype=bool)  # by line index
        self.valid[rows] = np.frombuffer(valid, dtype=np.uint8).view(bool)

    row = NumberLines.row
    counts = NumberLines.counts
    rows_of = NumberLines.rows_of
    block = NumberLines.block


def range_values(data: bytes, starts: np.ndarray, ends: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray | None] | None:
    """The value of each text ``data[starts[i] : ends[i]]`` that is one NUMBER between
    blanks, by the compiled kernels: (values, good), ``good[i]`` False where the text is
    not (its value then 0.0; ``good`` None when every text is one). None without the
    kernels. As the reader's rule for an entry's value: NUMBER characters and blanks only,
    and ``float(text)`` bit for bit."""
    kernels = dpomdp_kernels.KERNELS
    if kernels is None:
        return None
    n = len(starts)
    got, counts, valid = kernels.number_lines(
        data, np.ascontiguousarray(starts, dtype=np.int64),
        np.ascontiguousarray(ends, dtype=np.int64), np.arange(n, dtype=np.int64))
    counts = np.frombuffer(counts, dtype=np.int64)
    good = np.frombuffer(valid, dtype=np.uint8).view(bool) & (counts == 1)
    got = np.frombuffer(got, dtype=np.float64)
    if bool(good.all()) and len(got) == n:
        return got.copy(), None
    values = np.zeros(n)
    values[good] = got[np.cumsum(counts)[good] - 1]
    return values, good

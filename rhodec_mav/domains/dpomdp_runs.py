"""Regular structure of big ``.dpomdp`` files, for the line-template scan of
:mod:`.dpomdp_fastscan`: fields whose keys come in runs or repeat with a period, and lines
of one length in a row.

MADP writes its entries in nested loops: in ``R: a : s : s' : * : r`` the joint action comes
in runs of |S|² lines, the state in runs of |S| and the end state repeats the |S| state
names with period |S|. :func:`field_codes` finds the distinct keys of such a field from its
runs' first keys or its first period only, and :func:`expand` writes the field's per-line
indices from them by broadcasting (no per-line gather, no per-line hash).
"""

from __future__ import annotations

import mmap
import os
import stat
import threading
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from rhodec_mav.domains import dpomdp_kernels
from rhodec_mav.domains.dpomdp_keys import _LOW, _hashed_codes, _Words, run_codes, word_codes
from rhodec_mav.domains.dpomdp_scan import factorize


class Coded(NamedTuple):
    """The codes of the distinct keys of a field, in one of three forms: ``codes`` per line
    (``counts`` None, ``period`` 0); per run of equal keys (``counts`` the run lengths); per
    line of the first ``period`` lines, the keys repeating with that period. ``rep[c]``: a
    line holding the c-th distinct key."""

    codes: np.ndarray
    rep: np.ndarray
    counts: np.ndarray | None
    period: int


def period(key: np.ndarray) -> int:
    """The smallest p ≤ n / 4 found with key[i + p] = key[i] for every i (tried: the first
    four p with key[p] = key[0], among the first 2^16 keys), else 0."""
    n = len(key)
    if n < 8:
        return 0
    probe = key[1 : min(n // 4, 1 << 16) + 1]
    for h in np.flatnonzero(probe == key[0])[:4].tolist():
        p = h + 1
        if bool((key[p:] == key[:-p]).all()):
            return p
    return 0


def field_codes(key: np.ndarray) -> Coded:
    """:class:`Coded` of uint64 keys (exact: every key's code is that of its distinct key):
    by runs (:func:`.dpomdp_keys.run_codes`), by period (:func:`period`), else per line by
    a hash (:func:`.dpomdp_keys._hashed_codes`)."""
    runs = run_codes(key)
    if runs is not None:
        return Coded(runs[0], runs[1], runs[2], 0)
    p = period(key)
    if p:
        codes, rep = word_codes(key[:p])
        return Coded(codes, rep, None, p)
    codes, rep = factorize(key) if len(key) < 2 else _hashed_codes(key)
    return Coded(codes, rep, None, 0)


def expand(out: np.ndarray, table: np.ndarray, coded: Coded) -> None:
    """``out[i] = table[code of line i]`` for the n = len(out) lines of ``coded``."""
    values = table[coded.codes]
    n = len(out)
    if coded.counts is not None:
        c = coded.counts
        if int(c[0]) * len(c) == n and bool((c == c[0]).all()):  # runs of one length
            out.reshape(len(c), int(c[0]))[:] = values[:, None]
        else:
            out[:] = np.repeat(values, c)
    elif coded.period:
        p = coded.period
        whole = n - n % p
        out[:whole].reshape(-1, p)[:] = values
        out[whole:] = values[: n - whole]
    else:
        out[:] = values


#: Lines of one length in a row taken as a run (their ends by arithmetic) from this many.
MIN_RUN = 1024
#: Bytes scanned at a time for the control characters outside runs.
WINDOW = 1 << 20
#: Lines whose bytes are reduced together when a run is verified (:func:`_run_length`).
_GROUP = 64
#: A run is tried after a window whose last this many lines have one length.
_TAIL = 16


def _window_ends(buf: np.ndarray, lo: int, hi: int, mask: np.ndarray) -> np.ndarray | None:
    """The ``\\n`` positions in buf[lo:hi]; None if it holds a byte ≥ 128 or a control
    character other than ``\\n`` and tab."""
    kernels = dpomdp_kernels.KERNELS
    if kernels is not None:  # compiled: one pass
        got = kernels.newlines(buf, lo, hi)
        return None if got is None else np.frombuffer(got, dtype=np.int64)
    piece = buf[lo:hi]
    if len(piece) and int(piece.max()) >= 128:
        return None
    m = mask[: len(piece)]
    np.less(piece, 32, out=m)
    ctrl = np.flatnonzero(m)
    nl = piece[ctrl] == 10
    if not nl.all():
        if not bool((piece[ctrl[~nl]] == 9).all()):
            return None
        ctrl = ctrl[nl]
    return ctrl + lo


def _clean(block: np.ndarray, L: int) -> bool:
    """Whether every line of ``block`` (k lines of length L as a (k / g, g·L) array) is
    ASCII, ends in ``\\n`` and has no other byte below 32: one min and one max per
    column."""
    mins = np.minimum.reduce(block, axis=0).reshape(_GROUP, L).min(axis=0)
    maxs = np.maximum.reduce(block, axis=0).reshape(_GROUP, L).max(axis=0)
    return (int(maxs.max()) < 128 and int(mins[L - 1]) == 10 and int(maxs[L - 1]) == 10
            and (L == 1 or int(mins[: L - 1].min()) >= 32))


def _first_bad(lines: np.ndarray) -> int:
    """The index of the first line of ``lines`` (k, L) that is not clean (as
    :func:`_clean`), k if none."""
    L = lines.shape[1]
    bad = lines[:, L - 1] != 10
    bad |= lines.max(axis=1) >= 128
    if L > 1:
        bad |= lines[:, : L - 1].min(axis=1) < 32
    return int(np.argmax(bad)) if bad.any() else len(lines)


def _run_length(buf: np.ndarray, first: int, L: int) -> int:
    """How many lines of length L (``\\n`` included) follow from byte ``first`` on, each
    clean (ASCII, no control character but its ``\\n``), checked in growing blocks."""
    n = len(buf)
    most = (n - first) // L
    got, size = 0, 4 * _GROUP
    while got < most:
        k = min(size, most - got)
        k -= k % _GROUP
        at = first + got * L
        if k == 0:
            return got + _first_bad(buf[at : at + (most - got) * L].reshape(-1, L))
        block = buf[at : at + k * L].reshape(k // _GROUP, _GROUP * L)
        if not _clean(block, L):
            return got + _first_bad(block.reshape(k, L))
        got += k
        size = min(4 * size, 1 << 16)
    return got


def line_ends(buf: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int, int]]] | None:
    """``(ends, runs)``: the position of each line's ``\\n`` (the text's length for a last
    line without one) and the runs ``(first line, count, length)`` of at least
    :data:`MIN_RUN` lines of one length in a row, whose ends are found by arithmetic and
    verified by a min and a max per column (:func:`_run_length`) instead of a scan for
    ``\\n``. None when the text holds a byte ≥ 128 or a control character other than ``\\n``
    and tab (the exact scan must then decide)."""
    n = len(buf)
    mask = np.empty(min(n, WINDOW), dtype=bool)
    parts: list[np.ndarray] = []
    runs: list[tuple[int, int, int]] = []
    pos, count = 0, 0
    while pos < n:
        hi = min(n, pos + WINDOW)
        e = _window_ends(buf, pos, hi, mask)
        if e is None:
            return None
        parts.append(e)
        count += len(e)
        pos = hi
        if len(e) < _TAIL:
            continue
        last, L = int(e[-1]), int(e[-1] - e[-2])
        if int(e[-1] - e[-_TAIL]) != (_TAIL - 1) * L or last + L < hi:
            continue  # the window's last lines are not of one length (or it ends early)
        probe = buf[last + L : last + L * MIN_RUN + 1 : L]  # the first MIN_RUN lines' ends
        if len(probe) < MIN_RUN or not bool((probe == 10).all()):
            continue  # (cheap: no run of MIN_RUN lines can start here)
        got = _run_length(buf, last + 1, L)
        if got < MIN_RUN:
            continue
        parts.append(np.arange(last + L, last + L * got + 1, L, dtype=np.int64))
        runs.append((count, got, L))
        count += got
        pos = last + 1 + L * got
    ends = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
    if n and buf[-1] != 10:
        ends = np.append(ends, n)
    return ends, runs


def uniform_length(starts: np.ndarray, ends: np.ndarray, rows: np.ndarray,
                   runs: list[tuple[int, int, int]]) -> int:
    """L when the lines ``rows`` (sorted) are consecutive and each is L bytes long with
    its ``\\n`` (ends[r] - starts[r] = L - 1; a last line without one counts as if it had
    it), else 0. Lines inside ``runs`` (:func:`line_ends`) are known to be so; only the
    others are compared."""
    k = len(rows)
    if k < 2:
        return 0
    r0, r1 = int(rows[0]), int(rows[-1])
    if r1 - r0 != k - 1:
        return 0
    L = int(ends[r0] - starts[r0]) + 1

    def same(i: int, j: int) -> bool:  # lines i..j-1 outside the runs
        return i >= j or bool((ends[i:j] - starts[i:j] == L - 1).all())

    i = r0
    for first, count, length in runs:
        if first + count <= i:
            continue
        if first > r1:
            break
        if not same(i, first) or length != L:
            return 0
        i = first + count
    return L if same(i, r1 + 1) else 0


#: Threads the big array loops of the scan run on (NumPy releases the GIL in them). One:
#: on this project's 2-vCPU machine two threads measured no faster (the 1.68 M R lines of
#: the 432-state fire-fighting file: 45 against 47 ms, min of 12; the whole parse 0.281
#: against 0.292 s, min of 10 fresh processes) — the chunks are cache-bound, not
#: core-bound. Set it to 2 where a second core pays (the tests run both).
THREADS = 1
#: Fewest lines per thread worth a thread of their own.
MIN_SPLIT = 1 << 16


def in_parallel(tasks: list[Callable[[], Any]]) -> list[Any]:
    """The tasks' results in order, the first run in this thread and each other in a thread
    of its own (all at once); the first exception raised by any is raised after all ended."""
    out: list[Any] = [None] * len(tasks)
    errors: list[BaseException] = []

    def run(i: int) -> None:
        try:
            out[i] = tasks[i]()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(1, len(tasks))]
    for t in threads:
        t.start()
    run(0)
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return out


def halves(n: int, step: int = 1) -> list[tuple[int, int]]:
    """[0, n) as :data:`THREADS` ranges (one when n < 2·:data:`MIN_SPLIT`), the inner
    bounds multiples of ``step``."""
    if THREADS < 2 or n < 2 * MIN_SPLIT:
        return [(0, n)]
    mid = n // 2 // step * step
    return [(0, mid), (mid, n)]


def uniform_keys(words: _Words, first: int, step: int, checks: list[tuple[int, int, int]],
                 fields: list[tuple[int, int]], keys: list[np.ndarray | None],
                 value: tuple[int, int, np.ndarray], chunk: int, n: int) -> bool:
    """The keys of n lines of one template and one length, line i at byte first + step·i:
    for each line the checked words (offset, mask, pattern) must match; then
    ``keys[f][i]`` = the field's bytes (offset, width ≤ 8 of fields[f]; None: not read)
    and ``value[2][i]`` = the value's (offset, width). Read ``chunk`` lines at a time (they
    stay in the cache for all their words), in :func:`halves` on threads. False (the keys
    partly written) when a line fails a check."""

    def part(lo: int, hi: int) -> bool:
        for c0 in range(lo, hi, chunk):
            got = min(hi, c0 + chunk) - c0
            at = first + step * c0
            for o, mask, pattern in checks:
                w = words.run(at + o, step, got) & np.uint64(mask)
                if not bool((w == np.uint64(pattern)).all()):
                    return False
            for key, (o, width) in zip(keys, fields, strict=True):
                if key is not None:
                    np.bitwise_and(words.run(at + o, step, got), _LOW[width],
                                   out=key[c0 : c0 + got])
            np.bitwise_and(words.run(at + value[0], step, got), _LOW[value[1]],
                           out=value[2][c0 : c0 + got])
        return True

    return all(in_parallel([lambda lo=lo, hi=hi: part(lo, hi) for lo, hi in halves(n, chunk)]))


def ranks(small: np.ndarray, big: np.ndarray) -> np.ndarray:
    """``np.searchsorted(small, big)`` (both sorted): for each of ``big`` the number of
    ``small`` below it; by the searches of ``small`` in ``big`` when ``small`` is the
    shorter by far (then the ranks come in runs; one rank for all: a read-only broadcast
    view, no memory)."""
    if 8 * len(small) >= len(big):
        return np.searchsorted(small, big)
    counts = np.diff(np.searchsorted(big, small, side="right"), prepend=0, append=len(big))
    if int(np.count_nonzero(counts)) == 1:
        return np.broadcast_to(np.int64(np.flatnonzero(counts)[0]), (len(big),))
    return np.repeat(np.arange(len(small) + 1), counts)


#: Files at least this big are mapped (read-only, their pages populated) instead of read:
#: no copy of the file into fresh memory (a page fault per 4 KiB of it).
MAP_BYTES = 1 << 22


def mapped_ascii(fh: Any, limit: int) -> mmap.mmap | None:
    """The open file ``fh`` as a read-only mapping when it is a regular file of
    :data:`MAP_BYTES` to ``limit`` bytes, all ASCII (one max over them); None otherwise
    (then read it). The mapping slices to ``bytes`` and has the buffer protocol, which is
    all the line-template scan uses."""
    if not hasattr(mmap, "MAP_PRIVATE"):
        return None
    try:
        info = os.fstat(fh.fileno())
    except (OSError, AttributeError, ValueError):
        return None
    if not stat.S_ISREG(info.st_mode) or not MAP_BYTES <= info.st_size <= limit:
        return None
    flags = mmap.MAP_PRIVATE | getattr(mmap, "MAP_POPULATE", 0)
    try:
        mm = mmap.mmap(fh.fileno(), info.st_size, flags=flags, prot=mmap.PROT_READ)
    except (OSError, ValueError):
        return None
    if len(mm) != info.st_size or int(np.frombuffer(mm, dtype=np.uint8).max()) >= 128:
        mm.close()
        return None
    return mm


def line_pairs(data: bytes, starts: np.ndarray, runs: list[tuple[int, int, int]]
               ) -> np.ndarray:
    """Each line's first two bytes as a little-endian uint16 (a line starting at the last
    byte or past it: whatever the gather gives; the caller fixes those), by one gather of
    the lines outside ``runs`` and a strided copy of each run."""
    n = len(data)
    view = np.ndarray((n - 1,), dtype="<u2", buffer=data, strides=(1,))
    if not runs:
        return view[np.minimum(starts, n - 2)]
    out = np.empty(len(starts), dtype="<u2")
    prev = 0
    for first, count, length in runs:
        out[prev:first] = view[np.minimum(starts[prev:first], n - 2)]
        p0 = int(starts[first])
        if p0 + length * (count - 1) <= n - 2:
            out[first : first + count] = np.ndarray((count,), dtype="<u2", buffer=data,
                                                    offset=p0, strides=(length,))
        else:
            out[first : first + count] = view[np.minimum(starts[first : first + count], n - 2)]
        prev = first + count
    out[prev:] = view[np.minimum(starts[prev:], n - 2)]
    return out

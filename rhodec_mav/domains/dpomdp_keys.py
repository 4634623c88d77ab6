"""Exact integer keys of short byte ranges of a ``.dpomdp`` text, for the line-template
scan of :mod:`.dpomdp_fastscan`: a range's 8-byte words (:class:`_Words`, strided views for
lines of one length in a row), one ``uint64`` per range of at most 8 bytes, hashed and
verified words for longer ones (:func:`text_keys`), and the codes of the distinct keys by a
collision-free multiplicative hash (:func:`word_codes`, :func:`run_codes`)."""

from __future__ import annotations

import numpy as np

from rhodec_mav.domains import dpomdp_kernels
from rhodec_mav.domains.dpomdp_scan import _MULTIPLIERS, factorize

#: Widest field / value (bytes) read by words.
_WIDE = 32
#: ``_LOW[k]``: the low k bytes of a uint64 word.
_LOW = np.array([(1 << (8 * k)) - 1 for k in range(8)] + [(1 << 64) - 1], dtype=np.uint64)
#: Odd multipliers combining the words of a text into one hash.
_MIX = [np.uint64(m) for m in (
    0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB, 0xD6E8FEB86659FD93,
    0xA0761D6478BD642F)]
#: The multipliers of the levels of :func:`_table_codes`.
_MIX_LEVELS = _MULTIPLIERS * 2


class _Words:
    """``words[p]``: the 8 bytes of the text from each position p, as a little-endian
    uint64; past the text's end the bytes are blanks (fastest for increasing p)."""

    def __init__(self, data: bytes) -> None:
        n = len(data)
        self.data = data
        self.last = n - 8
        self.view = np.ndarray((n - 7,), dtype="<u8", buffer=data, strides=(1,))
        self.tail0 = max(0, n - 1024)
        tail = data[self.tail0 :] + b" " * 1024
        self.tail = np.ndarray((len(tail) - 7,), dtype="<u8", buffer=tail, strides=(1,))

    def __getitem__(self, p: np.ndarray) -> np.ndarray:
        if not len(p) or p[-1] <= self.last:
            try:
                return self.view[p]
            except IndexError:  # positions not increasing, one of them past the view
                tail = p > self.last
                out = np.empty(len(p), dtype=np.uint64)
                out[~tail] = self.view[p[~tail]]
                out[tail] = self.tail[p[tail] - self.tail0]
                return out
        k = len(p) - int(np.searchsorted(p, self.last, side="right"))
        out = self.view[p[: len(p) - k]] if k < len(p) else np.zeros(0, dtype=np.uint64)
        return np.concatenate((out, self.tail[p[len(p) - k :] - self.tail0]))

    def run(self, first: int, step: int, count: int) -> np.ndarray:
        """``self[first + step · arange(count)]``: a strided view of the text (no gather)
        when the words lie inside it."""
        if count and first + (count - 1) * step <= self.last:
            return np.ndarray((count,), dtype="<u8", buffer=self.data, offset=first,
                              strides=(step,))
        return self[first + step * np.arange(count, dtype=np.int64)]


def _step(st: np.ndarray) -> int:
    """d if the positions ``st`` are first + d · i (lines of one length in a row: their
    words are strided views, :meth:`_Words.run`), else 0."""
    n = len(st)
    if n < 64:
        return 0
    d = int(st[1] - st[0])
    if d <= 0 or int(st[-1] - st[0]) != d * (n - 1) or not bool((np.diff(st) == d).all()):
        return 0
    return d


class _Collision(Exception):
    """Two different texts got one hash (never seen; the scan is then abandoned)."""


def text_keys(words: np.ndarray, st: np.ndarray, length: np.ndarray | int
              ) -> tuple[np.ndarray, np.ndarray]:
    """``(codes, rep)`` as :func:`.dpomdp_scan.factorize` of the byte ranges
    [st, st + length) (length ≤ 32; the text has no NUL byte, so the masked words and the
    length identify a range's bytes). Raises :class:`_Collision` if the hash is not exact."""
    fixed = np.isscalar(length) or np.ndim(length) == 0
    top = int(length) if fixed else int(np.max(length, initial=0))
    parts = []
    if not fixed and len(st) and int(np.min(length)) > 8:
        # every range longer than a word: whole words inside it, the last one ending at its
        # end (overlapping the one before), with the length, give its bytes — no masks
        last = st + length - 8
        parts.append(words[st])
        for k in range(1, -(-top // 8) - 1):
            parts.append(words[np.minimum(st + 8 * k, last)])
        parts += [words[last], np.asarray(length, dtype=np.uint64)]
    else:
        for k in range(max(1, -(-top // 8))):
            if fixed:
                mask = _LOW[min(8, top - 8 * k)]
            else:
                mask = _LOW[np.clip(length - 8 * k, 0, 8)]
            parts.append(words[st + 8 * k] & mask)
        if not fixed:
            parts.append(np.asarray(length, dtype=np.uint64))
    if len(parts) == 1:
        return factorize(parts[0])
    h = parts[0] * _MIX[0]
    for k, p in enumerate(parts[1:], 1):
        h ^= p * _MIX[k]
        h = (h << np.uint64(17)) | (h >> np.uint64(47))
    codes, rep = _hashed_codes(h)
    for p in parts:
        if not np.array_equal(p[rep][codes], p):
            raise _Collision
    return codes, rep


#: Keys coded by a sort (``np.unique``) up to this many (cheaper than the tables' set-up).
_FEW = 1 << 12
#: Distinct keys beyond which :func:`_hashed_codes` sorts instead (:func:`factorize`).
_MAX_HASHED = 1 << 12


def _hashed_codes(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(codes, rep)`` of uint64 keys (codes in any order: rep[c] a position of the c-th
    distinct key): the distinct keys of a sample coded in the small tables of
    :func:`_table_codes`, then the keys the sample missed, among themselves, until every key
    has its code (:func:`factorize` past :data:`_MAX_HASHED` distinct keys)."""
    n = len(key)
    if n < 2:
        return factorize(key)
    kernels = dpomdp_kernels.KERNELS
    if kernels is not None:  # compiled: one pass (in order of first appearance)
        codes, rep = kernels.word_codes(np.ascontiguousarray(key, dtype=np.uint64))
        return np.frombuffer(codes, dtype=np.int64), np.frombuffer(rep, dtype=np.int64)
    if n <= _FEW:  # a few numpy calls (the tables' dozens cost more here)
        _, rep, codes = np.unique(key, return_index=True, return_inverse=True)
        return codes.reshape(-1), rep
    at = np.append(np.arange(min(n, 2048), dtype=np.int64) * 2654435761 % n, n - 1)  # scattered
    u, first = np.unique(key[at], return_index=True)
    rep = at[first]
    codes = _table_codes(key, u)
    if codes is None:
        return factorize(key)
    miss = np.flatnonzero(codes < 0)
    total = len(u)
    while len(miss):  # keys not in u: coded among the new distinct keys only
        sub = key[miss]
        if len(miss) <= 4 * _MAX_HASHED:
            more, first = np.unique(sub, return_index=True)
        else:  # a sample of them
            pick = np.concatenate((np.arange(1024), np.arange(0, len(miss), len(miss) // 1024)))
            more, first = np.unique(sub[pick], return_index=True)
            first = pick[first]
        total += len(more)
        c2 = _table_codes(sub, more) if total <= _MAX_HASHED else None
        if c2 is None:
            return factorize(key)
        found = c2 >= 0
        codes[miss[found]] = len(rep) + c2[found]
        rep = np.concatenate((rep, miss[first]))
        miss = miss[~found]
    return codes, rep


def _table_codes(key: np.ndarray, u: np.ndarray) -> np.ndarray | None:
    """codes[i] = j where key[i] == u[j] (u distinct), -1 where key[i] is not in u; None if
    the tables fail (never seen). Level L hashes the keys still unplaced by multiplier L
    into a table of 8-16 slots per key: a key of u alone in its slot is placed there, the
    others go to level L + 1; a key is looked up level by level (one multiply, shift,
    gather and compare of the keys not yet found) — a few small tables (cache-resident)
    instead of one collision-free table of 2·|u|² slots."""
    codes = np.zeros(0, dtype=np.int64)
    todo = np.arange(len(u))
    idx: np.ndarray | None = None  # the keys not yet found (None: all)
    for m in _MIX_LEVELS:
        bits = max(4, (8 * len(todo) - 1).bit_length())
        shift = np.uint64(64 - bits)
        su = ((u[todo] * m) >> shift).view(np.int64)  # (int64 indices: the fast gathers)
        alone = np.bincount(su, minlength=1 << bits)[su] == 1
        if not alone.any():
            continue
        place = todo[alone]
        # an empty slot holds the first placed key, with its code: a match there is right
        tkey = np.full(1 << bits, u[place[0]], dtype=np.uint64)
        tidx = np.full(1 << bits, place[0], dtype=np.int64)
        tkey[su[alone]] = u[place]
        tidx[su[alone]] = place
        sub = key if idx is None else key[idx]
        slot = ((sub * m) >> shift).view(np.int64)
        hit = tkey[slot] == sub
        if idx is None:
            codes = np.where(hit, tidx[slot], -1)
            idx = np.flatnonzero(~hit)
        else:
            codes[idx[hit]] = tidx[slot[hit]]
            idx = idx[~hit]
        todo = todo[~alone]
        if not len(todo) or not len(idx):
            return codes
    return None


#: With the compiled kernels, keys this many or more are first looked at for runs (a
#: field of sorted entries, MADP's 1.68 M ``R`` lines: one key per run hashed); fewer are
#: hashed in C at once.
RUNS_FIRST = 1 << 16


def word_codes(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_hashed_codes` of keys that come in runs (a field of sorted entries) over the
    runs' first keys only, else over all."""
    if dpomdp_kernels.KERNELS is not None and 1 < len(key) < RUNS_FIRST:
        return _hashed_codes(key)  # compiled: one pass, runs or not
    runs = run_codes(key)
    if runs is None:
        return factorize(key) if len(key) < 2 else _hashed_codes(key)
    c, rep, counts = runs
    return np.repeat(c, counts), rep


def run_codes(key: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """For keys in at most n / 4 runs of equal keys: (code of each run, rep as in
    :func:`_hashed_codes`, length of each run); None otherwise."""
    n = len(key)
    if n < 2:
        return None
    change = key[1:] != key[:-1]
    runs = int(np.count_nonzero(change)) + 1
    if runs * 4 > n:
        return None
    heads = np.concatenate(([0], np.flatnonzero(change) + 1))
    c, rep = _hashed_codes(key[heads])
    return c, heads[rep], np.diff(np.append(heads, n))


def short_keys(words: np.ndarray, st: np.ndarray, length: np.ndarray | int,
               key: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`text_keys` with the ranges of at most 8 bytes keyed by their one word
    (:func:`word_codes`) and only the longer ones by :func:`text_keys`; ``key``: the
    ranges' first words masked to min(length, 8) bytes, if already at hand (overwritten)."""
    if np.ndim(length) == 0:
        if int(length) > 8:
            return text_keys(words, st, length)
        return word_codes(words[st] & _LOW[int(length)])
    if key is None:
        key = words[st] & _LOW[np.minimum(length, 8)]
    long = np.flatnonzero(length > 8)
    if len(long):
        key[long] = 0  # no text of 1..8 bytes has key 0: the long ones are keyed apart
    codes, rep = word_codes(key)
    if len(long):
        c2, r2 = text_keys(words, st[long], length[long])
        codes[long] = len(rep) + c2
        rep = np.concatenate((rep, long[r2]))
    return codes, rep


def _field_key(W: list[np.ndarray], o: int, width: int) -> np.ndarray:
    """The key of the field of ``width`` ≤ 8 bytes at offset o of the lines whose words
    (at offsets 0, 8, ...) are ``W``: its bytes as a little-endian word."""
    i, at = divmod(o, 8)
    if at == 0:
        return W[i] & _LOW[width]
    if at + width <= 8:
        return (W[i] >> np.uint64(8 * at)) & _LOW[width]
    key = W[i] >> np.uint64(8 * at)
    key |= W[i + 1] << np.uint64(64 - 8 * at)
    return key & _LOW[width]

"""Line-template scanning of big ``.dpomdp`` files (a faster :class:`.dpomdp_scan.TextScan`).

MADP's generated files are millions of single-line entries of one *shape*: every ``R`` line
of the 432-state fire-fighting file is ``R: go0 go1 : s_000_00 : s_010_0S : * : -1.5`` with
its ``:`` at the same offsets from the line start. :class:`TemplateScan` finds the lines by
one byte scan for ``\\n`` only (no scan for ``:``, whose 8 M positions cost more than the
rest; runs of lines of one length, by arithmetic and a min and a max per column:
:func:`.dpomdp_runs.line_ends`), and for each kind ``T`` / ``O`` / ``R`` learns the colon
offsets of a few *templates* from sample lines; a line whose bytes at a template's offsets
are all ``:`` is a candidate with fixed-width fields:

* field f is the bytes between its two colons (at most 32); its exact key is the tuple of
  its 8-byte words, hashed into one ``uint64`` and **verified** word by word against the
  representative of its hash (a collision abandons the scan), so each distinct field text
  is resolved by the parser once;
* the value is the bytes after the last colon (at most 32, to the line end), keyed the same
  way with its length; each distinct value text is converted by Python's ``float`` once
  and kept only if it is a NUMBER (as :meth:`.dpomdp_scan.TextScan._values`).

The words of a template's lines are read :data:`CHUNK` lines at a time (each chunk's text
stays in the cache for all its words), as strided views where the lines have one length in a
row (MADP's ``R`` lines: :func:`.dpomdp_runs.uniform_keys`, each key straight from the text,
in halves on threads where set: THREADS); for a kind of at most :data:`JOINT_MAX` such
lines, each line's words are gathered once and shared by the templates tried after each
other. Row-form entries ``T: a : s :`` / ``O: a : s' :``
(a line ending in ``:``) get templates of their own; one whose next physical line is a
converted line of |S| / |Z| numbers is a single bulk entry (t = -1 - j: the j-th row of
``BulkEntries.rows``, assigned as a row by :func:`.dpomdp_bulk.assign_scalars`) and its row
is no text line; any other goes back to the text lines.

With the compiled kernels, each kind's lines are first split at their ``:`` in one pass
(:mod:`.dpomdp_split`: one group of every line whose fields have 1..8 bytes, whatever their
widths; long runs of lines of one length keep the strided templates); the templates then
take the lines left. A field with an extra ``:`` or a ``#`` does not resolve and a value
with one is not a number, so such a line goes back to the text lines, where the parser's
general path reads it (or reports it) exactly as the line-by-line reader. When the
templates leave more than :data:`MAX_LEFT` candidate-looking lines unmatched, the scan gives
up (``ok`` False) and the parser uses :class:`.dpomdp_scan.TextScan`. Lines of numbers are
converted in bulk by :func:`number_lines`.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import repeat

import numpy as np

from rhodec_mav.domains import dpomdp_kernels
from rhodec_mav.domains.dpomdp_keys import (  # noqa: F401  (word_codes: for the tests)
    _LOW,
    _WIDE,
    _Collision,
    _field_key,
    _hashed_codes,
    _step,
    _Words,
    run_codes,
    short_keys,
    word_codes,
)
from rhodec_mav.domains.dpomdp_lines import DistinctLines, repeats
from rhodec_mav.domains.dpomdp_numbers import CompiledNumberLines, NumberLines, range_values
from rhodec_mav.domains.dpomdp_runs import (
    Coded,
    expand,
    field_codes,
    line_ends,
    line_pairs,
    ranks,
    uniform_keys,
    uniform_length,
)
from rhodec_mav.domains.dpomdp_scan import (
    _COLONS,
    _KEYS,
    _KINDS,
    _NUMBER_BYTES,
    BULK_MIN_CHARS,
    BulkEntries,
    BulkFallback,
    TextScan,
)
from rhodec_mav.domains.dpomdp_split import Converted, compiled_match, split_group

#: Texts shorter than this are read line by line; lines of numbers are converted in bulk
#: when they hold this many bytes in all (module constants: the tests set them to 0).
MIN_CHARS, NUMBER_BYTES = BULK_MIN_CHARS, 1 << 16
#: Unmatched lines starting with ``T:`` / ``O:`` / ``R:`` beyond this: use the full scan.
MAX_LEFT = 64
#: Templates tried per kind.
MAX_TEMPLATES = 12
#: Lines whose words are read together (their text stays in the cache meanwhile).
CHUNK = 1 << 14
def open_scan(text: str | bytes) -> TemplateScan | TextScan | None:
    """The bulk scan of a text: :class:`TemplateScan` where it applies, else
    :class:`.dpomdp_scan.TextScan`, None for a short text or one neither covers."""
    if len(text) < max(MIN_CHARS, 1):
        return None
    if not isinstance(text, str) or text.isascii():  # (bytes, or an mmap of them)
        data = text if not isinstance(text, str) else text.encode("ascii")
        fast = TemplateScan(data)
        if fast.ok:
            return fast
    scan = TextScan(text if isinstance(text, str) else text[:].decode("utf-8"))
    return scan if scan.ok else None


def _template(line: bytes, colons: int) -> tuple[list, list, int] | None:
    """The shape of a sample line with ``colons`` colons (None otherwise, or when a field is
    wider than 32 bytes): ``(checks, fields, value)`` — checks (offset, length, bytes as a
    word) of each colon with the blanks around it, fields (offset, width) of each field's
    text between them, the value's offset."""
    offs = [i for i, c in enumerate(line) if c == 58]
    if len(offs) != colons or offs[0] != 1:
        return None
    lead, trail = [], [0]
    for a, b in zip(offs, offs[1:] + [len(line)], strict=True):
        piece = line[a + 1 : b]
        lead.append(min(4, len(piece) - len(piece.lstrip(b" "))))
        rest = piece[lead[-1] :]
        trail.append(min(3, len(rest) - len(rest.rstrip(b" "))))
    checks = []
    for k, o in enumerate(offs):
        st, ln = o - trail[k], trail[k] + 1 + lead[k]
        checks.append((st, ln, int.from_bytes(line[st : st + ln], "little")))
    fields = []
    for k in range(colons - 1):
        st = offs[k] + 1 + lead[k]
        width = offs[k + 1] - trail[k + 1] - st
        if width > _WIDE:
            return None
        fields.append((st, width))
    return checks, fields, offs[-1] + 1 + lead[-1]


#: Templates of more lines than this are coded on their own (:meth:`TemplateScan._match`:
#: their fields by runs / periods, :mod:`.dpomdp_runs`), the others together
#: (:meth:`TemplateScan._code_all`).
JOINT_MAX = 1 << 16
#: Lines of one length in a row or of one sampled shape, more than this, keep the templates
#: (:meth:`_groups`); SPLIT False: the templates only (for the tests).
UNIFORM_MIN, SPLIT = JOINT_MAX, True
#: Lines whose shapes are sampled (:func:`_frequent_shapes`), and from how many lines on.
SAMPLE, SAMPLE_FROM = 16, 1024


#: ``bytes.translate`` table: every digit as ``0`` (:func:`_frequent_shapes`).
_DIGITS_AS_0 = bytes(48 if 48 <= c <= 57 else c for c in range(256))


def _frequent_shapes(data: bytes, starts: np.ndarray, ends: np.ndarray, rows: np.ndarray,
                     colons: int) -> list:
    """The distinct :func:`_template` shapes of :data:`SAMPLE` lines spread over ``rows``
    (none for fewer than :data:`SAMPLE_FROM` lines), the most frequent first."""
    if len(rows) < SAMPLE_FROM:
        return []
    counts: dict[tuple, list] = {}
    seen: dict[bytes, tuple | None] = {}
    for r in rows[:: len(rows) // SAMPLE].tolist():
        line = data[starts[r] : ends[r]]
        # the shape depends on the bytes up to 4 past the last ':' (the blanks before the
        # value) and on no digit: lines alike there, digits aside, have one shape
        like = line.translate(_DIGITS_AS_0)
        like = like[: like.rfind(b":") + 5]
        if like in seen:
            shape = seen[like]
        else:
            shape = seen[like] = _template(line, colons)
        if shape is not None:
            key = (tuple(shape[0]), tuple(shape[1]), shape[2])
            counts.setdefault(key, [0, shape])[0] += 1
    return [shape for _, shape in sorted(counts.values(), key=lambda c: -c[0])]


class TemplateScan:
    """The text's lines and its scalar entries by line templates (module docstring); the
    interface of :class:`.dpomdp_scan.TextScan` (``ok``, ``lines``, ``last_line``,
    :meth:`numbers`, :meth:`entries`)."""

    def __init__(self, data: bytes) -> None:
        self.ok = False
        self.lines: list[tuple[int, str]] = []
        self.last_line = 1
        self.data = data
        self._numbers = None
        n = len(data)
        if n < 64:
            return
        buf = np.frombuffer(data, dtype=np.uint8)
        # line ends (runs of lines of one length by arithmetic), ASCII and the control
        # characters ("\n" and tabs only; else the full scan decides): dpomdp_runs
        found = line_ends(buf)
        if found is None:
            return
        ends, self._runs = found
        starts = np.empty_like(ends)
        starts[0] = 0
        np.add(ends[:-1], 1, out=starts[1:])
        self.last_line = max(1, len(ends))
        self._starts, self._ends = starts, ends
        words = _Words(data)
        # each line's first two bytes by one gather (a line's byte past the text: 0 / ':'?)
        pair = line_pairs(data, starts, self._runs).view(np.uint8)  # (by runs: strided)
        head, looks = pair[0::2], pair[1::2] == 58
        for r in np.flatnonzero(starts > n - 2).tolist():  # the last line or two
            head[r] = buf[starts[r]] if starts[r] < n else 0
            looks[r] = buf[min(int(starts[r]) + 1, n - 1)] == 58
        self.groups: dict[str, list] = {}
        self.row_groups: dict[str, list] = {"T": [], "O": []}
        left: list[np.ndarray] = []
        try:
            for byte, key in _KEYS.items():
                rows = np.flatnonzero(looks & (head == byte))
                if key in self.row_groups:  # ending in ':': "T: a : s :", "O: a : s' :"
                    ro = buf[np.maximum(ends[rows] - 1, 0)] == 58
                    self.row_groups[key], rest = self._groups(rows[ro], _COLONS[byte] - 1,
                                                              True, buf, words)
                    rows = rows[~ro]
                    left.append(rest)
                self.groups[key], rest = self._groups(rows, _COLONS[byte], False, buf, words)
                left.append(rest)
                if sum(len(r) for r in left) > MAX_LEFT:
                    return  # too many lines no template fits: the full scan (no more kinds)
        except _Collision:
            return
        rest = np.concatenate(left)
        if len(rest) > MAX_LEFT:
            return
        self.ok = True
        self._words = words
        self._buf = buf
        text_rows = np.ones(len(ends), dtype=bool)
        for groups in (*self.groups.values(), *self.row_groups.values()):
            for g in groups:
                text_rows[g[0]] = False
        other = np.flatnonzero(text_rows)
        self._numbers = number_lines(data, buf, starts, ends, other)
        if self._numbers.ok:
            # a converted line of numbers after the first line that starts like an entry
            # (so after the header: else the parser reports an error and the line-by-line
            # reader reads again) is never read as text: "#" (no text line is) stands for it
            sep = buf[np.minimum(starts + 1, n - 1)]
            entry = ((head == 84) | (head == 79) | (head == 82)) & (
                (sep == 58) | (sep == 32) | (sep == 9))
            first = int(np.argmax(entry)) if entry.any() else len(ends)
            later = other[(other > first) & self._numbers.valid[other]]
            text_rows[later] = False
            self.lines = _merge(self._text_lines(np.flatnonzero(text_rows)),
                                list(zip((later + 1).tolist(), repeat("#"))))
        else:
            self.lines = self._text_lines(other)

    def _groups(self, rows: np.ndarray, colons: int, row_form: bool, buf: np.ndarray,
                words: np.ndarray) -> tuple[list, np.ndarray]:
        """:meth:`_match` of the lines ``rows``; with the kernels, the lines that split at
        their colons first, as one group (:func:`.dpomdp_split.split_group`)."""
        kernels = dpomdp_kernels.KERNELS
        if kernels is None or not SPLIT or not len(rows) or (
                len(rows) > UNIFORM_MIN
                and (uniform_length(self._starts, self._ends, rows, self._runs)
                     or len(_frequent_shapes(self.data, self._starts, self._ends, rows,
                                             colons)) <= 1)):
            # (many lines of one length in a row: MADP's R lines, whose strided words
            # (uniform_keys) are faster than a split of each line; or of one shape in the
            # sample: one template, whose chunked check is faster too)
            return self._match(rows, colons, buf, words)
        group, rows = split_group(kernels, self.data, self._starts, self._ends, rows,
                                  colons, row_form)
        out, rest = self._match(rows, colons, buf, words)
        return ([group] if group is not None else []) + out, rest

    def _match(self, rows: np.ndarray, colons: int, buf: np.ndarray, words: np.ndarray
               ) -> tuple[list, np.ndarray]:
        """Templates over the lines ``rows``: a list of (rows, line starts, fields, field
        keys, value starts, line ends, value keys, value lengths) and the rows no template
        matched (the keys are coded in :meth:`entries`, over every template at once)."""
        out = []
        data, starts, ends = self.data, self._starts, self._ends
        skipped: list[np.ndarray] = []
        tried = 0
        # the shapes of a sample of the lines first, the most frequent first: lines of
        # several shapes (indices of 1-3 digits) are then checked against few templates each
        frequent = _frequent_shapes(data, starts, ends, rows, colons)
        # the gathered words of the remaining lines (word k at line start + 8 k), kept over
        # the templates (filtered with ``rows``): each line's words gathered once (up to
        # JOINT_MAX lines; more are read CHUNK lines at a time, in the cache)
        cached: dict[int, np.ndarray] = {}
        kernels = dpomdp_kernels.KERNELS  # (the compiled template check: no words kept)
        keep_words = len(rows) <= JOINT_MAX and kernels is None
        while len(rows) and tried < MAX_TEMPLATES:
            tried += 1
            if frequent:
                shape = frequent.pop(0)
            else:
                r = int(rows[0])
                shape = _template(data[starts[r] : ends[r]], colons)
            if shape is None:  # not a one-line scalar entry (or too wide): a text line
                skipped.append(rows[:1])
                rows = rows[1:]
                cached = {k: w[1:] for k, w in cached.items()}
                continue
            checks, fields, value = shape
            # the line's first K words hold every checked byte: one masked compare a word
            K = -(-value // 8)
            masks, pats = [0] * K, [0] * K
            for o, ln, pattern in checks:
                for b in range(ln):
                    k, at = divmod(o + b, 8)
                    masks[k] |= 0xFF << (8 * at)
                    pats[k] |= ((pattern >> (8 * b)) & 0xFF) << (8 * at)
            nr, m, done = len(rows), 0, 0
            # lines of one length, one after the other (dpomdp_runs): views, one step
            L = uniform_length(starts, ends, rows, self._runs)
            if L:
                st, en = starts[rows[0] : rows[-1] + 1], ends[rows[0] : rows[-1] + 1]
                vst = st + value
                vlen = np.int64(L - 1 - value)
                hit = np.full(nr, bool(0 <= vlen <= _WIDE))
                step = L
            else:
                st, en = starts[rows], ends[rows]
                vst = st + value
                vlen = en - vst
                hit = (vlen >= 0) & (vlen <= _WIDE)
                step = _step(st)
                if not step and keep_words:
                    for k in range(K):
                        if k not in cached:
                            cached[k] = words[st + 8 * k]
            # the words of the lines, CHUNK lines at a time (the chunk's text stays in the
            # cache for all its words): the checks, then the fields' keys and the value's
            # word of the lines that pass them (in order: m of them so far)
            # the keys in the rows of the fields' future indices (overwritten by them)
            ids_buf = np.empty((len(fields), nr), dtype=np.int64)
            keys: list[np.ndarray | None] = [
                None if width > 8 else ids_buf[f].view(np.uint64)
                for f, (_, width) in enumerate(fields)]
            vkey = np.empty(nr, dtype=np.uint64)
            if L and bool(hit.all()) and uniform_keys(
                    words, int(st[0]), step,
                    [(8 * k, masks[k], pats[k]) for k in range(K) if masks[k]], fields, keys,
                    (value, min(int(vlen), 8), vkey), CHUNK, nr):
                m = done = nr  # every line passed: no chunk loop below
            elif kernels is not None:  # compiled: every line in one pass
                m = compiled_match(kernels, data, st, vst, vlen, hit, masks, pats, fields,
                                   keys, vkey)
                done = nr
            for c0 in range(done, nr, CHUNK):
                sl = slice(c0, min(nr, c0 + CHUNK))
                W, hc = [], hit[sl]
                for k in range(K):
                    W.append(words.run(int(st[c0]) + 8 * k, step, sl.stop - c0) if step
                             else cached[k][sl] if keep_words else words[st[sl] + 8 * k])
                    if masks[k]:
                        hc &= (W[k] & np.uint64(masks[k])) == np.uint64(pats[k])
                if bool(hc.all()):
                    vw = (words.run(int(vst[c0]), step, sl.stop - c0) if step
                          else words[vst[sl]])
                    vl = vlen if L else vlen[sl]
                else:
                    at = np.flatnonzero(hc)
                    W = [w[at] for w in W]
                    vw, vl = words[vst[sl][at]], (vlen if L else vlen[sl][at])
                got = len(vw)
                for key, (o, width) in zip(keys, fields, strict=True):
                    if key is not None:
                        key[m : m + got] = _field_key(W, o, width)
                vkey[m : m + got] = vw & _LOW[np.minimum(vl, 8)]
                m += got
            W = []
            keys = [None if key is None else key[:m] for key in keys]
            vkey = vkey[:m]
            if bool(hit.all()):
                mine, rows = rows, rows[:0]
            else:
                sel, miss = np.flatnonzero(hit), ~hit
                mine, rows = rows[sel], rows[miss]
                cached = {k: w[miss] for k, w in cached.items()} if not L else {}
                st, vst, en = st[sel], vst[sel], en[sel]
                vlen = vlen if L else vlen[sel]
            if L:
                vlen = np.full(len(mine), vlen) if len(mine) <= JOINT_MAX else en - vst
            vcoded = None  # a big template's values coded here (few templates: joint below)
            if len(mine) > JOINT_MAX:
                vcoded = (word_codes(vkey) if L and int(vlen[0]) <= 8
                          else short_keys(words, vst, vlen, key=vkey))
            out.append((mine, st, fields, keys, vst, en, vkey, vlen, ids_buf[:, :m], vcoded))
        return out, np.concatenate(skipped + [rows])

    def _text_lines(self, rows: np.ndarray) -> list[tuple[int, str]]:
        data, starts, ends = self.data, self._starts, self._ends
        out = []
        if not len(rows):
            return out
        lo, hi = int(starts[rows[0]]), int(ends[rows[-1]])
        st, en = starts[rows], ends[rows]
        if 2 * int((en - st).sum()) > hi - lo:  # mostly these lines: decode them at once
            text, st, en = data[lo:hi].decode("ascii"), st - lo, en - lo
        else:
            text = None
        hashes = b"#" in data
        for r, a, b in zip(rows.tolist(), st.tolist(), en.tolist(), strict=True):
            c = text[a:b] if text is not None else data[a:b].decode("ascii")
            if hashes and "#" in c:
                c = c.partition("#")[0]
            c = c.strip()
            if c:
                out.append((r + 1, c))
        return out

    def numbers(self, no: int) -> np.ndarray | None:
        """The numbers of physical line ``no`` if it was converted in bulk, else None."""
        return self._numbers.row(no) if self._numbers.ok else None

    def block(self, lines: list[tuple[int, str]], pos: int, rows: int, cols: int
              ) -> np.ndarray | None:
        """The (rows, cols) matrix of the text lines ``lines[pos : pos + rows]`` if each is
        a converted line of ``cols`` numbers, else None (then read them row by row)."""
        if not self._numbers.ok or pos + rows > len(lines) or rows < 1:
            return None
        first, last = lines[pos][0], lines[pos + rows - 1][0]
        if last - first == rows - 1:  # physical lines one after the other (no gaps)
            return self._numbers.block(range(first, last + 1), cols)
        return self._numbers.block([no for no, _ in lines[pos : pos + rows]], cols)

    def _values(self, vst: np.ndarray, en: np.ndarray, codes: np.ndarray, rep: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(value of each entry, whether it is a NUMBER — None: all are) from the distinct
        value texts."""
        data = self.data
        table = np.zeros(len(rep))
        good = np.ones(len(rep), dtype=bool)
        for c, (a, b) in enumerate(zip(vst[rep].tolist(), en[rep].tolist(), strict=True)):
            piece = data[a:b]
            try:
                good[c] = not piece.translate(None, _NUMBER_BYTES)
                table[c] = float(piece)
            except ValueError:
                good[c] = False
        return table[codes], (None if good.all() else good[codes])

    def _code_all(self, resolve: Callable[[str, str], int], known: dict
                  ) -> tuple[dict, dict]:
        """The keys of every template coded at once: one factorisation and one ``resolve``
        per distinct text for each field kind (a, s, z) over the fields of at most 8 bytes
        of all templates of T, O and R (a key is the field's bytes, so its text), and one
        for the values of the scalar templates. Returns ``pre[(key, row_form, i)]``: the
        ids of each field of group i (None: a wider field, coded by :meth:`_field_ids`),
        and ``vals[(key, i)]``: (value, good or None) of scalar group i."""
        jobs: dict[str, list] = {"a": [], "s": [], "z": []}
        pre: dict[tuple[str, bool, int], list] = {}
        for byte, key in _KEYS.items():
            kinds = _KINDS[byte]
            for row_form, groups in ((False, self.groups[key]),
                                     (True, self.row_groups.get(key, ()))):
                for i, g in enumerate(groups):
                    slots = pre[(key, row_form, i)] = [None] * len(g[2])
                    for f, k in enumerate(g[3]):
                        if k is not None and len(g[0]) <= JOINT_MAX:
                            jobs[kinds[f]].append((slots, f, k))
        for kind, todo in jobs.items():
            if not todo:
                continue
            keys = np.concatenate([k for *_, k in todo])
            codes, rep = word_codes(keys)
            get, table = known.get, []
            # keys as bytes (a uint64 as "S8": its text, trailing NULs dropped; no text has
            # a NUL byte)
            for t in (b.decode("ascii") for b in keys[rep].view("S8").tolist()):
                v = get((kind, t))
                if v is None:
                    v = known[(kind, t)] = resolve(kind, t)
                table.append(v)
            ids, at = np.array(table, dtype=np.int64)[codes], 0
            for slots, f, k in todo:
                slots[f] = ids[at : at + len(k)]
                at += len(k)
        vals: dict[tuple[str, int], tuple] = {}
        scalar = []
        for key in _KEYS.values():
            for i, g in enumerate(self.groups[key]):
                if g[9] is None:
                    scalar.append((key, i, g))
                elif isinstance(g[9], Converted):  # converted by dpomdp_split's kernel
                    vals[(key, i)] = g[9]
                else:  # a big template: its values coded in :meth:`_match`
                    vals[(key, i)] = self._values(g[4], g[5], *g[9])
        if scalar:
            vst, en, vkey, vlen = (np.concatenate([g[j] for *_, g in scalar])
                                   for j in (4, 5, 6, 7))
            compiled = range_values(self.data, vst, en)  # each text parsed in C
            if compiled is not None:
                value, good = compiled
            else:  # each distinct text converted once
                try:
                    codes, rep = short_keys(self._words, vst, vlen, key=vkey)
                except _Collision:
                    raise BulkFallback from None
                value, good = self._values(vst, en, codes, rep)
            at = 0
            for key, i, g in scalar:
                n = len(g[0])
                vals[(key, i)] = (value[at : at + n],
                                  None if good is None else good[at : at + n])
                at += n
        return pre, vals

    def _field_ids(self, kinds: tuple[str, ...], st: np.ndarray, fields: list, keys: list,
                   resolve: Callable[[str, str], int], known: dict, every: int,
                   pre: list | None = None, out: np.ndarray | None = None
                   ) -> tuple[np.ndarray, bool]:
        """``ids[f]``: the resolved index of field f of each line of a template (kinds[f],
        at offset / width fields[f]; ``pre[f]`` if coded by :meth:`_code_all`) and whether
        every one is a single item (or, past the first two fields, ``every`` = -1 for every
        item). ``out``: the array to write them to, which may hold the keys (each row is read
        before it is written)."""
        data, words = self.data, self._words
        ids = out if out is not None else np.empty((len(kinds), len(st)), dtype=np.int64)
        valid = True
        for f, (kind, (o, width), key_f) in enumerate(zip(kinds, fields, keys, strict=True)):
            if pre is not None and pre[f] is not None:
                ids[f] = pre[f]
                valid &= int(np.min(pre[f], initial=0)) >= (0 if f < 2 else every)
                continue
            try:  # a field in runs or periodic: resolved per run / period (dpomdp_runs)
                coded = (field_codes(key_f) if key_f is not None
                         else Coded(*short_keys(words, st + o, width), None, 0))
            except _Collision:
                raise BulkFallback from None
            rep = coded.rep
            # the texts: a key's bytes (trailing NULs dropped: no text has one), else the
            # field's bytes at its offset (a group of dpomdp_split has keys, no offsets)
            texts = (key_f[rep].view("S8").tolist() if key_f is not None
                     else [data[p : p + width] for p in (st[rep] + o).tolist()])
            table = np.array(
                [known[(kind, t)] if (kind, t) in known
                 else known.setdefault((kind, t), resolve(kind, t))
                 for t in (b.decode("ascii") for b in texts)],
                dtype=np.int64,
            )
            expand(ids[f], table, coded)
            valid &= bool((table >= (0 if f < 2 else every)).all())
        return ids, valid

    def _row_entries(self, group: tuple, kinds: tuple[str, ...],
                     resolve: Callable[[str, str], int], known: dict,
                     back: list[np.ndarray], data_rows: list[np.ndarray], first: int,
                     pre: list | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """The row-form entries ``T: a : s :`` / ``O: a : s' :`` of one template whose next
        physical line is a converted line of n = |S| (T) / |Z| (O) numbers: ids (3, k) =
        (a, s, -1 - j) with j the entry's row in ``blocks`` (:func:`.dpomdp_bulk.
        assign_scalars` sets P[a, s, :] to it), values (unused) and line indices, and the
        rows (k, n). The others go to ``back`` (read as text), the data lines taken to
        ``data_rows``; j counts from ``first``."""
        rows, st, fields, keys, vst, en = group[:6]
        if not self._row_width:
            back.append(rows)
            return None
        n = self._row_width[kinds[2]]
        ids, _ = self._field_ids(kinds[:2], st, fields, keys, resolve, known, 0, pre)
        ok = (ids >= 0).all(axis=0) & (en == vst)
        nums = self._numbers
        if not nums.ok:
            ok[:] = False
        else:
            d = np.minimum(rows + 1, len(nums.valid) - 2)
            ok &= (rows + 1 == d) & nums.valid[d] & (nums.counts(d) == n)
        if not ok.all():
            back.append(rows[~ok])
        if not ok.any():
            return None
        rows, ids = rows[ok], ids[:, ok]
        data_rows.append(rows + 1)
        k = len(rows)
        block = nums.rows_of(rows + 1, n)
        out = np.empty((3, k), dtype=np.int64)
        out[:2] = ids
        out[2] = -1 - (first + np.arange(k))
        return out, np.zeros(k), rows, block

    def entries(
        self, lines: list[tuple[int, str]], body_start: int, resolve: Callable[[str, str], int],
        sizes: tuple[int, ...] = (),
    ) -> tuple[list[tuple[int, str]], BulkEntries]:
        """As :meth:`.dpomdp_scan.TextScan.entries`; with ``sizes`` = (|S|, |Z|) the
        row-form entries too (:meth:`_row_entries`)."""
        self._row_width = dict(zip("sz", sizes, strict=True)) if sizes else {}
        header_end = lines[body_start - 1][0] if body_start else 0
        out = BulkEntries()
        back: list[np.ndarray] = []
        data_rows: list[np.ndarray] = []
        known: dict[tuple[str, str], int] = {}  # resolved field texts (of every template)
        pre, vals = self._code_all(resolve, known)
        for byte, key in _KEYS.items():
            kinds = _KINDS[byte]
            every = -1 if key == "R" else 0
            parts_ids, parts_v, parts_rows = [], [], []
            for i, (rows, st, fields, keys, *_, buf, _v) in enumerate(self.groups[key]):
                if len(rows) and int(rows[0]) + 1 <= header_end:
                    raise BulkFallback  # a scalar entry before the header is complete
                ids, valid = self._field_ids(kinds, st, fields, keys, resolve, known, every,
                                             pre[(key, False, i)],
                                             buf if len(buf) == len(kinds) else None)
                value, good = vals[(key, i)]
                if valid and good is None:
                    ok = np.ones(0, dtype=bool)
                else:
                    ok = (ids[:2] >= 0).all(axis=0) & (ids[2:] >= every).all(axis=0)
                    if good is not None:
                        ok &= good
                if not ok.all():
                    back.append(rows[~ok])
                    ids, value, rows = ids[:, ok], value[ok], rows[ok]
                parts_ids.append(ids)
                parts_v.append(value)
                parts_rows.append(rows)
            blocks: list[np.ndarray] = []
            for j, group in enumerate(self.row_groups.get(key, ())):
                if len(group[0]) and int(group[0][0]) + 1 <= header_end:
                    raise BulkFallback
                got = self._row_entries(group, kinds, resolve, known, back, data_rows,
                                        sum(len(b) for b in blocks), pre[(key, True, j)])
                if got is not None:
                    parts_ids.append(got[0])
                    parts_v.append(got[1])
                    parts_rows.append(got[2])
                    blocks.append(got[3])
            if blocks:
                out.rows[key] = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
            if len(parts_rows) == 1:
                ids, value, rows = parts_ids[0], parts_v[0], parts_rows[0]
            elif parts_rows:
                rows = np.concatenate(parts_rows)
                order = np.argsort(rows, kind="stable")
                rows = rows[order]
                # (np.take: [:, order] is ~5x slower)
                ids = np.take(np.concatenate(parts_ids, axis=1), order, axis=1)
                value = np.concatenate(parts_v)[order]
            else:
                ids = np.zeros((len(kinds), 0), dtype=np.int64)
                value, rows = np.zeros(0), np.zeros(0, dtype=np.int64)
            out.ids[key], out.values[key], out.line_nos[key] = ids, value, rows + 1
        if data_rows:  # the rows of numbers read with their row-form entries
            drop = set((np.concatenate(data_rows) + 1).tolist())
            lines = lines[:body_start] + [x for x in lines[body_start:] if x[0] not in drop]
        if back:
            more = self._text_lines(np.sort(np.concatenate(back)))
            lines = lines[:body_start] + sorted(lines[body_start:] + more)
        body_nos = np.array([no for no, _ in lines[body_start:]], dtype=np.int64)
        for key in _KEYS.values():
            out.gpos[key] = ranks(body_nos, out.line_nos[key])
        out.all_gpos = None  # BulkEntries.check_block searches each kind's gpos
        return lines, out


def number_lines(data: bytes, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                 rows: np.ndarray) -> NumberLines | DistinctLines | CompiledNumberLines:
    """The bulk conversion of the lines of numbers among ``rows``: by the compiled kernels
    where built (:class:`.dpomdp_numbers.CompiledNumberLines`, which convert a repeated row
    of 32 bytes or more once and copy it), else once per distinct line text when a sample of
    them repeats (:mod:`.dpomdp_lines`), else :class:`NumberLines`."""
    rows = rows[ends[rows] > starts[rows]]
    if dpomdp_kernels.KERNELS is not None:
        return CompiledNumberLines(data, starts, ends, rows, NUMBER_BYTES)
    if repeats(data, starts, ends, rows):
        return DistinctLines(data, starts, ends, rows, NUMBER_BYTES)
    return NumberLines(data, buf, starts, ends, rows, NUMBER_BYTES)


def _merge(a: list[tuple[int, str]], b: list[tuple[int, str]]) -> list[tuple[int, str]]:
    """Two lists of (line number, text) sorted by line number, merged."""
    if not b:
        return a
    if not a or a[-1][0] < b[0][0]:
        return a + b
    return sorted(a + b)

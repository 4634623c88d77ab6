"""Entry lines split at their colons in one compiled pass (a group of
:class:`.dpomdp_fastscan.TemplateScan`, compiled path only).

A template (:meth:`.dpomdp_fastscan.TemplateScan._match`) fixes the offsets of a line's
``:``; where the fields vary in width (MADP's Mars file: indices of 1-3 digits) a kind
needs a dozen templates, each costing numpy calls. The kernel ``split_rows``
(``_dpomdp_kernels.c``) instead splits every candidate line of a kind at its ``:`` bytes:
a line *splits* when it has exactly the kind's number of ``:`` (the first at offset 1) and
no ``#``, each field trimmed of blanks (space, tab) has 1..8 bytes and the value (after the
last ``:``, trimmed) 1..32 bytes (none in a row form ``T: a : s :``). Field f's key is its
trimmed text as one little-endian ``uint64`` word (the key a template gives the same
text), the value's key its first 8 bytes. The lines that split make one group, in
``_match``'s format; every other line goes through the templates unchanged.

A field's text differs from a template's only by blanks around it, which neither the
field resolver (:func:`.dpomdp_bulk.quick_field`, else the parser's general path: both
split at blanks) nor the value rule (NUMBER characters and blanks, ``float``) sees, so
the entries read are the templates' (and the line-by-line reader's).

:func:`compiled_match` is the compiled check of one template (``match_rows``).
"""

from __future__ import annotations

from types import ModuleType
from typing import NamedTuple

import numpy as np


class Converted(NamedTuple):
    """The values of a group converted by the kernel (the last element of its tuple): as
    :func:`.dpomdp_numbers.range_values`, value[i] of line i and good[i] whether it is one
    NUMBER between blanks (None: every one is)."""

    value: np.ndarray
    good: np.ndarray | None


def split_group(kernels: ModuleType, data: bytes, starts: np.ndarray, ends: np.ndarray,
                rows: np.ndarray, colons: int, row_form: bool
                ) -> tuple[tuple | None, np.ndarray]:
    """The lines ``rows`` (increasing) of one kind that split (module docstring) as one
    group of :meth:`.dpomdp_fastscan.TemplateScan._match` — (rows, line starts, fields,
    field keys, value starts, value ends, value keys, value lengths, ids buffer, values) —
    or None when none does, and the rows that do not (for the templates).

    Parameters
    ----------
    kernels : the compiled module (``split_rows``).
    data, starts, ends : the text and its lines (line r is ``data[starts[r] : ends[r]]``).
    rows : the candidate lines (their first bytes ``T:`` / ``O:`` / ``R:``).
    colons : the number of ``:`` of the kind's entries (F = colons - 1 fields).
    row_form : lines ``T: a : s :`` / ``O: a : s' :`` (an empty value).

    The group's ``fields`` are (-1, 8) each: the offsets vary from line to line, and every
    field has its key (read instead of the text at an offset). Its value ends ``en`` are
    those of the trimmed values; ``ids buffer`` (F, m) holds the keys (``keys[f]`` is its
    row f as uint64), to be overwritten by the resolved ids; its values are
    :class:`Converted` (a template's: None, or the codes of a big template's values).
    """
    n, F = len(rows), colons - 1
    i64 = np.int64
    rows = np.ascontiguousarray(rows, dtype=i64)
    m, hit, keys, vst, ven, vkey, value, good = kernels.split_rows(
        data, np.ascontiguousarray(starts, dtype=i64), np.ascontiguousarray(ends, dtype=i64),
        rows, colons, row_form)
    if m == 0:
        return None, rows
    hit = np.frombuffer(hit, dtype=np.uint8).view(bool)
    ids_buf = np.frombuffer(keys, dtype=i64).reshape(F, n)[:, :m]
    mine, rest = (rows, rows[:0]) if m == n else (rows[hit], rows[~hit])
    vst = np.frombuffer(vst, dtype=i64)[:m]
    en = np.frombuffer(ven, dtype=i64)[:m]
    good = np.frombuffer(good, dtype=np.uint8)[:m].view(bool)
    values = Converted(np.frombuffer(value, dtype=np.float64)[:m],
                       None if bool(good.all()) else good)
    group = (mine, starts[mine], [(-1, 8)] * F, [ids_buf[f].view(np.uint64) for f in range(F)],
             vst, en, np.frombuffer(vkey, dtype=np.uint64)[:m], en - vst, ids_buf, values)
    return group, rest


def compiled_match(kernels: ModuleType, data: bytes, st: np.ndarray, vst: np.ndarray,
                   vlen: np.ndarray, hit: np.ndarray, masks: list[int], pats: list[int],
                   fields: list[tuple[int, int]], keys: list[np.ndarray | None],
                   vkey: np.ndarray) -> int:
    """The chunk loop of :meth:`.dpomdp_fastscan.TemplateScan._match` (one template) by
    the compiled ``match_rows``: ``hit`` cleared where the checks fail, the fields' keys
    (width ≤ 8) and the value's word of the m lines that pass written to ``keys`` /
    ``vkey`` (in order); returns m."""
    narrow = [f for f, (_, width) in enumerate(fields) if width <= 8]
    i64 = np.int64
    flags = hit.view(np.uint8)
    m, out, vout = kernels.match_rows(
        data, np.ascontiguousarray(st, dtype=i64), np.ascontiguousarray(vst, dtype=i64),
        np.ascontiguousarray(np.atleast_1d(vlen), dtype=i64), flags,
        np.array(masks, dtype=np.uint64), np.array(pats, dtype=np.uint64),
        np.array([fields[f][0] for f in narrow], dtype=i64),
        np.array([fields[f][1] for f in narrow], dtype=i64))
    n = len(st)
    out = np.frombuffer(out, dtype=np.uint64).reshape(len(narrow), n) if narrow else None
    for j, f in enumerate(narrow):
        keys[f][:m] = out[j, :m]
    vkey[:m] = np.frombuffer(vout, dtype=np.uint64)[:m]
    return m

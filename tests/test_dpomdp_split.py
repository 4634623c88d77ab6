"""The compiled split of entry lines at their colons (``split_rows``, :mod:`.dpomdp_split`):
against a pure-Python split of random lines, and the reader with it on / off / the old
reader on files whose fields vary in width."""

from __future__ import annotations

import random
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from dpomdp_baseline import parse_dpomdp_baseline  # noqa: E402
from test_dpomdp_equal import BAD_NUMBERS, NUMBERS, assert_same, outcome  # noqa: E402

from rhodec_mav.domains import dpomdp_fastscan, dpomdp_kernels  # noqa: E402
from rhodec_mav.domains.dpomdp import dumps_dpomdp, parse_dpomdp  # noqa: E402
from rhodec_mav.domains.dpomdp_fastscan import TemplateScan, open_scan  # noqa: E402

KERNELS = dpomdp_kernels.KERNELS
needs_kernels = pytest.mark.skipif(KERNELS is None, reason="the compiled kernels are not built")

_NUMBER = set(b"0123456789eE+-.")


def reference_split(line: bytes, colons: int, row_form: bool) -> tuple | None:
    """The split of one line (the kernel's rule, by ``bytes.split``): None, or (field keys,
    value start, value end (offsets in the line), value key, value, good)."""
    parts = line.split(b":")
    if b"#" in line or len(parts) != colons + 1 or len(parts[0]) != 1:
        return None
    fields = [p.strip(b" \t") for p in parts[1:-1]]
    value = parts[-1].strip(b" \t")
    if any(not 1 <= len(f) <= 8 for f in fields) or (
            value if row_form else not 1 <= len(value) <= 32):
        return None
    vst = len(line) - len(parts[-1]) + len(parts[-1]) - len(parts[-1].lstrip(b" \t"))
    good, number = bool(value) and set(value) <= _NUMBER, 0.0
    if good:
        try:
            number = float(value)
        except ValueError:
            good = False
    return ([int.from_bytes(f, "little") for f in fields], vst, vst + len(value),
            int.from_bytes(value[:8], "little"), number, good)


_BLANKS = ["", "", " ", "  ", "\t", " \t ", "     "]
_TOKENS = ["0", "7", "12", "123", "s9", "s_000_01", "a0 a1", "0 12", "*", "go0 go1",
           "123456789", "s_000_01x", "", "#", "x#y", "  ", "longer than eight"]
_VALUES = NUMBERS + BAD_NUMBERS + [
    "0.15384615384615385", "1" * 32, "1" * 33, "0.5 x", "1 2", "", "  ", "-0.0", "1e400",
    "2.5e-320", "123456789012345678901234567890", "0.1#", "+.5e-3", "5.e2"]


def random_line(rng: random.Random, colons: int, row_form: bool) -> str:
    """An entry-like line: mostly ``colons`` colons, blanks / tabs around the fields, now
    and then a wide, empty or odd field, an extra or missing colon, junk in the value."""
    head = rng.choice(["T", "O", "R"] * 6 + ["TT", " T", ""])
    n = colons - 1 + (rng.choice([-1, 1]) if rng.random() < 0.08 else 0)
    fields = [rng.choice(_BLANKS) + (rng.choice(_TOKENS) if rng.random() < 0.3
                                     else str(rng.randrange(10 ** rng.randint(1, 3))))
              + rng.choice(_BLANKS) for _ in range(max(n, 0))]
    value = "" if row_form and rng.random() < 0.9 else rng.choice(_VALUES)
    return ":".join([head] + fields + [rng.choice(_BLANKS) + value + rng.choice(_BLANKS)])


@needs_kernels
@pytest.mark.parametrize("seed", range(6))
def test_split_rows_equals_a_python_split(seed: int) -> None:
    """``split_rows`` on random lines (the last one possibly at the text's very end, without
    a newline) equals :func:`reference_split`, line by line: which lines split, their keys,
    value ranges, value keys and converted values."""
    rng = random.Random(seed)
    colons, row_form = [(4, False), (5, False), (3, True)][seed % 3]
    lines = [random_line(rng, colons, row_form).encode() for _ in range(2000)]
    data = b"\n".join(lines) + (b"\n" if seed % 2 else b"")
    lengths = np.array([len(line) for line in lines], dtype=np.int64)
    ends = np.cumsum(lengths + 1) - 1
    starts = ends - lengths
    order = np.array(sorted(rng.sample(range(len(lines)), 1500)), dtype=np.int64)
    m, hit, keys, vst, ven, vkey, value, good = KERNELS.split_rows(
        data, starts, ends, order, colons, row_form)
    n, F = len(order), colons - 1
    keys = np.frombuffer(keys, dtype=np.uint64).reshape(F, n)
    vst, ven = np.frombuffer(vst, dtype=np.int64), np.frombuffer(ven, dtype=np.int64)
    vkey, value = np.frombuffer(vkey, dtype=np.uint64), np.frombuffer(value)
    j = 0
    for i, r in enumerate(order.tolist()):
        want = reference_split(lines[r], colons, row_form)
        assert hit[i] == (want is not None), lines[r]
        if want is None:
            continue
        k, a, b, vk, number, ok = want
        assert keys[:, j].tolist() == k, lines[r]
        assert (int(vst[j]) - starts[r], int(ven[j]) - starts[r], int(vkey[j])) == (a, b, vk)
        assert good[j] == ok, lines[r]
        assert struct.pack("<d", value[j]) == struct.pack("<d", number), lines[r]
        j += 1
    assert j == m and m > n // 4  # (most lines split)


def varying_width_file(seed: int) -> str:
    """A random model in MADP's sparse layout whose state indices have 1-3 digits (as
    MADP's Mars file: ``T: 0 1 : 12 : 104 : 0.9``), with formatting noise: blanks, tabs,
    comments, extra colons, fields wider than 8 bytes, ``#`` in a field, junk values."""
    from tests.conftest import three_successor_model

    rng = np.random.default_rng(seed)
    S = 120
    model = three_successor_model(rng, S, 2, "widths")
    lines = dumps_dpomdp(model, form="sparse").split("\n")
    for k, line in enumerate(lines):  # names as indices: fields of 1-3 digits
        if line[:2] in ("T:", "O:", "R:"):
            for s in range(S - 1, -1, -1):
                line = line.replace(f"s{s} ", f"{s} ")
            lines[k] = line
    body = [k for k, line in enumerate(lines) if line[:2] in ("T:", "O:", "R:")]
    noise = [lambda x: x.replace(" : ", "  :\t", 1), lambda x: x + " # c",
             lambda x: x + " \t", lambda x: x + "#", lambda x: x.replace(": ", ":", 2),
             lambda x: x.replace(" : ", " : 00000000000", 1)]
    for k in rng.choice(body, 30, replace=False).tolist():
        lines[k] = noise[int(rng.integers(len(noise)))](lines[k])
    if seed % 3 == 2:  # and one line the reader reports, late (an error even when not strict)
        error = [lambda x: x.rsplit(":", 1)[0] + ":", lambda x: x.replace(" 1", " #1", 1),
                 lambda x: x.rsplit(":", 1)[0] + ": 0.5x", lambda x: x.replace(":", ": :", 1)]
        k = body[-int(rng.integers(2, 50))]
        lines[k] = error[seed % 4](lines[k])
    return "\n".join(lines)


@pytest.mark.parametrize("seed", range(6))
def test_varying_widths_read_alike_with_and_without_the_split(
        seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """A file of fields of 1-3 digits with noise reads the same (entries, their line
    numbers, or the error and its line) by the split
    (one group per kind: nearly every line), by the templates alone, by the numpy path and
    by the old reader."""
    text = varying_width_file(seed)
    monkeypatch.setattr(dpomdp_fastscan, "MIN_CHARS", 0)
    if seed % 2:
        monkeypatch.setattr(dpomdp_fastscan, "JOINT_MAX", 0)  # (coded by runs / periods)
    old = outcome(parse_dpomdp_baseline, text, False)
    assert isinstance(old, str) == (seed % 3 == 2)
    for split, kernels in ((True, KERNELS), (False, KERNELS), (True, None)):
        monkeypatch.setattr(dpomdp_fastscan, "SPLIT", split)
        monkeypatch.setattr(dpomdp_kernels, "KERNELS", kernels)
        scan = open_scan(text)
        assert isinstance(scan, TemplateScan)
        if split and kernels is not None:
            n_t = sum(line[:2] == "T:" for line in text.split("\n"))
            assert len(scan.groups["T"][0][0]) >= n_t - 30  # the split group
        assert_same(outcome(parse_dpomdp, text, False), old)

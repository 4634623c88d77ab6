"""The compiled helper of the reader's lines of numbers (rhodec_mav/domains/_dpomdp_kernels.c,
:class:`~rhodec_mav.domains.dpomdp_numbers.CompiledNumberLines`): every token's value is
Python's ``float(token)`` bit for bit, a line is valid exactly when each of its tokens is a
number, and it answers as the numpy path (:class:`~rhodec_mav.domains.dpomdp_numbers.NumberLines`)
on the same lines. (Whole files read with and without it: tests/test_dpomdp_equal.py.)"""

from __future__ import annotations

import random
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rhodec_mav.domains import dpomdp_kernels
from rhodec_mav.domains.dpomdp_numbers import CompiledNumberLines, NumberLines

COMPILED = dpomdp_kernels.KERNELS
needs_helper = pytest.mark.skipif(
    COMPILED is None, reason="the compiled helper was not built (no C compiler at install)")


def _float(token: str) -> float | None:
    try:
        return float(token)
    except ValueError:
        return None


def _lines(texts: list[str]) -> tuple[bytes, np.ndarray, np.ndarray]:
    data = ("\n".join(texts) + "\n").encode("latin-1")
    ends = np.flatnonzero(np.frombuffer(data, dtype=np.uint8) == 10).astype(np.int64)
    starts = np.concatenate(([0], ends[:-1] + 1)).astype(np.int64)
    return data, starts, ends


def _convert(texts: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data, starts, ends = _lines(texts)
    values, counts, valid = COMPILED.number_lines(data, starts, ends,
                                             np.arange(len(texts), dtype=np.int64))
    return (np.frombuffer(values), np.frombuffer(counts, dtype=np.int64),
            np.frombuffer(valid, dtype=np.uint8).astype(bool))


def _expected(line: str) -> list[float] | None:
    """The numbers of a line by the line-by-line reader's rule, or None."""
    if any(c not in "0123456789eE+-. \t" for c in line):
        return None
    out = [_float(t) for t in line.split()]
    return None if any(v is None or len(t) > 64 for v, t in zip(out, line.split(),
                                                                  strict=True)) else out


def _same_bits(a: float, b: float) -> bool:
    return struct.pack("<d", a) == struct.pack("<d", b)


def _check(texts: list[str]) -> None:
    values, counts, valid = _convert(texts)
    at = 0
    for k, line in enumerate(texts):
        want = _expected(line)
        assert valid[k] == (want is not None), line
        if want is None:
            assert counts[k] == 0
            continue
        assert counts[k] == len(want), line
        got = values[at : at + len(want)]
        assert all(_same_bits(g, w) for g, w in zip(got.tolist(), want, strict=True)), line
        at += len(want)
    assert at == len(values)


@needs_helper
def test_tokens_convert_as_float_bit_for_bit() -> None:
    """Hand-picked edges (signs, zeros, exponents, 17 significant digits, overflow,
    subnormals, > 19 digits, malformed tokens) and 20 000 seeded random tokens."""
    edges = ["0", "-0", "+0", "0.0", "-0.0", ".5", "5.", "-.5", "+5.", ".", "-", "+", "e5",
             "1e", "1e+", "1e-5", "1E5", "1.5e+300", "1e400", "-1e400", "1e-400", "4.9e-324",
             "2.2250738585072014e-308", "0.1", "0.30000000000000004", "9007199254740993",
             "9007199254740992", "123456789012345678901234567890", "1.00000000000000000000001",
             "0.043199999999999995", "--1", "1-2", "1.2.3", "1e5e5", "00000.000100",
             "1" * 64, "1" * 65, "0." + "0" * 30 + "1"]
    rng = random.Random(5)
    tokens = list(edges)
    for _ in range(20_000):
        if rng.random() < 0.5:
            v = rng.random() * 10 ** rng.randint(-40, 40)
            tokens.append(rng.choice([repr(v), f"{v:.{rng.randint(0, 25)}g}", f"{v:e}",
                                      f"-{v!r}", f"{v:.{rng.randint(0, 20)}f}"]))
        else:
            tokens.append("".join(rng.choice("0123456789eE+-.") for _ in range(rng.randint(1, 9))))
    _check(tokens)
    _check([" ".join(tokens[i : i + 7]) for i in range(0, len(tokens), 7)])


@needs_helper
@settings(max_examples=300, deadline=None)
@given(st.lists(st.text(alphabet="0123456789eE+-. \t\r_xn", max_size=40), min_size=1,
                max_size=8))
def test_lines_are_valid_exactly_when_every_token_is_a_number(texts: list[str]) -> None:
    _check(texts)


@needs_helper
@pytest.mark.parametrize("seed", range(6))
def test_compiled_lines_answer_as_the_numpy_path(seed: int) -> None:
    """Rows, counts, blocks and validity of both classes agree on mixed lines (numbers,
    entries with ':', blanks, a CR, tokens past the numpy path's 32 bytes excluded)."""
    rng = np.random.default_rng(seed)
    texts = []
    for _ in range(300):
        kind = rng.integers(0, 6)
        if kind == 0:
            texts.append("T: 0 : 1 : 0.5")
        elif kind == 1:
            texts.append("   ")
        elif kind == 2:
            texts.append("0.25 0.75\r")
        else:
            texts.append(" ".join(rng.choice(["0.0", "1", "0.125", "-3e-2", "1.", "x"],
                                             size=int(rng.integers(1, 6)),
                                             p=[0.5, 0.1, 0.1, 0.1, 0.15, 0.05])))
    data, starts, ends = _lines(texts)
    rows = np.array([k for k, t in enumerate(texts) if ":" not in t and t.strip()],
                    dtype=np.int64)
    a = NumberLines(data, np.frombuffer(data, dtype=np.uint8), starts, ends, rows, 0)
    b = CompiledNumberLines(data, starts, ends, rows, 0)
    assert a.ok and b.ok
    assert np.array_equal(a.valid[rows], b.valid[rows])
    good = rows[b.valid[rows]]
    assert np.array_equal(a.counts(good), b.counts(good))
    for r in rows.tolist():
        x, y = a.row(r + 1), b.row(r + 1)
        assert (x is None) == (y is None) and (x is None or np.array_equal(x, y))
    for width in (1, 2, 3):
        run = [r + 1 for r in good.tolist() if b.counts(np.array([r]))[0] == width][:5]
        if run:
            assert np.array_equal(a.rows_of(np.array(run) - 1, width),
                                  b.rows_of(np.array(run) - 1, width))
        for lo in range(0, len(texts) - 3, 37):  # blocks of 3 consecutive lines
            got_a, got_b = a.block(range(lo + 1, lo + 4), width), b.block(range(lo + 1, lo + 4),
                                                                          width)
            assert (got_a is None) == (got_b is None)
            assert got_a is None or np.array_equal(got_a, got_b)
            listed = b.block([lo + 1, lo + 2, lo + 3], width)
            assert (listed is None) == (got_b is None)


@needs_helper
@pytest.mark.parametrize("seed", range(3))
def test_repeated_rows_take_the_numbers_of_their_text(seed: int) -> None:
    """A row of 32 bytes or more equal to an earlier one is copied, not converted: every
    row still gets the numbers and verdict of its own text — among near-copies (one byte
    changed, one token short, a blank added, a bad token) and short rows that repeat."""
    rng = random.Random(seed)
    base = [" ".join(rng.choice(["0", "0.0", "1", "0.25", "1e-3", "0.1234567890123"])
                     for _ in range(rng.randint(8, 60))) for _ in range(6)]
    variants = []
    for row in base:
        cut = rng.randrange(len(row))
        variants += [row, row + " ", row.rsplit(" ", 1)[0], row[:cut] + "x" + row[cut + 1:],
                     row.replace(" ", "\t", 2), row + " 1e5", "1 2"]
    texts = [rng.choice(variants) for _ in range(600)]
    assert len(set(texts)) < len(texts) // 4  # (many repeats)
    _check(texts)
    data, starts, ends = _lines(texts)  # the same physical line asked for twice
    rows = np.array([3, 3, 0, 3], dtype=np.int64)
    values, counts, valid = COMPILED.number_lines(data, starts, ends, rows)
    counts = np.frombuffer(counts, dtype=np.int64)
    want = [_expected(texts[r]) for r in rows.tolist()]
    assert counts.tolist() == [0 if w is None else len(w) for w in want]
    flat = [v for w in want if w is not None for v in w]
    assert all(_same_bits(a, b) for a, b in zip(np.frombuffer(values).tolist(), flat,
                                                strict=True))


@needs_helper
def test_bad_rows_are_refused_not_read() -> None:
    data, starts, ends = _lines(["1 2", "3"])
    with pytest.raises(IndexError):
        COMPILED.number_lines(data, starts, ends, np.array([0, 5], dtype=np.int64))
    with pytest.raises(ValueError):
        COMPILED.number_lines(data, starts, ends[:1], np.array([0], dtype=np.int64))


@needs_helper
def test_entry_values_follow_the_readers_rule() -> None:
    """range_values: one NUMBER between blanks is good, with float()'s value; blanks only,
    two numbers, a CR, a word or a 65-byte number are not (the reader reads such lines
    one by one)."""
    from rhodec_mav.domains.dpomdp_numbers import range_values

    texts = ["0.5", " 0.25\t", "1e-3  ", "", "   ", "0.5 0.5", "0.5\r", "x", "-0", "1" * 65,
             "0.16000000000000003", "+.5", "5."]
    data, starts, ends = _lines(texts)
    values, good = range_values(data, starts, ends)
    for k, t in enumerate(texts):
        want = _expected(t)
        ok = want is not None and len(want) == 1
        assert good[k] == ok, t
        assert not ok or _same_bits(values[k], want[0]), t
    data, starts, ends = _lines(["0.5", "2"])
    values, good = range_values(data, starts, ends)
    assert good is None and values.tolist() == [0.5, 2.0]


@needs_helper
@pytest.mark.parametrize("seed", range(4))
def test_newlines_as_the_numpy_scan(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """dpomdp_runs._window_ends by the kernel and by numpy: the same newline positions, and
    None for a byte >= 128 or a control character other than newline and tab."""
    from rhodec_mav.domains import dpomdp_runs

    rng = np.random.default_rng(seed)
    alphabet = np.frombuffer(b"ab :0.1\n\t", dtype=np.uint8)
    for trial in range(40):
        buf = rng.choice(alphabet, size=int(rng.integers(0, 3000)))
        if trial % 4 == 1 and len(buf):
            buf[rng.integers(0, len(buf))] = rng.choice([0, 13, 31, 127, 128, 200])
        lo = int(rng.integers(0, len(buf) + 1))
        hi = int(rng.integers(lo, len(buf) + 1))
        mask = np.empty(max(1, hi - lo), dtype=bool)
        fast = dpomdp_runs._window_ends(buf, lo, hi, mask)
        monkeypatch.setattr(dpomdp_kernels, "KERNELS", None)
        slow = dpomdp_runs._window_ends(buf, lo, hi, mask)
        monkeypatch.setattr(dpomdp_kernels, "KERNELS", COMPILED)
        assert (fast is None) == (slow is None)
        assert fast is None or np.array_equal(fast, slow)

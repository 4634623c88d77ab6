"""The regular-structure shortcuts of the .dpomdp scan (rhodec_mav.domains.dpomdp_runs):
line ends by runs, keys by runs / periods, lines of one length read on two threads, the
mapped file — each equal to the plain computation, and whole files equal to the old reader
(the thresholds lowered so that small files take every path)."""

from __future__ import annotations

import random
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from dpomdp_baseline import parse_dpomdp_baseline  # noqa: E402
from test_dpomdp_equal import assert_same, one_width_file, outcome  # noqa: E402

from rhodec_mav.domains import dpomdp_fastscan, dpomdp_runs  # noqa: E402
from rhodec_mav.domains.dpomdp import parse_dpomdp, read_dpomdp_text  # noqa: E402
from rhodec_mav.domains.dpomdp_fastscan import TemplateScan, open_scan  # noqa: E402
from rhodec_mav.domains.dpomdp_runs import (  # noqa: E402
    expand,
    field_codes,
    in_parallel,
    line_ends,
    ranks,
    uniform_length,
)


@pytest.fixture
def small(monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs, windows and thread splits at sizes small files reach."""
    monkeypatch.setattr(dpomdp_fastscan, "MIN_CHARS", 0)
    monkeypatch.setattr(dpomdp_runs, "MIN_RUN", 8)
    monkeypatch.setattr(dpomdp_runs, "WINDOW", 1024)
    monkeypatch.setattr(dpomdp_runs, "MIN_SPLIT", 16)
    monkeypatch.setattr(dpomdp_runs, "THREADS", 2)
    monkeypatch.setattr(dpomdp_fastscan, "JOINT_MAX", 4)  # big templates coded on their own
    monkeypatch.setattr(dpomdp_fastscan, "UNIFORM_MIN", 4)  # long runs: not split


def _plain_ends(data: bytes) -> np.ndarray:
    ends = np.flatnonzero(np.frombuffer(data, dtype=np.uint8) == 10)
    return ends if data.endswith(b"\n") else np.append(ends, len(data))


@pytest.mark.parametrize("seed", range(40))
def test_line_ends_by_runs_equal_the_newlines(seed: int, small: None) -> None:
    rng = random.Random(seed)
    lines = []
    for _ in range(rng.randint(1, 6)):  # runs of one length between irregular lines
        width = rng.randint(0, 30)
        lines += ["x" * width] * rng.randint(1, 200)
        lines += ["y" * rng.randint(0, 40) for _ in range(rng.randint(0, 20))]
    data = "\n".join(lines).encode() + (b"\n" if seed % 3 else b"")
    k = rng.randrange(len(data))
    spoil = seed % 5
    if spoil == 1 and data[k] != 10:  # a tab: allowed, wherever it is
        data = data[:k] + b"\t" + data[k + 1 :]
    elif spoil == 2 and data[k] != 10:  # a line separator or a non-ASCII byte: refused
        data = data[:k] + rng.choice([b"\r", b"\x0c", b"\x00", b"\xe9"]) + data[k + 1 :]
    got = line_ends(np.frombuffer(data, dtype=np.uint8))
    if spoil == 2 and data[k] != 10 and data[k : k + 1] != b"\t":
        assert got is None
        return
    assert got is not None
    ends, runs = got
    assert np.array_equal(ends, _plain_ends(data))
    for first, count, length in runs:  # each run: lines of that length
        assert count >= dpomdp_runs.MIN_RUN
        starts = np.append(0, ends[:-1] + 1)
        assert (ends[first : first + count] - starts[first : first + count] == length - 1).all()
    if seed % 5 == 0 and len(data) > 4000:
        assert runs  # a long regular text has its runs found


def test_uniform_length_keys_and_ranks_equal_the_plain_ones() -> None:
    rng = np.random.default_rng(1)
    starts = np.cumsum(rng.choice([5, 5, 5, 7], 500)) - 5
    ends = starts + np.diff(np.append(starts, starts[-1] + 5)) - 1
    for r0, r1 in ((0, 499), (10, 60), (3, 3), (100, 140)):
        rows = np.arange(r0, r1 + 1)
        same = (ends[rows] - starts[rows] == ends[r0] - starts[r0]).all()
        want = int(ends[r0] - starts[r0]) + 1 if same and len(rows) > 1 else 0
        assert uniform_length(starts, ends, rows, []) == want
    assert uniform_length(starts, ends, np.array([1, 3, 4]), []) == 0  # not consecutive
    u = rng.integers(1, 2**63, 40, dtype=np.int64).astype(np.uint64)
    for key in (np.repeat(u[:5], [30, 30, 30, 30, 30]), np.repeat(u[:6], [9, 40, 1, 7, 3, 50]),
                np.tile(u[:12], 37)[:440], np.tile(u[:12], 40), u[rng.integers(0, 40, 999)],
                np.concatenate((np.tile(u[:8], 20), u[:3]))):
        coded = field_codes(key)
        table = rng.integers(-5, 100, len(coded.rep))
        out = np.empty(len(key), dtype=np.int64)
        expand(out, table, coded)
        # codes of equal keys are equal, of different keys different, rep[c] holds code c
        first = {}
        for k, v in zip(key.tolist(), out.tolist(), strict=True):
            assert first.setdefault(k, v) == v
        assert np.array_equal(table[np.arange(len(coded.rep))], out[coded.rep])
        assert len(coded.rep) == len(np.unique(key))
    small, big = np.array([3, 50, 51, 400]), np.sort(rng.integers(0, 500, 1000))
    assert np.array_equal(ranks(small, big), np.searchsorted(small, big))
    assert np.array_equal(ranks(big, small), np.searchsorted(big, small))
    for few in (np.zeros(0, dtype=np.int64), np.array([-1, 0]), np.array([600, 700])):
        assert np.array_equal(ranks(few, big), np.searchsorted(few, big))  # one rank


def test_in_parallel_keeps_order_and_raises() -> None:
    assert in_parallel([lambda: 1, lambda: 2, lambda: 3]) == [1, 2, 3]

    def boom() -> None:
        raise KeyError("x")

    with pytest.raises(KeyError):
        in_parallel([lambda: 1, boom])


def _uniform_file(seed: int) -> str:
    """MADP's layout with names and values of one width (every R line of one length),
    spoiled here and there: a duplicate (a, s, s') later in the file (last wins, possibly
    across the threads' split), a bad number, a tab or an extra blank, a comment line."""
    rng = np.random.default_rng(seed)
    lines = one_width_file(rng, "uniform").split("\n")
    body = [k for k, x in enumerate(lines) if x.startswith("R:")]
    for _ in range(int(rng.integers(0, 4))):
        k = int(rng.choice(body))
        c = int(rng.integers(0, 5))
        if c == 0:  # the same (a, s, s') again further on, another value
            at = int(rng.integers(k + 1, body[-1] + 2))
            lines.insert(at, lines[k].rsplit(":", 1)[0] + ": -9.5")
        elif c == 1:
            lines[k] = lines[k].rsplit(":", 1)[0] + ": -x.5"
        elif c == 2:
            lines[k] = lines[k].replace(" : ", "\t: ", 1)
        elif c == 3:
            lines[k] = lines[k].replace(" : ", "  : ", 1)
        else:
            lines.insert(k, "# a comment")
    text = "\n".join(lines)
    return text if seed % 4 == 3 else text.rstrip("\n")


@pytest.mark.parametrize("seed", range(24))
def test_lines_of_one_length_on_two_threads_read_like_the_old_reader(
        seed: int, small: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(dpomdp_fastscan, "CHUNK", [7, 50, 100, 1 << 14][seed % 4])
    splits: list[int] = []
    halves = dpomdp_runs.halves
    monkeypatch.setattr(dpomdp_runs, "halves", lambda *a: splits.append(len(halves(*a)))
                        or halves(*a))
    text = _uniform_file(seed)
    assert isinstance(open_scan(text), TemplateScan)
    assert_same(outcome(parse_dpomdp, text, True), outcome(parse_dpomdp_baseline, text, True))
    if "# a comment" not in text and "  :" not in text:  # the R lines: one length, in a row
        assert max(splits) == 2  # read in two halves


def test_a_big_ascii_file_is_mapped_and_reads_the_same(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(dpomdp_runs, "MAP_BYTES", 1)
    text = _uniform_file(0)
    path = tmp_path / "u.dpomdp"
    path.write_text(text)
    data = read_dpomdp_text(path, ascii_bytes=True, mapped=True)
    assert not isinstance(data, (bytes, str))  # an mmap
    assert_same(parse_dpomdp(data), parse_dpomdp_baseline(text))
    assert read_dpomdp_text(path, ascii_bytes=True) == text.encode()  # not mapped: a copy
    assert read_dpomdp_text(path) == text  # (without ascii_bytes: the text)
    path.write_bytes(text.encode() + "# \u00e9\n".encode())  # not ASCII: read, decoded
    assert isinstance(read_dpomdp_text(path, ascii_bytes=True, mapped=True), str)
    for spoil in ("\r\n", "R: 0 : 9 : 0 : * : 1\n"):  # the full scan / the reference reader
        path.write_text(text + "\n" + spoil.replace("\r\n", "# crlf\r\n"))
        data = read_dpomdp_text(path, ascii_bytes=True, mapped=True)
        assert not isinstance(data, (bytes, str))
        assert_same(outcome(parse_dpomdp, data, True),
                    outcome(parse_dpomdp_baseline, path.read_bytes().decode(), True))
    empty = tmp_path / "e.dpomdp"
    empty.write_bytes(b"")
    assert read_dpomdp_text(empty, ascii_bytes=True, mapped=True) == b""


def test_grid_sums_over_the_non_zero_transitions_equal_the_dense_ones() -> None:
    """R(s, a) of MADP's complete R grid: the sums over the non-zero T only are bit for bit
    the dense sequential sums (signed zeros included; an infinite r takes the dense way)."""
    from rhodec_mav.domains.dpomdp_bulk import _grid

    rng = np.random.default_rng(0)
    for trial in range(200):
        A, S = int(rng.integers(1, 5)), int(rng.integers(1, 9))
        T = rng.random((A, S, S)) * (rng.random((A, S, S)) < 0.2)
        osum = rng.random((A, S)) * rng.choice([0, 1, 3], (A, S))
        r = rng.choice([-0.0, 0.0, -1.5, 2.25, -7.1, 1e-300], (A, S, S))
        if trial % 50 == 0:
            r[0, 0, -1] = np.inf
        with np.errstate(invalid="ignore"):  # (0 · inf: NaN, either way)
            w = T * osum[:, None, :] * r
            got = _grid(r, T, osum)[0]
        total = np.cumsum(w, axis=2)[:, :, -1] + 0.0
        first = r[:, :, 0]
        constant = (r == first[:, :, None]).all(axis=2)
        want = np.where(constant, np.where(first == 0.0, 0.0, first), total).T
        assert got.tobytes() == want.tobytes(), trial

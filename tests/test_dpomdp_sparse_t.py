"""T kept sparse while reading (:mod:`rhodec_mav.domains.dpomdp_sparse_t`): a file whose every
``T`` entry sets one cell is read into CSR, the same T (densified, bit for bit), T_lines, R,
model and errors as the pre-#18 reader (benchmarks/dpomdp_baseline.py), which fills a dense T.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from dpomdp_baseline import parse_dpomdp_baseline  # noqa: E402

from rhodec_mav.domains import dpomdp_runs, dpomdp_sparse_t  # noqa: E402
from rhodec_mav.domains.dpomdp import DPOMDPError, parse_dpomdp, read_dpomdp_text  # noqa: E402
from rhodec_mav.sparse import SparseTransitions  # noqa: E402
from tests.test_dpomdp_equal import assert_same, model_outcome, outcome  # noqa: E402

#: 9 joint actions, 64 states: 36 864 cells, above dpomdp_sparse_t.MIN_ENTRIES (2^15)
A_SIZES, S = (3, 3), 64


def scalar_file(rng: np.random.Generator, *, n_states: int = S, duplicates: int = 40,
                reward: str = "plain", skip: tuple[int, int] | None = None) -> str:
    """A valid file with every T entry ``T: a : s : s' : p`` (2-3 successors per (a, s),
    states by name or index, joint actions by names or index), ``duplicates`` entries
    written twice (first a wrong value, the right one later: last wins), a few explicit
    zeros and a ``-0.0``; ``reward`` ``plain`` (``R: a : s : * : * : r``), ``next`` (one
    ``R: a : s : s' : * : r`` per (a, s, s'), MADP's layout), ``some`` (those of every other
    s' only) or ``cells`` (``R: a : s : s' : z : r`` here and there: the general
    reduction); no entry for the row ``skip`` (a, s)."""
    names = [f"x{k}" for k in range(n_states)]
    acts = [[f"a{i}{k}" for k in range(n)] for i, n in enumerate(A_SIZES)]
    joint = [f"{x} {y}" for x in acts[0] for y in acts[1]]
    lines = ["agents: 2", "discount: 0.9", "values: reward", "states: " + " ".join(names),
             "start: uniform", "actions:", *(" ".join(a) for a in acts), "observations:",
             "2", "2"]
    entries = []
    for a, ja in enumerate(joint):
        for s in range(n_states):
            if (a, s) == skip:
                continue
            k = int(rng.integers(2, 4))
            succ = rng.choice(n_states, k, replace=False)
            w = rng.integers(1, 5, k).astype(float)
            for t, p in zip(succ.tolist(), (w / w.sum()).tolist(), strict=True):
                at = str(a) if rng.random() < 0.3 else ja
                st = str(s) if rng.random() < 0.3 else names[s]
                entries.append(f"T: {at} : {st} : {names[t]} : {p!r}")
            zero = int(rng.integers(n_states))
            if zero not in succ.tolist():
                entries.append(f"T: {ja} : {names[s]} : {names[zero]} : "
                               f"{'-0.0' if (a + s) % 7 == 0 else '0'}")
    order = rng.permutation(len(entries)) if rng.random() < 0.5 else np.arange(len(entries))
    entries = [entries[k] for k in order.tolist()]
    for k in rng.choice(len(entries), duplicates, replace=False).tolist():
        head = entries[k].rsplit(":", 1)[0]
        entries.insert(int(rng.integers(0, k + 1)), f"{head}: 0.75")  # overwritten later
    lines += entries
    lines += ["O: * : * : * : 0.25"]
    if reward in ("next", "some"):  # every s' / every other s': _grid / _rows_only
        lines += [f"R: {ja} : {names[s]} : {names[t]} : * : {rng.integers(-3, 3) / 2}"
                  for ja in joint for s in range(n_states)
                  for t in range(0, n_states, 1 if reward == "next" else 2)]
    else:
        lines += [f"R: {ja} : {names[s]} : * : * : {rng.integers(-9, 9) / 4}"
                  for ja in joint for s in range(n_states)]
    if reward == "cells":
        lines += [f"R: {ja} : {names[s]} : {names[(s + 1) % n_states]} : 1 : 5"
                  for ja in joint[:2] for s in range(0, n_states, 3)]
    return "\n".join(lines) + "\n"


def check(text: str, *, sparse: bool) -> object:
    """The new reader equals the old one on ``text`` (parse and model); T was read in CSR
    iff ``sparse``. Returns the new parse (or its error)."""
    new = outcome(parse_dpomdp, text, True)
    assert_same(new, outcome(parse_dpomdp_baseline, text, True), model=True)
    if not isinstance(new, str):
        assert (new.T_sparse is not None) == sparse
    return new


def small_sparse(monkeypatch: pytest.MonkeyPatch) -> None:
    """32-state files (9 216 cells) read sparse and stored sparse (fewer reward lines)."""
    from rhodec_mav import model as model_module

    monkeypatch.setattr(dpomdp_sparse_t, "MIN_ENTRIES", 0)
    monkeypatch.setattr(model_module, "SPARSE_T_MIN_ENTRIES", 0)


@pytest.mark.parametrize("reward", ["plain", "next", "some", "cells"])
def test_all_scalar_T_read_sparse_last_wins(reward: str, monkeypatch: pytest.MonkeyPatch
                                            ) -> None:
    rng = np.random.default_rng(len(reward))
    few = reward in ("next", "some")  # (fewer R lines)
    if few:
        small_sparse(monkeypatch)
    text = scalar_file(rng, reward=reward, n_states=32 if few else S)
    check(text, sparse=True)
    new = parse_dpomdp(text)
    sp = new.T_sparse
    assert sp is not None and bool((np.diff(sp.flat_indices()) > 0).all())
    model = new.to_model()
    assert "T" not in new.__dict__  # never densified
    assert model.T_sparse is not None and "T" not in model.__dict__
    assert bool((model.T_sparse.data != 0).all())  # explicit zeros (and -0.0) dropped
    dense = SparseTransitions.from_dense(parse_dpomdp_baseline(text).T)
    for name in ("indptr", "indices", "data"):
        assert getattr(model.T_sparse, name).tobytes() == getattr(dense, name).tobytes()


def test_crlf_and_the_line_by_line_reader_read_sparse_alike() -> None:
    text = scalar_file(np.random.default_rng(3))
    check(text.replace("\n", "\r\n"), sparse=True)
    from rhodec_mav.domains.dpomdp_parser import _Parser

    line_by_line = _Parser(text, "<string>", True, bulk=False).parse()
    assert line_by_line.T_sparse is not None
    assert_same(line_by_line, parse_dpomdp_baseline(text), model=True)


@pytest.mark.parametrize("entry", [
    "T: * : x3 : x4 : 0.5",  # a wildcard
    "T: a00 a01 : x3 : * : 0.5",
    "T: a00 a01 : x3 :\n" + " ".join(["0.015625"] * S),  # a row
    "T: 4 :\nidentity",  # a matrix keyword
    "T: a00 a01 : x3 : x4 :\n0.5",  # one cell, its value on the next line: stays sparse
])
def test_another_T_entry_mid_file_materialises_the_dense_T(entry: str) -> None:
    rng = np.random.default_rng(5)
    lines = scalar_file(rng).split("\n")
    at = next(k for k, line in enumerate(lines) if line.startswith("O:"))
    mid = (12 + at) // 2  # among the scalar T entries
    text = "\n".join(lines[:mid] + entry.split("\n") + lines[mid:])
    check(text, sparse=entry.endswith("0.5") and "*" not in entry)


@pytest.mark.parametrize("bad", ["sum", "negative", "unset", "inf"])
def test_invalid_rows_give_the_dense_readers_error(bad: str) -> None:
    text = scalar_file(np.random.default_rng(7), duplicates=0,
                       skip=(4, 9) if bad == "unset" else None)
    lines = text.split("\n")
    k = next(k for k, line in enumerate(lines) if line.startswith("T:"))
    head = lines[k].rsplit(":", 1)[0]
    if bad == "sum":
        lines.insert(k + 40, f"{head}: 0.001")  # that row no longer sums to 1
    elif bad == "negative":
        lines.insert(k + 40, f"{head}: -0.25")
    elif bad == "inf":
        lines.insert(k + 40, f"{head}: 1e999")
    # (unset: no entry of the file sets row (4, 9))
    new = check("\n".join(lines), sparse=True)
    assert not isinstance(new, str)
    err = model_outcome(new)
    assert isinstance(err, str) and ("this line set it last" in err) == (bad != "unset")


def test_a_row_within_the_margin_of_the_tolerance_is_checked_dense() -> None:
    """A row summing to 1 + tolerance, to the last bits: the dense check decides."""
    text = scalar_file(np.random.default_rng(9), duplicates=0)
    lines = text.split("\n")
    k = next(k for k, line in enumerate(lines) if line.startswith("T:"))
    head, value = lines[k].rsplit(":", 1)
    for extra in (1e-5, 1e-5 + 1e-12, 1e-5 - 1e-12):
        edited = list(lines)
        edited[k] = f"{head}: {float(value) + extra!r}"
        sp = parse_dpomdp("\n".join(edited)).T_sparse
        assert sp is not None and not dpomdp_sparse_t_valid(sp)
        check("\n".join(edited), sparse=True)


def dpomdp_sparse_t_valid(sp: SparseTransitions) -> bool:
    from rhodec_mav.domains.dpomdp_format import transitions_valid

    return transitions_valid(sp)


def test_small_models_and_dense_ish_T_are_read_dense(monkeypatch: pytest.MonkeyPatch) -> None:
    small = scalar_file(np.random.default_rng(11), n_states=20)  # 3 600 cells < 2^15
    check(small, sparse=False)
    monkeypatch.setattr(dpomdp_sparse_t, "MIN_ENTRIES", 0)
    check(small, sparse=True)
    monkeypatch.setattr(dpomdp_sparse_t, "MAX_SHARE", 0.01)  # more entries: dense from there
    check(small, sparse=False)


def test_mapped_file_read_sparse_and_the_cli_never_densifies(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    small_sparse(monkeypatch)
    text = scalar_file(np.random.default_rng(13), reward="next", n_states=32)
    path = tmp_path / "sparse.dpomdp"
    path.write_text(text)
    monkeypatch.setattr(dpomdp_runs, "MAP_BYTES", 0)
    data = read_dpomdp_text(path, ascii_bytes=True, mapped=True)
    assert not isinstance(data, (str, bytes))  # an mmap
    parsed = parse_dpomdp(data, source=path.name)
    data.close()  # (nothing of the parse refers to the mapping)
    assert_same(parsed, parse_dpomdp_baseline(text, source=path.name), model=True)

    def refuse(self: SparseTransitions) -> np.ndarray:
        raise AssertionError("dense T built")

    monkeypatch.setattr(SparseTransitions, "dense", refuse)
    from rhodec_mav.cli.plan import read_dpomdp_file

    model = read_dpomdp_file(path)  # as `rhodec-gcs solve FILE`
    assert model.T_sparse is not None and "T" not in model.__dict__
    with pytest.raises(AssertionError, match="dense T built"):
        _ = parse_dpomdp(text).T


def test_errors_in_a_sparse_file_are_the_dense_readers() -> None:
    text = scalar_file(np.random.default_rng(17), duplicates=0)
    lines = text.split("\n")
    k = next(k for k, line in enumerate(lines) if line.startswith("T:"))
    for bad in (lines[k].rsplit(":", 1)[0] + ": x1", lines[k].replace("x", "y", 1),
                "T: 99 : x0 : x1 : 0.5"):
        edited = "\n".join(lines[:k + 5] + [bad] + lines[k + 5:])
        assert_same(outcome(parse_dpomdp, edited, True),
                    outcome(parse_dpomdp_baseline, edited, True), model=True)
        lenient = outcome(parse_dpomdp, edited, False)
        assert_same(lenient, outcome(parse_dpomdp_baseline, edited, False), model=True)
    assert isinstance(outcome(parse_dpomdp, edited, True), str)
    with pytest.raises(DPOMDPError):
        parse_dpomdp(edited)

"""The bulk ``.dpomdp`` reader equals the pre-#18 one (benchmarks/dpomdp_baseline.py) on
random files: same tensors, lines, warnings and outcome blocks, or the same error message.

The generator mixes every entry form (single-line scalars with names, indices and ``*``,
rows, matrices, ``uniform`` / ``identity``), formatting variants (blanks, tabs, comments,
blank lines, CRLF) and corruptions (bad numbers, out-of-range indices, missing values,
a scalar entry inside a matrix or before the header ends, truncated data).
"""

from __future__ import annotations

import random
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from dpomdp_baseline import parse_dpomdp_baseline  # noqa: E402

from rhodec_mav import model as model_module  # noqa: E402
from rhodec_mav.domains import (  # noqa: E402
    dpomdp_fastscan,
    dpomdp_kernels,
    dpomdp_scan,
    dpomdp_sparse_t,
)
from rhodec_mav.domains.dpomdp import DPOMDPError, dumps_dpomdp, parse_dpomdp  # noqa: E402
from rhodec_mav.domains.dpomdp_fastscan import TemplateScan, open_scan  # noqa: E402
from rhodec_mav.domains.dpomdp_numbers import CompiledNumberLines, NumberLines  # noqa: E402
from rhodec_mav.domains.dpomdp_scan import TextScan, factorize  # noqa: E402
from rhodec_mav.domains.fire_fighting import fire_fighting, reward_by_next_state  # noqa: E402

NUMBERS = ["0", "1", "0.5", "5.", ".25", "1e-1", "+0.3", "-2", "0.125", "3E0", "1.5e+1"]
BAD_NUMBERS = ["x", "1.2.3", "e5", "1e", "--1", "nan", "1_0", "0x1"]


def _pick(rng: random.Random, names: list[str], star: bool = True) -> str:
    r = rng.random()
    if star and r < 0.15:
        return "*"
    k = rng.randrange(len(names))
    return str(k) if r < 0.45 else names[k]


def _joint(rng: random.Random, per_agent: list[list[str]]) -> str:
    r = rng.random()
    if r < 0.1:
        return "*"
    if r < 0.25:
        return str(rng.randrange(int(np.prod([len(x) for x in per_agent]))))
    return " ".join(_pick(rng, names) for names in per_agent)


def _vector(rng: random.Random, n: int) -> str:
    return " ".join(rng.choice(NUMBERS) for _ in range(n))


def random_text(seed: int) -> str:
    """A random ``.dpomdp`` text (valid or slightly corrupted)."""
    rng = random.Random(seed)
    n_agents = rng.randint(1, 3)
    S = rng.randint(1, 5)
    states = [f"s{k}x" for k in range(S)]
    acts = [[f"a{i}{k}" for k in range(rng.randint(1, 3))] for i in range(n_agents)]
    obs = [[f"o{i}{k}" for k in range(rng.randint(1, 3))] for i in range(n_agents)]
    Z = int(np.prod([len(o) for o in obs]))
    use_counts = rng.random() < 0.3
    lines = [
        "# random file",
        f"agents: {n_agents}",
        f"discount: {rng.choice(['1', '0.9', '1.0'])}",
        f"values: {rng.choice(['reward', 'cost'])}",
        f"states: {S if use_counts else ' '.join(states)}",
    ]
    if use_counts:
        states = [f"s{k}" for k in range(S)]
        acts = [[f"a{k}" for k in range(len(a))] for a in acts]
        obs = [[f"z{k}" for k in range(len(o))] for o in obs]
    lines += ["start:", rng.choice(["uniform", _vector(rng, S)])]
    lines += ["actions:"] + [str(len(a)) if use_counts else " ".join(a) for a in acts]
    lines += ["observations:"] + [str(len(o)) if use_counts else " ".join(o) for o in obs]
    for _ in range(rng.randint(0, 40)):
        key = rng.choice("TTOORRR")
        a = _joint(rng, acts)
        form = rng.random()
        if key == "T":
            if form < 0.6:
                lines.append(f"T: {a} : {_pick(rng, states)} : {_pick(rng, states)} : "
                             f"{rng.choice(NUMBERS)}")
            elif form < 0.8:
                lines += [f"T: {a} : {_pick(rng, states)} :", _vector(rng, S)]
            else:
                lines += [f"T: {a} :"] + (
                    [rng.choice(["uniform", "identity"])] if rng.random() < 0.4
                    else [_vector(rng, S) for _ in range(S)])
        elif key == "O":
            z = _joint(rng, obs)
            if form < 0.6:
                lines.append(f"O: {a} : {_pick(rng, states)} : {z} : {rng.choice(NUMBERS)}")
            elif form < 0.8:
                lines += [f"O: {a} : {_pick(rng, states)} :", _vector(rng, Z)]
            else:
                lines += [f"O: {a} :"] + (["uniform"] if rng.random() < 0.4
                                          else [_vector(rng, Z) for _ in range(S)])
        else:
            s = _pick(rng, states)
            if form < 0.7:
                lines.append(f"R: {a} : {s} : {_pick(rng, states)} : {_joint(rng, obs)} : "
                             f"{rng.choice(NUMBERS)}")
            elif form < 0.85:
                lines += [f"R: {a} : {s} : {_pick(rng, states)} :", _vector(rng, Z)]
            else:
                lines += [f"R: {a} : {s} :"] + [_vector(rng, Z) for _ in range(S)]
    body = len(lines) - rng.randint(0, 3)
    for _ in range(rng.randint(0, 4)):  # formatting variants
        k = rng.randrange(len(lines))
        variant = rng.random()
        if variant < 0.25:
            lines[k] = "  " + lines[k]
        elif variant < 0.5:
            lines[k] = lines[k] + "   # note"
        elif variant < 0.65:
            lines[k] = lines[k].replace(" : ", "\t:\t", 1)
        elif variant < 0.8:
            lines.insert(k, "")
        else:
            lines[k] = lines[k].replace("R:", "R :").replace("T:", "T :")
    if rng.random() < 0.35:  # a corruption
        k = rng.randrange(len(lines))
        c = rng.random()
        scalar = f"T: * : {states[0]} : {states[-1]} : 0.5"
        if c < 0.2 and lines[k].split(":")[-1].strip():
            head = lines[k].rsplit(":", 1)[0]
            lines[k] = f"{head}: {rng.choice(BAD_NUMBERS)}"
        elif c < 0.35:
            lines[k] = lines[k].replace(" 0 ", " 7 ").replace(": 1 :", ": 9 :")
        elif c < 0.5:
            lines.insert(min(k, body), scalar)  # possibly inside a data block or the header
        elif c < 0.6:
            lines.insert(rng.randint(1, 12), scalar)
        elif c < 0.75:
            lines[k] = lines[k].rsplit(":", 1)[0] + ":" if ":" in lines[k] else lines[k]
        elif c < 0.85:
            del lines[k]
        else:
            lines[k] = lines[k] + " 0.5"
    newline = "\r\n" if rng.random() < 0.1 else "\n"
    return newline.join(lines) + (newline if rng.random() < 0.8 else "")


def outcome(fn, text: str, strict: bool):  # noqa: ANN001, ANN201
    try:
        return fn(text, strict=strict)
    except DPOMDPError as exc:
        return str(exc)


def model_outcome(parsed):  # noqa: ANN001, ANN201
    """(T dense, O, R, whether T is stored sparse) of ``parsed.to_model()``, or its error."""
    try:
        m = parsed.to_model(factor=False)
    except DPOMDPError as exc:
        return str(exc)
    return (m.T.tobytes(), m.O.tobytes(), m.R, m.T_sparse is not None,
            None if m.T_sparse is None else (m.T_sparse.indptr.tobytes(),
                                             m.T_sparse.indices.tobytes()))


def assert_same(new, old, model: bool = False) -> None:  # noqa: ANN001
    """The same parse (or error) and, with ``model``, the same model (or error)."""
    assert type(new) is type(old), (new, old)
    if isinstance(new, str):
        assert new == old
        return
    if model:
        got, want = model_outcome(new), model_outcome(old)
        assert type(got) is type(want), (got, want)
        if isinstance(got, str):
            assert got == want
        else:
            assert got[:2] == want[:2] and got[3:] == want[3:]
            np.testing.assert_allclose(got[2], want[2], rtol=1e-12, atol=1e-12)
    for name in ("T", "O", "b0", "T_lines", "O_lines"):
        assert getattr(new, name).tobytes() == getattr(old, name).tobytes(), name
    np.testing.assert_allclose(new.R, old.R, rtol=1e-12, atol=1e-12)
    assert new.warnings == old.warnings
    assert (new.discount, new.values, new.state_names, new.action_names,
            new.observation_names, new.last_line, new.start_line) == (
        old.discount, old.values, old.state_names, old.action_names,
        old.observation_names, old.last_line, old.start_line)
    assert sorted(new.reward_outcome) == sorted(old.reward_outcome)
    for key in new.reward_outcome:
        np.testing.assert_allclose(new.reward_outcome[key], old.reward_outcome[key], atol=1e-12)


@pytest.mark.parametrize("seed", range(240))
def test_random_files_read_like_the_old_reader(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    text = random_text(seed)
    strict = seed % 3 != 0
    # every text read in bulk: by line templates (seed % 4 < 2) or by the full scan
    monkeypatch.setattr(dpomdp_fastscan, "MIN_CHARS", 0)
    if seed % 4 >= 2:
        monkeypatch.setattr(dpomdp_fastscan, "MAX_LEFT", -1)
    if seed % 2:  # lines of numbers converted in bulk however few they are
        monkeypatch.setattr(dpomdp_scan, "_NUMERIC_BYTES", 0)
        monkeypatch.setattr(dpomdp_fastscan, "NUMBER_BYTES", 0)
    if seed % 5 == 0:  # every template coded on its own (as the big ones), not jointly
        monkeypatch.setattr(dpomdp_fastscan, "JOINT_MAX", 0)
    if (seed // 2) % 2:  # lines of numbers by the numpy path, not the compiled helper
        monkeypatch.setattr(dpomdp_kernels, "KERNELS", None)
    if seed % 3 != 2:  # T kept sparse while every T entry sets one cell (dpomdp_sparse_t)
        monkeypatch.setattr(dpomdp_sparse_t, "MIN_ENTRIES", 0)
    if seed % 6 < 3:  # and the model stores it sparse when smaller
        monkeypatch.setattr(model_module, "SPARSE_T_MIN_ENTRIES", 0)
    assert_same(outcome(parse_dpomdp, text, strict), outcome(parse_dpomdp_baseline, text, strict),
                model=True)


def _madp_layout(seed: int, form: str) -> str:
    """A random model in MADP's layout (``sparse``: one line per entry, rewards per
    (a, s, s')) or as matrices, with formatting noise: blanks, a comment, a tab."""
    from rhodec_mav.model import RhoDecPOMDP

    rng = np.random.default_rng(seed)
    S, n_a, n_z = int(rng.integers(2, 12)), (2, 3), (2, 2)
    A, Z = 6, 4

    def dist(shape: tuple[int, ...]) -> np.ndarray:
        P = rng.integers(0, 3, shape).astype(float)
        P[..., 0] += 1
        return (P / P.sum(axis=-1, keepdims=True)).round(int(rng.integers(1, 18)))

    T, O = dist((A, S, S)), dist((A, S, Z))
    T /= T.sum(axis=-1, keepdims=True)
    O /= O.sum(axis=-1, keepdims=True)
    model = RhoDecPOMDP(T=T, O=O, R=rng.normal(size=(S, A)).round(3), b0=np.full(S, 1.0 / S),
                        n_actions=n_a, n_observations=n_z, name="madp")
    r_next = rng.choice([0.0, -1.0, 2.5, -0.125], (A, S, S)) if rng.random() < 0.7 else None
    text = dumps_dpomdp(model, form=form, reward_next=r_next if form == "sparse" else None)
    lines = text.split("\n")
    for _ in range(int(rng.integers(0, 4))):
        k = int(rng.integers(14, len(lines) - 1))
        lines[k] = rng.choice([lines[k] + "  ", lines[k].replace(" : ", "  :  ", 1),
                               lines[k] + " # c", lines[k].replace(" ", "\t", 1), ""])
    return "\n".join(lines)


@pytest.mark.parametrize("seed", range(24))
def test_madp_layout_files_read_like_the_old_reader(seed: int,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    text = _madp_layout(seed, "sparse" if seed % 2 else "matrix")
    monkeypatch.setattr(dpomdp_fastscan, "MIN_CHARS", 0)
    monkeypatch.setattr(dpomdp_fastscan, "NUMBER_BYTES", 0)
    if seed % 3 == 0:  # every template coded on its own (as the big ones), not jointly
        monkeypatch.setattr(dpomdp_fastscan, "JOINT_MAX", 0)
    if seed % 4 < 2:  # lines of numbers by the numpy path, not the compiled helper
        monkeypatch.setattr(dpomdp_kernels, "KERNELS", None)
    monkeypatch.setattr(dpomdp_sparse_t, "MIN_ENTRIES", 0 if seed % 4 else 1 << 15)
    monkeypatch.setattr(dpomdp_sparse_t, "MAX_SHARE", 1.0)  # (these T are dense-ish)
    monkeypatch.setattr(model_module, "SPARSE_T_MIN_ENTRIES", 0 if seed % 8 < 4 else 1 << 15)
    assert isinstance(open_scan(text), TemplateScan)
    new = outcome(parse_dpomdp, text, True)
    assert_same(new, outcome(parse_dpomdp_baseline, text, True), model=True)
    if seed % 4 and not isinstance(new, str):  # (the sparse layout: T read as CSR)
        assert (new.T_sparse is not None) == (seed % 2 == 1)


def test_the_generator_reaches_both_paths() -> None:
    kinds = {type(outcome(parse_dpomdp, random_text(s), True)).__name__ for s in range(60)}
    assert kinds == {"str", "ParsedDPOMDP"}
    scans = [TextScan(random_text(s)) for s in range(60)]
    assert sum(len(sc.cand) for sc in scans if sc.ok) > 100  # most scalars go in bulk


@pytest.mark.parametrize("form", ["matrix", "sparse"])
def test_fire_fighting_files_read_like_the_old_reader(form: str) -> None:
    model = fire_fighting(2, 3, 3) if form == "sparse" else fire_fighting(2, 4, 3)
    text = dumps_dpomdp(model, form=form, reward_next=reward_by_next_state(model))
    assert_same(parse_dpomdp(text), parse_dpomdp_baseline(text))
    scan = TextScan(text)
    assert scan.ok and (len(scan.cand) > 8000 if form == "sparse" else scan._num_off is not None)
    fast = open_scan(text)  # the line templates cover the whole file; rows go in bulk
    assert isinstance(fast, TemplateScan)
    assert sum(text != "#" for _, text in fast.lines) < (20 if form == "sparse" else 60)
    assert form == "sparse" or fast._numbers.ok


def test_factorize_is_exact() -> None:
    rng = np.random.default_rng(3)
    for n_distinct in (1, 5, 300, 70_000):
        u = rng.integers(0, 2**63, n_distinct, dtype=np.int64).astype(np.uint64)
        key = u[rng.integers(0, n_distinct, 100_000)]
        codes, rep = factorize(key)
        assert np.array_equal(key[rep][codes], key)
        assert len(rep) == len(np.unique(key))


def test_long_fields_and_values_stay_exact() -> None:
    names = " ".join(f"state_with_a_rather_long_name_{k}" for k in range(3))
    text = (f"agents: 1\ndiscount: 1\nvalues: reward\nstates: {names}\nstart: uniform\n"
            "actions:\n2\nobservations:\n1\n")
    text += "".join(
        f"T: {a} : state_with_a_rather_long_name_{s} : state_with_a_rather_long_name_{t} : "
        f"0.{s}{t}{a}0000000000000000000000000000001\n"
        for a in range(2) for s in range(3) for t in range(3))
    assert_same(parse_dpomdp(text), parse_dpomdp_baseline(text))


def test_word_codes_are_exact() -> None:
    """The hashed codes of the line templates: exact, however the keys come (runs, a few
    distinct keys missing from the sample, more than the hash table takes)."""
    from rhodec_mav.domains.dpomdp_fastscan import word_codes

    rng = np.random.default_rng(5)
    for n_distinct, runs in ((1, False), (7, True), (300, False), (3000, False), (50, True)):
        u = rng.integers(1, 2**63, n_distinct, dtype=np.int64).astype(np.uint64)
        key = u[rng.integers(0, n_distinct, 50_000)]
        if runs:
            key = np.sort(key)
        key[rng.integers(0, len(key), 3)] = np.uint64(12345)  # rare keys the sample misses
        codes, rep = word_codes(key)
        assert np.array_equal(key[rep][codes], key)
        assert len(rep) == len(np.unique(key))


def _row_layout(seed: int) -> str:
    """A random model written in the row layout — ``T: a : s :`` / ``O: a : s' :`` each
    followed by a row of |S| / |Z| numbers — with, here and there, a wildcard ``*`` in an
    entry, a ``uniform`` / ``identity`` matrix entry, a scalar entry, a comment or blank line
    between an entry and its row, a row one number short, and blanks / tabs."""
    rng = random.Random(seed)
    S, n_a, n_z = rng.randint(2, 9), (2, rng.randint(1, 3)), (2, 2)
    states = [f"s{k:02d}" for k in range(S)] if seed % 3 else [str(k) for k in range(S)]
    acts = [[f"a{i}{k}" for k in range(n)] for i, n in enumerate(n_a)]
    obs = [[f"o{i}{k}" for k in range(n)] for i, n in enumerate(n_z)]
    Z = 4
    header = " ".join(states) if seed % 3 else str(S)  # (a count: states by index)
    lines = ["agents: 2", "discount: 0.95", "values: reward", f"states: {header}",
             "start:", "uniform", "actions:", *(" ".join(a) for a in acts), "observations:",
             *(" ".join(o) for o in obs)]
    joint = [f"{x} {y}" for x in acts[0] for y in acts[1]]
    for key, n in (("T", S), ("O", Z)):
        for ja in joint:
            if rng.random() < 0.1:
                lines += [f"{key}: {ja} :", "uniform" if key == "O" or rng.random() < 0.5
                          else "identity"]
            for s in states:
                c = rng.random()
                a_txt = "*" if c < 0.03 else ja
                s_txt = "*" if 0.03 <= c < 0.06 else s
                lines.append(f"{key}: {a_txt} : {s_txt} :")
                if 0.06 <= c < 0.08:
                    lines.append(rng.choice(["# a comment", ""]))
                width = n - 1 if 0.08 <= c < 0.09 else n
                lines.append(" ".join(rng.choice(NUMBERS) for _ in range(width)))
                if 0.09 <= c < 0.12:
                    end = rng.choice(states if key == "T" else ["0", "1"])
                    lines.append(f"{key}: {ja} : {s} : {end} : 0.5")
    lines += [f"R: {ja} : {s} : * : * : {rng.choice(NUMBERS)}" for ja in joint for s in states]
    for _ in range(rng.randint(0, 3)):
        k = rng.randrange(12, len(lines))
        lines[k] = rng.choice([lines[k] + "  ", lines[k].replace(" : ", "\t:\t", 1)])
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("seed", range(24))
def test_row_layout_files_read_like_the_old_reader(seed: int,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Row-form entries are read by the line templates (each as |S| / |Z| scalar entries),
    entry by entry as the old reader, wildcards, ``uniform`` / ``identity`` and the
    corrupted rows included."""
    text = _row_layout(seed)
    monkeypatch.setattr(dpomdp_fastscan, "MIN_CHARS", 0)
    monkeypatch.setattr(dpomdp_fastscan, "NUMBER_BYTES", 0)
    if seed % 2:  # lines of numbers by the numpy path, not the compiled helper
        monkeypatch.setattr(dpomdp_kernels, "KERNELS", None)
    taken: list[int] = []
    original = TemplateScan._row_entries

    def spy(self, group, *args):  # noqa: ANN001, ANN002, ANN202
        got = original(self, group, *args)
        taken.append(0 if got is None else len(got[2]))
        return got

    monkeypatch.setattr(TemplateScan, "_row_entries", spy)
    assert isinstance(open_scan(text), TemplateScan)
    new = outcome(parse_dpomdp, text, True)
    assert_same(new, outcome(parse_dpomdp_baseline, text, True))
    if not isinstance(new, str):
        assert sum(taken) > 0  # the fast path was taken


def one_width_file(rng: np.random.Generator, name: str) -> str:
    """A random 8-state model in MADP's sparse layout whose ``R: a : s : s' : * : r`` lines
    all have one length (fixed-width names, rewards of 4 characters)."""
    from rhodec_mav.model import RhoDecPOMDP

    S, A, Z = 8, 6, 4
    T = rng.integers(0, 3, (A, S, S)).astype(float) + np.eye(S)
    O = rng.integers(0, 3, (A, S, Z)).astype(float) + 1.0
    model = RhoDecPOMDP(T=T / T.sum(-1, keepdims=True), O=O / O.sum(-1, keepdims=True),
                        R=np.zeros((S, A)), b0=np.full(S, 1.0 / S), n_actions=(2, 3),
                        n_observations=(2, 2), name=name)
    r_next = rng.choice([-1.5, -2.5, -0.5, -3.5], (A, S, S))
    return dumps_dpomdp(model, form="sparse", reward_next=r_next)


@pytest.mark.parametrize("seed", range(4))
def test_lines_of_one_length_read_as_strided_words(seed: int,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """MADP's ``R: a : s : s' : * : r`` lines all of one length (fixed-width names and
    values, to the end of the file): their words are strided views of the text, the last
    ones past the text's end read as blanks — the same as the old reader."""
    from rhodec_mav import domains

    text = one_width_file(np.random.default_rng(seed), "strided")
    if seed % 2:
        text = text.rstrip("\n")  # the last line without its newline
    monkeypatch.setattr(dpomdp_fastscan, "MIN_CHARS", 0)
    steps: list[int] = []
    original = domains.dpomdp_fastscan._step
    monkeypatch.setattr(dpomdp_fastscan, "_step", lambda st: steps.append(original(st))
                        or steps[-1])
    uniform = domains.dpomdp_fastscan.uniform_length  # (lines of one length: one step)
    monkeypatch.setattr(dpomdp_fastscan, "uniform_length",
                        lambda *args: steps.append(uniform(*args)) or steps[-1])
    monkeypatch.setattr(dpomdp_fastscan, "CHUNK", 100 if seed < 2 else 1 << 14)
    monkeypatch.setattr(dpomdp_fastscan, "UNIFORM_MIN", 0)  # (not split: dpomdp_split)
    assert isinstance(open_scan(text), TemplateScan)
    assert_same(outcome(parse_dpomdp, text, True), outcome(parse_dpomdp_baseline, text, True))
    assert max(steps) > 0  # the R lines were read as strided views


def _repeated_rows_file(layout: str) -> str:
    """fireFighting_2_3_3 (27 states) in the matrix or the row layout: its matrix rows
    repeat, so the lines of numbers are converted per distinct text."""
    from dpomdp_read import row_layout  # (benchmarks/ is on the path)

    model = fire_fighting(2, 3, 3)
    text = dumps_dpomdp(model)
    return row_layout(text, len(model.T[0])) if layout == "rows" else text


@pytest.mark.parametrize("kernels", [False, True])
@pytest.mark.parametrize("layout", ["matrix", "rows"])
def test_repeated_rows_read_once_like_the_old_reader(layout: str, kernels: bool,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Lines of numbers converted once per distinct text (numpy: dpomdp_lines.DistinctLines;
    compiled: a repeated row copied in number_lines): the same model as the old reader;
    corrupted copies of a repeated row (one number short, a token that is no number, a
    comment after it) give the old reader's result or error."""
    from rhodec_mav.domains.dpomdp_lines import DistinctLines

    monkeypatch.setattr(dpomdp_fastscan, "MIN_CHARS", 0)
    monkeypatch.setattr(dpomdp_fastscan, "NUMBER_BYTES", 0)
    if kernels:
        if dpomdp_kernels.KERNELS is None:
            pytest.skip("the compiled kernels were not built (no C compiler at install)")
    else:
        monkeypatch.setattr(dpomdp_kernels, "KERNELS", None)
    text = _repeated_rows_file(layout)
    fast = open_scan(text)
    assert isinstance(fast, TemplateScan) and fast._numbers.ok
    if kernels:
        assert isinstance(fast._numbers, CompiledNumberLines)
    else:
        assert isinstance(fast._numbers, DistinctLines)
        assert isinstance(fast._numbers.inner, NumberLines)
        assert len(set(fast._numbers.code.tolist())) < 400
    assert_same(parse_dpomdp(text), parse_dpomdp_baseline(text))
    lines = text.split("\n")
    rows = [i for i, line in enumerate(lines) if line[:1].isdigit()]
    row = max(set(lines[i] for i in rows), key=lambda r: sum(lines[i] == r for i in rows))
    at = [i for i in rows if lines[i] == row]
    for bad in (row.rsplit(" ", 1)[0], "1.0e " + row.split(" ", 1)[1], row + " # note",
                row.replace(" ", "\t", 3)):
        edited = list(lines)
        edited[at[len(at) // 2]] = bad
        edited = "\n".join(edited)
        assert_same(outcome(parse_dpomdp, edited, True),
                    outcome(parse_dpomdp_baseline, edited, True))


def test_text_keys_are_exact() -> None:
    """Keys of byte ranges of 9-32 bytes (whole overlapping words) and of mixed lengths
    (masked words): equal codes exactly for equal bytes."""
    from rhodec_mav.domains.dpomdp_keys import _hashed_codes, _Words, text_keys

    rng = np.random.default_rng(11)
    pieces = [bytes(rng.integers(48, 58, rng.integers(1, 33)).astype(np.uint8))
              for _ in range(300)]
    for low in (9, 1):
        chosen = [p for p in pieces if len(p) >= low]
        picks = rng.integers(0, len(chosen), 3000)
        data = b" ".join(chosen[k] for k in picks)
        lens = np.array([len(chosen[k]) for k in picks])
        st = np.concatenate(([0], np.cumsum(lens + 1)[:-1]))
        codes, rep = text_keys(_Words(data), st, lens)
        texts = [data[a : a + b] for a, b in zip(st.tolist(), lens.tolist(), strict=True)]
        assert [texts[r] for r in rep[codes]] == texts
        assert len(rep) == len(set(texts))
    for n, k in ((3000, 40), (20_000, 5000), (50_000, 300)):  # np.unique, sort, tables
        u = rng.integers(1, 2**63, k, dtype=np.int64).astype(np.uint64)
        key = u[rng.integers(0, k, n)]
        key[rng.integers(0, n, 200)] = rng.integers(1, 2**63, 200).astype(np.uint64)
        codes, rep = _hashed_codes(key)
        assert np.array_equal(key[rep][codes], key) and len(rep) == len(np.unique(key))


@pytest.mark.parametrize("split", [False, True])
@pytest.mark.parametrize("joint_max", [None, 0])
def test_many_shapes_share_the_gathered_words(joint_max: int | None, split: bool,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """Lines of many shapes (state names of 1-2 digits, extra blanks, a comment, a field
    wider than a template takes) read by several templates, which share each line's
    gathered words (``TemplateScan._match``), equal the old reader; so with every template
    coded on its own (JOINT_MAX 0: words read a chunk at a time). With the lines split at
    their colons first (``split``, :mod:`.dpomdp_split`): one group of nearly all lines,
    the templates for the rest (the comment, the wide fields)."""
    from tests.conftest import three_successor_model

    rng = np.random.default_rng(7)
    model = three_successor_model(rng, 60, 3, "shapes")
    lines = dumps_dpomdp(model, form="sparse").split("\n")
    body = [k for k, line in enumerate(lines) if line[:2] in ("T:", "O:")]
    for k in rng.choice(body, 8, replace=False).tolist():
        lines[k] = rng.choice([lines[k].replace(" : ", "  :  ", 1), lines[k] + " # c",
                               lines[k].replace(" : ", " :\t", 1), lines[k] + "   "])
    # fields wider than a template takes (a joint index with 40 digits): no template (before
    # the lines the templates of single lines then take)
    lines[body[0]:body[0]] = [f"T: {'0' * 39}{k} : s{k} : s{2 * k} : 0.25" for k in (1, 4, 8)]
    text = "\n".join(lines)
    monkeypatch.setattr(dpomdp_fastscan, "MIN_CHARS", 0)
    if joint_max is not None:
        monkeypatch.setattr(dpomdp_fastscan, "JOINT_MAX", joint_max)
    monkeypatch.setattr(dpomdp_fastscan, "SPLIT", split)
    scan = open_scan(text)
    assert isinstance(scan, TemplateScan)
    if split and dpomdp_kernels.KERNELS is not None:
        n_t = sum(line[:2] == "T:" for line in lines)
        assert len(scan.groups["T"][0][0]) >= n_t - 8
    else:
        assert len(scan.groups["T"]) >= 4
    assert_same(parse_dpomdp(text), parse_dpomdp_baseline(text))


def test_sampled_shapes_equal_one_template_per_line() -> None:
    """:func:`_frequent_shapes` computes a sampled line's template once per text of the
    line up to 4 bytes past its last ':' with digits as 0; the same shapes, in the same
    order, as a template per sampled line."""
    from rhodec_mav.domains.dpomdp_fastscan import SAMPLE, _frequent_shapes, _template

    rng = random.Random(5)
    digits = "0123456789"
    for case in range(40):
        lines = []
        for _ in range(1100):
            a = " ".join(rng.choice(["0", "12"] if case % 2 else ["a1", "*", "007"])
                         for _ in range(2))
            pad = rng.choice(["", " "] if case % 2 else ["  ", "\t", "     "])
            value = rng.choice(["0.5", " 1", "\t1", ":", "# c", "", "  1.25", "     2",
                                "   3", "    4", "x" * 40])
            if case % 4 == 0:  # one prefix but for a blank or a tab: many lines alike
                lines.append(f"T: 0 :{rng.choice([' ', chr(9)])}1 : 2 :{value}")
                continue
            lines.append(f"T:{pad}{a} :{pad}{rng.choice(digits) * rng.randint(1, 2)} : "
                         f"{''.join(rng.choices(digits, k=rng.choice([1, 2, 33])))}{pad}:"
                         f"{value}")
        data = "\n".join(lines).encode()
        ends = np.flatnonzero(np.frombuffer(data + b"\n", dtype=np.uint8) == 10)
        starts = np.concatenate(([0], ends[:-1] + 1))
        rows = np.arange(len(lines))
        for colons in (3, 4, 5):
            counts: dict[tuple, list] = {}
            for r in rows[:: len(rows) // SAMPLE].tolist():
                shape = _template(data[starts[r] : ends[r]], colons)
                if shape is not None:
                    key = (tuple(shape[0]), tuple(shape[1]), shape[2])
                    counts.setdefault(key, [0, shape])[0] += 1
            want = [shape for _, shape in sorted(counts.values(), key=lambda c: -c[0])]
            assert _frequent_shapes(data, starts, ends, rows, colons) == want, (case, colons)

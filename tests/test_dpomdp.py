"""Tests of the MADP .dpomdp reader / writer (rhodec_mav.domains.dpomdp)."""

from __future__ import annotations

import io
import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rhodec_mav.domains.dpomdp import (
    DPOMDPError,
    ParsedDPOMDP,
    dumps_dpomdp,
    parse_dpomdp,
    read_dpomdp,
    write_dpomdp,
)
from rhodec_mav.model import RhoDecPOMDP

PROBLEMS = Path(__file__).resolve().parents[1].parent / "shared" / "problems"
needs_problems = pytest.mark.skipif(
    not PROBLEMS.is_dir(),
    reason=f"benchmark folder {PROBLEMS} (shared/ beside the repo) is missing",
)

# name: (|S|, n_actions, n_observations, discount)
BENCHMARKS = {
    "dectiger": (2, (3, 3), (2, 2), 1.0),
    "broadcastChannel": (4, (2, 2), (2, 2), 1.0),
    "recycling": (4, (3, 3), (2, 2), 0.9),
    "GridSmall": (16, (5, 5), (2, 2), 0.9),
    "2generals": (2, (2, 2), (2, 2), 1.0),
    "prisoners": (1, (2, 2), (2, 2), 1.0),
}


def problem(name: str) -> Path:
    return PROBLEMS / f"{name}.dpomdp"


def same_bits(x: np.ndarray, y: np.ndarray) -> bool:
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    return x.shape == y.shape and x.tobytes() == y.tobytes()


def assert_same_model(m1: RhoDecPOMDP, m2: RhoDecPOMDP) -> None:
    for what in ("T", "O", "R", "b0"):
        assert same_bits(getattr(m1, what), getattr(m2, what)), what
    assert m1.discount == m2.discount
    assert m1.n_actions == m2.n_actions and m1.n_observations == m2.n_observations
    assert m1.state_names == m2.state_names
    assert m1.action_names == m2.action_names
    assert m1.observation_names == m2.observation_names


# ---- the benchmark files -------------------------------------------------------------------


@needs_problems
def test_every_file_in_the_problems_folder_parses() -> None:
    files = sorted(PROBLEMS.glob("*.dpomdp"))
    assert {f.stem for f in files} >= set(BENCHMARKS) | {"example"}
    for f in files:
        parsed = parse_dpomdp(f.read_text(), f.name, strict=f.stem != "example")
        assert isinstance(parsed, ParsedDPOMDP)
        assert parsed.T.shape[1] == parsed.n_states


@needs_problems
@pytest.mark.parametrize("name", sorted(BENCHMARKS))
def test_benchmark_builds_a_valid_model(name: str) -> None:
    S, n_actions, n_obs, discount = BENCHMARKS[name]
    model = read_dpomdp(problem(name))
    assert model.name == name
    assert model.n_states == S
    assert model.n_actions == n_actions and model.n_observations == n_obs
    assert model.discount == discount
    A, Z = math.prod(n_actions), math.prod(n_obs)
    assert model.T.shape == (A, S, S) and model.O.shape == (A, S, Z) and model.R.shape == (S, A)


SOURCES = ["generated", pytest.param("file", marks=needs_problems)]


def load(name: str, source: str) -> RhoDecPOMDP:
    """The MADP file's model, or the generated one (rhodec_mav.domains.benchmarks)."""
    from rhodec_mav.domains.benchmarks import benchmark_model

    return read_dpomdp(problem(name)) if source == "file" else benchmark_model(name)


@pytest.mark.parametrize("source", SOURCES)
def test_dectiger_entries(source: str) -> None:
    m = load("dectiger", source)
    assert m.state_names == ("tiger-left", "tiger-right")
    assert m.action_names == (("listen", "open-left", "open-right"),) * 2
    assert m.observation_names == (("hear-left", "hear-right"),) * 2
    np.testing.assert_array_equal(m.b0, [0.5, 0.5])  # start: uniform
    listen2 = m.joint_action([0, 0])
    np.testing.assert_array_equal(m.T[listen2], np.eye(2))  # T: listen listen : identity
    others = [a for a in range(9) if a != listen2]
    np.testing.assert_array_equal(m.T[others], 0.5)  # T: * : uniform
    hl_hl, hl_hr = m.joint_observation([0, 0]), m.joint_observation([0, 1])
    assert m.O[listen2, 0, hl_hl] == 0.7225
    # each agent hears the tiger correctly with probability 0.85, independently
    assert m.O[listen2, 0, hl_hl] + m.O[listen2, 0, hl_hr] == pytest.approx(0.85)
    assert m.O[listen2, 1].tolist() == [0.0225, 0.1275, 0.1275, 0.7225]
    np.testing.assert_array_equal(m.O[m.joint_action([1, 2])], 0.25)  # O: * : uniform
    left, right = 0, 1
    R = m.R
    np.testing.assert_array_equal(R[:, listen2], -2.0)
    assert R[left, m.joint_action([1, 1])] == -50.0
    assert R[right, m.joint_action([1, 1])] == 20.0  # written "+20"
    assert R[left, m.joint_action([2, 2])] == 20.0
    assert R[left, m.joint_action([1, 2])] == -100.0
    assert R[left, m.joint_action([1, 0])] == -101.0  # "R: open-left listen: tiger-left"
    assert R[right, m.joint_action([1, 0])] == 9.0  # "R: open-left listen: tiger-right"


@pytest.mark.parametrize("source", SOURCES)
def test_other_benchmark_entries(source: str) -> None:
    bc = load("broadcastChannel", source)
    np.testing.assert_array_equal(bc.b0, [0, 0, 0, 1])  # start: S11
    # "T: send send : * : S10 : 0.81" sets the column for every start state
    s10 = bc.state_names.index("S10")
    np.testing.assert_array_equal(bc.T[bc.joint_action([0, 0]), :, s10], 0.81)
    rec = load("recycling", source)
    np.testing.assert_array_equal(rec.b0, [1, 0, 0, 0])
    assert rec.T[rec.joint_action([1, 1]), 0].tolist() == [0.49, 0.21, 0.21, 0.09]
    assert rec.R[0, rec.joint_action([2, 2])] == 5.0 and rec.R[0, 0] == 0.0
    grid = load("GridSmall", source)
    assert grid.b0[6] == 1.0 and grid.b0.sum() == 1.0
    assert grid.T[grid.joint_action([0, 0]), 0, 0] == 0.64  # "T: up up : 0 : 0 : 0.64"
    # "R: * : * : s' : * : 1.0" for s' in {0, 5, 10, 15}: R(s, a) = P(meet | s, a)
    meet = grid.T[:, :, [0, 5, 10, 15]].sum(axis=-1).T
    np.testing.assert_allclose(grid.R, meet, rtol=0, atol=1e-15)
    assert grid.R[6].max() == pytest.approx(0.37)  # MADP's published h = 1 value
    pris = load("prisoners", source)
    assert pris.R[0].tolist() == [-1.0, -10.0, 0.0, -5.0]


@needs_problems
def test_gridsmall_parses_fast() -> None:
    text = problem("GridSmall").read_text()
    start = time.perf_counter()
    parse_dpomdp(text, "GridSmall.dpomdp")
    assert time.perf_counter() - start < 1.0


# ---- example.dpomdp: every construct ------------------------------------------------------


@needs_problems
def test_example_is_strict_about_out_of_range_indices() -> None:
    with pytest.raises(DPOMDPError) as info:
        parse_dpomdp(problem("example").read_text(), "example.dpomdp")
    assert info.value.line == 199  # "T: 1 2 :" — agent 1 has only 2 actions
    assert "action index 2 is out of range for agent 1" in str(info.value)


@needs_problems
def test_example_constructs() -> None:
    p = parse_dpomdp(problem("example").read_text(), "example.dpomdp", strict=False)
    # the five entries with an out-of-range index are skipped and reported
    assert [w.split(":")[1] for w in p.warnings] == ["199", "243", "262", "270", "273"]
    assert p.state_names == ("state-one", "s2")
    assert p.action_names == (("agent1-a1", "a12", "a13"), ("a0", "a1"))
    assert p.observation_names == (("z0", "z1"), ("hear-left", "hear-right"))
    assert p.n_actions == (3, 2) and p.n_observations == (2, 2)
    assert p.agent_names == ("agent0", "agent1") and p.values == "reward"
    np.testing.assert_array_equal(p.b0, [1.0, 0.0])  # start exclude: s2

    # T, by hand: "T: * : uniform", then "T: * * : * : * : 0.5" overrides everything
    # (incl. "T: a12 1 : s2 :"); then rows / identity / matrix on joint actions 0..3.
    T = np.full((6, 2, 2), 0.5)
    T[1, 0] = [0.123, 0.876]  # "T: 1 : 0 :" joint index 1 = (agent1-a1, 1)
    T[0, 0] = [0.11111, 0.88888]  # "T: 0 0 : 0 :"
    T[2] = np.eye(2)  # "T: 2 : identity"
    T[3] = [[0.2222, 0.2233], [0.2244, 0.2255]]  # "T: 3 :" overrides "T: 1 1 : 0 : …"
    np.testing.assert_array_equal(p.T, T)

    # O (jo = z_agent0 * 2 + z_agent1), by hand
    O = np.full((6, 2, 4), 0.25)  # noqa: E741 - "O: * * : uniform"
    O[0] = 0.9  # "O: 0 0 : * : * : 0.9"
    O[2, 1, [1, 3]] = 0.0225  # "O: 1 0 : 1 : * hear-right : 0.0225"
    O[4, 0, 1] = 0.1275  # "O: 2 0 : 0 : 0 hear-right : 0.1275"
    # "O: * 1 : uniform" resets joint actions 1, 3, 5; then "O: a12 1 : s2 :" row
    O[3, 1] = [0.1, 0.1, 0.1, 0.6]
    np.testing.assert_array_equal(p.O, O)

    # R: "R: * : s2 :" (matrix s' x jo) sets R(s2, a, ·, ·) for all a; the later
    # "R: ja : 1 : * : * : v" lines override it for joint actions 1..5, leaving joint
    # action 0 with an outcome-dependent reward, reduced by expectation.
    matrix = np.array([[4.3, 34.2, 253, 12], [5.3, 2352, 2.3, 1.2]])
    expected_r10 = 0.5 * 0.9 * (4.3 + 34.2 + 253 + 12) + 0.5 * 0.9 * (5.3 + 2352 + 2.3 + 1.2)
    R = np.zeros((2, 6))
    R[:, 2] = -2  # "R: a12 0 : * : * : * : -2"
    R[0, 0] = -50
    R[1, 1] = 20  # "+20"
    R[0, 2] = -100
    R[1, 3] = -10
    R[1, 4] = -101
    R[1, 5] = 9
    R[1, 2] = -2
    R[1, 0] = expected_r10
    np.testing.assert_allclose(p.R, R, rtol=1e-14, atol=0)
    assert expected_r10 == pytest.approx(1198.935)
    assert list(p.reward_outcome) == [(1, 0)]
    np.testing.assert_array_equal(p.reward_outcome[(1, 0)], matrix)

    # T rows of example.dpomdp are not distributions: to_model says where
    with pytest.raises(DPOMDPError) as info:
        p.to_model()
    assert info.value.line == 205 and "T[a=1, s=0, :] sums to 0.999," in str(info.value)


# ---- small hand-written files --------------------------------------------------------------

BASE = """\
agents: 2
discount: 0.95
values: reward
states: left right
start:
uniform
actions:
listen open
2
observations:
hl hr
hl hr
T: * :
identity
O: * :
uniform
R: listen * : * : * : * : -1
"""  # 17 lines


def test_base_file_and_to_model_options() -> None:
    p = parse_dpomdp(BASE, "base.dpomdp")
    m = p.to_model(alpha=0.5, discount=0.5, name="b")
    assert (m.alpha, m.discount, m.name) == (0.5, 0.5, "b")
    assert m.action_names == (("listen", "open"), ("a0", "a1"))
    np.testing.assert_array_equal(m.R, [[-1, -1, 0, 0], [-1, -1, 0, 0]])
    assert p.to_model().discount == 0.95 and p.to_model().name == "base"


def test_values_cost_negates_rewards() -> None:
    reward = parse_dpomdp(BASE).to_model()
    cost = parse_dpomdp(BASE.replace("values: reward", "values: cost")).to_model()
    np.testing.assert_array_equal(cost.R, -reward.R)
    assert cost.R[0, 0] == 1.0
    # and writing a cost model gives a reward file with the same R
    again = parse_dpomdp(dumps_dpomdp(cost)).to_model()
    assert "values: reward" in dumps_dpomdp(cost)
    assert same_bits(again.R, cost.R)


@pytest.mark.parametrize(
    ("start", "b0"),
    [
        ("start: right", [0, 1]),
        ("start: 0", [1, 0]),
        ("start: uniform", [0.5, 0.5]),
        ("start:\n0.25 0.75", [0.25, 0.75]),
        ("start: 0.25 0.75", [0.25, 0.75]),
        ("start include: 1 left", [0.5, 0.5]),
        ("start exclude: 0", [0, 1]),
    ],
)
def test_start_forms(start: str, b0: list[float]) -> None:
    text = BASE.replace("start:\nuniform", start)
    np.testing.assert_array_equal(parse_dpomdp(text).b0, b0)


def test_counts_names_agents_and_comments() -> None:
    text = (
        "# a comment\n\nagents: alpha beta\n  # indented comment\ndiscount: 1e-0\n"
        "values: reward\nstates: 3\nstart include: s0 2\nactions:\n1\nx y\n"
        "observations:\nonly\n2\nT: * :\nuniform\nO: * : * : * : 0.5 # inline comment\n"
        "R: 0 y : s1 : * : * : -2.5e1\n"
    )
    p = parse_dpomdp(text)
    assert p.agent_names == ("alpha", "beta")
    assert p.state_names == ("s0", "s1", "s2") and p.discount == 1.0
    np.testing.assert_array_equal(p.b0, [0.5, 0, 0.5])
    assert p.action_names == (("a0",), ("x", "y"))
    assert p.observation_names == (("only",), ("z0", "z1"))
    assert p.R[1, 1] == -25.0 and p.R.sum() == -25.0
    p.to_model()


def test_reward_outcome_forms_reduce_by_expectation() -> None:
    text = BASE + (
        "R: open 0 : left : right : * : 10\n"  # depends on s' only
        "R: open 1 : right : * :\n1 2 3 4\n"  # row over joint observations, all s'
        "R: open 1 : left : right :\n8 8 8 8\n"  # constant block once T is identity
        "R: open 1 : left : left : * hr : 4\n"
    )
    m = parse_dpomdp(text).to_model()
    # T is the identity for every joint action, O uniform (1/4)
    assert m.R[0, 2] == 0.0  # P(s'=right | left) = 0
    assert m.R[1, 2] == 0.0  # untouched
    assert m.R[1, 3] == pytest.approx((1 + 2 + 3 + 4) / 4)
    # block for (left, open 1): s'=left row [0, 4, 0, 4], s'=right row 8s
    assert m.R[0, 3] == pytest.approx((0 + 4 + 0 + 4) / 4)
    # a later plain "R: ... : * : * :" entry removes the outcome dependence
    plain = parse_dpomdp(text + "R: open 1 : * : * : * : 7\n")
    assert plain.R[:, 3].tolist() == [7.0, 7.0] and set(plain.reward_outcome) == {(0, 2)}


# ---- malformed input -----------------------------------------------------------------------

ERRORS = [
    # (edit: appended text, or (old, new) replacement), line, phrase
    (
        "R: lisen * : * : * : * : 1\n",
        18,
        "unknown action 'lisen' for agent 0 (expected one of: listen, open or an index 0..1)",
    ),
    ("O: * : * : hl hx : 0.5\n", 18, "unknown observation 'hx' for agent 1"),
    ("T: 0 : left :\n0.5 0.25 0.25\n", 19, "expected 2 numbers (one per end-state)"),
    ("T: * : left : right 0.5\n", 18, "missing ':' before the number '0.5'"),
    (
        ("discount: 0.95\nvalues: reward", "values: reward\ndiscount: 0.95"),
        2,
        "header entry 'values:' is out of order: expected 'discount:'",
    ),
    ("Q: * : 1\n", 18, "unknown keyword 'Q'"),
    (
        "T: * : middle : left : 1\n",
        18,
        "unknown start-state 'middle' (expected one of: left, right",
    ),
    ("O: 0 : 2 : * : 0.5\n", 18, "end-state index 2 is out of range (expected 0..1)"),
    ("T: 4 : * : * : 0\n", 18, "joint action index 4 is out of range (expected 0..3)"),
    ("R: * : * : * : * : abc\n", 18, "'abc' is not a number"),
    ("T: * : * : * : 1e\n", 18, "'1e' is not a number"),
    ("T: 1 :\n1 0\n", 18, "truncated after 1 of 2 rows"),
    ("O: * :\n0.25 0.25 0.25 0.25\n0.5 0.5\n", 20, "row 2 of the matrix"),
    ("T: 0 0 0 : * : * : 1\n", 18, "has 3 component(s) but there are 2 agents"),
    ("states: 3\n", 18, "'states:' may appear only once"),
    (("hl hr\nhl hr\n", "hl hr\n"), 12, "expected 2 lines after 'observations:'"),
    ("T: 0 : left :\n1 0\n0 1\n", 20, "unexpected numbers '0 1'"),
    (("values: reward", "values: gain"), 3, "expected 'values: reward' or 'values: cost'"),
    (("start:\nuniform", "start exclude: left 1"), 5, "excludes every state"),
    (("start:\nuniform", "start:\n0.5"), 6, "2 numbers (one per state)"),
    ("T: * : identity\n", 18, "'identity' goes on the next line"),
    (("agents: 2", "agents: 0"), 1, "must be at least 1"),
    (("states: left right", "states: left left"), 4, "duplicate name 'left'"),
    (("actions:\n", ""), 7, "expected 'actions: ...', found 'listen open'"),
    (("states: left right", "states: left 2x"), 4, "'2x' is not a valid name"),
    ("R: * :\n1 2 3 4\n1 2 3 4\n", 18, "'R:' needs at least 2"),
]


def _edit(edit: str | tuple[str, str]) -> str:
    if isinstance(edit, tuple):
        assert edit[0] in BASE
        return BASE.replace(edit[0], edit[1], 1)
    return BASE + edit


@pytest.mark.parametrize(("edit", "line", "phrase"), ERRORS)
def test_malformed_input_gives_a_located_error(
    edit: str | tuple[str, str], line: int, phrase: str
) -> None:
    with pytest.raises(DPOMDPError) as info:
        parse_dpomdp(_edit(edit), "bad.dpomdp")
    message = str(info.value)
    assert message.startswith(f"bad.dpomdp:{line}: "), message
    assert info.value.line == line
    assert phrase in message, message


def test_truncated_header_and_validation_errors_are_located() -> None:
    with pytest.raises(
        DPOMDPError, match=r"^x:13: unexpected end of file: 'T: \* :' needs a 2 x 2 matrix"
    ):
        parse_dpomdp(BASE.split("T:")[0] + "T: * :\n", "x")
    with pytest.raises(DPOMDPError, match=r"^x:2: unexpected end of file: expected 'values:'"):
        parse_dpomdp("agents: 2\ndiscount: 1\n", "x")
    bad_row = BASE + "T: 0 : left :\n0.5 0.6\n"
    with pytest.raises(DPOMDPError, match=r"^x:18: T\[a=0, s=0, :\] sums to 1.1"):
        parse_dpomdp(bad_row, "x").to_model()
    never_set = BASE.replace("O: * :\nuniform\n", "")
    with pytest.raises(DPOMDPError, match=r"^x:15: O\[a=0, s'=0, :\] sums to 0, .*no entry"):
        parse_dpomdp(never_set, "x").to_model()
    with pytest.raises(DPOMDPError, match=r"^x:2: discount must be in \(0, 1\]"):
        parse_dpomdp(BASE.replace("discount: 0.95", "discount: 0"), "x").to_model()


@settings(max_examples=150, derandomize=True, deadline=None)
@given(data=st.data())
def test_corrupted_files_never_raise_anything_but_dpomdp_error(data: st.DataObject) -> None:
    lines = (BASE + "O: listen 1 : right :\n0.1 0.2 0.3 0.4\n").splitlines()
    k = data.draw(st.integers(0, len(lines) - 1))
    how = data.draw(st.sampled_from(["drop", "dup", "truncate", "token"]))
    if how == "drop":
        del lines[k]
    elif how == "dup":
        lines.insert(k, lines[k])
    elif how == "truncate":
        lines[k] = lines[k][: data.draw(st.integers(0, max(0, len(lines[k]) - 1)))]
    else:
        tokens = lines[k].split(" ")
        j = data.draw(st.integers(0, len(tokens) - 1))
        tokens[j] = data.draw(st.sampled_from(["*", ":", "9", "-1", "x", "", "uniform", "1.5"]))
        lines[k] = " ".join(tokens)
    try:
        parse_dpomdp("\n".join(lines), "c").to_model()
    except DPOMDPError as exc:
        assert str(exc).startswith("c:")


# ---- writing and round trips ---------------------------------------------------------------


@needs_problems
@pytest.mark.parametrize("name", sorted(BENCHMARKS))
def test_benchmark_round_trip(name: str, tmp_path: Path) -> None:
    model = read_dpomdp(problem(name))
    path = tmp_path / f"{name}.dpomdp"
    write_dpomdp(model, path)
    again = read_dpomdp(path)
    assert again.name == name
    assert_same_model(model, again)
    assert dumps_dpomdp(again) == path.read_text()


def test_write_to_open_file_and_text_layout() -> None:
    model = parse_dpomdp(BASE).to_model(name="base")
    buffer = io.StringIO()
    write_dpomdp(model, buffer)
    text = buffer.getvalue()
    assert text == dumps_dpomdp(model)
    assert "T: listen a1 :\n1.0 0.0\n0.0 1.0\n" in text
    assert "O: open a0 :\n0.25 0.25 0.25 0.25\n" in text
    assert "R: listen a0 : right : * : * : -1.0\n" in text
    assert "states: left right\nstart:\n0.5 0.5\n" in text


def test_writer_rejects_names_the_format_cannot_hold() -> None:
    model = parse_dpomdp(BASE).to_model()
    with pytest.raises(ValueError, match="state name 'two words'"):
        dumps_dpomdp(model.replace(state_names=("two words", "b")))
    with pytest.raises(ValueError, match="not unique"):
        dumps_dpomdp(model.replace(action_names=(("p", "p"), ("a", "b"))))


IDENT = st.from_regex(r"[A-Za-z][A-Za-z0-9_-]{0,5}", fullmatch=True)


@st.composite
def random_models(draw: st.DrawFn) -> RhoDecPOMDP:
    n = draw(st.integers(2, 3))
    n_actions = tuple(draw(st.integers(1, 3)) for _ in range(n))
    n_obs = tuple(draw(st.integers(1, 3)) for _ in range(n))
    S = draw(st.integers(1, 4))
    A, Z = math.prod(n_actions), math.prod(n_obs)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    T = rng.dirichlet(np.full(S, 0.7), size=(A, S))
    O = rng.dirichlet(np.full(Z, 0.7), size=(A, S))  # noqa: E741
    R = rng.normal(size=(S, A)) * 10.0 ** rng.integers(-8, 8, size=(S, A))
    R[rng.random((S, A)) < 0.2] = 0.0
    b0 = rng.dirichlet(np.ones(S))

    def names(count: int) -> tuple[str, ...] | None:
        if draw(st.booleans()):
            return None
        return tuple(draw(st.lists(IDENT, min_size=count, max_size=count, unique=True)))

    return RhoDecPOMDP(
        T=T,
        O=O,
        R=R,
        b0=b0,
        n_actions=n_actions,
        n_observations=n_obs,
        discount=draw(st.floats(min_value=1e-6, max_value=1.0)),
        state_names=names(S),
        action_names=tuple(names(k) or tuple(f"a{j}" for j in range(k)) for k in n_actions),
        observation_names=tuple(names(k) or tuple(f"z{j}" for j in range(k)) for k in n_obs),
    )


@settings(
    max_examples=30, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(model=random_models())
def test_random_model_round_trip(model: RhoDecPOMDP) -> None:
    again = parse_dpomdp(dumps_dpomdp(model)).to_model()
    assert_same_model(model, again)

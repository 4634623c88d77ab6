"""Files whose dense T[a, s, s'] would pass the reader's limit (issue #18, MADP's
fireFighting_2_4_3 with positions: 2025 states): T is read and written sparse, only the
dense O[a, s', z] counts against ``MAX_TENSOR_ENTRIES``, and an entry that needs the dense T
is refused at its line. Small models here, with the limits monkeypatched."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rhodec_mav import model as model_mod
from rhodec_mav.domains import dpomdp, dpomdp_format, dpomdp_sparse_t
from rhodec_mav.domains.dpomdp import DPOMDPError, dumps_dpomdp, parse_dpomdp
from rhodec_mav.domains.fire_fighting import (
    fire_fighting,
    reward_by_next_state,
    write_fire_fighting,
)
from rhodec_mav.sparse import SparseTransitions


@pytest.fixture
def small_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    """(2, 2, 3) with positions (81 states, 4 joint actions, 26 244 T cells, 1 296 O
    entries) behaves as the 2025-state file does: its dense T does not fit, T is kept
    sparse from the first entry, the model stores it sparse, and the writer writes the
    ``R: a : s : s' : * : r`` lines of the cells T > 0 only."""
    monkeypatch.setattr(dpomdp_format, "MAX_TENSOR_ENTRIES", 20_000)
    monkeypatch.setattr(dpomdp_sparse_t, "MIN_ENTRIES", 0)
    monkeypatch.setattr(model_mod, "SPARSE_T_MIN_ENTRIES", 0)
    monkeypatch.setattr(dpomdp, "REWARD_ALL_CELLS_MAX", 0)


def _no_dense(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(self: SparseTransitions) -> np.ndarray:
        raise AssertionError("the dense T was built")
    monkeypatch.setattr(SparseTransitions, "dense", refuse)


def test_positions_file_round_trips_sparse(tmp_path: Path, small_limits: None,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "ff_pos.dpomdp"
    m = write_fire_fighting(path, 2, 2, 3, positions=True, form="sparse")
    sparse = fire_fighting(2, 2, 3, positions=True, sparse=True)
    assert m.T_sparse is not None
    text = path.read_text()
    nnz = int(np.count_nonzero(m.T_sparse.data))
    assert text.count("\nT: ") == nnz and text.count("\nR: ") == nnz  # the cells T > 0
    _no_dense(monkeypatch)  # neither the writer (above), the reader nor the reduction
    parsed = parse_dpomdp(text, "ff_pos.dpomdp")
    assert parsed.T_sparse is not None and "T" not in parsed.__dict__
    back = parsed.to_model(factor=False)
    assert back.T_sparse is not None and "T" not in back.__dict__
    for what in ("indptr", "indices", "data"):
        assert np.array_equal(getattr(back.T_sparse, what), getattr(sparse.T_sparse, what))
    assert back.O.tobytes() == m.O.tobytes() and back.b0.tobytes() == m.b0.tobytes()
    np.testing.assert_allclose(back.R, m.R, rtol=0, atol=1e-12)
    assert back.state_names == m.state_names and back.action_names == m.action_names
    # the written rewards are R(s, a, s') = −Σ levels(s') at the written cells
    assert len(parsed.reward_outcome) > 0
    s, a = next(iter(parsed.reward_outcome))
    block = parsed.reward_outcome[(s, a)][:, 0]
    row = m.T_sparse.row(a, s) > 0
    np.testing.assert_array_equal(block[row], reward_by_next_state(m)[a, s][row])


def _synthetic(extra: str = "") -> str:
    """4 joint actions, 81 states (26 244 T cells), every T entry one cell; ``extra``
    entries appended."""
    names = " ".join(f"s{k}" for k in range(81))
    lines = ["agents: 2", "discount: 1", "values: reward", f"states: {names}",
             "start: uniform", "actions:", "2", "2", "observations:", "2", "2"]
    for a in range(4):
        for s in range(81):
            lines.append(f"T: {a} : s{s} : s{(s + a) % 81} : 0.5")
            lines.append(f"T: {a} : s{s} : s{(s + a + 1) % 81} : 0.5")
    lines += ["O: * : * : * : 0.25", "R: * : * : * : * : -1"]
    return "\n".join(lines) + "\n" + extra


def test_one_cell_entries_are_read_sparse_past_the_limit(
        small_limits: None, monkeypatch: pytest.MonkeyPatch) -> None:
    text = _synthetic()
    _no_dense(monkeypatch)
    parsed = parse_dpomdp(text, "syn.dpomdp")
    assert parsed.T_sparse is not None and parsed.T_sparse.nnz == 2 * 4 * 81
    model = parsed.to_model()
    assert model.T_sparse is not None
    assert model.transition_row(1, 80)[[0, 1]].tolist() == [0.5, 0.5]
    np.testing.assert_array_equal(model.R, -1.0)


@pytest.mark.parametrize("entry", ["T: 0 : s3 :\n" + " ".join(["0.0"] * 80 + ["1.0"]),
                                   "T: * : s3 : s4 : 1.0", "T: 1 :\nidentity"])
def test_an_entry_needing_the_dense_t_is_refused_at_its_line(small_limits: None,
                                                             entry: str) -> None:
    text = _synthetic(entry + "\n")
    line = text.count("\n", 0, text.index(entry)) + 1
    with pytest.raises(DPOMDPError) as info:
        parse_dpomdp(text, "syn.dpomdp")
    msg = str(info.value)
    assert msg.startswith(f"syn.dpomdp:{line}: this T entry needs the dense T[a, s, s'] ")
    assert "(4 joint actions x 81² states = 26244 probabilities, more than this reader " \
        "accepts (20000) with O)" in msg and "\n" not in msg


def test_kept_entries_are_bounded(small_limits: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(dpomdp_format, "MAX_TENSOR_ENTRIES", 1296 + 600)  # O, then T: 600
    text = _synthetic()
    with pytest.raises(DPOMDPError, match=r"syn.dpomdp:\d+: more than 600 one-cell T entries"):
        parse_dpomdp(text, "syn.dpomdp")


def test_o_alone_past_the_limit_is_refused_up_front(small_limits: None) -> None:
    with pytest.raises(DPOMDPError, match=r"syn.dpomdp:9: the model needs \|A\|·\|S\|·\|Z\| "
                       r"= 1296 observation probabilities"):
        dpomdp_format.MAX_TENSOR_ENTRIES = 1000  # (restored by monkeypatch)
        parse_dpomdp(_synthetic(), "syn.dpomdp")


def test_small_sparse_writer_is_unchanged() -> None:
    """Below REWARD_ALL_CELLS_MAX: one R line per (a, s, s') (MADP's layout), as before."""
    m = fire_fighting(2, 2, 3)
    text = dumps_dpomdp(m, form="sparse", reward_next=reward_by_next_state(m))
    assert text.count("\nR: ") == m.n_joint_actions * m.n_states**2


def test_general_rewards_reduce_on_the_csr(monkeypatch: pytest.MonkeyPatch) -> None:
    """R entries by cell (z given), by row (every z) and by column (every s') with a CSR T
    whose dense form does not fit: reduced on the stored entries (no dense T), the same R
    as the dense reading to rounding."""
    rewards = "\n".join([
        "R: * : * : * : * : -1", "R: 0 : s3 : s3 : 1 : 5", "R: 1 : s4 : s6 : * : 2.5",
        "R: 2 : s7 : * : 0 : 4", "R: 3 : s9 : s12 : 0 : 3", "R: 3 : s9 : * : 1 : -2",
        "R: 3 : s9 : s10 : * : 7"]) + "\n"
    text = _synthetic(rewards)
    dense = parse_dpomdp(text, "syn.dpomdp")
    assert dense.T_sparse is None or dense.T_sparse.shape[1] == 81
    monkeypatch.setattr(dpomdp_format, "MAX_TENSOR_ENTRIES", 20_000)
    monkeypatch.setattr(dpomdp_sparse_t, "MIN_ENTRIES", 0)
    _no_dense(monkeypatch)
    sparse = parse_dpomdp(text, "syn.dpomdp")
    assert sparse.T_sparse is not None
    np.testing.assert_allclose(sparse.R, dense.R, rtol=0, atol=1e-12)
    assert sparse.R[3, 0] != -1.0 and sparse.R[9, 3] != -1.0  # the records did count


def test_sampled_next_states_from_the_csr_rows_equal_the_dense_draws() -> None:
    """graph_mc draws s' of a CSR T past its dense table from the rows' stored entries
    (_csr_cumulative): the same draws as the dense rows' cumulative sums, u near 1 included."""
    from rhodec_mav import graph_mc

    sp = fire_fighting(2, 3, 3, positions=True).T_sparse
    assert sp is not None
    cum, cols = graph_mc._csr_cumulative(sp)
    assert cum is not None and cols is not None
    A, S, _ = sp.shape
    dense = np.cumsum(sp.dense(), axis=2).reshape(A * S, S)
    rng = np.random.default_rng(0)
    r, u = rng.integers(0, A * S, 20_000), rng.random(20_000)
    u[:5] = np.nextafter(1.0, 0.0)
    k = graph_mc._draw(cum[r], u)
    got = np.where(k < cols.shape[1], cols[r, np.minimum(k, cols.shape[1] - 1)], S - 1)
    np.testing.assert_array_equal(got, graph_mc._draw(dense[r], u))

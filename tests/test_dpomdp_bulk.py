"""The vectorised reward reduction of the .dpomdp reader on mixed R entry forms."""

from __future__ import annotations

import numpy as np
import pytest

from rhodec_mav.domains.dpomdp import parse_dpomdp

HEAD = """agents: 2
discount: 1
values: reward
states: s0 s1
start: uniform
actions:
2
1
observations:
2
1
T: * : s0 :
0.25 0.75
T: * : s1 :
0.5 0.5
O: * : * :
0.1 0.9
"""


def test_rows_columns_cells_and_plain_entries_in_file_order() -> None:
    # joint actions 0 = (a0, a0), 1 = (a1, a0); joint observations 0, 1
    text = HEAD + (
        "R: 0 : s0 : * : * : 5\n"  # plain: base 5
        "R: 0 : s0 : s1 : * : 7\n"  # row s' = s1
        "R: 0 : s0 : * : 1 : 2\n"  # column z = 1 (overrides the row's (s1, 1) cell)
        "R: 0 : s0 : s1 : 0 : -1\n"  # cell
        "R: 1 : s1 : * : * : 3\n"
        "R: 1 : s1 : s0 : * : 3\n"  # equal to the base: constant block
        "R: 1 : s0 : s0 : * : 4\n"  # no base: uncovered s' = s1 cells are 0
        "R: 0 : s1 : s0 : 1 : 9\n"
        "R: 0 : s1 : * : * : 6\n"  # a later plain entry voids the earlier cell
    )
    p = parse_dpomdp(text)
    T0 = np.array([0.25, 0.75])
    Oz = np.array([0.1, 0.9])
    block = np.array([[5.0, 2.0], [-1.0, 2.0]])  # rows s', columns z
    assert p.R[0, 0] == pytest.approx(float(T0 @ (block * Oz).sum(axis=1)), abs=1e-12)
    np.testing.assert_array_equal(p.reward_outcome[(0, 0)], block)
    assert p.R[1, 1] == 3.0 and (1, 1) not in p.reward_outcome
    assert p.R[0, 1] == pytest.approx(0.25 * 4.0, abs=1e-12)
    np.testing.assert_array_equal(p.reward_outcome[(0, 1)], [[4.0, 4.0], [0.0, 0.0]])
    assert p.R[1, 0] == 6.0 and (1, 0) not in p.reward_outcome
    assert sorted(p.reward_outcome) == [(0, 0), (0, 1)]


def test_cost_files_negate_blocks_and_bad_numbers_are_located() -> None:
    text = HEAD.replace("values: reward", "values: cost") + "R: 0 : s0 : s1 : * : 7\n"
    p = parse_dpomdp(text)
    np.testing.assert_array_equal(p.reward_outcome[(0, 0)], [[0.0, 0.0], [-7.0, -7.0]])
    assert p.R[0, 0] == pytest.approx(-0.75 * 7.0)
    bad = HEAD + "R: 0 : s0 : s1 : * : 7\nT: 0 : s0 : s1 : 0.5x\nR: 0 : s0 : s1 : * : 1e\n"
    with pytest.raises(ValueError, match=r"<string>:19: .*'0.5x' is not a number"):
        parse_dpomdp(bad)


def test_assign_scalars_runs_and_rows_equal_one_by_one() -> None:
    """``assign_scalars`` on random batches — scalar entries (one run of cells in order, or
    any), row entries (t = -1 - j) and both mixed — equals applying them one by one."""
    from rhodec_mav.domains.dpomdp_bulk import assign_scalars

    rng = np.random.default_rng(3)
    A, S, n = 3, 4, 5
    for trial in range(60):
        k = int(rng.integers(1, 30))
        if trial % 4 == 0:  # one run of cells in file order
            first = int(rng.integers(0, A * S * n - k))
            a, s, t = np.unravel_index(np.arange(first, first + k), (A, S, n))
        else:
            a, s = rng.integers(0, A, k), rng.integers(0, S, k)
            t = rng.integers(0, n, k)
        rows = rng.random((k, n))
        if trial % 4 >= 2:  # row entries among them (all rows when trial % 4 == 3)
            whole = np.ones(k, bool) if trial % 4 == 3 else rng.random(k) < 0.5
            t = np.where(whole, -1 - np.arange(k), t)
        v, nos = rng.random(k), np.arange(1, k + 1)
        P, lines = np.zeros((A, S, n)), np.zeros((A, S), dtype=np.int64)
        assign_scalars(P, lines, np.array([a, s, t]), v, nos, rows)
        P2, lines2 = np.zeros((A, S, n)), np.zeros((A, S), dtype=np.int64)
        for i in range(k):
            if t[i] < 0:
                P2[a[i], s[i]] = rows[-1 - t[i]]
            else:
                P2[a[i], s[i], t[i]] = v[i]
            lines2[a[i], s[i]] = nos[i]
        assert P.tobytes() == P2.tobytes() and lines.tobytes() == lines2.tobytes(), trial

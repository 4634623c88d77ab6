"""The fire-fighting Dec-POMDP family (Oliehoek, Spaan, Whiteson, Vlassis, AAMAS 2008).

n agents fight fires in a row of n_h houses, each with a fire level in {0, …, n_f − 1}. The
definition follows the MADP toolbox's ``ProblemFireFighting`` (flat, the ``fireFighting_*``
files of its distribution) and ``ProblemFireFightingGraph`` (``graph=True``).

State: the fire levels (f_0, …, f_{n_h−1}), house n_h − 1 fastest in the flat index (MADP's
IndexTools, the package's "last fastest" rule). With ``positions=True`` the state also holds
each agent's position p_i ∈ {0, …, n_h} (n_h = the start position), appended after the
levels (MADP's "including positions" form, used when moving has a cost; |S| = n_f^n_h ·
(n_h + 1)^n). The positions after a step are the houses just fought at.

Actions: agent i goes to a house and fights there — any house ``go0 … go{n_h−1}`` (flat), or
``left`` / ``right`` = house i / i + 1 (graph, n_h = n + 1).

Transitions, per house h independently, given k = the number of agents at h and whether a
neighbour h ± 1 burns (level > 0); "up" is min(f + 1, n_f − 1), "down" max(f − 1, 0):

=====  ==================  ====================  ==================
k      neighbour burning   f = 0, no neighbour   f > 0, no neighbour
=====  ==================  ====================  ==================
0      f 0.2, up 0.8       0 w.p. 1              f 0.6, up 0.4
1      f 0.4, down 0.6     0 w.p. 1              down w.p. 1
≥ 2    0 w.p. 1            0 w.p. 1              0 w.p. 1
=====  ==================  ====================  ==================

Observations: agent i sees ``Flames__`` (index 0) or ``NoFlames`` at the house it went to,
P(flames) = 0.2 / 0.5 / 0.8 for next-state level 0 / 1 / ≥ 2 (with positions: at its
next-state position, level 0 at the start position); agents observe independently.

Reward: R(s, a, s') = −Σ_h f_h(s'); the model keeps R(s, a) = Σ_{s'} T[a, s, s'] R(s, a, s').
Start: uniform over the fire levels (all agents at the start position). Discount 1.

Published optimal values (MADP, ``fireFighting_2_3_3``: 2 agents, 3 houses, 3 levels):
h = 2 … 6: −4.383496, −5.736969, −6.578834, −7.069874, −7.175591 (:data:`PUBLISHED_VALUES`).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from rhodec_mav.model import MAX_JOINT_ENTRIES, ModelError, RhoDecPOMDP, factor_observations
from rhodec_mav.sparse import SparseTransitions

__all__ = ["PUBLISHED_VALUES", "fire_fighting", "fire_fighting_name", "write_fire_fighting"]

#: (n_agents, n_houses, n_levels) -> {horizon: optimal value}, MADP's fireFighting_2_3_3.
PUBLISHED_VALUES: dict[tuple[int, int, int], dict[int, float]] = {
    (2, 3, 3): {2: -4.383496, 3: -5.736969, 4: -6.578834, 5: -7.069874, 6: -7.175591},
}

#: P(flames) for next-state fire level 0, 1, ≥ 2.
_P_FLAMES = (0.2, 0.5, 0.8)


def fire_fighting_name(
    n_agents: int, n_houses: int, n_levels: int, *, positions: bool = False, graph: bool = False
) -> str:
    """``fireFighting_{n}_{n_h}_{n_f}`` (MADP's file names), ``…Graph…`` / ``…_pos``."""
    base = "fireFightingGraph" if graph else "fireFighting"
    return f"{base}_{n_agents}_{n_houses}_{n_levels}" + ("_pos" if positions else "")


def _house_next(level: int, neighbour: bool, agents: int, n_levels: int) -> np.ndarray:
    """P(next level of one house) (module docstring's table)."""
    p = np.zeros(n_levels)
    up, down = min(level + 1, n_levels - 1), max(level - 1, 0)
    if agents >= 2 or (level == 0 and not neighbour):
        p[0] = 1.0
    elif agents == 0:
        p[level] += 0.2 if neighbour else 0.6
        p[up] += 0.8 if neighbour else 0.4
    else:
        p[level] += 0.4 if neighbour else 0.0
        p[down] += 0.6 if neighbour else 1.0
    return p


def fire_fighting(
    n_agents: int = 2,
    n_houses: int = 3,
    n_levels: int = 3,
    *,
    positions: bool = False,
    graph: bool = False,
    name: str | None = None,
    sparse: bool | None = None,
) -> RhoDecPOMDP:
    """The fire-fighting Dec-POMDP (module docstring) as a :class:`RhoDecPOMDP`.

    Parameters
    ----------
    n_agents, n_houses, n_levels:
        n ≥ 1 agents, n_h ≥ 1 houses, n_f ≥ 2 fire levels. ``graph=True`` needs
        n_h = n + 1.
    positions:
        Keep the agents' positions in the state (MADP's form with a move cost; the same
        values, |S| multiplied by (n_h + 1)^n).
    graph:
        Agent i chooses between houses i and i + 1 (``left`` / ``right``).
    name:
        The model's name (default :func:`fire_fighting_name`).
    sparse:
        Build T[a, s, s'] directly in CSR (:class:`~rhodec_mav.sparse.SparseTransitions`,
        rows a·|S| + s, columns s' increasing; the model's ``T_sparse``) instead of dense.
        Default: when the dense T would have more than ``MAX_JOINT_ENTRIES`` entries
        (2 agents, 4 houses, 3 levels with positions: 16 · 2025² = 6.6e7). T, O and b0 are
        the dense construction's bit for bit; R(s, a) = Σ_{s'} T[a, s, s'] r(s') is summed
        over the stored entries only (equal up to the last bits).

    Raises ModelError for sizes out of range.
    """
    n, H, L = int(n_agents), int(n_houses), int(n_levels)
    if n < 1 or H < 1 or L < 2:
        raise ModelError(f"fire fighting needs ≥ 1 agent, ≥ 1 house, ≥ 2 levels; got {n}, {H}, {L}")
    if graph and H != n + 1:
        raise ModelError(f"the graph variant has n_houses = n_agents + 1 = {n + 1}, got {H}")
    n_levels_states = L**H
    n_pos = H + 1 if positions else 1
    S = n_levels_states * n_pos**n
    actions = ("left", "right") if graph else tuple(f"go{h}" for h in range(H))
    n_act = len(actions)
    A = n_act**n
    Z = 2**n
    too_big = A * S * (Z + (2**H if sparse or A * S * S > MAX_JOINT_ENTRIES else S))
    if too_big > 1 << 27:
        raise ModelError(f"fire fighting with {S} states and {A} joint actions is too big")
    level_vecs = list(itertools.product(range(L), repeat=H))  # last house fastest
    pos_vecs = list(itertools.product(range(n_pos), repeat=n)) if positions else [()]

    def house_of(i: int, act: int) -> int:
        return i + act if graph else act

    # per joint action: the houses, the agent count per house, the next positions
    joint = list(itertools.product(range(n_act), repeat=n))
    n_pp = n_pos**n
    O = np.zeros((A, S, Z))  # noqa: E741 - the paper's name
    fl_reward = np.array([-float(sum(v)) for v in level_vecs])
    r_next = np.tile(fl_reward[:, None], (1, n_pp)).reshape(-1)  # reward of each s'
    rows_of: list[list[np.ndarray]] = []  # rows_of[a][f] = P(next levels | levels f, a)
    next_of: list[int] = []
    for acts in joint:
        houses = [house_of(i, k) for i, k in enumerate(acts)]
        counts = [houses.count(h) for h in range(H)]
        next_of.append(int(np.ravel_multi_index(houses, (n_pos,) * n)) if positions else 0)
        level_rows = []
        for levels in level_vecs:
            row = np.ones(1)
            for h in range(H):
                neighbour = (h > 0 and levels[h - 1] > 0) or (h + 1 < H and levels[h + 1] > 0)
                row = np.kron(row, _house_next(levels[h], neighbour, counts[h], L))
            level_rows.append(row)
        rows_of.append(level_rows)
        a = len(rows_of) - 1
        # observations: P(z | s', a) = Π_i P(z_i | level at agent i's house in s')
        for f_idx, levels in enumerate(level_vecs):
            for p_idx, pos in enumerate(pos_vecs):
                per_agent = []
                for i in range(n):
                    if positions:
                        h = pos[i]
                        fl = 0 if h == H else levels[h]
                    else:
                        fl = levels[houses[i]]
                    pf = _P_FLAMES[min(fl, 2)]
                    per_agent.append(np.array([pf, 1.0 - pf]))
                row = np.ones(1)
                for v in per_agent:
                    row = np.kron(row, v)
                O[a, f_idx * n_pp + p_idx] = row
    if sparse is None:
        sparse = A * S * S > MAX_JOINT_ENTRIES
    T_sparse = _sparse_transitions(rows_of, next_of, S, n_pp) if sparse else None
    if T_sparse is not None:
        T = None
        R = T_sparse.expect(r_next)
    else:
        T = np.zeros((A, S, S))
        for a, level_rows in enumerate(rows_of):
            for f_idx, row in enumerate(level_rows):
                dest = np.zeros((n_levels_states, n_pp))
                dest[:, next_of[a]] = row
                T[a, f_idx * n_pp:(f_idx + 1) * n_pp] = dest.reshape(-1)
        R = np.einsum("ast,t->sa", T, r_next)
    b0 = np.zeros(S)
    start = int(np.ravel_multi_index((H,) * n, (n_pos,) * n)) if positions else 0
    b0[np.arange(n_levels_states) * n_pos**n + start] = 1.0 / n_levels_states
    state_names = []
    for levels in level_vecs:
        for pos in pos_vecs:
            text = "s_" + "".join(map(str, levels))
            if positions:
                text += "_" + "".join("S" if p == H else str(p) for p in pos)
            state_names.append(text)
    # the agents observe independently given (s', a): O stored per agent, as the reader
    # stores a file's (factor_observations keeps the hash), so that no joint kernel
    # TO[a, s, z, s'] is needed (2 025 states: 2.6e8 entries)
    return factor_observations(RhoDecPOMDP(
        T=T,
        T_sparse=T_sparse,
        O=O,
        R=R,
        b0=b0,
        n_actions=(n_act,) * n,
        n_observations=(2,) * n,
        discount=1.0,
        name=name or fire_fighting_name(n, H, L, positions=positions, graph=graph),
        state_names=tuple(state_names),
        action_names=(actions,) * n,
        observation_names=(("Flames__", "NoFlames"),) * n,
    ))


def _sparse_transitions(
    rows_of: list[list[np.ndarray]], next_of: list[int], S: int, n_pp: int  # noqa: N803
) -> SparseTransitions:
    """T[a, s, s'] in CSR (rows r = a·|S| + s, s = f·n_pp + p, columns increasing).

    Parameters
    ----------
    rows_of
        ``rows_of[a][f]`` = P(next fire levels f' | levels f, a) over the L^H level vectors.
    next_of
        ``next_of[a]`` = the agents' flat position p' after joint action a (0 without
        positions).
    S, n_pp
        |S| and the number of position vectors n_pp (S = L^H · n_pp).

    Row (a, f·n_pp + p) is the same for every position p: T[a, s, f'·n_pp + p'] =
    rows_of[a][f][f'] at p' = next_of[a], 0 elsewhere. Only the non-zero entries are kept
    (as :meth:`SparseTransitions.from_dense` of the dense T).
    """
    A = len(rows_of)
    counts, cols, vals = [], [], []
    for a, level_rows in enumerate(rows_of):
        for row in level_rows:
            nz = np.flatnonzero(row)
            counts.append(np.full(n_pp, len(nz), dtype=np.int64))
            cols.append(np.tile(nz * n_pp + next_of[a], n_pp))
            vals.append(np.tile(row[nz], n_pp))
    indptr = np.concatenate([[0], np.cumsum(np.concatenate(counts))]).astype(np.int64)
    out = SparseTransitions((A, S, S), indptr, np.concatenate(cols).astype(np.int32),
                            np.concatenate(vals).astype(float))
    for arr in (out.indptr, out.indices, out.data):
        arr.setflags(write=False)
    return out


def reward_by_next_state(model: RhoDecPOMDP) -> np.ndarray:
    """R(s, a, s') = −Σ_h f_h(s') as an (|A|, |S|, |S|) array, read from the state names."""
    levels = [sum(int(c) for c in name.split("_")[1]) for name in model.state_names or ()]
    r = -np.array(levels, dtype=float)
    return np.broadcast_to(r, (model.n_joint_actions, model.n_states, model.n_states))


def write_fire_fighting(
    path: str | Path,
    n_agents: int = 2,
    n_houses: int = 3,
    n_levels: int = 3,
    *,
    positions: bool = False,
    graph: bool = False,
    form: str = "matrix",
) -> RhoDecPOMDP:
    """Build :func:`fire_fighting` and write it as ``.dpomdp``; returns the model.

    ``form="matrix"``: :func:`~rhodec_mav.domains.dpomdp.write_dpomdp` (reads back
    bit-identically). ``form="sparse"``: the layout of MADP's own files — one line per
    non-zero T and O entry and one ``R: a : s : s' : * : r`` line per (a, s, s') — which
    reads back to the same T, O and (up to rounding) R.
    """
    from rhodec_mav.domains.dpomdp import dumps_dpomdp

    model = fire_fighting(n_agents, n_houses, n_levels, positions=positions, graph=graph)
    if form == "matrix":
        text = dumps_dpomdp(model)
    elif form == "sparse":
        text = dumps_dpomdp(model, form="sparse", reward_next=reward_by_next_state(model))
    else:
        raise ValueError(f"form must be 'matrix' or 'sparse', got {form!r}")
    Path(path).write_text(text, encoding="utf-8")
    return model


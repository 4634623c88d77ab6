"""Cooperative box pushing (Seuken and Zilberstein, UAI 2007): MADP's ``boxPushing``.

Two agents on a 3 × 4 grid (rows 0 top … 2 bottom, columns 0 … 3). Row 0 is the goal row;
row 1 holds a small box in column 0, the large box in columns 1–2 and a small box in column 3;
the agents live in row 2. Boxes only move north, so the agents can never leave row 2 nor pass
each other: agent 0 is always left of agent 1.

State: 96 = 6 position pairs (p0 < p1) × 4 × 4 orientations (N, E, S, W), ordered
p0, p1, o0, o1 (o1 fastest), then 4 goal states — left small box, right small box, both small
boxes, large box in the goal row — 100 states. Start: agent 0 in column 0 facing east,
agent 1 in column 3 facing west (deterministic).

Actions (per agent): ``turnLeft``, ``turnRight`` (the orientation turns by 90°),
``moveForward``, ``stay``. Each agent's action is executed independently w.p. p = 0.9
(turns and moves alike); otherwise nothing happens for that agent. Given the executed
actions: a move east/west enters the neighbouring cell of row 2 unless it is a wall, the
other agent's current cell, or the cell the other agent enters at the same step (then both
stay); a move south is a wall. A move north pushes the box in front: a small box (columns
0, 3) reaches the goal row; the large box moves only if both agents, in columns 1 and 2,
push it at the same step (so w.p. p² when both push).

Reward R(s, a): the reward of the joint action *as chosen*, i.e. of the outcome in which
both actions are executed, whether or not they then are: −0.1 per agent per step; −5 per
move into a wall, into the other agent (or the cell it enters), or against the large box
without the other agent's push; +10 per small box and +100 for the large box pushed. A box
in the goal row sends the system to the goal state; from a goal state every joint action
leads to the start state with reward 0 (the episode resets).

Observations (per agent, deterministic, of s'): what is in the cell in front of it —
``empty``, ``wall``, ``agent``, ``smallBox``, ``largeBox`` (index order); in a goal state both
agents observe ``empty`` (the goal states do not keep positions).

Published optimal values (undiscounted, MADP's ``boxPushing``; the GMAA*-ICE tables of
Oliehoek, Spaan, Amato and Whiteson, JAIR 2013, as given in the project's brief): h = 2, 3,
4: 17.60, 66.081, 98.593; h = 5: 107.72 (remembered, a secondary check). MAAStar on this
model: 17.6, 66.081, 98.5936132, 107.7298514 — every published figure is the optimum
truncated to its decimals. Why h = 2, 3 do not tell this reading from the literal one
below: at h = 2 (turn, push the small boxes) 2 · 0.9 · 10 − 0.4 = 17.6 whether the 0.9 is
on the turn (here) or on the push (there), and at h = 3 (move, turn, push the large box)
the +100 comes w.p. 0.9⁴ = 0.6561 in both. At h = 4 they part: here a push is paid whether
or not it is executed, and one that was not is repeated and paid again. The fully
observable (MDP) values are 17.6, 66.81, 106.4306 (h = 2 … 4).

Within this reading the goal states' observations (``empty`` or the box), a −5 for bumping
into the other agent and moves into the cell it leaves change no optimum up to h = 5;
absorbing goal states give the same h ≤ 4 but 107.8361 at h = 5, an immediate reset without
goal states 98.4711 at h = 4, no −5 for the large box pushed alone 66.81 at h = 3.

The ``"sz"`` reading (:data:`NAME_SZ`, ``box_pushing(reading="sz")``) is the definition
read literally: turns always executed and R(s, a) the reward expected over the executed
outcomes (a push pays +10 only w.p. 0.9, a bump costs −5 only when the move is executed).
It equals MADP's at h = 2, 3 (17.6, 66.081) but not at h = 4: 84.04066 (h = 5:
88.259202), below even its MDP value 90.3446. No variant of it gives 98.593 at h = 4:
goal-state observations, absorbing goal states, moves into the cell the other agent leaves,
no −5 for bumping the other agent (all 84.04066), goal-state reward −0.2 or an immediate
reset (83.89144), no −5 for the large box alone (h3 66.81), turns executed w.p. 0.9 with
pushes always (86.69422), boxes back with the agents in place (136.9351). Mixed readings
are off at h = 2 or 3: turns w.p. 0.9 with expected rewards (h2 15.8), with only the box
rewards as chosen (h3 65.5634) or only the bumps (h2 15.8); turns always with rewards as
chosen (h2 19.6). ``python benchmarks/box_pushing_variants.py [--h5]`` prints that table.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from rhodec_mav.model import RhoDecPOMDP

__all__ = [
    "ACTIONS",
    "NAME",
    "NAME_SZ",
    "OBSERVATIONS",
    "PUBLISHED_VALUES",
    "READINGS",
    "REMEMBERED_VALUES",
    "VALUES",
    "VALUES_SZ",
    "box_pushing",
    "box_pushing_reward_next",
    "write_box_pushing",
]

#: The model's name: MADP's ``boxPushing`` (the default reading reproduces its optima).
NAME = "boxPushing"
#: The name of the ``"sz"`` reading (equal to MADP's at h = 2, 3 only).
NAME_SZ = "boxPushing_sz"
#: The readings :func:`box_pushing` builds.
READINGS = ("madp", "sz")
#: Published optima of MADP's ``boxPushing`` (undiscounted): horizon -> (value, decimals).
PUBLISHED_VALUES: dict[int, tuple[float, int]] = {2: (17.60, 2), 3: (66.081, 3), 4: (98.593, 3)}
#: Later published optima as remembered (a secondary check): horizon -> (value, decimals).
REMEMBERED_VALUES: dict[int, tuple[float, int]] = {5: (107.72, 2)}
#: This model's optima (MAAStar, undiscounted), per reading.
VALUES: dict[int, float] = {2: 17.6, 3: 66.081, 4: 98.5936132, 5: 107.7298514}
VALUES_SZ: dict[int, float] = {2: 17.6, 3: 66.081, 4: 84.04066, 5: 88.259202}
ACTIONS = ("turnLeft", "turnRight", "moveForward", "stay")
OBSERVATIONS = ("empty", "wall", "agent", "smallBox", "largeBox")

_N, _E, _S, _W = range(4)
_EMPTY, _WALL, _AGENT, _SMALL, _LARGE = range(5)
_ORIENT = "NESW"
_GOALS = ("goalSmallLeft", "goalSmallRight", "goalSmallBoth", "goalLarge")
#: Reward terms.
_STEP, _BUMP, _SMALL_R, _LARGE_R = -0.1, -5.0, 10.0, 100.0


def _regular_states() -> list[tuple[int, int, int, int]]:
    """(p0, p1, o0, o1) with p0 < p1, in the state order (o1 fastest)."""
    return [
        (p0, p1, o0, o1)
        for p0, p1 in itertools.combinations(range(4), 2)
        for o0 in range(4)
        for o1 in range(4)
    ]


def _agent_outcomes(
    action: int, orient: int, p: float, p_turn: float
) -> list[tuple[float, int, bool]]:
    """(probability, new orientation, move executed) of one agent's action: a turn is
    executed w.p. ``p_turn``, a move w.p. ``p``; otherwise nothing happens."""
    if action in (0, 1):
        turned = (orient + (1 if action == 1 else -1)) % 4
        return [(p_turn, turned, False), (1.0 - p_turn, orient, False)]
    if action == 2:
        return [(p, orient, True), (1.0 - p, orient, False)]
    return [(1.0, orient, False)]


def _step(
    pos: tuple[int, int], ori: tuple[int, int], moves: tuple[bool, bool]
) -> tuple[tuple[int, int], list[int], bool, int]:
    """One outcome: (new positions, small boxes pushed (columns), large pushed, bumps)."""
    new = list(pos)
    small: list[int] = []
    bumps = 0
    pushing_large = [moves[i] and ori[i] == _N and pos[i] in (1, 2) for i in range(2)]
    large = all(pushing_large)
    for i in range(2):
        if not moves[i]:
            continue
        if ori[i] == _N:
            if pos[i] in (0, 3):
                small.append(pos[i])
            elif not large:
                bumps += 1  # the large box does not move for one agent
            continue
        if ori[i] == _S:
            bumps += 1
            continue
        target = pos[i] + (1 if ori[i] == _E else -1)
        if not 0 <= target <= 3 or target == pos[1 - i]:
            bumps += 1  # wall or the other agent
            continue
        new[i] = target
    if new[0] == new[1]:  # both entered the same cell: both stay, both bump
        bumps += 2
        new = list(pos)
    return (new[0], new[1]), small, large, bumps


def _front(pos: int, orient: int, other: int) -> int:
    """What an agent in row 2, column ``pos``, facing ``orient`` sees."""
    if orient == _N:
        return _SMALL if pos in (0, 3) else _LARGE
    if orient == _S:
        return _WALL
    target = pos + (1 if orient == _E else -1)
    if not 0 <= target <= 3:
        return _WALL
    return _AGENT if target == other else _EMPTY


def _outcome_reward(bumps: int, small: list[int], large: bool) -> float:
    return 2 * _STEP + _BUMP * bumps + _SMALL_R * len(small) + _LARGE_R * large


def _tensors(p: float, reading: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """T[a, s, s'], O[a, s', z], R[s, a] and reward_next[a, s, s'] (module docstring)."""
    if reading not in READINGS:
        raise ValueError(f"reading must be one of {READINGS}, got {reading!r}")
    intended = reading == "madp"
    p_turn = p if intended else 1.0
    regular = _regular_states()
    index = {s: k for k, s in enumerate(regular)}
    n_states = len(regular) + len(_GOALS)
    goal = {name: len(regular) + k for k, name in enumerate(_GOALS)}
    start = index[(0, 3, _E, _W)]
    T = np.zeros((16, n_states, n_states))
    mass = np.zeros((16, n_states, n_states))  # Σ P(outcome) · r(outcome) per s'
    R = np.zeros((n_states, 16))
    for k, (p0, p1, o0, o1) in enumerate(regular):
        for a, (a0, a1) in enumerate(itertools.product(range(4), repeat=2)):
            if intended:  # the reward of the joint action as chosen: both actions executed
                _, small, large, bumps = _step((p0, p1), (o0, o1), (a0 == 2, a1 == 2))
                R[k, a] = _outcome_reward(bumps, small, large)
            for (q0, n0, m0), (q1, n1, m1) in itertools.product(
                _agent_outcomes(a0, o0, p, p_turn), _agent_outcomes(a1, o1, p, p_turn)
            ):
                q = q0 * q1
                if q == 0.0:
                    continue
                new, small, large, bumps = _step((p0, p1), (n0, n1), (m0, m1))
                if large:
                    nxt = goal["goalLarge"]
                elif len(small) == 2:
                    nxt = goal["goalSmallBoth"]
                elif small:
                    nxt = goal["goalSmallLeft" if small[0] == 0 else "goalSmallRight"]
                else:
                    nxt = index[(new[0], new[1], n0, n1)]
                T[a, k, nxt] += q
                r = R[k, a] if intended else _outcome_reward(bumps, small, large)
                mass[a, k, nxt] += q * r
    for g in goal.values():
        T[:, g, start] = 1.0
    if not intended:
        R = mass.sum(axis=2).T
    with np.errstate(invalid="ignore", divide="ignore"):
        reward_next = np.where(T > 0.0, mass / np.where(T > 0.0, T, 1.0), 0.0)
    O = np.zeros((16, n_states, 25))  # noqa: E741 - the paper's name
    for k, (p0, p1, o0, o1) in enumerate(regular):
        O[:, k, _front(p0, o0, p1) * 5 + _front(p1, o1, p0)] = 1.0
    O[:, len(regular) :, _EMPTY * 5 + _EMPTY] = 1.0
    return T, O, R, reward_next


def _state_names() -> tuple[str, ...]:
    names = [f"s{p0}{_ORIENT[o0]}{p1}{_ORIENT[o1]}" for p0, p1, o0, o1 in _regular_states()]
    return (*names, *_GOALS)


def box_pushing(p: float = 0.9, *, reading: str = "madp", name: str | None = None) -> RhoDecPOMDP:
    """Cooperative box pushing (module docstring) as a :class:`RhoDecPOMDP`, discount 1.

    Parameters
    ----------
    p:
        Probability that an action is executed (0.9 in the definition): every action in
        the ``"madp"`` reading, ``moveForward`` only in the ``"sz"`` reading.
    reading:
        ``"madp"`` (default; MADP's ``boxPushing``): R(s, a) is the reward of the joint
        action as chosen. ``"sz"``: turns always executed, R(s, a) the reward expected over
        the executed outcomes (equal to MADP's at h = 2, 3 only).
    name:
        The model's name (default :data:`NAME` for ``"madp"``, :data:`NAME_SZ` for ``"sz"``).

    Index conventions of :mod:`rhodec_mav.model`: joint indices last agent fastest,
    ``T[a, s, s']``, ``O[a, s', z]`` with z = 5 · z_0 + z_1, ``R[s, a]``.
    """
    T, O, R, _ = _tensors(float(p), reading)  # noqa: E741
    b0 = np.zeros(T.shape[1])
    b0[_state_names().index("s0E3W")] = 1.0
    if name is None:
        name = NAME if reading == "madp" else NAME_SZ
    return RhoDecPOMDP(
        T=T, O=O, R=R, b0=b0, n_actions=(4, 4), n_observations=(5, 5), discount=1.0,
        name=name, state_names=_state_names(), action_names=(ACTIONS, ACTIONS),
        observation_names=(OBSERVATIONS, OBSERVATIONS),
    )  # fmt: skip


def box_pushing_reward_next(p: float = 0.9, *, reading: str = "madp") -> np.ndarray:
    """R(s, a, s') as an (|A|, |S|, |S|) array: the expected reward of the outcomes that
    lead to s' (0 where T = 0), so that Σ_{s'} T[a, s, s'] R(s, a, s') = R[s, a]; in the
    ``"madp"`` reading R(s, a, s') = R(s, a) wherever T > 0."""
    return _tensors(float(p), reading)[3]


def write_box_pushing(
    path: str | Path, *, form: str = "sparse", reading: str = "madp"
) -> RhoDecPOMDP:
    """Build :func:`box_pushing` (``reading``) and write it as ``.dpomdp``; returns the model.

    ``form="sparse"``: MADP's layout — one ``T: a : s : s' : p`` / ``O: a : s' : z : p`` line
    per non-zero entry and one ``R: a : s : * : * : r`` line per (joint action, state);
    ``form="matrix"``: :func:`~rhodec_mav.domains.dpomdp.dumps_dpomdp`'s matrices.
    """
    from rhodec_mav.domains.dpomdp import write_dpomdp

    model = box_pushing(reading=reading)
    write_dpomdp(model, Path(path), form=form)
    return model

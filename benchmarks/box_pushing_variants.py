"""Readings of cooperative box pushing against MADP's published boxPushing optima.

Builds each reading of the definition (Seuken and Zilberstein 2007; domains/box_pushing.py)
by flags and prints, per reading: states, the fully observable (MDP) value at h = 4 — a
reading whose MDP value is below the published 98.593 cannot reach it — and the Dec-POMDP
optima at h = 2, 3, 4 (MAAStar, undiscounted), against the published 17.60, 66.081, 98.593.
The flags' baseline is the ``"sz"`` reading; the ``madp`` row (every action executed
w.p. 0.9, R(s, a) the reward of the joint action as chosen) is checked equal to
``box_pushing()`` before the table.

    python benchmarks/box_pushing_variants.py [--h5]
"""

from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rhodec_mav.domains.box_pushing import box_pushing  # noqa: E402
from rhodec_mav.model import RhoDecPOMDP  # noqa: E402
from rhodec_mav.planners import MAAStar, solve  # noqa: E402

_N, _E, _S, _W = range(4)
_EMPTY, _WALL, _AGENT, _SMALL, _LARGE = range(5)
PUBLISHED = {2: 17.60, 3: 66.081, 4: 98.593}


@dataclass(frozen=True)
class Reading:
    """One reading. Probabilities that a turn / an east-west-south move / a push north is
    executed; ``reward``: "expected" (over the executed outcomes), "intended" (of the joint
    action as chosen), "intended_boxes" / "intended_bumps" (only that part as chosen);
    ``goal``: "state" (a goal state, then ``reset``), "immediate" (``reset`` at once),
    "absorb"; ``reset``: "start" or "inplace" (the agents stay, the boxes come back)."""

    p_turn: float = 1.0
    p_move: float = 0.9
    p_push: float = 0.9
    reward: str = "expected"
    goal: str = "state"
    reset: str = "start"
    goal_obs: str = "empty"  # or "box": the box in front
    goal_reward: float = 0.0
    large_alone_bump: bool = True
    bump_agent: bool = True
    follow: bool = False  # a move into the cell the other agent leaves succeeds


def _outcomes(r: Reading, action: int, orient: int) -> list[tuple[float, int, bool]]:
    if action in (0, 1):
        new = (orient + (1 if action == 1 else -1)) % 4
        return [(r.p_turn, new, False), (1.0 - r.p_turn, orient, False)]
    if action == 2:
        p = r.p_push if orient == _N else r.p_move
        return [(p, orient, True), (1.0 - p, orient, False)]
    return [(1.0, orient, False)]


def _step(r: Reading, pos, ori, moves):  # noqa: ANN001, ANN202
    """(new positions, small boxes pushed, large pushed, bumps) of executed moves."""
    new, small, bumps = list(pos), [], 0
    large = all(moves[i] and ori[i] == _N and pos[i] in (1, 2) for i in range(2))
    for i in range(2):
        if not moves[i]:
            continue
        if ori[i] == _N:
            if pos[i] in (0, 3):
                small.append(pos[i])
            elif not large and r.large_alone_bump:
                bumps += 1
            continue
        target = pos[i] + {_E: 1, _W: -1, _S: 99}[ori[i]]
        if not 0 <= target <= 3:
            bumps += 1
            continue
        if target == pos[1 - i]:
            j = 1 - i
            away = pos[j] + {_E: 1, _W: -1}.get(ori[j], 99)
            if not (r.follow and moves[j] and 0 <= away <= 3 and away != pos[i]):
                bumps += r.bump_agent
                continue
        new[i] = target
    if new[0] == new[1]:
        bumps += 2 * r.bump_agent
        new = list(pos)
    return (new[0], new[1]), small, large, bumps


def _front(pos: int, orient: int, other: int) -> int:
    if orient == _N:
        return _SMALL if pos in (0, 3) else _LARGE
    target = pos + {_E: 1, _W: -1, _S: 99}[orient]
    if not 0 <= target <= 3:
        return _WALL
    return _AGENT if target == other else _EMPTY


def _value(small: list[int], large: bool, bumps: int, part: str = "all") -> float:
    boxes, bump = 10.0 * len(small) + 100.0 * large, -5.0 * bumps
    return {"all": -0.2 + boxes + bump, "boxes": boxes, "bumps": bump}[part]


def build(r: Reading) -> RhoDecPOMDP:
    """The reading as a model (state order of domains/box_pushing.py, goal states last)."""
    regular = [(p0, p1, o0, o1) for p0, p1 in itertools.combinations(range(4), 2)
               for o0 in range(4) for o1 in range(4)]  # fmt: skip
    index = {s: k for k, s in enumerate(regular)}
    start = index[(0, 3, _E, _W)]
    kinds = ("gL", "gR", "gB", "gX")
    inplace = r.reset == "inplace"
    goals: dict[tuple[str, tuple | None], int] = {}
    rows: dict[tuple[int, int], dict[int, float]] = {}
    R_reg = np.zeros((len(regular), 16))
    for k, (p0, p1, o0, o1) in enumerate(regular):
        for a, (a0, a1) in enumerate(itertools.product(range(4), repeat=2)):
            row: dict[int, float] = {}
            expected = {"all": 0.0, "boxes": 0.0, "bumps": 0.0}
            for (q0, n0, m0), (q1, n1, m1) in itertools.product(
                _outcomes(r, a0, o0), _outcomes(r, a1, o1)
            ):
                q = q0 * q1
                if q == 0.0:
                    continue
                new, small, large, bumps = _step(r, (p0, p1), (n0, n1), (m0, m1))
                for part in expected:
                    expected[part] += q * _value(small, large, bumps, part)
                after = (new[0], new[1], n0, n1)
                if large or small:
                    kind = kinds[3 if large else 2 if len(small) == 2 else small[0] // 3]
                    if r.goal == "immediate":
                        nxt = index[after] if inplace else start
                    else:
                        key = (kind, after if inplace and r.goal == "state" else None)
                        nxt = goals.setdefault(key, len(regular) + len(goals))
                else:
                    nxt = index[after]
                row[nxt] = row.get(nxt, 0.0) + q
            chosen = _step(r, (p0, p1), (o0, o1), (a0 == 2, a1 == 2))[1:]
            R_reg[k, a] = {
                "expected": expected["all"],
                "intended": _value(*chosen),
                "intended_boxes": -0.2 + _value(*chosen, "boxes") + expected["bumps"],
                "intended_bumps": -0.2 + _value(*chosen, "bumps") + expected["boxes"],
            }[r.reward]
            rows[(k, a)] = row
    n = len(regular) + len(goals)
    T, R, O = np.zeros((16, n, n)), np.zeros((n, 16)), np.zeros((16, n, 25))  # noqa: E741
    for (k, a), row in rows.items():
        for nxt, q in row.items():
            T[a, k, nxt] += q
    R[: len(regular)] = R_reg
    for k, (p0, p1, o0, o1) in enumerate(regular):
        O[:, k, _front(p0, o0, p1) * 5 + _front(p1, o1, p0)] = 1.0
    seen = {"gL": (_SMALL, _EMPTY), "gR": (_EMPTY, _SMALL), "gB": (_SMALL, _SMALL),
            "gX": (_LARGE, _LARGE)}  # fmt: skip
    for (kind, after), g in goals.items():
        R[g] = r.goal_reward
        T[:, g, g if r.goal == "absorb" else index[after] if after else start] = 1.0
        z = seen[kind] if r.goal_obs == "box" else (_EMPTY, _EMPTY)
        O[:, g, z[0] * 5 + z[1]] = 1.0
    b0 = np.zeros(n)
    b0[start] = 1.0
    return RhoDecPOMDP(T=T, O=O, R=R, b0=b0, n_actions=(4, 4), n_observations=(5, 5),
                       discount=1.0, name="boxPushing_variant")  # fmt: skip


def mdp_value(model: RhoDecPOMDP, horizon: int) -> float:
    V = np.zeros(model.n_states)
    for _ in range(horizon):
        V = (model.R + model.expected_next(V)).max(axis=1)
    return float(model.b0 @ V)


SZ = Reading()
MADP = Reading(p_turn=0.9, reward="intended")
READINGS = {
    "madp (domains/box_pushing.py default)": MADP,
    "sz (reading='sz')": SZ,
    "sz, goal states observe the box": replace(SZ, goal_obs="box"),
    "sz, goal-state reward -0.2": replace(SZ, goal_reward=-0.2),
    "sz, immediate reset to start": replace(SZ, goal="immediate"),
    "sz, absorbing goal states": replace(SZ, goal="absorb"),
    "sz, move into the cell the other leaves": replace(SZ, follow=True),
    "sz, no -5 for the large box alone": replace(SZ, large_alone_bump=False),
    "sz, no -5 for bumping the other agent": replace(SZ, bump_agent=False),
    "sz, turns 0.9, pushes always": replace(SZ, p_turn=0.9, p_push=1.0),
    "sz, turns 0.9": replace(SZ, p_turn=0.9),
    "sz, boxes back, agents in place": replace(SZ, goal="immediate", reset="inplace"),
    "sz, goal state, then agents in place": replace(SZ, reset="inplace"),
    "sz, box rewards as chosen": replace(SZ, reward="intended_boxes"),
    "turns 0.9, box rewards as chosen": replace(MADP, reward="intended_boxes"),
    "turns 0.9, bumps as chosen": replace(MADP, reward="intended_bumps"),
    "sz, rewards as chosen (turns always)": replace(SZ, reward="intended"),
    "madp, pushes always": replace(MADP, p_push=1.0),
    "madp, no -5 for the large box alone": replace(MADP, large_alone_bump=False),
    "madp, immediate reset to start": replace(MADP, goal="immediate"),
    "madp, absorbing goal states": replace(MADP, goal="absorb"),
    "madp, goal states observe the box": replace(MADP, goal_obs="box"),
    "madp, no -5 for bumping, follow": replace(MADP, bump_agent=False, follow=True),
}


def main() -> int:
    h5 = "--h5" in sys.argv[1:]  # also h = 5 (≈ 20 s each) for the readings that match
    for reading, reference in (("madp", MADP), ("sz", SZ)):
        ours, built = box_pushing(reading=reading), build(reference)
        for a, b in ((ours.T, built.T), (ours.R, built.R), (ours.O, built.O)):
            np.testing.assert_allclose(a, b, atol=1e-12)
    print(f"published (MADP boxPushing): h2 {PUBLISHED[2]}, h3 {PUBLISHED[3]}, "
          f"h4 {PUBLISHED[4]} (h5 107.72 as remembered); match = within 10^-decimals "
          "at h2, h3 and h4")  # fmt: skip
    print(f"{'reading':42} {'states':>6} {'MDP h4':>9} {'h2':>9} {'h3':>9} {'h4':>11} match"
          + ("          h5" if h5 else ""))  # fmt: skip
    for label, r in READINGS.items():
        model = build(r)
        dec = {h: solve(MAAStar(), model, horizon=h).value for h in (2, 3, 4)}
        match = all(abs(dec[h] - PUBLISHED[h]) < 10.0 ** -{2: 2, 3: 3, 4: 3}[h] for h in dec)
        five = f" {solve(MAAStar(), model, horizon=5).value:>11.7f}" if h5 and match else ""
        print(f"{label:42} {model.n_states:>6} {mdp_value(model, 4):>9.4f} {dec[2]:>9.4f} "
              f"{dec[3]:>9.4f} {dec[4]:>11.7f} {'yes' if match else 'no':>5}{five}",
              flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

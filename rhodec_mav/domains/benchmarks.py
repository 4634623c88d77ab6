"""The classic finite-horizon Dec-POMDP benchmarks, built in code from their definitions.

Each builder returns the :class:`~rhodec_mav.model.RhoDecPOMDP` (α = 0, a standard
Dec-POMDP) that the MADP toolbox's ``.dpomdp`` file of the same name defines — same state,
action and observation names, same discount and start belief, T, O and R equal entry by entry,
bit for bit (probabilities are rounded to 12 decimals so that products of the factored
definitions below equal the files' decimal literals), so :func:`rhodec_mav.model.model_hash`
is the same too. ``tests/test_benchmark_domains.py`` checks this against the files when the
MADP problem folder is available. Index conventions are those of :mod:`rhodec_mav.model`
(joint indices last agent fastest, ``T[a, s, s']``, ``O[a, s', z]``, ``R[s, a]``).

Problems (name: definition, source):

* ``dectiger`` — Dec-Tiger (Nair et al., IJCAI 2003): a tiger behind the left or right door;
  listen (each agent hears the correct side w.p. 0.85, independently) or open a door; any
  opening resets the tiger uniformly. Rewards: both listen −2; both open the tiger's door −50,
  both the other +20; different doors −100; one opens the tiger's door, the other listens −101,
  the other door +9. Undiscounted, uniform start.
* ``broadcastChannel`` — the broadcast channel (Hansen, Bernstein and Zilberstein, AAAI 2004):
  state = whether each agent's buffer holds a message (``S<x1><x2>``). An agent that sends
  empties its buffer (a collision loses both messages); an empty buffer then refills w.p. 0.9
  (agent 0) / 0.1 (agent 1). Reward 1 when exactly one agent sends a full buffer. Each agent
  observes "Collision" w.p. 0.9 if both sent, else w.p. 0.1. Start ``S11``, undiscounted.
* ``recycling`` — recycling robots (Amato, Bernstein and Zilberstein, UAI 2007), as in MADP's
  ``recycling.dpomdp``: each robot's battery high/low (state index 2·b0 + b1), observed
  exactly; per robot ``searchbig`` leaves the battery high, ``searchlittle`` keeps it high
  w.p. 0.7 (recharges a low one w.p. 0.2), ``waitandrecharge`` w.p. 0.5 (0.3); the joint reward
  table :data:`RECYCLING_R` (a big can needs both robots). Discount 0.9, start high-high.
* ``GridSmall`` — meeting on a 2 × 2 grid (Bernstein et al., IJCAI 2005 / MADP): cells
  0 1 / 2 3, state 4·cell0 + cell1; each agent moves up/down/left/right/stay, the move
  succeeding w.p. 0.6 and each other of the five moves happening w.p. 0.1 (a move into the wall
  stays; stay is exact); each agent observes the column of its cell (names as in the file);
  reward 1 for ending a step in the same cell, R(s, a) = P(same cell after a | s). Discount
  0.9, start: agent 0 in cell 1, agent 1 in cell 2.
* ``2generals`` — two generals (MADP): a small or a large enemy army (static while both
  observe, else reset uniformly); observing gives the right size w.p. 0.85 each; both attack:
  +5 against small, −20 against large; one attacks alone −10; both observe −1.
* ``prisoners`` — the prisoner's dilemma repeated (MADP): one state, each agent observes its
  own last action; rewards −1 (both silent), −10 / 0 (silent / betray against the other), −5.

:data:`BENCHMARK_VALUES` / :func:`benchmark_values` give the known optimal values
(``benchmark_values.tsv`` next to this module, with its sources).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from rhodec_mav.domains.benchmark_index import benchmark_names, is_benchmark
from rhodec_mav.domains.benchmark_index import canonical_name as _canonical
from rhodec_mav.model import ModelError, RhoDecPOMDP

if TYPE_CHECKING:  # (at run time from __getattr__ below, on first use)
    from rhodec_mav.domains.published_values import BenchmarkValue, benchmark_values

__all__ = [
    "BENCHMARKS",
    "BenchmarkValue",
    "benchmark_model",
    "benchmark_names",
    "benchmark_values",
    "is_benchmark",
]


def _joint(*factors: np.ndarray) -> np.ndarray:
    """Kronecker product of per-agent kernels ``K_i[a_i, x_i, y_i]`` → ``K[a, x, y]``.

    Joint indices (a, x, y) are last agent fastest, as everywhere in the package.
    """
    out = factors[0]
    for f in factors[1:]:
        na, nx, ny = out.shape
        ma, mx, my = f.shape
        out = np.einsum("axy,bpq->abxpyq", out, f).reshape(na * ma, nx * mx, ny * my)
    return out


def _table(n_states: int, n_actions: Sequence[int], entries: dict) -> np.ndarray:
    """R[s, a] from ``{(a_0, a_1): value or per-state list}``; missing joint actions are 0."""
    R = np.zeros((n_states, int(np.prod(n_actions))))
    for ja, v in entries.items():
        a = int(np.ravel_multi_index(ja, tuple(n_actions)))
        R[:, a] = v
    return R


def _decimal(x: np.ndarray) -> np.ndarray:
    """Probabilities rounded to 12 decimals: products such as 0.85 · 0.85 then equal the
    definitions' decimal literals (0.7225) bit for bit, as a reader of the file gets them."""
    return np.round(np.asarray(x, dtype=float), 12)


def dectiger() -> RhoDecPOMDP:
    """Dec-Tiger (module docstring)."""
    L, OL, OR = 0, 1, 2
    # per agent: listen keeps the tiger, any door resets it (only joint listen keeps it).
    T = np.full((9, 2, 2), 0.5)
    T[0] = np.eye(2)
    hear = np.array([[0.85, 0.15], [0.15, 0.85]])  # hear[s', z_i]
    O = np.full((9, 2, 4), 0.25)  # noqa: E741
    O[0] = np.einsum("sx,sy->sxy", hear, hear).reshape(2, 4)
    # R[s, a] with s = tiger-left (0) / tiger-right (1)
    R = _table(
        2,
        (3, 3),
        {
            (L, L): -2,
            (OL, OL): [-50, 20],
            (OR, OR): [20, -50],
            (OL, OR): -100,
            (OR, OL): -100,
            (OL, L): [-101, 9],
            (L, OL): [-101, 9],
            (OR, L): [9, -101],
            (L, OR): [9, -101],
        },
    )
    names = ("listen", "open-left", "open-right")
    obs = ("hear-left", "hear-right")
    return RhoDecPOMDP(
        T=_decimal(T), O=_decimal(O), R=R,
        b0=[0.5, 0.5], n_actions=(3, 3), n_observations=(2, 2),
        discount=1.0, name="dectiger", state_names=("tiger-left", "tiger-right"),
        action_names=(names, names), observation_names=(obs, obs),
    )  # fmt: skip


def broadcast_channel() -> RhoDecPOMDP:
    """The broadcast channel (module docstring)."""
    refill = (0.9, 0.1)
    per_agent = []
    for p in refill:
        K = np.zeros((2, 2, 2))  # K[a_i, x_i, x_i'] with a_i = send (0) / wait (1)
        empty = np.array([1.0 - p, p])
        K[0, 0] = K[0, 1] = empty  # sending empties the buffer, then it may refill
        K[1, 0] = empty
        K[1, 1] = [0.0, 1.0]
        per_agent.append(K)
    T = _joint(*per_agent)
    coll = np.array([[0.1, 0.9], [0.9, 0.1]])  # coll[both sent, z_i]: Collision, No-Collision
    O = np.empty((4, 4, 4))  # noqa: E741
    for a in range(4):
        row = coll[int(a == 0)]
        O[a] = np.outer(row, row).reshape(-1)
    full = np.array([[0, 0], [0, 1], [1, 0], [1, 1]])  # S00 S01 S10 S11 -> (x0, x1)
    R = _table(4, (2, 2), {(0, 1): full[:, 0], (1, 0): full[:, 1]})
    acts = ("send", "wait")
    obs = ("Collision", "No-Collision")
    return RhoDecPOMDP(
        T=_decimal(T), O=_decimal(O), R=R,
        b0=[0.0, 0.0, 0.0, 1.0], n_actions=(2, 2), n_observations=(2, 2),
        discount=1.0, name="broadcastChannel", state_names=("S00", "S01", "S10", "S11"),
        action_names=(acts, acts), observation_names=(obs, obs),
    )  # fmt: skip


#: Recycling robots' joint reward R[s, a] (rows s = battery pairs HH HL LH LL, columns the
#: joint actions big-big, big-little, …, wait-wait), from the published definition.
RECYCLING_R = np.array(
    [
        [0.0, 2.0, 0.0, 2.0, 4.0, 2.0, 0.0, 2.0, 5.0],
        [0.0, -0.4, -3.0, 2.0, 1.2, -1.6, 0.0, -0.4, 0.5],
        [0.0, 2.0, 0.0, -0.4, 1.2, -0.4, -3.0, -1.6, 0.5],
        [0.0, -0.4, -3.0, -0.4, -1.44, -3.88, -3.0, -3.88, -3.55],
    ]
)


def recycling() -> RhoDecPOMDP:
    """Recycling robots (module docstring)."""
    K = np.array(
        [
            [[1.0, 0.0], [1.0, 0.0]],  # searchbig: battery high afterwards
            [[0.7, 0.3], [0.2, 0.8]],  # searchlittle
            [[0.5, 0.5], [0.3, 0.7]],  # waitandrecharge
        ]
    )
    T = _joint(K, K)
    O = np.broadcast_to(np.eye(4), (9, 4, 4)).copy()  # noqa: E741 - each robot sees its battery
    acts = ("searchbig", "searchlittle", "waitandrecharge")
    return RhoDecPOMDP(
        T=_decimal(T), O=_decimal(O), R=RECYCLING_R,
        b0=[1.0, 0.0, 0.0, 0.0], n_actions=(3, 3),
        n_observations=(2, 2), discount=0.9, name="recycling",
        action_names=(acts, acts),
    )  # fmt: skip


def _grid_moves() -> np.ndarray:
    """K[a_i, cell, cell'] of one agent on the 2 × 2 grid (module docstring)."""
    moves = [(-1, 0), (1, 0), (0, -1), (0, 1), (0, 0)]  # up down left right stay

    def target(cell: int, move: tuple[int, int]) -> int:
        r, c = divmod(cell, 2)
        r2, c2 = r + move[0], c + move[1]
        return r2 * 2 + c2 if 0 <= r2 < 2 and 0 <= c2 < 2 else cell

    K = np.zeros((5, 4, 4))
    for a in range(5):
        for cell in range(4):
            if a == 4:
                K[a, cell, cell] = 1.0
                continue
            for b, m in enumerate(moves):
                K[a, cell, target(cell, m)] += 0.6 if b == a else 0.1
    return K


def grid_small() -> RhoDecPOMDP:
    """Meeting on a 2 × 2 grid (module docstring)."""
    K = _grid_moves()
    T = _decimal(_joint(K, K))
    column = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])  # column[cell, z_i]
    obs_joint = np.einsum("px,qy->pqxy", column, column).reshape(16, 4)
    O = np.broadcast_to(obs_joint, (25, 16, 4)).copy()  # noqa: E741
    meet = np.zeros(16)
    meet[[0, 5, 10, 15]] = 1.0
    # R(s, a) = Σ_s' T[a, s, s'] [same cell in s'] (computed as the .dpomdp reader does)
    R = np.array([[float(T[a, s] @ meet) for a in range(25)] for s in range(16)])
    b0 = np.zeros(16)
    b0[4 * 1 + 2] = 1.0
    acts = ("up", "down", "left", "right", "stay")
    obs = ("nnnnnynnn", "nnnynnnnn")
    return RhoDecPOMDP(
        T=_decimal(T), O=_decimal(O), R=R,
        b0=b0, n_actions=(5, 5), n_observations=(2, 2), discount=0.9,
        name="GridSmall", action_names=(acts, acts), observation_names=(obs, obs),
    )  # fmt: skip


def two_generals() -> RhoDecPOMDP:
    """Two generals (module docstring)."""
    T = np.full((4, 2, 2), 0.5)
    T[0] = np.eye(2)
    see = np.array([[0.85, 0.15], [0.15, 0.85]])
    O = np.full((4, 2, 4), 0.25)  # noqa: E741
    O[0] = np.einsum("sx,sy->sxy", see, see).reshape(2, 4)
    R = _table(2, (2, 2), {(0, 0): -1, (1, 1): [5, -20], (1, 0): -10, (0, 1): -10})
    acts = ("observe", "attack")
    obs = ("o_small", "o_large")
    return RhoDecPOMDP(
        T=_decimal(T), O=_decimal(O), R=R,
        b0=[0.5, 0.5], n_actions=(2, 2), n_observations=(2, 2),
        discount=1.0, name="2generals", state_names=("s_small", "s_large"),
        action_names=(acts, acts), observation_names=(obs, obs),
    )  # fmt: skip


def prisoners() -> RhoDecPOMDP:
    """The repeated prisoner's dilemma (module docstring)."""
    O = np.eye(4).reshape(4, 1, 4)  # noqa: E741 - joint observation = joint action
    R = _table(1, (2, 2), {(0, 0): -1, (0, 1): -10, (1, 0): 0, (1, 1): -5})
    acts = ("StaySilent", "Betray")
    obs = ("O_StaySilent", "O_Betray")
    return RhoDecPOMDP(
        T=np.ones((4, 1, 1)), O=O, R=R, b0=[1.0], n_actions=(2, 2), n_observations=(2, 2),
        discount=1.0, name="prisoners", state_names=("NULL_STATE",),
        action_names=(acts, acts), observation_names=(obs, obs),
    )  # fmt: skip


#: name → builder; the names are the MADP file stems.
BENCHMARKS: dict[str, Callable[[], RhoDecPOMDP]] = {
    "dectiger": dectiger,
    "broadcastChannel": broadcast_channel,
    "recycling": recycling,
    "GridSmall": grid_small,
    "2generals": two_generals,
    "prisoners": prisoners,
}


def benchmark_model(name: str, **changes: object) -> RhoDecPOMDP:
    """The benchmark ``name`` (case-insensitive; aliases ``tiger``, ``broadcast``,
    ``meeting``, …) as a model.

    Parameters
    ----------
    name:
        One of :func:`benchmark_names`.
    changes:
        Fields replaced on the model (``discount=1.0`` for the undiscounted values,
        ``alpha``, ``objective``, ``b0``, …), see :meth:`RhoDecPOMDP.replace`.

    Raises :class:`~rhodec_mav.model.ModelError` naming the known problems.
    """
    canonical = _canonical(name)
    if canonical is None:
        raise ModelError(
            f"unknown benchmark {name!r}; known: {', '.join(BENCHMARKS)}"
        )
    model = BENCHMARKS[canonical]()
    return model.replace(**changes) if changes else model


def __getattr__(name: str) -> object:
    """``BenchmarkValue`` and ``benchmark_values`` are :mod:`~rhodec_mav.domains.published_values`'s
    (not loaded to solve a benchmark: start-up time, issue #18)."""
    if name in ("BenchmarkValue", "benchmark_values"):
        from rhodec_mav.domains import published_values

        return getattr(published_values, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""The paper's Table II: total reward of 51-decision episodes under periodic communication.

For each episode e (world seed :func:`~rhodec_mav.experiments.simulate.episode_seed`
(S, e), the same for every row: common random numbers) and each row:

* ``optimal_c{c}`` for c = 1, 2, 3: at every step t ≡ 0 (mod c) an optimal horizon-h policy
  (h = 3; the mission's exact planner, MAA* by default, a fresh instance per solve so that no
  memo carries over between solves) is computed from b_t given the shared joint history and
  applied for the next c decisions, each agent acting on its own observations since t;
* ``cameras_only``, ``fixed_roles_cr``/``_rc``, ``turn_taking_cr``/``_rc``: the heuristic
  policies applied by absolute step over the whole episode (never restarted);
* ``random``: a uniformly random action per agent per step (its own seeded streams).

The episode's total reward is Σ_{t<T} ρ(b_t, a_t) with b_t the joint belief given the true
joint history (objective ``paper``;
:meth:`~rhodec_mav.experiments.simulate.SimulatedEpisode.total` for the others). Rows report
the mean ± the 95 % CI half-width over episodes; ``fixed_roles`` and ``turn_taking`` pool
both orders.

A :class:`~rhodec_mav.experiments.readings.Reading` varies the parts of the protocol the paper
leaves open: the world's target status per episode (``world_status``, independent of the
planner's b0), the belief and objective of each re-plan, the horizon near the end of the
episode and the reward term of the score. The default reading is the protocol above.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from rhodec_mav.experiments.common import ExperimentSource
from rhodec_mav.experiments.parallel import Executor, Progress, parallel_map
from rhodec_mav.experiments.readings import (
    Reading,
    ReadingPlanner,
    world_initial_distribution,
)
from rhodec_mav.experiments.simulate import (
    RandomTeamController,
    TeamController,
    episode_seed,
    heuristic_controller,
    simulate_episode,
)
from rhodec_mav.experiments.stats import Summary, summarize
from rhodec_mav.model import Objective, RhoDecPOMDP

#: The paper's Table II (mean, 95 % CI half-width), objective as in its Eq. for V.
PAPER_TABLE_II: dict[str, tuple[float, float]] = {
    "optimal_c1": (-89.9, 1.2),
    "optimal_c2": (-90.1, 1.6),
    "optimal_c3": (-89.8, 1.2),
    "cameras_only": (-96.6, 2.0),
    "fixed_roles": (-95.0, 1.5),
    "turn_taking": (-90.7, 1.4),
    "random": (-104.2, 2.1),
}

HEURISTIC_ROWS = (
    "cameras_only", "fixed_roles_cr", "fixed_roles_rc", "turn_taking_cr", "turn_taking_rc",
)

#: Pooled rows: both orders of a pair.
POOLED_ROWS: dict[str, tuple[str, str]] = {
    "fixed_roles": ("fixed_roles_cr", "fixed_roles_rc"),
    "turn_taking": ("turn_taking_cr", "turn_taking_rc"),
}


def optimal_row(period: int) -> str:
    return f"optimal_c{period}"


def row_names(periods: Sequence[int] = (1, 2, 3)) -> tuple[str, ...]:
    """The simulated rows in table order (pooled rows are derived, not simulated)."""
    return (*(optimal_row(c) for c in periods), *HEURISTIC_ROWS, "random")


def display_rows(periods: Sequence[int] = (1, 2, 3)) -> tuple[str, ...]:
    """Rows as printed: optimal, cameras only, each pair's two orders then pooled, random."""
    return (
        *(optimal_row(c) for c in periods),
        "cameras_only",
        "fixed_roles_cr",
        "fixed_roles_rc",
        "fixed_roles",
        "turn_taking_cr",
        "turn_taking_rc",
        "turn_taking",
        "random",
    )


@dataclass(frozen=True)
class EpisodeResult:
    """One episode of one row, as written to the per-episode CSV/JSON."""

    row: str
    episode: int
    seed: int
    total: float
    initial_state: int
    status: str
    expected_reward_sum: float
    state_reward_sum: float
    uncertainty_sum: float
    final_uncertainty: float
    mean_entropy_bits: float
    radar_uses: int
    solves: int
    solve_seconds: float


# ---- worker side ------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(source: ExperimentSource, horizon: int) -> None:
    mission, model = source.load()
    _WORKER.clear()
    _WORKER.update(mission=mission, model=model, horizon=horizon)


def make_controller(
    row: str,
    model: RhoDecPOMDP,
    horizon: int,
    planner_factory: Callable[[], Any] | None = None,
    reading: Reading | None = None,
    steps: int = 51,
) -> TeamController:
    """The controller of a simulated row (see the module docstring). ``planner_factory``
    makes a fresh planner for every solve (default ``MAAStar()``; the mission's ``planner``);
    ``reading`` and ``steps`` set how the optimal rows re-plan (:class:`ReadingPlanner`)."""
    if row.startswith("optimal_c"):
        if planner_factory is None:
            from rhodec_mav.planners import MAAStar

            planner_factory = MAAStar
        period = int(row.removeprefix("optimal_c"))
        return ReadingPlanner(planner_factory, horizon, period, reading or Reading(), steps,
                              name=row)
    if row == "random":
        return RandomTeamController()
    return heuristic_controller(row, model)


def status_of(model: RhoDecPOMDP, state: int) -> str:
    """The target status in a state's name (``l2-hostile`` → ``hostile``), else ``all``."""
    names = model.state_names or ()
    name = names[state] if state < len(names) else ""
    return name.rsplit("-", 1)[1] if "-" in name else "all"


def run_one(task: tuple[str, int, int, int, Reading]) -> EpisodeResult:
    """Simulate (row, episode index, world seed, steps, reading) in this worker."""
    row, episode, seed, steps, reading = task
    model: RhoDecPOMDP = _WORKER["model"]
    mission = _WORKER["mission"]
    controller = make_controller(row, model, _WORKER["horizon"],
                                 getattr(mission, "planner", None), reading, steps)
    world_b0 = world_initial_distribution(model, reading.world_status)
    ep = simulate_episode(model, controller, seed, steps, world_b0=world_b0)
    T = ep.steps
    radar = int(np.sum(ep.actions == 1))
    total = ep.total(model.objective)
    state_sum = float(np.dot(model.discount ** np.arange(T), ep.state_reward))
    if reading.score == "state":
        total += state_sum - float(np.dot(model.discount ** np.arange(T), ep.expected_reward))
    return EpisodeResult(
        row=row,
        episode=episode,
        seed=seed,
        total=total,
        initial_state=int(ep.states[0]),
        status=status_of(model, int(ep.states[0])),
        expected_reward_sum=float(ep.expected_reward.sum()),
        state_reward_sum=float(ep.state_reward.sum()),
        uncertainty_sum=float(ep.uncertainty[:T].sum()),
        final_uncertainty=float(ep.uncertainty[T]),
        mean_entropy_bits=float(ep.entropy_bits[:T].mean()) if T else float("nan"),
        radar_uses=radar,
        solves=len(ep.plans),
        solve_seconds=float(sum(p.solve_seconds for p in ep.plans)),
    )


# ---- driver -----------------------------------------------------------------------------
@dataclass
class Table2Result:
    """All episodes of every row, with the settings and timing of the run."""

    mission: str
    objective: str
    horizon: int
    periods: tuple[int, ...]
    episodes: int
    steps: int
    seed: int
    workers: int
    wall_seconds: float
    episodes_by_row: dict[str, list[EpisodeResult]] = field(default_factory=dict)
    reading: Reading = field(default_factory=Reading)

    @property
    def world_status(self) -> str:
        return self.reading.world_status

    def returns(self, row: str) -> np.ndarray:
        """Per-episode totals of a simulated row, or of both orders for a pooled row."""
        if row in POOLED_ROWS:
            return np.concatenate([self.returns(r) for r in POOLED_ROWS[row]])
        return np.array([e.total for e in self.episodes_by_row[row]], dtype=float)

    def statuses(self, row: str) -> list[str]:
        if row in POOLED_ROWS:
            return [s for r in POOLED_ROWS[row] for s in self.statuses(r)]
        return [e.status for e in self.episodes_by_row[row]]

    def summary(self, row: str) -> Summary:
        return summarize(self.returns(row))

    def summary_by_status(self, row: str) -> dict[str, Summary]:
        x, st = self.returns(row), np.array(self.statuses(row))
        return {s: summarize(x[st == s]) for s in sorted(set(st.tolist()))}

    def rows(self) -> tuple[str, ...]:
        return display_rows(self.periods)

    @property
    def total_solves(self) -> int:
        return sum(e.solves for eps in self.episodes_by_row.values() for e in eps)

    @property
    def total_solve_seconds(self) -> float:
        return sum(e.solve_seconds for eps in self.episodes_by_row.values() for e in eps)

    def paired_difference(self, row: str, other: str) -> Summary:
        """Mean ± 95 % CI of the per-episode difference row − other (same seeds)."""
        a = {e.episode: e.total for e in self.episodes_by_row[row]}
        b = {e.episode: e.total for e in self.episodes_by_row[other]}
        return summarize([a[k] - b[k] for k in sorted(a) if k in b])

    def to_json(self) -> dict[str, Any]:
        return {
            "mission": self.mission,
            "objective": self.objective,
            "world_status": self.world_status,
            "reading": asdict(self.reading),
            "reading_label": self.reading.label(),
            "horizon": self.horizon,
            "communication_periods": list(self.periods),
            "episodes": self.episodes,
            "steps": self.steps,
            "seed": self.seed,
            "workers": self.workers,
            "wall_seconds": self.wall_seconds,
            "total_solves": self.total_solves,
            "total_solve_seconds": self.total_solve_seconds,
            "summary": {
                row: {
                    **asdict(self.summary(row)),
                    "paper": PAPER_TABLE_II.get(row),
                    "by_status": {k: asdict(v) for k, v in self.summary_by_status(row).items()},
                }
                for row in self.rows()
            },
            "episodes_by_row": {
                row: [asdict(e) for e in eps] for row, eps in self.episodes_by_row.items()
            },
        }


def run_table2(
    source: ExperimentSource,
    *,
    horizon: int = 3,
    periods: Sequence[int] = (1, 2, 3),
    episodes: int = 50,
    steps: int = 51,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = False,
    reading: Reading | None = None,
    executor: Executor | None = None,
) -> Table2Result:
    """Simulate every row of Table II for ``episodes`` episodes of ``steps`` decisions.

    Episode e of every row uses world seed ``episode_seed(seed, e)``. Tasks are (row,
    episode) pairs, run on ``workers`` processes (or on the Dask workers of ``executor``,
    see :func:`~rhodec_mav.experiments.parallel.parallel_map`); the result does not depend
    on ``workers`` or on the executor (only ``workers`` and the timings record them).
    ``reading`` (default ``Reading()``, the documented protocol) sets the world's
    target status, what the optimal rows plan from and with, and the score's reward term.
    """
    reading = reading or Reading()
    periods = tuple(int(c) for c in periods)
    for c in periods:
        if not 1 <= c <= horizon:
            raise ValueError(f"communication period c = {c} must satisfy 1 ≤ c ≤ h = {horizon}")
    if episodes < 1 or steps < 1:
        raise ValueError("episodes and steps must be ≥ 1")
    mission, model = source.load()
    world_initial_distribution(model, reading.world_status)  # fail now, not in a worker
    rows = row_names(periods)
    tasks: list[tuple[str, int, int, int, Reading]] = []
    weights: list[float] = []
    for row in rows:  # optimal rows first: they are the expensive ones
        if row.startswith("optimal_c"):
            c = int(row.removeprefix("optimal_c"))
            w = float(-(-steps // c))  # the number of solves in the episode
        else:
            w = 0.02 * steps
        for e in range(episodes):
            tasks.append((row, e, episode_seed(seed, e), steps, reading))
            weights.append(float(w))
    bar = Progress("table2", sum(weights), enabled=progress)
    t0 = time.perf_counter()
    stats: dict[str, Any] = {}
    results = parallel_map(
        run_one,
        tasks,
        workers=workers,
        initializer=_init_worker,
        initargs=(source, horizon),
        progress=bar,
        weights=weights,
        executor=executor,
        stats=stats,
    )
    n_workers = int(stats["workers"])
    wall = time.perf_counter() - t0
    bar.close()
    by_row: dict[str, list[EpisodeResult]] = {row: [] for row in rows}
    for r in results:
        by_row[r.row].append(r)
    return Table2Result(
        mission=str(getattr(mission, "name", source.mission_path)),
        objective=Objective.parse(model.objective).value,
        horizon=int(horizon),
        periods=periods,
        episodes=int(episodes),
        steps=int(steps),
        seed=int(seed),
        workers=n_workers,
        wall_seconds=wall,
        episodes_by_row=by_row,
        reading=reading,
    )


ROW_LABELS: dict[str, str] = {
    "cameras_only": "Cameras only",
    "fixed_roles_cr": "Fixed roles (cam/radar)",
    "fixed_roles_rc": "Fixed roles (radar/cam)",
    "fixed_roles": "Fixed roles (pooled)",
    "turn_taking_cr": "Turn-taking (cam first)",
    "turn_taking_rc": "Turn-taking (radar first)",
    "turn_taking": "Turn-taking (pooled)",
    "random": "Random",
}


def row_label(row: str) -> str:
    if row.startswith("optimal_c"):
        return f"Optimal h=3, c={row.removeprefix('optimal_c')}"
    return ROW_LABELS.get(row, row)


def format_table2(result: Table2Result) -> str:
    """The table printed by ``rhodec-gcs experiment table2``: ours beside the paper's."""
    statuses = sorted({e.status for eps in result.episodes_by_row.values() for e in eps})
    head = f"{'Policy':<28} {'c':>2} {'n':>4} {'ours: mean ± 95% CI':>20} {'paper':>15}"
    for s in statuses:
        head += f" {s + ' (n)':>20}"
    lines = [
        f"Table II — mission {result.mission}, objective {result.objective}, h = {result.horizon}, "
        f"{result.episodes} episodes × {result.steps} steps, seed {result.seed}; "
        f"{result.reading.label()} (planner's b0: the mission's)",
        head,
        "-" * len(head),
    ]
    for row in result.rows():
        s = result.summary(row)
        c = row.removeprefix("optimal_c") if row.startswith("optimal_c") else "-"
        paper = PAPER_TABLE_II.get(row)
        paper_s = f"{paper[0]:.1f} ± {paper[1]:.1f}" if paper else ""
        line = f"{row_label(row):<28} {c:>2} {s.n:>4} {s.format():>20} {paper_s:>15}"
        by = result.summary_by_status(row)
        for st in statuses:
            v = by.get(st)
            line += f" {(v.format() + f' ({v.n})') if v and v.n else '':>20}"
        lines.append(line)
    lines.append(
        f"wall clock {result.wall_seconds:.1f} s on {result.workers} worker(s); "
        f"{result.total_solves} optimal solves, {result.total_solve_seconds:.1f} s solving in total"
    )
    return "\n".join(lines)


def markdown_table2(result: Table2Result) -> str:
    """The Markdown table of docs/reproduction.md (``table2.md`` of every run): per row n,
    mean ± 95 % CI, sd, the paper's value and ours − paper; one mean ± CI (n) column per
    target status when the episodes have more than one."""
    statuses = sorted({e.status for eps in result.episodes_by_row.values() for e in eps})
    split = statuses if len(statuses) > 1 else []
    head = ["Policy", "c", "n", "ours: mean ± 95 % CI", "sd", "paper", "ours − paper",
            *(f"target {s}" for s in split)]
    lines = ["| " + " | ".join(head) + " |",
             "|---|" + "---:|" * (len(head) - 1)]
    for row in result.rows():
        s = result.summary(row)
        paper = PAPER_TABLE_II.get(row)
        c = row.removeprefix("optimal_c") if row.startswith("optimal_c") else "-"
        cells = [row_label(row), c, str(s.n), s.format(), f"{s.std:.1f}",
                 f"{paper[0]:.1f} ± {paper[1]:.1f}" if paper else "",
                 f"{s.mean - paper[0]:+.1f}" if paper else ""]
        by = result.summary_by_status(row)
        cells += [f"{by[st].format()} ({by[st].n})" if st in by else "" for st in split]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

"""The simulated sector-tracking experiment (Lauri et al., ICRA 2017, Section VI; design.md §4).

One episode (seed σ) of ``steps`` 1-second steps t = 0..steps−1:

1. Target (state x_t ∈ R², v_t ∈ R²): x_0 = ``target_start``, heading of v_0 uniform, |v| =
   ``target_speed``. Step: v' = v + a·Δt with a ~ N(0, σ_a² I), then rescaled to |v'| =
   ``target_speed`` (the heading performs a random walk, the speed stays "about 0.15 m/s"),
   x' = x + ½(v + v')Δt, reflected at the box walls (the velocity component flips).
2. Each observer k chooses a sector a^k of its fan (sector_tracking.sector_fan) anchored at the
   KF mean at the last planning step (``fan_anchor = "plan"``, every c steps, the same for all
   policies so the ρDec-POMDP's geometry is exact over a period; ``"step"`` re-anchors each step).
3. Sensor of observer k about x_{t+1}, with f_k the overlapped fraction of its sector: with
   probability f_k the data are *corrupted*: detected with probability ½, at a point uniform in
   the sector; otherwise nominal: if x_{t+1} is in the sector, detected with 1 − p_fn at
   x_{t+1} + N(0, σ_fix² I), else a false positive with p_fp at a point uniform in the sector.
   Marginally P(detected) = 1 − p_fn,k(a) or p_fp,k(a) of the planning model, exactly.
4. The KF (filterpy ``KalmanFilter``, constant velocity, Δt = 1 s, white acceleration σ_a) is
   predicted and updated with each detection whose point lies inside the chosen sector and
   passes the χ² gate (corrupted and false detections are fed as they come). The observation
   is z^k = 1 iff observer k detected a point inside its chosen sector, *before* the gate: the
   planning model's "detected" and what a running agent (which has no KF) can observe.
   The all-data KF is updated with both observers' true fixes x_{t+1} + N(0, σ_fix² I) (the
   same noise draws) every step, regardless of sectors, misses and interference.

Random numbers (common random numbers): every draw comes from
``numpy.random.Generator(SeedSequence([seed, step, purpose, TAG]))`` with one purpose for the
target and one per observer's sensor; each sensor draws (u_corrupt, u_detect, n_x, n_y, u_r,
u_θ) in that order at every step, used or not, so all policies face the same trajectory and
the same sensor noise. The random policy uses :func:`rhodec_mav.sampling.action_stream`.

Reported per policy and seed: the differential entropy of the KF position estimate after each
step, H_t = ½ ln((2πe)² det Σ_pos) (nats), its mean over t = 1..steps; steps with interference
(at least one observer's data corrupted), steps with overlapping sectors; the sum over t of
‖μ_t − μ_t^all‖² (m²) against the all-data KF and against the true position.

Policies: ``rho`` (ρDec-POMDP, objective ``each_step_and_final``), ``rho_paper`` (objective
``paper``: the last of the h choices does not affect the value, so ties are broken by the
planner), ``sweep`` (observer 1 a1..a5 cyclically, observer 2 a5..a1), ``random``, and
``all_data`` (the reference KF).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from rhodec_mav.domains.sector_kf import gated, make_kf, position_entropy, project_to_box
from rhodec_mav.domains.sector_simulation import SectorTrajectory, make_world, sense
from rhodec_mav.domains.sector_tracking import (
    Estimate,
    Sector,
    SectorTrackingParams,
    overlap_area,
    sector_fan,
    sector_tracking_model,
)
from rhodec_mav.experiments.parallel import Executor
from rhodec_mav.experiments.stats import Summary, summarize
from rhodec_mav.sampling import action_stream

#: Policies compared by default (``all_data`` is the reference KF).
POLICIES = ("rho", "rho_paper", "sweep", "random", "all_data")
POLICY_LABELS = {
    "rho": "ρDec-POMDP (each_step_and_final)",
    "rho_paper": "ρDec-POMDP (paper)",
    "sweep": "sweep heuristic",
    "random": "random",
    "all_data": "all-data KF",
}
#: The paper's real-robot figures (Sec. VI): SSE vs the all-data KF and interference steps.
PAPER_FIGURES = {"rho": (143.4, 2), "sweep": (178.4, 41), "random": (519.7, 5)}

# ---------------------------------------------------------------------------------------------
# Controllers
# ---------------------------------------------------------------------------------------------
class SectorController:
    """Chooses (a^1, a^2) each step; ``observe`` receives each observer's z^k."""

    name = "controller"

    def plan(self, t: int, estimate: Estimate, anchor: np.ndarray) -> None:
        """Called at every planning step (t % c == 0) before ``act``."""

    def act(self, t: int) -> tuple[int, int]:
        raise NotImplementedError

    def observe(self, t: int, z: tuple[int, int]) -> None:
        """Own observations z^k ∈ {0, 1} after step t."""


class SweepController(SectorController):
    """Observer 1 cycles a1..a5, observer 2 a5..a1."""

    name = "sweep"

    def __init__(self, n_sectors: int = 5) -> None:
        self.n = n_sectors

    def act(self, t: int) -> tuple[int, int]:
        j = t % self.n
        return (j, self.n - 1 - j)


class RandomSectorController(SectorController):
    """Uniform sectors from ``action_stream(seed, t, k)``."""

    name = "random"

    def __init__(self, seed: int, n_sectors: int = 5) -> None:
        self.seed, self.n = seed, n_sectors

    def act(self, t: int) -> tuple[int, int]:
        a1, a2 = (int(action_stream(self.seed, t, k).integers(self.n)) for k in range(2))
        return (a1, a2)


class RhoController(SectorController):
    """Plans the h-step ρDec-POMDP at each planning step and follows it with own histories."""

    def __init__(self, params: SectorTrackingParams, objective: str, name: str,
                 deadline: float | None = None,
                 planner_factory: Callable[[], Any] | None = None) -> None:
        from rhodec_mav.planners import MAAStar

        self.params = replace(params, objective=objective)
        self.name = name
        self.deadline = deadline
        self.planner_factory = planner_factory or MAAStar
        self.solve_seconds: list[float] = []
        self.build_seconds: list[float] = []
        self.gaps: list[float] = []
        self.policy: Any = None
        self.histories: list[list[int]] = [[], []]

    def plan(self, t: int, estimate: Estimate, anchor: np.ndarray) -> None:
        from rhodec_mav.planners import solve

        t0 = time.perf_counter()
        sm = sector_tracking_model(self.params, estimate, anchor)
        t1 = time.perf_counter()
        sol = solve(self.planner_factory(), sm.model, self.params.horizon, deadline=self.deadline)
        t2 = time.perf_counter()
        self.build_seconds.append(t1 - t0)
        self.solve_seconds.append(t2 - t1)
        self.gaps.append(float(sol.gap))
        self.policy = sol.policy
        self.histories = [[], []]

    def act(self, t: int) -> tuple[int, int]:
        stage = len(self.histories[0])
        if stage >= self.policy.horizon:  # c > h cannot happen; keep the last stage's rule
            stage = self.policy.horizon - 1
            hist = [h[:stage] for h in self.histories]
        else:
            hist = self.histories
        a1, a2 = self.policy.actions(hist)
        return (int(a1), int(a2))

    def observe(self, t: int, z: tuple[int, int]) -> None:
        for k in range(2):
            self.histories[k].append(int(z[k]))


def make_controller(name: str, params: SectorTrackingParams, seed: int,
                    deadline: float | None = None) -> SectorController:
    if name == "rho":
        return RhoController(params, params.objective, "rho", deadline)
    if name == "rho_paper":
        return RhoController(params, "paper", "rho_paper", deadline)
    if name == "sweep":
        return SweepController(params.n_sectors)
    if name == "random":
        return RandomSectorController(seed, params.n_sectors)
    raise ValueError(f"unknown policy {name!r} (known: {', '.join(POLICIES)})")


# ---------------------------------------------------------------------------------------------
# Episodes
# ---------------------------------------------------------------------------------------------
@dataclass
class SectorEpisode:
    """One policy on one seed. Arrays over t = 0..steps (index 0 = the initial estimate)."""

    policy: str
    seed: int
    entropy: np.ndarray
    means: np.ndarray
    actions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=int))
    interference: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    overlap: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    fed: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=bool))
    solve_seconds: list[float] = field(default_factory=list)
    build_seconds: list[float] = field(default_factory=list)
    gaps: list[float] = field(default_factory=list)
    sse_all: float = 0.0
    sse_truth: float = 0.0

    @property
    def mean_entropy(self) -> float:
        return float(np.mean(self.entropy[1:]))

    @property
    def interference_steps(self) -> int:
        return int(np.sum(self.interference))

    @property
    def overlap_steps(self) -> int:
        return int(np.sum(self.overlap))

    @property
    def fixes(self) -> int:
        return int(np.sum(self.fed))


def run_all_data(params: SectorTrackingParams, world: SectorTrajectory, seed: int) -> SectorEpisode:
    """The reference KF: both observers' true fixes every step."""
    kf = make_kf(params)
    n = len(world.positions) - 1
    ent = np.zeros(n + 1)
    means = np.zeros((n + 1, 2))
    ent[0], means[0] = position_entropy(kf.P), kf.x[:2, 0]
    for t in range(n):
        kf.predict()
        x = world.positions[t + 1]
        for k in range(2):
            nx, ny = world.draws[t + 1, k, 2:4]
            kf.update((x + params.fix_sigma * np.array([nx, ny])).reshape(2, 1))
        ent[t + 1], means[t + 1] = position_entropy(kf.P), kf.x[:2, 0]
    sse_truth = float(np.sum((means[1:] - world.positions[1:]) ** 2))
    return SectorEpisode("all_data", seed, ent, means, sse_truth=sse_truth,
                   fed=np.ones((n, 2), dtype=bool))


def run_episode(params: SectorTrackingParams, world: SectorTrajectory,
                controller: SectorController, seed: int, reference: SectorEpisode | None = None,
                period: int | None = None) -> SectorEpisode:
    """``controller`` on ``world`` (module docstring); SSE against ``reference`` if given."""
    c = params.horizon if period is None else period
    kf = make_kf(params)
    n = len(world.positions) - 1
    ent, means = np.zeros(n + 1), np.zeros((n + 1, 2))
    ent[0], means[0] = position_entropy(kf.P), kf.x[:2, 0]
    actions = np.zeros((n, 2), dtype=int)
    interference = np.zeros(n, dtype=bool)
    overlap = np.zeros(n, dtype=bool)
    fed = np.zeros((n, 2), dtype=bool)
    anchor = kf.x[:2, 0].copy()
    fans: list[list[Sector]] = [sector_fan(params, k, anchor) for k in range(2)]
    overlap_cache: dict[tuple[int, int], float] = {}
    for t in range(n):
        if t % c == 0 or params.fan_anchor == "step":
            anchor = kf.x[:2, 0].copy()
            fans = [sector_fan(params, k, anchor) for k in range(2)]
            overlap_cache = {}
        if t % c == 0:
            controller.plan(t, Estimate(kf.x[:, 0].copy(), kf.P.copy()), anchor)
        a = controller.act(t)
        actions[t] = a
        sectors = (fans[0][a[0]], fans[1][a[1]])
        if a not in overlap_cache:
            overlap_cache[a] = overlap_area(*sectors)
        inter = overlap_cache[a]
        overlap[t] = inter > 0.0
        kf.predict()
        x = world.positions[t + 1]
        z = [0, 0]
        for k in range(2):
            frac = min(1.0, inter / sectors[k].area)
            rep = sense(params, sectors[k], x, frac, world.draws[t + 1, k])
            interference[t] |= rep.corrupted
            # z^k: detected inside the chosen sector, before the KF's gate (the observation
            # the planning model, and the running agents, have; docs/sector_tracking.md)
            z[k] = int(rep.fed)
            if rep.fed and gated(kf, rep.point, params.gate):
                assert rep.point is not None
                kf.update(rep.point.reshape(2, 1))
                fed[t, k] = True
        if params.project_to_box:
            project_to_box(kf, params.box)
        controller.observe(t, (z[0], z[1]))
        ent[t + 1], means[t + 1] = position_entropy(kf.P), kf.x[:2, 0]
    ep = SectorEpisode(controller.name, seed, ent, means, actions, interference, overlap, fed)
    ep.sse_truth = float(np.sum((means[1:] - world.positions[1:]) ** 2))
    if reference is not None:
        ep.sse_all = float(np.sum((means[1:] - reference.means[1:]) ** 2))
    if isinstance(controller, RhoController):
        ep.solve_seconds = list(controller.solve_seconds)
        ep.build_seconds = list(controller.build_seconds)
        ep.gaps = list(controller.gaps)
    return ep


def run_seed(params: SectorTrackingParams, seed: int, policies: Sequence[str] = POLICIES,
             steps: int | None = None, deadline: float | None = None) -> dict[str, SectorEpisode]:
    """Every policy on the same world of ``seed``."""
    world = make_world(params, seed, steps)
    ref = run_all_data(params, world, seed)
    out: dict[str, SectorEpisode] = {}
    for name in policies:
        if name == "all_data":
            out[name] = ref
            continue
        ctrl = make_controller(name, params, seed, deadline)
        out[name] = run_episode(params, world, ctrl, seed, ref)
    return out


# ---------------------------------------------------------------------------------------------
# Runner and summaries
# ---------------------------------------------------------------------------------------------
METRICS = ("mean_entropy", "interference_steps", "overlap_steps", "sse_all", "sse_truth", "fixes")


@dataclass
class SectorsResult:
    """All episodes of a run: ``episodes[policy]`` in seed order."""

    params: SectorTrackingParams
    seeds: list[int]
    policies: list[str]
    episodes: dict[str, list[SectorEpisode]]
    wall_seconds: float = 0.0

    def metric(self, policy: str, name: str) -> np.ndarray:
        return np.array([float(getattr(e, name)) for e in self.episodes[policy]])

    def summary(self, policy: str, name: str) -> Summary:
        return summarize(self.metric(policy, name))

    def entropy_curves(self, policy: str) -> np.ndarray:
        """H[seed, t]."""
        return np.stack([e.entropy for e in self.episodes[policy]])

    def solve_seconds(self, policy: str = "rho") -> np.ndarray:
        return np.array([s for e in self.episodes.get(policy, []) for s in e.solve_seconds])

    def build_seconds(self, policy: str = "rho") -> np.ndarray:
        return np.array([s for e in self.episodes.get(policy, []) for s in e.build_seconds])

    def paired_difference(self, policy: str, other: str, name: str) -> Summary:
        return summarize(self.metric(policy, name) - self.metric(other, name))

    def to_json(self) -> dict[str, Any]:
        from dataclasses import asdict

        out: dict[str, Any] = {
            "experiment": "sectors",
            "params": {k: list(v) if isinstance(v, tuple) else v
                       for k, v in asdict(self.params).items()},
            "seeds": self.seeds,
            "wall_seconds": self.wall_seconds,
            "paper": {k: {"sse_all": v[0], "interference_steps": v[1]}
                      for k, v in PAPER_FIGURES.items()},
            "summary": {},
            "solve_seconds": {},
        }
        for p in self.policies:
            out["summary"][p] = {
                m: {"mean": s.mean, "ci95": s.ci95, "std": s.std, "n": s.n}
                for m in METRICS for s in [self.summary(p, m)]
            }
            st = self.solve_seconds(p)
            if st.size:
                out["solve_seconds"][p] = timing_summary(st)
        return out


def timing_summary(seconds: np.ndarray) -> dict[str, float]:
    s = np.asarray(seconds, dtype=float)
    return {"n": int(s.size), "median": float(np.median(s)), "p95": float(np.percentile(s, 95)),
            "max": float(s.max()), "mean": float(s.mean())}


def _run_seed_task(task: tuple[SectorTrackingParams, int, tuple[str, ...], float | None]
                   ) -> dict[str, SectorEpisode]:
    params, seed, policies, deadline = task
    return run_seed(params, seed, policies, deadline=deadline)


def run_sectors(params: SectorTrackingParams | None = None, seeds: Sequence[int] = range(10),
                policies: Sequence[str] = POLICIES, steps: int | None = None,
                deadline: float | None = None,
                progress: bool = False, workers: int | None = 1,
                executor: Executor | None = None) -> SectorsResult:
    """Every policy on every seed (each seed's world is shared by all policies). ``progress``:
    the bar with ETA of ``parallel.Progress`` on stderr; ``workers``: processes, one seed per
    task (None: all cores). Draws are keyed by (seed, step, purpose) and results come back in
    seed order, so they do not depend on ``workers`` or on ``executor`` (the process pool
    or Dask, see :func:`~rhodec_mav.experiments.parallel.parallel_map`; the anytime
    ``deadline`` aside)."""
    from rhodec_mav.experiments.parallel import Progress, parallel_map

    params = params or SectorTrackingParams()
    if steps is not None:
        params = replace(params, steps=steps)
    t0 = time.perf_counter()
    episodes: dict[str, list[SectorEpisode]] = {p: [] for p in policies}
    seeds = list(seeds)
    bar = Progress("sectors", len(seeds), enabled=bool(progress))
    results = parallel_map(_run_seed_task,
                           [(params, seed, tuple(policies), deadline) for seed in seeds],
                           workers=workers, progress=bar, executor=executor)
    bar.close()
    for res in results:
        for name, ep in res.items():
            episodes[name].append(ep)
    return SectorsResult(params, seeds, list(policies), episodes, time.perf_counter() - t0)


def format_sectors(result: SectorsResult) -> str:
    """The table: mean ± 95% CI over seeds, beside the paper's real-robot figures."""
    n = len(result.seeds)
    lines = [
        f"Sector tracking (Sec. VI, simulated): {n} seeds, {result.params.steps} steps, "
        f"h = {result.params.horizon}, c = {result.params.horizon}; mean ± 95% CI over seeds",
        f"{'policy':<34}{'mean H [nats]':>16}{'interference':>15}{'overlap':>13}"
        f"{'SSE vs all [m²]':>18}{'SSE vs true':>15}{'fixes':>13}   paper SSE / interf.",
    ]
    for p in result.policies:
        cells = [result.summary(p, m) for m in METRICS]
        paper = PAPER_FIGURES.get(p)
        ptxt = f"{paper[0]:.1f} / {paper[1]}" if paper else ("(reference)" if p == "all_data"
                                                             else "—")
        lines.append(
            f"{POLICY_LABELS.get(p, p):<34}{cells[0].format(3):>16}{cells[1].format(1):>15}"
            f"{cells[2].format(1):>13}{cells[3].format(2):>18}{cells[4].format(2):>15}"
            f"{cells[5].format(1):>13}   {ptxt}"
        )
    for p in ("rho", "rho_paper"):
        if p in result.policies and "sweep" in result.policies:
            dh = result.paired_difference(p, "sweep", "mean_entropy")
            di = result.paired_difference(p, "sweep", "interference_steps")
            lines.append(f"paired {p} − sweep: mean H {dh.format(3)} nats, interference "
                         f"{di.format(1)} steps")
    for p in ("rho", "rho_paper"):
        st = result.solve_seconds(p)
        if st.size:
            ts = timing_summary(st)
            bt = timing_summary(result.build_seconds(p))
            lines.append(
                f"{p}: solve per planning step (n = {ts['n']}): "
                f"median {ts['median'] * 1e3:.0f} ms, "
                f"p95 {ts['p95'] * 1e3:.0f} ms, max {ts['max'] * 1e3:.0f} ms; model build median "
                f"{bt['median'] * 1e3:.0f} ms (step period {result.params.dt:g} s)"
            )
    lines.append("The paper's figures are from its real-robot run (units not stated); they are "
                 "shown for comparison, not as targets.")
    return "\n".join(lines)


#: The mission file ``experiment sectors`` reads unless told otherwise.
DEFAULT_SECTOR_MISSION = "missions/sector_tracking.toml"


def params_from_mission(path: str | None = None) -> SectorTrackingParams:
    """The domain parameters of a sector-tracking mission file, with the mission's horizon and
    objective (``[mission]`` wins over ``[domain]``)."""
    from pathlib import Path

    from rhodec_mav.mission import MissionError, load_mission

    p = Path(path) if path is not None else Path(DEFAULT_SECTOR_MISSION)
    mission = load_mission(p)  # missions/NAME.toml falls back to the packaged mission
    if mission.domain_kind != "sector_tracking":
        raise MissionError(
            f"{p}: domain.kind is {mission.domain_kind!r}, expected 'sector_tracking'")
    params = SectorTrackingParams.from_mapping(mission.domain_params)
    return replace(params, horizon=mission.horizon, objective=mission.objective.value)


#: Fewest seeds for which the entropy plot draws a 95 % CI band (below it: lines only).
MIN_SEEDS_FOR_CI = 10


def entropy_band(H: np.ndarray) -> np.ndarray | None:
    """Half-width t_{0.975, n−1}·s/√n of the 95 % CI of the mean of H[seed, t] per t, or None
    with fewer than ``MIN_SEEDS_FOR_CI`` seeds (no CI is drawn then)."""
    from rhodec_mav.experiments.stats import student_t_quantile

    n = H.shape[0]
    if n < MIN_SEEDS_FOR_CI:
        return None
    return student_t_quantile(0.975, n - 1) * H.std(axis=0, ddof=1) / math.sqrt(n)

"""The paper's Fig. 2: values of the optimal and heuristic policies versus P(target neutral).

For each p in the sweep, b0 is uniform over the L locations with P(neutral) = p:
b0(neutral, l) = p / L, b0(hostile, l) = (1 − p) / L
(:func:`rhodec_mav.domains.mav_tracking.uniform_location_belief`), and for horizon h (3):

* ``optimal``   — V* = value of ``solve(MAAStar(), model, h, b0)`` (exact, the MAA* optimum);
* each heuristic π — V(π) = ``evaluate(model, heuristic_policy(model, name, h), b0)``;
* ``random``    — the exact value of uniformly random actions at every step.

All values are exact expectations (no sampling) under the model's objective.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rhodec_mav.domains.mav_tracking import uniform_location_belief
from rhodec_mav.experiments.common import ExperimentSource
from rhodec_mav.experiments.parallel import Executor, Progress, parallel_map
from rhodec_mav.model import Objective, RhoDecPOMDP

FIG2_POLICIES = (
    "optimal",
    "cameras_only",
    "fixed_roles_cr",
    "fixed_roles_rc",
    "turn_taking_cr",
    "turn_taking_rc",
    "random",
)

FIG2_LABELS: dict[str, str] = {
    "optimal": "optimal (MAA*)",
    "cameras_only": "1: cameras only",
    "fixed_roles_cr": "2: fixed roles, MAV1 camera / MAV2 radar",
    "fixed_roles_rc": "3: fixed roles, MAV1 radar / MAV2 camera",
    "turn_taking_cr": "4: turn-taking, MAV1 camera first",
    "turn_taking_rc": "5: turn-taking, MAV1 radar first",
    "random": "random",
}


def default_p_values(step: float = 0.05) -> np.ndarray:
    """0, step, 2·step, …, 1 (21 points for step 0.05), rounded to 10 decimals."""
    n = int(round(1.0 / step))
    if abs(n * step - 1.0) > 1e-9:
        raise ValueError(f"the sweep step must divide 1, got {step}")
    return np.round(np.linspace(0.0, 1.0, n + 1), 10)


def n_locations(model: RhoDecPOMDP) -> int:
    """L of the MAV domain's state layout s = status·L + l (|S| = 2L)."""
    if model.n_states % 2:
        raise ValueError(f"{model.name}: Fig. 2 needs the MAV tracking layout (|S| = 2L)")
    return model.n_states // 2


def point_values(model: RhoDecPOMDP, horizon: int, p_neutral: float) -> dict[str, float]:
    """Every Fig. 2 policy's exact value at one p (plus ``optimal_upper_bound``)."""
    from rhodec_mav.planners import MAAStar, solve
    from rhodec_mav.planners.baselines import heuristic_policy, random_policy_value
    from rhodec_mav.policy import evaluate

    b0 = uniform_location_belief(n_locations(model), p_neutral)
    sol = solve(MAAStar(), model, horizon, b0=b0)
    out = {"optimal": float(sol.value), "optimal_upper_bound": float(sol.upper_bound)}
    for name in FIG2_POLICIES[1:-1]:
        out[name] = float(evaluate(model, heuristic_policy(model, name, horizon), b0))
    out["random"] = float(random_policy_value(model, horizon, b0))
    return out


_WORKER: dict[str, Any] = {}


def _init_worker(source: ExperimentSource) -> None:
    _WORKER["model"] = source.load()[1]


def _point(task: tuple[int, float]) -> dict[str, float]:
    horizon, p = task
    return point_values(_WORKER["model"], horizon, p)


@dataclass
class Fig2Result:
    mission: str
    objective: str
    horizon: int
    p_values: np.ndarray
    values: dict[str, np.ndarray] = field(default_factory=dict)

    def rows(self) -> list[dict[str, float]]:
        return [
            {"p_neutral": float(p), **{k: float(v[j]) for k, v in self.values.items()}}
            for j, p in enumerate(self.p_values)
        ]

    def best_heuristic_gap(self) -> np.ndarray:
        """V* − max over heuristics and random, per p (≥ 0 if the optimum is optimal)."""
        others = np.vstack([self.values[k] for k in FIG2_POLICIES[1:]])
        return self.values["optimal"] - others.max(axis=0)


def run_fig2(
    source: ExperimentSource,
    *,
    horizon: int = 3,
    p_values: Sequence[float] | None = None,
    workers: int | None = None,
    progress: bool = False,
    executor: Executor | None = None,
) -> Fig2Result:
    """The Fig. 2 sweep: one exact solve and six exact evaluations per p, one task per p on
    ``workers`` processes or the Dask workers of ``executor`` (the values do not depend on
    either)."""
    mission, model = source.load()
    ps = default_p_values() if p_values is None else np.asarray(p_values, dtype=float)
    bar = Progress("fig2", len(ps), enabled=progress)
    points = parallel_map(
        _point,
        [(int(horizon), float(p)) for p in ps],
        workers=workers,
        initializer=_init_worker,
        initargs=(source,),
        progress=bar,
        executor=executor,
    )
    bar.close()
    keys = [*FIG2_POLICIES, "optimal_upper_bound"]
    return Fig2Result(
        mission=str(getattr(mission, "name", source.mission_path)),
        objective=Objective.parse(model.objective).value,
        horizon=int(horizon),
        p_values=ps,
        values={k: np.array([pt[k] for pt in points]) for k in keys},
    )


def format_fig2(result: Fig2Result) -> str:
    """The printed Fig. 2 table: one row per p, one column per policy."""
    short = {
        "optimal": "optimal",
        "cameras_only": "cams",
        "fixed_roles_cr": "fixed_cr",
        "fixed_roles_rc": "fixed_rc",
        "turn_taking_cr": "turn_cr",
        "turn_taking_rc": "turn_rc",
        "random": "random",
    }
    head = f"{'P(neutral)':>10} " + " ".join(f"{short[k]:>10}" for k in FIG2_POLICIES)
    head += f" {'V*-best':>9}"
    lines = [
        f"Fig. 2 — mission {result.mission}, objective {result.objective}, h = {result.horizon}, "
        "b0 uniform over location",
        head,
        "-" * len(head),
    ]
    gap = result.best_heuristic_gap()
    for j, p in enumerate(result.p_values):
        vals = " ".join(f"{result.values[k][j]:>10.4f}" for k in FIG2_POLICIES)
        lines.append(f"{p:>10.2f} {vals} {gap[j]:>9.4f}")
    return "\n".join(lines)

"""What every process of one run must agree on: the mission file plus command-line overrides
(design.md §5), and the command-line options that set them.

:func:`runtime_settings` validates the overrides (1 ≤ c ≤ horizon, steps ≥ 1, periods and
timeouts finite and ≥ 0, zenoh loss in [0, 1)) and derives the solve deadline; the ground
station, the agents, replay and the demo all build their :class:`RuntimeSettings` with it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from rhodec_mav.mission import Mission, MissionError
from rhodec_mav.model import RhoDecPOMDP
from rhodec_mav.runtime import messages as msg


@dataclass(frozen=True)
class RuntimeSettings:
    """What every process of one run must agree on (mission file + command-line overrides).

    ``solve_deadline``: seconds per solve, ``None`` = exact. By default it follows the step
    period (80 % of it) when the period is > 0 and ``exact`` is not asked for (design.md §5);
    the mission's ``runtime.solve_deadline`` (> 0) overrides that.
    """

    mission: Mission
    c: int
    steps: int
    seed: int
    step_period: float
    policy_timeout: float
    history_timeout: float
    solve_deadline: float | None
    startup_timeout: float = 30.0
    zenoh_loss: float = 0.0
    zenoh_delay: float = 0.0
    fault_seed: int = 0

    @property
    def model(self) -> RhoDecPOMDP:
        return self.mission.model

    @property
    def name(self) -> str:
        return self.mission.name

    def log_header(self, instance: str = "") -> dict[str, Any]:
        """The fields of a mission log's ``header`` record (mission_log.py): the log version,
        these settings and the mission's model, b0 and planner; ``instance`` the mission's
        instance id ("": not authenticated, left out)."""
        from rhodec_mav.runtime.mission_log import LOG_VERSION

        m = self.mission
        return dict(
            log_version=LOG_VERSION, mission=m.name,
            mission_file=str(m.path.resolve()) if m.path else None, horizon=m.horizon,
            c=self.c, steps=self.steps, seed=self.seed, objective=m.objective.value,
            model=self.model.describe(), b0=self.model.b0, step_period=self.step_period,
            policy_timeout=self.policy_timeout, history_timeout=self.history_timeout,
            solve_deadline=self.solve_deadline, planner=m.planner_name,
            heuristic=m.heuristic, fallback=m.fallback,
            **({"instance": instance} if instance else {}))

    @property
    def limits(self) -> msg.Limits:
        m = self.model
        return msg.Limits(self.name, m.n_agents, m.n_actions, m.n_observations, self.c)

    @property
    def keys(self) -> msg.Keys:
        return msg.Keys(self.name)


def runtime_settings(
    mission: Mission,
    *,
    c: int | None = None,
    steps: int | None = None,
    seed: int | None = None,
    step_period: float | None = None,
    policy_timeout: float | None = None,
    history_timeout: float | None = None,
    exact: bool = False,
    startup_timeout: float = 30.0,
    zenoh_loss: float | None = None,
    zenoh_delay: float | None = None,
    fault_seed: int | None = None,
) -> RuntimeSettings:
    """Apply command-line overrides to a mission; raises :class:`MissionError` on bad values."""
    rt = mission.runtime
    c = mission.communication_period if c is None else int(c)
    if not 1 <= c <= mission.horizon:
        raise MissionError(f"communication period c = {c} must satisfy 1 ≤ c ≤ horizon = "
                           f"{mission.horizon}")
    steps = mission.steps if steps is None else int(steps)
    if steps < 1:
        raise MissionError(f"steps must be ≥ 1, got {steps}")
    period = float(rt["step_period"]) if step_period is None else float(step_period)  # type: ignore[arg-type]
    for name, v in (("step period", period), ("policy timeout", policy_timeout),
                    ("history timeout", history_timeout), ("startup timeout", startup_timeout)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise MissionError(f"{name} must be a number ≥ 0, got {v}")
    configured = float(rt["solve_deadline"])  # type: ignore[arg-type]
    deadline: float | None
    if configured > 0:
        deadline = configured
    elif exact or period <= 0:
        deadline = None
    else:
        deadline = 0.8 * period
    mission = dataclasses.replace(mission, communication_period=c, steps=steps,
                                  seed=mission.seed if seed is None else int(seed))
    msg.Keys(mission.name)  # the name must fit a key expression
    loss = float(rt.get("zenoh_loss", 0.0) if zenoh_loss is None else zenoh_loss)  # type: ignore[arg-type]
    zdelay = float(rt.get("zenoh_delay", 0.0) if zenoh_delay is None else zenoh_delay)  # type: ignore[arg-type]
    if not (math.isfinite(loss) and 0 <= loss < 1):
        raise MissionError(f"zenoh loss must be in [0, 1), got {loss}")
    if not (math.isfinite(zdelay) and zdelay >= 0):
        raise MissionError(f"zenoh delay must be a number ≥ 0, got {zdelay}")
    return RuntimeSettings(
        mission=mission, c=c, steps=steps, seed=mission.seed, step_period=period,
        policy_timeout=float(rt["policy_timeout"]) if policy_timeout is None else policy_timeout,  # type: ignore[arg-type]
        history_timeout=(float(rt["history_timeout"]) if history_timeout is None  # type: ignore[arg-type]
                         else history_timeout),
        solve_deadline=deadline, startup_timeout=startup_timeout,
        zenoh_loss=loss, zenoh_delay=zdelay,
        fault_seed=mission.seed if fault_seed is None else int(fault_seed),
    )


def camera_actions(model: RhoDecPOMDP) -> tuple[int, ...]:
    """Per agent the index of its ``camera`` action (what the world counts an absent MAV as);
    action 0 for models without one."""
    out = []
    for names in model.action_names or ((),) * model.n_agents:
        out.append(names.index("camera") if "camera" in names else 0)
    return tuple(out)


def add_run_options(p: argparse.ArgumentParser) -> None:
    """Options every runtime process shares (they must agree across processes)."""
    p.add_argument("--c", type=int, default=None, metavar="C",
                   help="communication period c, 1 ≤ c ≤ horizon (default: the mission's)")
    p.add_argument("--steps", type=int, default=None, help="steps of the mission (default: "
                   "the mission's)")
    p.add_argument("--seed", type=int, default=None, help="world seed (default: the mission's)")
    p.add_argument("--step-period", "--period", dest="step_period", type=float, default=None,
                   metavar="SECONDS",
                   help="seconds per step, 0 = as fast as possible (default: the mission's "
                        "runtime.step_period)")
    p.add_argument("--policy-timeout", type=float, default=None, metavar="SECONDS",
                   help="how long an agent waits for the next policy at a period boundary "
                        "(default: the mission's runtime.policy_timeout)")
    p.add_argument("--history-timeout", type=float, default=None, metavar="SECONDS",
                   help="how long the ground station waits for missing histories "
                        "(default: the mission's runtime.history_timeout)")
    p.add_argument("--startup-timeout", type=float, default=30.0, metavar="SECONDS",
                   help="how long to wait for the other processes at start (default 30)")
    p.add_argument("--zenoh-loss", type=float, default=None, metavar="P",
                   help="fault injection for tests: drop each zenoh put / query reply of this "
                        "process with probability P (default: the mission's runtime.zenoh_loss, "
                        "0)")
    p.add_argument("--zenoh-delay", type=float, default=None, metavar="SECONDS",
                   help="fault injection for tests: delay each zenoh put by U[0, SECONDS] "
                        "(default: the mission's runtime.zenoh_delay, 0)")
    p.add_argument("--fault-seed", type=int, default=None,
                   help="seed of the injected zenoh faults (default: the world seed)")


def settings_from_args(mission: Mission, args: argparse.Namespace, *, exact: bool = False
                       ) -> RuntimeSettings:
    """:func:`runtime_settings` from the options :func:`add_run_options` added to ``args``."""
    return runtime_settings(
        mission, c=args.c, steps=args.steps, seed=args.seed, step_period=args.step_period,
        policy_timeout=args.policy_timeout, history_timeout=args.history_timeout,
        exact=exact, startup_timeout=args.startup_timeout, zenoh_loss=args.zenoh_loss,
        zenoh_delay=args.zenoh_delay, fault_seed=args.fault_seed)

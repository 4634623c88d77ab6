"""Mission files: one TOML file says which ρDec-POMDP to plan for and how the mission runs.

::

    [mission]
    name = "two_mav_tracking"     # zenoh key prefix and log name
    horizon = 3                   # planning horizon h
    communication_period = 3      # c, 1 ≤ c ≤ h
    objective = "paper"           # paper | final | each_step_and_final (design.md §2)
    fallback = "cameras_only"     # what an agent does when its policy runs out
    steps = 51                    # decisions per mission
    seed = 0

    [planner]
    name = "maa_star"             # maa_star | brute_force | auto | jesp | policy_graph
    heuristic = "auto"            # auto | mpomdp | qbg | hybrid | grid | mdp

    [domain]
    kind = "mav_tracking"         # mav_tracking | dpomdp
    ...                           # the domain's parameters (see the domain module)

    [runtime]                     # the running system (agents, ground station)
    step_period = 1.0             # seconds per step; 0 = as fast as possible
    policy_timeout = 0.5          # seconds an agent waits for a new policy at a period boundary
    continue_policy = true        # a late policy: keep acting on the one in hand (plan_horizon)
    plan_horizon = 0              # stages planned per epoch H ≥ h; 0 = max(h, 2c)
    retry_to_deadline = true      # MAVLink commands retransmitted until the step's deadline
    history_copies = 3            # each period's history put k times (runtime/redundancy.py)
    policy_copies = 2             # each policy packet put k times
    policy_queries = 3            # an agent's policy queries within policy_timeout

Every key is checked: an unknown key, a wrong type or c > h is a :class:`MissionError` that
names the file and the key.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from rhodec_mav.missions import resolve_mission  # (re-exported: its home loads no numpy)
from rhodec_mav.model import ModelError, Objective, RhoDecPOMDP
from rhodec_mav.planners.registry import HEURISTICS, PLANNERS, make_planner


class MissionError(ValueError):
    """A mission file is malformed; the message names the file and the key."""


FALLBACKS = (
    "cameras_only",
    "fixed_roles_cr",
    "fixed_roles_rc",
    "turn_taking_cr",
    "turn_taking_rc",
    "first_action",
)

_MISSION_KEYS: dict[str, type | tuple[type, ...]] = {
    "name": str,
    "horizon": int,
    "communication_period": int,
    "objective": str,
    "fallback": str,
    "steps": int,
    "seed": int,
    "description": str,
}
_PLANNER_KEYS: dict[str, type | tuple[type, ...]] = {"name": str, "heuristic": str}
#: Largest ``runtime.plan_horizon`` accepted (the policy's size is bounded again at planning).
MAX_PLAN_HORIZON = 64
#: runtime key → (type, default). ``continue_policy`` / ``plan_horizon``: the ground station
#: plans H = ``plan_horizon`` stages (0: max(h, 2c)) and an agent whose next policy is late
#: keeps applying the stages of the one it has; false = the old behaviour, H = h
#: (docs/runtime.md, "Late policy"). ``retry_to_deadline``: an agent retransmits each payload
#: command every ``command_timeout`` until the step's deadline (``command_retries`` bounds it
#: only while the vehicle's link is lost) and a measurement until its detection arrives;
#: false = the behaviour before (``command_retries`` + 1 transmissions, detections re-requested
#: with REQUEST_MESSAGE) (docs/mavlink.md, "Command protocol"). ``history_copies`` /
#: ``policy_copies`` / ``policy_queries``: redundant zenoh puts and queries (1 ≤ k ≤
#: :data:`MAX_COPIES`; all 1 = the behaviour before) (rhodec_mav/runtime/redundancy.py).
RUNTIME_DEFAULTS: dict[str, tuple[type | tuple[type, ...], object]] = {
    "step_period": ((int, float), 1.0),
    "policy_timeout": ((int, float), 0.5),
    "history_timeout": ((int, float), 0.5),
    "solve_deadline": ((int, float), 0.0),
    "mavlink_backend": (str, "pymavlink"),
    "command_timeout": ((int, float), 0.25),
    "command_retries": (int, 10),
    "zenoh_config": (str, ""),
    "signing_key": (str, ""),
    "zenoh_loss": ((int, float), 0.0),
    "zenoh_delay": ((int, float), 0.0),
    "continue_policy": (bool, True),
    "plan_horizon": (int, 0),
    "retry_to_deadline": (bool, True),
    "history_copies": (int, 3),
    "policy_copies": (int, 2),
    "policy_queries": (int, 3),
}
#: Largest ``runtime.history_copies`` / ``policy_copies`` / ``policy_queries`` accepted.
MAX_COPIES = 16

DomainBuilder = Callable[[Mapping[str, object], Path, str], RhoDecPOMDP]


def _build_mav(params: Mapping[str, object], base: Path, where: str) -> RhoDecPOMDP:
    from rhodec_mav.domains.mav_tracking import MAVTrackingParams, mav_tracking_model

    return mav_tracking_model(MAVTrackingParams.from_mapping(params, where))


def _build_dpomdp(params: Mapping[str, object], base: Path, where: str) -> RhoDecPOMDP:
    from rhodec_mav.domains.dpomdp import read_dpomdp

    allowed = {"file", "alpha", "discount", "uncertainty"}
    for key in params:
        if key not in allowed:
            raise MissionError(f"{where}.{key}: unknown key (known: {', '.join(sorted(allowed))})")
    file = params.get("file")
    if not isinstance(file, str):
        raise MissionError(f"{where}.file: expected the path of a .dpomdp file")
    path = (base / file).resolve()
    kwargs: dict[str, object] = {}
    if "alpha" in params:
        kwargs["alpha"] = _number(params["alpha"], f"{where}.alpha")
    if "discount" in params:
        kwargs["discount"] = _number(params["discount"], f"{where}.discount")
    model = read_dpomdp(path, **kwargs)
    if "uncertainty" in params:
        from rhodec_mav.model import uncertainty_by_name

        model = model.replace(uncertainty=uncertainty_by_name(str(params["uncertainty"])))
    return model


#: Domain kinds a mission can name; other modules may register theirs.
DOMAIN_BUILDERS: dict[str, DomainBuilder] = {"mav_tracking": _build_mav, "dpomdp": _build_dpomdp}
DOMAIN_BUILDERS["sector_tracking"] = lambda p, b, w: __import__(  # issue #7: Sec. VI domain
    "rhodec_mav.domains.sector_tracking", fromlist=["*"]
).build_from_mission(p, b, w)


#: Largest mission file read (bytes).
MAX_MISSION_BYTES = 1024 * 1024
#: Longest mission name: it is part of every zenoh key expression and of log names.
MAX_NAME_LENGTH = 64
_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


def check_mission_name(name: str, where: str = "mission.name") -> str:
    """A mission name usable in zenoh key expressions and file names: 1..MAX_NAME_LENGTH
    characters of ``[A-Za-z0-9_.-]``, not starting with '.' or '-'. Raises MissionError."""
    if not name:
        raise MissionError(f"{where}: must not be empty")
    if len(name) > MAX_NAME_LENGTH:
        raise MissionError(f"{where}: {len(name)} characters, at most {MAX_NAME_LENGTH}")
    bad = sorted(set(name) - _NAME_CHARS)
    if bad or name[0] in ".-":
        shown = "".join(bad)[:10] or name[0]
        raise MissionError(f"{where}: {name[:40]!r} may hold only letters, digits, '_', '-' "
                           f"and '.' (not first), found {shown!r}")
    return name


def _non_finite(value: object, where: str = "") -> str | None:
    """The dotted key of the first NaN or ±inf in parsed TOML, or None (bounded depth: the
    TOML parser already refused anything deeper than the interpreter's recursion limit)."""
    stack: list[tuple[object, str]] = [(value, where)]
    while stack:
        v, w = stack.pop()
        if isinstance(v, float) and not math.isfinite(v):
            return w or "value"
        if isinstance(v, dict):
            stack.extend((x, f"{w}.{k}" if w else str(k)) for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((x, f"{w}[{i}]") for i, x in enumerate(v))
    return None


def _number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise MissionError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _check_table(
    table: object, where: str, keys: Mapping[str, type | tuple[type, ...]]
) -> dict[str, object]:
    if not isinstance(table, dict):
        raise MissionError(f"{where}: expected a table")
    for key, value in table.items():
        if key not in keys:
            raise MissionError(f"{where}.{key}: unknown key (known: {', '.join(sorted(keys))})")
        want = keys[key]
        if isinstance(value, bool) and want is not bool:
            raise MissionError(f"{where}.{key}: expected {_type_name(want)}, got {value!r}")
        if not isinstance(value, want):
            raise MissionError(f"{where}.{key}: expected {_type_name(want)}, got {value!r}")
    return dict(table)


def _type_name(t: type | tuple[type, ...]) -> str:
    if isinstance(t, tuple):
        return "a number" if set(t) == {int, float} else " or ".join(x.__name__ for x in t)
    return {int: "an integer", float: "a number", str: "a string"}.get(t, t.__name__)


@dataclass(frozen=True)
class Mission:
    """A loaded, validated mission."""

    name: str
    horizon: int
    communication_period: int
    objective: Objective
    fallback: str
    steps: int
    seed: int
    planner_name: str
    heuristic: str
    domain_kind: str
    domain_params: dict[str, object]
    runtime: dict[str, object]
    model: RhoDecPOMDP
    path: Path | None = None
    description: str = ""
    extra: dict[str, object] = field(default_factory=dict)

    def planner(self) -> object:
        """A fresh planner as configured (:func:`make_planner`)."""
        return make_planner(self.planner_name, self.heuristic)

    def with_objective(self, objective: str | Objective) -> Mission:
        obj = Objective.parse(objective)
        return _replace(self, objective=obj, model=self.model.replace(objective=obj))


def _replace(m: Mission, **changes: object) -> Mission:
    import dataclasses

    return dataclasses.replace(m, **changes)  # type: ignore[arg-type]


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file (module docstring for the format).

    ``path`` may also name a packaged mission (:func:`resolve_mission`).
    """
    from rhodec_mav.missions import mission_names

    path = resolve_mission(path)
    try:
        with open(path, "rb") as fh:  # bounded before reading: /dev/zero is refused
            data = fh.read(MAX_MISSION_BYTES + 1)
    except FileNotFoundError:
        raise MissionError(
            f"{path}: no such mission file (packaged missions: {', '.join(mission_names())})"
        ) from None
    except OSError as exc:
        raise MissionError(f"{path}: cannot read ({exc.strerror})") from None
    if len(data) > MAX_MISSION_BYTES:
        raise MissionError(f"{path}: mission file larger than {MAX_MISSION_BYTES >> 20} MiB; "
                           "refused")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    return parse_mission(text, source=str(path), base=path.parent)


def parse_mission(text: str, source: str = "<mission>", base: Path | None = None) -> Mission:
    import tomllib

    base = base or Path.cwd()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{source}: invalid TOML: {exc}") from None
    except RecursionError:
        raise MissionError(f"{source}: invalid TOML: nested too deeply") from None
    bad = _non_finite(data)
    if bad is not None:
        raise MissionError(f"{source}: {bad}: NaN and infinity are not accepted")
    try:
        return _from_data(data, source, base)
    except MissionError as exc:
        raise MissionError(f"{source}: {exc}") from None
    except ModelError as exc:
        raise MissionError(f"{source}: {exc}") from None


def _from_data(data: dict[str, object], source: str, base: Path) -> Mission:
    for key in data:
        if key not in ("mission", "planner", "domain", "runtime"):
            raise MissionError(f"{key}: unknown table (known: mission, planner, domain, runtime)")
    if "mission" not in data:
        raise MissionError("mission: missing table [mission]")
    if "domain" not in data:
        raise MissionError("domain: missing table [domain]")
    mission = _check_table(data["mission"], "mission", _MISSION_KEYS)
    planner = _check_table(data.get("planner", {}), "planner", _PLANNER_KEYS)
    runtime_keys = {k: t for k, (t, _) in RUNTIME_DEFAULTS.items()}
    runtime_given = _check_table(data.get("runtime", {}), "runtime", runtime_keys)
    runtime = {k: d for k, (_, d) in RUNTIME_DEFAULTS.items()} | runtime_given
    for key in (
        "step_period",
        "policy_timeout",
        "history_timeout",
        "solve_deadline",
        "command_timeout",
    ):
        v = float(runtime[key])  # type: ignore[arg-type]
        if not (math.isfinite(v) and v >= 0):
            raise MissionError(f"runtime.{key}: expected a number ≥ 0, got {runtime[key]!r}")
        runtime[key] = v
    for key in ("zenoh_loss", "zenoh_delay"):
        v = float(runtime[key])  # type: ignore[arg-type]
        if not (math.isfinite(v) and v >= 0 and (key != "zenoh_loss" or v < 1)):
            raise MissionError(f"runtime.{key}: expected a number ≥ 0"
                               f"{' and < 1' if key == 'zenoh_loss' else ''}, got {runtime[key]!r}")
        runtime[key] = v
    if runtime["mavlink_backend"] not in ("pymavlink", "mavsdk"):
        raise MissionError("runtime.mavlink_backend: expected 'pymavlink' or 'mavsdk'")
    plan_h = runtime["plan_horizon"]
    if not isinstance(plan_h, int) or not 0 <= plan_h <= MAX_PLAN_HORIZON:
        raise MissionError(f"runtime.plan_horizon: expected 0 (auto) or an integer "
                           f"≤ {MAX_PLAN_HORIZON}, got {plan_h!r}")
    for key in ("history_copies", "policy_copies", "policy_queries"):
        v = runtime[key]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_COPIES:
            raise MissionError(f"runtime.{key}: expected an integer from 1 to {MAX_COPIES}, "
                               f"got {v!r}")

    domain = data["domain"]
    if not isinstance(domain, dict):
        raise MissionError("domain: expected a table")
    kind = domain.get("kind")
    if not isinstance(kind, str) or kind not in DOMAIN_BUILDERS:
        raise MissionError(
            f"domain.kind: expected one of {', '.join(DOMAIN_BUILDERS)}, got {kind!r}"
        )
    params = {k: v for k, v in domain.items() if k != "kind"}

    name = check_mission_name(str(mission.get(
        "name", Path(source).stem if source != "<mission>" else "mission")))
    horizon = int(mission.get("horizon", 3))  # type: ignore[arg-type]
    c = int(mission.get("communication_period", horizon))  # type: ignore[arg-type]
    if horizon < 1:
        raise MissionError(f"mission.horizon: expected an integer ≥ 1, got {horizon}")
    if not 1 <= c <= horizon:
        raise MissionError(
            f"mission.communication_period: c = {c} must satisfy 1 ≤ c ≤ horizon = {horizon}"
        )
    if 0 < int(runtime["plan_horizon"]) < horizon:  # type: ignore[call-overload]
        raise MissionError(f"runtime.plan_horizon: {runtime['plan_horizon']} is shorter than "
                           f"mission.horizon = {horizon}")
    steps = int(mission.get("steps", 51))  # type: ignore[arg-type]
    if steps < 1:
        raise MissionError(f"mission.steps: expected an integer ≥ 1, got {steps}")
    try:
        objective = Objective.parse(str(mission.get("objective", "paper")))
    except ModelError as exc:
        raise MissionError(f"mission.objective: {exc}") from None
    fallback = str(mission.get("fallback", "cameras_only"))
    if fallback not in FALLBACKS:
        raise MissionError(
            f"mission.fallback: expected one of {', '.join(FALLBACKS)}, got {fallback!r}"
        )
    pname = str(planner.get("name", "maa_star"))
    if pname not in PLANNERS:
        raise MissionError(f"planner.name: expected one of {', '.join(PLANNERS)}, got {pname!r}")
    heuristic = str(planner.get("heuristic", "auto"))
    if heuristic not in HEURISTICS and heuristic != "auto":
        raise MissionError(f"planner.heuristic: expected auto or one of {', '.join(HEURISTICS)}, "
                           f"got {heuristic!r}")
    model = DOMAIN_BUILDERS[str(kind)](params, base, "domain")
    model = model.replace(objective=objective)
    if fallback != "first_action":
        from rhodec_mav.planners.base import PlannerError
        from rhodec_mav.planners.baselines import heuristic_actions

        try:
            heuristic_actions(model, fallback, 0)
        except PlannerError as exc:
            raise MissionError(f"mission.fallback: {exc}") from None
    return Mission(
        name=str(name),
        horizon=horizon,
        communication_period=c,
        objective=objective,
        fallback=fallback,
        steps=steps,
        seed=int(mission.get("seed", 0)),  # type: ignore[arg-type]
        planner_name=pname,
        heuristic=heuristic,
        domain_kind=str(kind),
        domain_params=params,
        runtime=runtime,
        model=model,
        path=Path(source) if source != "<mission>" else None,
        description=str(mission.get("description", "")),
    )

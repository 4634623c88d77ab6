"""``rhodec-gcs solve`` and ``rhodec-gcs evaluate``.

A TARGET is a mission file (``.toml``), a packaged mission's name (``two_mav_tracking``), a
MADP ``.dpomdp`` file, a benchmark's name (``dectiger``, see
:mod:`rhodec_mav.domains.benchmarks`) or a generated problem's MADP name (``boxPushing``,
``fireFighting_2_3_3``, see :mod:`rhodec_mav.domains.generated`), built in code.

``solve --policy-out`` records in the policy file what the policy was planned for
(:func:`rhodec_mav.policy.planning_record`: model hash, objective, α, g, discount, horizon,
b0). ``evaluate`` refuses a policy whose model hash differs from the target's, and applies the
recorded settings unless an option overrides them. Policy files without the record (written
before it existed) are still evaluated, with the target's settings as before, and a one-line
note on stderr says so.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rhodec_mav.cli.startup import gc_paused
from rhodec_mav.errors import bounded_int, finite_float
from rhodec_mav.planners.registry import HEURISTICS, PLANNERS, make_planner

if TYPE_CHECKING:  # the rest is imported where it is used (start-up time, issue #18)
    import logging

    import numpy as np

    from rhodec_mav.model import RhoDecPOMDP
    from rhodec_mav.planners.base import Solution

DEFAULT_DPOMDP_HORIZON = 3


def _log() -> logging.Logger:
    import logging

    return logging.getLogger(__name__)


class Problem:
    """What a TARGET argument names: a model, a horizon and a planner choice."""

    def __init__(
        self, model: RhoDecPOMDP, horizon: int, planner_name: str, heuristic: str, source: str
    ) -> None:
        self.model = model
        self.horizon = horizon
        self.planner_name = planner_name
        self.heuristic = heuristic
        self.source = source

    def __repr__(self) -> str:
        return (f"Problem(model={self.model!r}, horizon={self.horizon!r}, planner_name="
                f"{self.planner_name!r}, heuristic={self.heuristic!r}, source={self.source!r})")


def add_target_options(p: argparse.ArgumentParser) -> None:
    from rhodec_mav.domains.benchmark_index import GENERATED, benchmark_names
    from rhodec_mav.missions import mission_names

    p.add_argument(
        "target",
        metavar="MISSION|FILE.dpomdp|BENCHMARK",
        help="a mission file or packaged mission (" + ", ".join(mission_names()) + "), a "
        "Dec-POMDP in the MADP .dpomdp format, a benchmark problem by name ("
        + ", ".join(benchmark_names()) + "), or a problem of the MADP distribution built "
        "in code by its file name (" + ", ".join(GENERATED) + ", e.g. fireFighting_2_3_3)",
    )
    p.add_argument(
        "--horizon",
        type=int,
        metavar="H",
        help=f"planning horizon (default: the mission's; {DEFAULT_DPOMDP_HORIZON} "
        "for .dpomdp files)",
    )
    p.add_argument(
        "--belief",
        metavar="B",
        help="initial joint belief: 'uniform', |S| comma-separated probabilities in the "
        "order of the states 'solve' prints, or name=p,... (unnamed states 0) "
        "(default: the model's b0)",
    )
    p.add_argument(
        "--discount",
        type=finite_float(),
        metavar="D",
        help="override the discount factor (default: the file's own)",
    )
    p.add_argument(
        "--objective",
        choices=("paper", "final", "each_step_and_final"),
        help="which uncertainty terms count (default: the mission's, else paper)",
    )
    p.add_argument(
        "--alpha",
        type=finite_float(),
        metavar="A",
        help="weight of the uncertainty term g (default: the model's; 0 for .dpomdp)",
    )
    p.add_argument(
        "--lenient",
        action="store_true",
        help=".dpomdp: skip entries whose indices are out of range (a warning per skipped "
        "line) instead of refusing the file",
    )


def read_dpomdp_file(path: Path, lenient: bool = False) -> RhoDecPOMDP:
    """Read a .dpomdp file; with ``lenient`` out-of-range entries are skipped, one warning
    per skipped line on stderr."""
    from rhodec_mav.domains.dpomdp import DPOMDPError, parse_dpomdp, read_dpomdp_text
    from rhodec_mav.domains.dpomdp_format import _OutOfRange

    text = read_dpomdp_text(path, ascii_bytes=True, mapped=True)  # (one-shot: mapped)
    try:
        parsed = parse_dpomdp(text, source=path.name, strict=not lenient)
    except _OutOfRange as exc:
        what = f"{exc.what} (--lenient skips such entries)"
        raise DPOMDPError(exc.source, exc.line, what) from None
    for warning in parsed.warnings:
        _log().warning("%s: %s", path.name, warning)
    return parsed.to_model(name=path.stem)


def target_kind(target: str) -> str:
    """What TARGET names, without reading it: ``dpomdp`` (a .dpomdp file), ``mission`` (a
    .toml file or a packaged mission), ``benchmark``, ``generated`` or ``unknown``
    (:func:`load_target`)."""
    from rhodec_mav.domains.benchmark_index import generated_spec, is_benchmark
    from rhodec_mav.missions import resolve_mission

    path = Path(target)
    if path.suffix == ".dpomdp" and path.is_file():  # (the benchmarks are not loaded)
        return "dpomdp"
    if path.suffix == ".toml" or resolve_mission(path) != path:
        return "mission"
    if path.suffix == ".dpomdp":
        return "dpomdp"
    if not path.suffix and is_benchmark(target):
        return "benchmark"
    if not path.suffix:
        try:
            if generated_spec(target) is not None:
                return "generated"
        except ValueError:  # the pattern with a size too big: load_target says so
            return "generated"
    return "unknown"


def load_target(target: str, lenient: bool = False) -> Problem:
    """The Problem a TARGET names (module docstring)."""
    kind = target_kind(target)
    if kind == "dpomdp":
        model = read_dpomdp_file(Path(target), lenient)
        return Problem(model, DEFAULT_DPOMDP_HORIZON, "maa_star", "auto", target)
    if kind == "mission":
        from rhodec_mav.mission import load_mission

        mission = load_mission(target)
        return Problem(
            mission.model, mission.horizon, mission.planner_name, mission.heuristic, target
        )
    if kind == "benchmark":
        from rhodec_mav.domains.benchmarks import benchmark_model

        model = benchmark_model(target)
        return Problem(model, DEFAULT_DPOMDP_HORIZON, "maa_star", "auto", target)
    if kind == "generated":
        from rhodec_mav.domains.generated import generated_model

        model = generated_model(target)
        return Problem(model, DEFAULT_DPOMDP_HORIZON, "maa_star", "auto", target)
    from rhodec_mav.domains.benchmark_index import GENERATED, benchmark_names
    from rhodec_mav.mission import MissionError
    from rhodec_mav.missions import mission_names

    raise MissionError(
        f"{target}: expected a .toml mission file, a .dpomdp file, a packaged mission "
        f"({', '.join(mission_names())}), a benchmark ({', '.join(benchmark_names())}) or a "
        f"generated problem ({', '.join(GENERATED)})"
    )


def load_problem(args: argparse.Namespace) -> tuple[Problem, np.ndarray]:
    import numpy as np

    prob = load_target(args.target, getattr(args, "lenient", False))
    changes: dict[str, object] = {}
    if args.discount is not None:
        changes["discount"] = args.discount
    if args.objective is not None:
        changes["objective"] = args.objective
    if args.alpha is not None:
        changes["alpha"] = args.alpha
    if changes:
        prob.model = prob.model.replace(**changes)
    if args.horizon is not None:
        prob.horizon = args.horizon
    b0 = parse_belief(args.belief, prob.model)
    _check_finite(np.asarray(b0, dtype=float), prob.model)
    return prob, b0


def parse_belief(text: str | None, model: RhoDecPOMDP) -> np.ndarray:
    import numpy as np

    from rhodec_mav.model import belief_from
    from rhodec_mav.planners.base import PlannerError

    if text is None:
        return model.b0
    if text.strip() == "uniform":
        return np.full(model.n_states, 1.0 / model.n_states)
    if "=" in text:
        return _named_belief(text, model)
    try:
        values = [float(x) for x in text.replace(";", ",").split(",") if x.strip()]
    except ValueError:
        raise PlannerError(
            f"--belief: expected 'uniform' or {model.n_states} comma-separated numbers, "
            f"got {text!r}"
        ) from None
    return belief_from(values, model.n_states, "--belief")


def _named_belief(text: str, model: RhoDecPOMDP) -> np.ndarray:
    """``name=p,name=p,…`` → a belief (states not named get 0)."""
    import numpy as np

    from rhodec_mav.model import belief_from
    from rhodec_mav.planners.base import PlannerError

    names = list(model.state_names or ())
    b = np.zeros(model.n_states)
    for item in (x.strip() for x in text.replace(";", ",").split(",")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in names:
            shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
            raise PlannerError(
                f"--belief: {item!r} is not name=p with a state name (states: {shown})"
            )
        try:
            b[names.index(name)] = float(value)
        except ValueError:
            raise PlannerError(f"--belief: {item!r}: {value.strip()!r} is not a number") from None
    return belief_from(b, model.n_states, "--belief")


def state_listing(model: RhoDecPOMDP, limit: int = 32) -> str:
    """``0=name 1=name …``: the state order of ``--belief`` (the first ``limit``)."""
    names = list(model.state_names or ())
    shown = " ".join(f"{i}={n}" for i, n in enumerate(names[:limit]))
    return shown + (f" … ({len(names)} states)" if len(names) > limit else "")


def cmd_solve(args: argparse.Namespace) -> int:
    from rhodec_mav.planners.threads import preset_blas_threads

    if (args.planner or _default_planner(args.target)) == "maa_star":
        preset_blas_threads(1)  # MAA*'s BLAS pool, set before numpy starts it (threads.py)
    with gc_paused():  # the imports and the model (cli/startup.py)
        prob, b0 = load_problem(args)
        from rhodec_mav.planners.base import solve

        planner = make_planner(args.planner or prob.planner_name,
                               args.heuristic or prob.heuristic)
    sol: Solution = solve(
        planner,
        prob.model,
        prob.horizon,
        b0,  # type: ignore[arg-type]
        deadline=args.deadline,
    )
    if args.policy_out:
        from rhodec_mav.policy import planning_record

        record = planning_record(prob.model, prob.horizon, b0)
        text = sol.policy.to_json(prob.model, planned_for=record)
        _write_policy(Path(args.policy_out), text + "\n")
    if args.json:
        import json

        from rhodec_mav.model import model_hash

        out = sol.to_dict(prob.model)
        out["problem"] = prob.source
        out["model"] = prob.model.describe()
        out["state_names"] = list(prob.model.state_names or ())
        out["model_hash"] = model_hash(prob.model)
        json.dump(_json_safe(out), sys.stdout, default=float, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    print(prob.model.describe())
    print(f"states      {state_listing(prob.model)}")
    print(f"planner     {sol.planner}, horizon {sol.horizon}, objective {sol.objective}")
    print(f"value       {sol.value:.9f}")
    print(f"upper bound {sol.upper_bound:.9f} (gap {sol.gap:.3g})")
    print("stats       " + ", ".join(f"{k}={_fmt(v)}" for k, v in sol.stats.items()))
    print("policy:")
    print(sol.policy.render(prob.model, max_lines=args.max_lines))
    if args.policy_out:
        print(f"policy written to {args.policy_out}")
    return 0


def _default_planner(target: str) -> str | None:
    """The planner a TARGET asks for, when known without reading it (a mission's is in its
    file: None)."""
    return None if target_kind(target) == "mission" else "maa_star"


def _write_policy(path: Path, text: str) -> None:
    """Write the policy file; an unwritable path is the user's mistake (one line, exit 2)."""
    from rhodec_mav.policy import PolicyError

    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise PolicyError(f"--policy-out {path}: cannot write ({exc.strerror or exc})") from None


def _check_finite(b0: np.ndarray, model: RhoDecPOMDP) -> None:
    """NaN or ±inf in the belief or the model's α, discount: refused (one line)."""
    import numpy as np

    from rhodec_mav.planners.base import PlannerError

    if not np.all(np.isfinite(b0)):
        raise PlannerError("--belief: NaN and infinity are not probabilities")
    for name in ("alpha", "discount"):
        v = float(getattr(model, name))
        if not np.isfinite(v):
            raise PlannerError(f"{name} = {v}: NaN and infinity are not accepted")


def cmd_evaluate(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from rhodec_mav.planners.base import PlannerError
    from rhodec_mav.policy import evaluate_batch, read_planning_record, simulate

    prob, b0 = load_problem(args)
    from rhodec_mav.policy import read_policy_file

    path = Path(args.policy)
    policy, data = read_policy_file(path)
    record = read_planning_record(data, str(path))
    if record is None:
        _log().warning("%s records no planning settings (an older file): evaluated with the "
                    "target's objective, alpha, g, discount and b0", path)
    else:
        prob.model, b0 = apply_planning_record(record, prob, args, b0, str(path))
    policy.check_fits(prob.model)
    ev = evaluate_batch(prob.model, [policy], b0)[0]
    out: dict[str, object] = {
        "value": ev.value,
        "reward": ev.reward,
        "uncertainty": ev.uncertainty,
        "objective": ev.objective.value,
        "horizon": policy.horizon,
    }
    if args.episodes == 1:
        raise PlannerError("--episodes: 0 or at least 2 (the standard error needs two)")
    if args.episodes:
        returns = simulate(prob.model, policy, args.episodes, seed=args.seed, b0=b0)
        out["monte_carlo_mean"] = float(returns.mean())
        out["monte_carlo_stderr"] = float(returns.std(ddof=1) / np.sqrt(len(returns)))
    if args.json:
        print(json.dumps(_json_safe(out), allow_nan=False))
        return 0
    print(
        f"value       {ev.value:.9f}  (reward {ev.reward:.6f}, uncertainty {ev.uncertainty:.6f}, "
        f"objective {ev.objective.value}, horizon {policy.horizon})"
    )
    if args.episodes:
        print(
            f"monte carlo {out['monte_carlo_mean']:.6f} ± {out['monte_carlo_stderr']:.6f} (1 s.e., "
            f"{args.episodes} episodes)"
        )
    return 0


def apply_planning_record(
    record: dict, prob: Problem, args: argparse.Namespace, b0: np.ndarray, source: str
) -> tuple[RhoDecPOMDP, np.ndarray]:
    """The target's model with the policy file's settings (those no option overrides),
    and the belief to evaluate from. Raises PolicyError when the policy was planned for
    another model (its model hash differs)."""
    from rhodec_mav.model import belief_from, model_hash
    from rhodec_mav.policy import PolicyError

    ours = model_hash(prob.model)
    if record["model_hash"] != ours:
        raise PolicyError(
            f"{source}: planned for another model (model hash {record['model_hash'][:12]}, "
            f"{prob.source} has {ours[:12]}); solve it again for this target"
        )
    changes: dict[str, object] = {}
    if args.objective is None:
        changes["objective"] = record["objective"]
    if args.alpha is None:
        changes["alpha"] = float(record["alpha"])
    if args.discount is None:
        changes["discount"] = float(record["discount"])
    if record["uncertainty"] != prob.model.uncertainty.name:
        changes["uncertainty"] = _uncertainty_named(record["uncertainty"], source)
    model = prob.model.replace(**changes)
    if args.belief is None:
        b0 = belief_from(record["b0"], model.n_states, f"{source}: planned_for.b0")
    return model, b0


def _uncertainty_named(name: str, source: str) -> object:
    """The built-in uncertainty function called ``name`` (``entropy(base=e)`` included)."""
    import re

    from rhodec_mav.model import uncertainty_by_name
    from rhodec_mav.planners.base import PlannerError
    from rhodec_mav.policy import PolicyError

    m = re.fullmatch(r"entropy\(base=([0-9.e+-]+)\)", name)
    try:
        return uncertainty_by_name("entropy", float(m.group(1))) if m else uncertainty_by_name(name)
    except (ValueError, PlannerError) as exc:
        raise PolicyError(
            f"{source}: planned with g = {name!r}, which cannot be rebuilt ({exc})"
        ) from None


def _json_safe(value: object) -> object:
    """``value`` with every NaN / ±inf float replaced by None (JSON has no NaN)."""
    import numpy as np

    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _fmt(v: object) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "solve",
        help="compute an optimal joint policy",
        description="Compute an optimal joint policy of a mission or a .dpomdp file by MAA* "
        "and print its value, the upper bound, statistics and the policy trees.",
    )
    add_target_options(p)
    p.add_argument(
        "--planner",
        choices=PLANNERS,
        help="planner (default: the mission's, else maa_star); jesp: approximate, alternating "
        "best responses with a certified gap; policy_graph: approximate, policy graphs "
        "improved by sampled backups (big teams), with a certified gap; auto: the "
        "approximate answer (jesp, or policy_graph where no best response fits), then "
        "maa_star from it",
    )
    p.add_argument(
        "--heuristic",
        choices=("auto", *HEURISTICS),
        help="MAA* heuristic (default: the mission's, else auto: qbg for 2 agents and h > 3, "
        "else mpomdp; grid when the exact bound's belief tree is too large)",
    )
    p.add_argument(
        "--deadline",
        type=finite_float(0.0, lo_open=True),
        metavar="SECONDS",
        help="answer within SECONDS with the best policy found and an upper bound "
        "(default: solve to optimality)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (top-level 'value' is the optimal value)",
    )
    p.add_argument("--policy-out", metavar="FILE", help="also write the policy as JSON to FILE")
    p.add_argument(
        "--max-lines",
        type=bounded_int(0),
        default=60,
        metavar="N",
        help="lines of policy text to print (default: 60)",
    )
    p.set_defaults(func=cmd_solve)

    e = sub.add_parser(
        "evaluate",
        help="value a policy file exactly",
        description="Exact value V(pi) of a policy JSON file (as written by 'solve "
        "--policy-out') on a mission or .dpomdp model, optionally with a "
        "Monte-Carlo estimate beside it.",
    )
    add_target_options(e)
    e.add_argument("policy", metavar="POLICY.json", help="the policy file")
    e.add_argument(
        "--episodes", type=bounded_int(0, 10**8), default=0, metavar="N",
            help="also simulate N episodes (default: 0)"
    )
    e.add_argument("--seed", type=int, default=0, help="Monte-Carlo seed (default: 0)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_evaluate)

"""``rhodec-gcs solve`` and ``rhodec-gcs evaluate``."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rhodec_mav.mission import MissionError, load_mission
from rhodec_mav.model import RhoDecPOMDP, belief_from
from rhodec_mav.planners.base import PlannerError, Solution, solve
from rhodec_mav.planners.bounds import BOUNDS as HEURISTICS

DEFAULT_DPOMDP_HORIZON = 3


@dataclass
class Problem:
    """What a TARGET argument names: a model, a horizon and a planner choice."""

    model: RhoDecPOMDP
    horizon: int
    planner_name: str
    heuristic: str
    source: str


def add_target_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "target",
        metavar="MISSION.toml|FILE.dpomdp",
        help="a mission file, or a Dec-POMDP in the MADP .dpomdp format",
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
        help="initial joint belief: 'uniform' or |S| comma-separated probabilities "
        "(default: the model's b0)",
    )
    p.add_argument(
        "--discount",
        type=float,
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
        type=float,
        metavar="A",
        help="weight of the uncertainty term g (default: the model's; 0 for .dpomdp)",
    )


def load_problem(args: argparse.Namespace) -> tuple[Problem, np.ndarray]:
    path = Path(args.target)
    if path.suffix == ".toml":
        mission = load_mission(path)
        prob = Problem(
            mission.model, mission.horizon, mission.planner_name, mission.heuristic, str(path)
        )
    elif path.suffix == ".dpomdp":
        from rhodec_mav.domains.dpomdp import read_dpomdp

        prob = Problem(read_dpomdp(path), DEFAULT_DPOMDP_HORIZON, "maa_star", "auto", str(path))
    else:
        raise MissionError(f"{path}: expected a .toml mission file or a .dpomdp file")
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
    return prob, b0


def parse_belief(text: str | None, model: RhoDecPOMDP) -> np.ndarray:
    if text is None:
        return model.b0
    if text.strip() == "uniform":
        return np.full(model.n_states, 1.0 / model.n_states)
    try:
        values = [float(x) for x in text.replace(";", ",").split(",") if x.strip()]
    except ValueError:
        raise PlannerError(
            f"--belief: expected 'uniform' or {model.n_states} comma-separated numbers, "
            f"got {text!r}"
        ) from None
    return belief_from(values, model.n_states, "--belief")


def make_planner(name: str, heuristic: str) -> object:
    from rhodec_mav.planners import BruteForce, MAAStar

    return BruteForce() if name == "brute_force" else MAAStar(heuristic=heuristic)


def cmd_solve(args: argparse.Namespace) -> int:
    prob, b0 = load_problem(args)
    planner = make_planner(args.planner or prob.planner_name, args.heuristic or prob.heuristic)
    sol: Solution = solve(
        planner,
        prob.model,
        prob.horizon,
        b0,  # type: ignore[arg-type]
        deadline=args.deadline,
    )
    if args.policy_out:
        Path(args.policy_out).write_text(sol.policy.to_json(prob.model) + "\n", encoding="utf-8")
    if args.json:
        out = sol.to_dict(prob.model)
        out["problem"] = prob.source
        out["model"] = prob.model.describe()
        json.dump(out, sys.stdout, default=float)
        sys.stdout.write("\n")
        return 0
    print(prob.model.describe())
    print(f"planner     {sol.planner}, horizon {sol.horizon}, objective {sol.objective}")
    print(f"value       {sol.value:.9f}")
    print(f"upper bound {sol.upper_bound:.9f} (gap {sol.gap:.3g})")
    print("stats       " + ", ".join(f"{k}={_fmt(v)}" for k, v in sol.stats.items()))
    print("policy:")
    print(sol.policy.render(prob.model, max_lines=args.max_lines))
    if args.policy_out:
        print(f"policy written to {args.policy_out}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from rhodec_mav.policy import JointPolicy, evaluate_batch, simulate

    prob, b0 = load_problem(args)
    path = Path(args.policy)
    policy = JointPolicy.from_json(path.read_text(encoding="utf-8"), source=str(path))
    policy.check_fits(prob.model)
    ev = evaluate_batch(prob.model, [policy], b0)[0]
    out: dict[str, object] = {
        "value": ev.value,
        "reward": ev.reward,
        "uncertainty": ev.uncertainty,
        "objective": ev.objective.value,
        "horizon": policy.horizon,
    }
    if args.episodes:
        returns = simulate(prob.model, policy, args.episodes, seed=args.seed, b0=b0)
        out["monte_carlo_mean"] = float(returns.mean())
        out["monte_carlo_stderr"] = float(returns.std(ddof=1) / np.sqrt(len(returns)))
    if args.json:
        print(json.dumps(out))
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
        choices=("maa_star", "brute_force"),
        help="planner (default: the mission's, else maa_star)",
    )
    p.add_argument(
        "--heuristic",
        choices=("auto", *HEURISTICS),
        help="MAA* heuristic (default: the mission's, else auto: qbg for 2 agents and h > 3, "
        "else mpomdp; grid when the exact bound's belief tree is too large)",
    )
    p.add_argument(
        "--deadline",
        type=float,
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
        type=int,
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
        "--episodes", type=int, default=0, metavar="N", help="also simulate N episodes (default: 0)"
    )
    e.add_argument("--seed", type=int, default=0, help="Monte-Carlo seed (default: 0)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_evaluate)

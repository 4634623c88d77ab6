"""Exact evaluation's uncertainty terms, before and now, interleaved round by round, min of
the rounds, with the values compared.

Before (frozen here): every stage's term Σ_θ P(θ) g(b_θ) from the formed masses, and the
terminal term from the formed successors of the stage-(h − 1) masses, policy by policy and
joint action by joint action. Now (``policy.evaluate_batch``): for g = Shannon entropy every
stage t ≥ 1's term and the terminal one from the stage before by the identity of
``belief.successor_entropy``, the histories of all policies of a group taken together by
joint action.

The work is ``evaluate_batch`` on many joint policies — what ``BruteForce`` does (CHUNK =
2048 policies per call) and what the heuristics' exact values in ``benchmarks/scale.py`` cost —
under the three objectives (α = 1, entropy in bits).

    OPENBLAS_NUM_THREADS=1 python benchmarks/exact_evaluation.py [--rounds 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rhodec_mav.policy as policy_module  # noqa: E402
from rhodec_mav.belief import successor_mass  # noqa: E402
from rhodec_mav.domains.benchmarks import benchmark_model  # noqa: E402
from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from rhodec_mav.evaluation import Evaluation  # noqa: E402
from rhodec_mav.model import RhoDecPOMDP  # noqa: E402
from rhodec_mav.planners import BruteForce, solve  # noqa: E402
from rhodec_mav.policy import (  # noqa: E402
    JointPolicy,
    LocalPolicy,
    _stage_rules,
    evaluate_batch,
    joint_action_grid,
    propagate,
    uncertainty_mass,
)

NEW = policy_module._evaluate_group


def terminal_uncertainty_before(model: RhoDecPOMDP, p: np.ndarray,
                                actions: np.ndarray) -> np.ndarray:
    """The terminal term as it was (frozen): a loop over the P rows, then their actions."""
    P, S, Z = p.shape[0], model.n_states, model.n_joint_observations
    flat_p = p.reshape(P, -1, S)
    flat_a = actions.reshape(P, -1)
    rows = max(1, policy_module.EVAL_CHUNK_FLOATS // (Z * S))
    out = np.zeros(P)
    for j in range(P):
        for a in np.unique(flat_a[j], return_index=True)[0]:
            idx = np.flatnonzero(flat_a[j] == a)
            for c in range(0, idx.size, rows):
                J = successor_mass(model, flat_p[j, idx[c : c + rows]], int(a))
                out[j] += model.uncertainty.mass_weighted(J.reshape(-1, S)).sum()
    return out


def evaluate_group_before(model: RhoDecPOMDP, policies: list[JointPolicy], b: np.ndarray,
                          h: int) -> list[Evaluation]:
    """``policy._evaluate_group`` as it was (frozen): every stage's term from its masses."""
    P, n = len(policies), model.n_agents
    p = np.broadcast_to(b, (P,) + (1,) * n + (model.n_states,)).copy()
    reward, unc = np.zeros(P), np.zeros(P)
    gamma, obj = model.discount, model.objective
    for t in range(h):
        acts = joint_action_grid(model, _stage_rules(policies, t))
        reward += gamma**t * (p * model.R.T[acts]).reshape(P, -1).sum(axis=1)
        if model.alpha and obj.per_step:
            unc += gamma**t * uncertainty_mass(model, p)
        if t + 1 < h:
            p = propagate(model, p, acts)
        elif model.alpha and obj.terminal:
            unc += gamma**h * terminal_uncertainty_before(model, p, acts)
    return [Evaluation(float(r - model.alpha * u), float(r), float(u), obj)
            for r, u in zip(reward, unc, strict=True)]


def random_policies(model: RhoDecPOMDP, horizon: int, count: int,
                    seed: int) -> list[JointPolicy]:
    """``count`` uniformly random deterministic joint policies."""
    rng = np.random.default_rng(seed)
    return [JointPolicy(tuple(
        LocalPolicy(tuple(rng.integers(0, na, size=no**t) for t in range(horizon)), no)
        for na, no in zip(model.n_actions, model.n_observations, strict=True)))
        for _ in range(count)]


def cases() -> list[tuple[str, Callable[[], list[float]]]]:
    """(label, run) pairs; run returns the values it computed."""
    out: list[tuple[str, Callable[[], list[float]]]] = []
    for obj in ("final", "each_step_and_final", "paper"):
        bc = benchmark_model("broadcastChannel", alpha=1.0, objective=obj)
        out.append((f"brute force broadcastChannel h3 α=1 {obj} (16 384 policies)",
                    lambda m=bc: [solve(BruteForce(), m, 3).value]))
    for n, L, h, obj, count in [(2, 4, 4, "final", 300), (3, 4, 3, "final", 300),
                                (2, 8, 3, "each_step_and_final", 300),
                                (4, 4, 3, "final", 20), (3, 8, 3, "final", 3),
                                (2, 4, 4, "paper", 300), (3, 4, 3, "paper", 300),
                                (2, 4, 6, "paper", 2)]:
        m = mav_tracking_model(mav_positions=spread_positions(n, L), n_locations=L,
                               objective=obj)
        pols = random_policies(m, h, count, seed=3)
        out.append((f"evaluate_batch {count} random policies, {n} MAVs L={L} h{h} {obj}",
                    lambda m=m, pols=pols: [e.value for e in evaluate_batch(m, pols)]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default 5)")
    args = ap.parse_args(argv)
    print("| case | before s | now s | speed-up | max |Δ value| |")
    print("|---|---|---|---|---|")
    for label, run in cases():
        best = {"before": float("inf"), "now": float("inf")}
        values: dict[str, list[float]] = {}
        for _ in range(args.rounds):
            for which, fn in (("before", evaluate_group_before), ("now", NEW)):
                policy_module._evaluate_group = fn
                t = time.perf_counter()
                values[which] = run()
                best[which] = min(best[which], time.perf_counter() - t)
        policy_module._evaluate_group = NEW
        diff = max(abs(a - b) for a, b in zip(values["before"], values["now"], strict=True))
        print(f"| {label} | {best['before']:.3f} | {best['now']:.3f} | "
              f"{best['before'] / best['now']:.2f}× | {diff:.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

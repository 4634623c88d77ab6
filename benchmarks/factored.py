"""Factored vs joint observation models on the hot paths (issue #18, point 1).

Table 1 (hot paths): every model is timed twice in the same run, as built (factored,
O_i[a, s', z_i]) and as its joint twin (``model.replace(O=model.O)``: the joint tensor and the
kernel TO[a, s, z, s'], the code path every model took before), min of ``--repeat`` runs:

* ``predict_all``  P(z, s' | b, a) for 256 beliefs and every joint action (the bounds' and the
  Bayesian games' backup);
* ``update``       τ(b, a, z) for 4096 (belief, action, observation) triples;
* ``evaluate``     exact V(π) of 16 random joint policies (policy.propagate);
* ``mpomdp``       the MPOMDP bound at b0 (bounds.py, h = 3, memo cleared);
* ``maa*``         MAA* to optimality (h = 3; the sector model h = 2);
* ``simulate``     200 Monte-Carlo episodes of the cameras-only / first policy.

The ratio is joint / factored (above 1: the factored model is faster). Values are checked
equal (to 1e-12) while timing.

Table 2 (sector planner): MAA* with its default options (the structured bound) on the
sector-tracking model of the packaged mission's defaults, each objective, h = 2 and 3.

Table 3 (memory): bytes of the model's arrays, factored (T, R, b0 and the factors:
``model.nbytes``) against the joint model of the same size as the package built it before
(T, O and the kernel TO = |A|·|S|·|Z|·|S|, 8 bytes each, computed — it does not fit for big
teams), for the MAV domain with n = 2..8 MAVs on L locations.

    python benchmarks/factored.py                 # both tables
    python benchmarks/factored.py --memory-only
    python benchmarks/factored.py --sector-only
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from rhodec_mav import belief  # noqa: E402
from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from rhodec_mav.domains.sector_tracking import sector_tracking_model  # noqa: E402
from rhodec_mav.model import RhoDecPOMDP  # noqa: E402
from rhodec_mav.planners import MAAStar, solve  # noqa: E402
from rhodec_mav.planners.bounds import make_bound  # noqa: E402
from rhodec_mav.planners.jesp import random_joint_policy  # noqa: E402
from rhodec_mav.policy import evaluate_batch, simulate  # noqa: E402


def best_of(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def pair(f_joint: Callable[[], object], f_fac: Callable[[], object], repeat: int
         ) -> tuple[float, object, float, object]:
    """Min-of-``repeat`` times of both, interleaved (joint, factored, joint, …)."""
    tj = tf = float("inf")
    vj = vf = None
    for _ in range(repeat):
        t, vj = best_of(f_joint, 1)
        tj = min(tj, t)
        t, vf = best_of(f_fac, 1)
        tf = min(tf, t)
    return tj, vj, tf, vf


def close(a: object, b: object) -> bool:
    return bool(np.max(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))) <= 1e-12)


def cases(model: RhoDecPOMDP, h_exact: int) -> dict[str, Callable[[RhoDecPOMDP], object]]:
    rng = np.random.default_rng(0)
    S, A, Z = model.n_states, model.n_joint_actions, model.n_joint_observations
    B = rng.dirichlet(np.ones(S), size=256)
    Bu = rng.dirichlet(np.ones(S), size=4096)
    au = rng.integers(0, A, 4096)
    # observations of positive probability: drawn from each belief's predictive distribution
    J = belief.predict_joint(model, Bu, au).sum(axis=-1)
    zu = np.array([rng.choice(Z, p=row / row.sum()) for row in J])
    pols = [random_joint_policy(model, 3, rng) for _ in range(16)]

    def mpomdp(m: RhoDecPOMDP) -> object:
        return make_bound("mpomdp", m).value(m.b0[None], 3)

    return {
        "predict_all": lambda m: belief.predict_all(m, B),
        "update": lambda m: belief.update(m, Bu, au, zu)[0],
        "evaluate": lambda m: [e.value for e in evaluate_batch(m, pols)],
        "mpomdp": mpomdp,
        "maa*": lambda m: solve(MAAStar(), m, h_exact).value,
        "simulate": lambda m: simulate(m, pols[0], 200, seed=1),
    }


def hot_paths(repeat: int) -> None:
    models = [
        ("MAV n=2 L=4", mav_tracking_model(), 3),
        ("MAV n=3 L=4", mav_tracking_model(mav_positions=spread_positions(3, 4)), 3),
        ("MAV n=2 L=8", mav_tracking_model(n_locations=8), 3),
        ("sector 5x5", sector_tracking_model().model, 2),
    ]
    print("| model | path | joint s | factored s | joint/factored | equal |")
    print("|---|---|---|---|---|---|")
    for label, fac, h in models:
        joint = fac.replace(O=np.array(fac.O))
        for name, fn in cases(fac, h).items():
            # warm both (lazy kernels, caches) before timing
            fn(joint)
            fn(fac)
            tj, vj, tf, vf = pair(lambda fn=fn, m=joint: fn(m), lambda fn=fn, m=fac: fn(m),
                                  repeat)
            eq = "yes" if close(vj, vf) else "NO"
            print(f"| {label} | {name} | {tj:.4f} | {tf:.4f} | {tj / tf:.2f} | {eq} |",
                  flush=True)


def sector_solves(repeat: int) -> None:
    """MAA* (default options: the structured bound) on the sector model, factored vs joint."""
    from rhodec_mav.domains.sector_tracking import SectorTrackingParams

    print()
    print("| sector model, MAA* | joint s | factored s | joint/factored | |Δ value| |")
    print("|---|---|---|---|---|")
    for obj in ("each_step_and_final", "paper", "final"):
        fac = sector_tracking_model(SectorTrackingParams(objective=obj)).model
        joint = fac.replace(O=np.array(fac.O))
        for h in (2, 3):
            tj, vj, tf, vf = pair(lambda m=joint, h=h: solve(MAAStar(), m, h).value,
                                  lambda m=fac, h=h: solve(MAAStar(), m, h).value, repeat)
            print(f"| {obj} h={h} | {tj:.4f} | {tf:.4f} | {tj / tf:.2f} | "
                  f"{abs(float(vj) - float(vf)):.1e} |", flush=True)  # type: ignore[arg-type]


def memory(locations: list[int]) -> None:
    print()
    print("| n | L | |A| | |S| | |Z| | joint model MB (T + O + TO) | factored MB | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for L in locations:
        for n in range(2, 9):
            m = mav_tracking_model(n_locations=L, mav_positions=spread_positions(n, L))
            A, S, Z = m.n_joint_actions, m.n_states, m.n_joint_observations
            joint = 8 * (A * S * S + A * S * Z + A * S * Z * S + S * A + S)
            fac = m.nbytes
            print(f"| {n} | {L} | {A} | {S} | {Z} | {joint / 2**20:.4g} | "
                  f"{fac / 2**20:.3f} | {joint / fac:.3g} |", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--L", type=int, nargs="+", default=[4, 8])
    ap.add_argument("--memory-only", action="store_true")
    ap.add_argument("--sector-only", action="store_true",
                    help="only table 2: MAA* on the sector model, factored vs joint")
    args = ap.parse_args(argv)
    if args.sector_only:
        sector_solves(args.repeat)
        return 0
    if not args.memory_only:
        hot_paths(args.repeat)
        sector_solves(args.repeat)
    memory(args.L)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

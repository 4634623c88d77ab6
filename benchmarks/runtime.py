"""Runtime figures: ground-station latency, demo throughput and wall time vs step period.

Runs ``rhodec-gcs demo`` (real processes: SITL mock, two agents, ground station, loopback
zenoh + MAVLink) and reads the mission logs:

* history-in → policy-out latency at the ground station (median, p95), including and excluding
  the solve, pooled over the runs at ``--period 0`` (exact solves);
* steps per second the demo sustains with a 0 s step period (wall time of the whole demo,
  process start-up included, and of the mission alone: first to last step record);
* the demo's wall time for each step period given (default 1 s → the paper's 51 steps).

Usage: ``python benchmarks/runtime.py [--seeds 3] [--periods 1.0 0.1 0.02]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rhodec_mav.runtime.mission_log import read_log  # noqa: E402


def demo(period: float, seed: int, work: Path, exact: bool = True
         ) -> tuple[float, list[dict]]:
    cmd = [sys.executable, "-m", "rhodec_mav.cli.main", "demo", "--period", str(period),
           "--seed", str(seed), "--workdir", str(work)] + (["--exact"] if exact else [])
    t0 = time.monotonic()
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=600)
    wall = time.monotonic() - t0
    if out.returncode != 0 or (exact and "EQUAL" not in out.stdout):
        raise SystemExit(f"demo failed (period {period}, seed {seed}):\n{out.stdout[-2000:]}"
                         f"\n{out.stderr[-2000:]}")
    records, _ = read_log(work / "mission-log.jsonl")
    return wall, records


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3, help="runs at period 0 (default 3)")
    p.add_argument("--periods", type=float, nargs="*", default=[1.0, 0.1, 0.02],
                   help="step periods for the wall-time table (default 1.0 0.1 0.02)")
    args = p.parse_args()
    incl, excl, solve = [], [], []
    rates_total, rates_mission = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            work = Path(tmp) / f"p0-s{seed}"
            wall, records = demo(0.0, seed, work)
            pol = [r for r in records if r["kind"] == "policy" and r["epoch"] > 0]
            incl += [1000 * r["latency_seconds"] for r in pol]
            excl += [1000 * r["latency_excl_solve_seconds"] for r in pol]
            solve += [1000 * r["solve_seconds"] for r in pol]
            steps = [r for r in records if r["kind"] == "step"]
            span = steps[-1]["t"] - steps[0]["t"]
            rates_total.append(len(steps) / wall)
            rates_mission.append((len(steps) - 1) / span)
        print(f"history-in -> policy-out at the ground station, {len(incl)} re-plans "
              f"({args.seeds} demo runs, c = 3, period 0, exact solves):")
        for name, v in (("including the solve", incl), ("excluding the solve", excl),
                        ("the solve alone", solve)):
            print(f"  {name:22s} median {np.median(v):7.2f} ms   "
                  f"p95 {np.percentile(v, 95):7.2f} ms")
        print(f"demo at --period 0: {np.mean(rates_total):.1f} steps/s over the whole demo "
              f"(start-up included), {np.mean(rates_mission):.1f} steps/s over the mission "
              f"(first to last step)")
        print("demo wall time by step period (51 steps, c = 3, seed 0):")
        for period in args.periods:
            work = Path(tmp) / f"p{period}"
            wall, records = demo(period, 0, work, exact=False)
            steps = [r for r in records if r["kind"] == "step"]
            span = steps[-1]["t"] - steps[0]["t"]
            cut = sum(1 for r in records if r["kind"] == "policy"
                      and r["stats"].get("stopped") == "deadline")
            print(f"  --period {period:<5g} wall {wall:7.1f} s (51 x period = "
                  f"{51 * period:5.1f} s; mission {span:6.1f} s; solves cut by the "
                  f"{0.8 * period:g} s deadline: {cut})")
    print(json.dumps({"latency_incl_ms_median": float(np.median(incl)),
                      "latency_incl_ms_p95": float(np.percentile(incl, 95)),
                      "latency_excl_ms_median": float(np.median(excl)),
                      "latency_excl_ms_p95": float(np.percentile(excl, 95))}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Memory growth per step of the ground station and the SITL mock (issue #8); not in CI.

Runs one fleet mission as real processes on loopback (the ``benchmarks/soak.py --load``
configuration: N MAVs on the MAV domain with 2 locations, c = 1, h = 1) for ``--steps`` steps
at ``--period`` seconds per step, samples the resident memory (VmRSS) of the SITL mock, the
ground station and agent 1 every ``--sample`` seconds together with the number of steps the
world has resolved (lines of its ground-truth file), and prints per process the memory at the
first sample past ``--warmup`` steps, at the last sample, and the least-squares slope in KB per
step over the samples past the warm-up::

    .venv/bin/python benchmarks/memory_growth.py --mavs 8 --steps 900 --period 0.1

Every process is started through :class:`rhodec_mav.runtime.processes.Processes` and stopped
by its PID.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.soak import fleet_mission, rss_mb  # noqa: E402
from rhodec_mav.runtime.processes import Processes  # noqa: E402
from tests.runtime_harness import launch  # noqa: E402


def resolved_steps(truth: Path) -> int:
    """Steps the world has resolved so far (its ground-truth file has a header line)."""
    try:
        with open(truth, "rb") as fh:
            return max(0, sum(1 for _ in fh) - 1)
    except OSError:
        return 0


def measure(args: argparse.Namespace) -> dict[str, Any]:
    work = Path(tempfile.mkdtemp(prefix="rhodec-memory-"))
    mission = fleet_mission(work, args.mavs, 2, 1)
    samples: dict[str, list[tuple[int, float]]] = {}
    t0 = time.monotonic()
    budget = args.steps * args.period + 300
    with Processes() as procs:
        run = launch(procs, work, c=1, steps=args.steps, period=args.period, seed=5,
                     mission=str(mission), exact=False, step_timeout=2 * args.period,
                     history_timeout=0.5 * args.period, policy_timeout=0.5 * args.period,
                     timeout=budget)
        assert run.gcs is not None
        watched = {"sitl": run.sitl, "gcs": run.gcs, "agent1": run.agents[0]}
        while run.gcs.poll() is None and time.monotonic() - t0 < budget:
            k = resolved_steps(work / "truth.jsonl")
            for name, proc in watched.items():
                r = None if proc is None else rss_mb(proc.pid)
                if r is not None and k < args.steps:
                    samples.setdefault(name, []).append((k, r))
            time.sleep(args.sample)
        code = run.gcs.wait(60)
        for a in run.agents:
            a.wait(60)
    out: dict[str, Any] = {"mavs": args.mavs, "steps": args.steps, "period_s": args.period,
                           "gcs_exit": code, "wall_s": round(time.monotonic() - t0, 1)}
    for name, ss in samples.items():
        after = [(k, r) for k, r in ss if k >= args.warmup]
        if len(after) < 3:
            continue
        ks = np.array([k for k, _ in after], dtype=float)
        rs = np.array([r for _, r in after], dtype=float)
        slope = float(np.polyfit(ks, rs, 1)[0]) * 1024.0  # KB per step
        out[name] = {"first_step": int(ks[0]), "first_mb": round(float(rs[0]), 1),
                     "last_step": int(ks[-1]), "last_mb": round(float(rs[-1]), 1),
                     "max_mb": round(float(rs.max()), 1), "kb_per_step": round(slope, 2)}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mavs", type=int, default=8)
    p.add_argument("--steps", type=int, default=900)
    p.add_argument("--period", type=float, default=0.1)
    p.add_argument("--warmup", type=int, default=100, help="steps before the first sample used")
    p.add_argument("--sample", type=float, default=1.0, help="seconds between samples")
    args = p.parse_args(argv)
    out = measure(args)
    print(json.dumps(out, indent=1))
    print()
    print(f"{args.mavs} MAVs, c = 1, {args.steps} steps at {args.period:g} s: ground station "
          f"exit {out['gcs_exit']}, wall {out['wall_s']:.0f} s")
    print("| process | RSS at step | RSS at step | growth | KB per step (fit) |")
    print("|---|---:|---:|---:|---:|")
    for name in ("gcs", "sitl", "agent1"):
        v = out.get(name)
        if v:
            print(f"| {name} | {v['first_mb']:.1f} MB @ {v['first_step']} | {v['last_mb']:.1f} MB "
                  f"@ {v['last_step']} | {v['last_mb'] - v['first_mb']:+.1f} MB | "
                  f"{v['kb_per_step']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

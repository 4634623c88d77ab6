"""The sector-tracking demo idle and under CPU contention (issue #14, item 3).

Runs ``rhodec-gcs demo --mission missions/sector_tracking.toml`` (real processes on loopback,
step period ``--period`` s, ``--steps`` steps, seed ``--seed``) twice: once as the machine is,
once with ``--busy`` busy-loop processes started before and stopped (by PID) after it — 8 on
2 cores is 4× contention. Prints a table: steps on a planned policy, SSE of the ground
station's KF mean against the true target position (Σ_t ‖μ_t − x_t‖², m²), solve median / p95
/ max, history-in → policy-out p95, and the machine's load average. Targets (issue #14):
≥ 95 % of steps on a planned policy and SSE within 1.5× of the idle run under contention.

    .venv/bin/python benchmarks/sector_load.py [--steps 60] [--period 1] [--busy 8]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

#: A busy process spins for at most this long (it is stopped by PID long before).
BUSY_SECONDS = 3600
BUSY_CODE = ("import time\nend = time.monotonic() + {s}\n"
             "while time.monotonic() < end:\n    pass\n")


def sse_vs_truth(work: Path, c: int) -> tuple[float, int]:
    """(Σ_t ‖μ_t − x_t‖², K) over the steps t = 1..K the ground station's KF covers."""
    means: dict[int, list[float]] = {}
    with open(work / "mission-log.jsonl", encoding="utf-8") as fh:
        for line in fh:
            try:
                r = json.loads(line)
            except ValueError:
                continue
            st = r.get("model_state") if r.get("kind") == "period" else None
            if st:
                t0 = int(r["period"]) * c
                for j, m in enumerate(st["step_means"]):
                    means[t0 + j + 1] = m
    truth: dict[int, list[float]] = {}
    with open(work / "ground-truth.jsonl", encoding="utf-8") as fh:
        for line in fh:
            d = json.loads(line)
            if d.get("kind") == "step":
                truth[int(d["step"])] = d["target"]
    ts = [t for t in sorted(means) if t - 1 in truth]
    sse = sum(float(np.sum((np.asarray(means[t]) - np.asarray(truth[t - 1])) ** 2)) for t in ts)
    return sse, len(ts)


def run_demo(args: argparse.Namespace, work: Path) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "rhodec_mav.cli.main", "demo", "--mission", args.mission,
           "--steps", str(args.steps), "--period", str(args.period), "--seed", str(args.seed),
           "--workdir", str(work)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f"demo failed ({proc.returncode}): {proc.stderr[-2000:]}")
    s = json.loads((work / "summary.json").read_text())
    sse, k = sse_vs_truth(work, int(s["c"]))
    return {"steps": s["steps"], "policy_steps": s["policy_steps"], "sse": sse, "kf_steps": k,
            "solve_median": s["solve_ms_median"], "solve_p95": s["solve_ms_p95"],
            "solve_max": s["solve_ms_max"], "latency_p95": s["latency_ms_p95"], "wall": wall,
            "load": os.getloadavg()[0]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="missions/sector_tracking.toml")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--period", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--busy", type=int, default=8, help="busy-loop processes (default 8)")
    ap.add_argument("--timeout", type=float, default=1800.0)
    args = ap.parse_args()
    if args.steps < 1 or args.busy < 0 or args.period < 0:
        print("sector_load: --steps ≥ 1, --busy ≥ 0 and --period ≥ 0 are needed",
              file=sys.stderr)
        return 2
    rows: list[tuple[str, dict[str, Any]]] = []
    with tempfile.TemporaryDirectory(prefix="sector-load-") as tmp:
        rows.append(("idle", run_demo(args, Path(tmp) / "idle")))
        busy: list[subprocess.Popen[bytes]] = []
        try:
            for _ in range(args.busy):
                busy.append(subprocess.Popen(
                    [sys.executable, "-c", BUSY_CODE.format(s=BUSY_SECONDS)]))
            time.sleep(2.0)
            rows.append((f"{args.busy} busy processes", run_demo(args, Path(tmp) / "busy")))
        finally:
            for p in busy:  # by PID, the ones this script started
                p.terminate()
            for p in busy:
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
    print(f"sector demo, {args.steps} steps, period {args.period:g} s, seed {args.seed}, "
          f"{os.cpu_count()} cores")
    print(f"{'run':<22}{'on policy':>12}{'SSE [m²]':>11}{'solve med':>11}{'p95':>9}"
          f"{'max':>9}{'lat p95':>9}{'load':>7}")
    for name, r in rows:
        print(f"{name:<22}{r['policy_steps']:>6d}/{r['steps']:<5d}{r['sse']:>11.2f}"
              f"{r['solve_median']:>9.0f}ms{r['solve_p95']:>7.0f}ms{r['solve_max']:>7.0f}ms"
              f"{r['latency_p95']:>7.0f}ms{r['load']:>7.1f}")
    if len(rows) == 2:
        idle, load = rows[0][1], rows[1][1]
        frac = load["policy_steps"] / max(1, load["steps"])
        ratio = load["sse"] / idle["sse"] if idle["sse"] > 0 else float("inf")
        print(f"under contention: {100 * frac:.0f} % of steps on a planned policy (target ≥ 95 %), "
              f"SSE {ratio:.2f}× idle (target ≤ 1.5×)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

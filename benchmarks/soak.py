"""Soak and fault benchmarks of the running system (issue #8); not part of the CI suite.

Two reports, each a run of real processes on loopback (SITL mock, ground station, one agent
per MAV), every process stopped by its PID at the end:

``--loss-table``
    The paper's 51-step mission (c = 3, h = 3) at 0 %, 10 %, 30 % and 50 % zenoh *and* MAVLink
    packet loss, with delays up to 2 step periods (zenoh: U[0, 2T] per put; MAVLink: T + U[0, T)
    per datagram from the mock), step period T = 0.02 s, in four variants with the same seeds
    (``--variants``): ``continue`` (the default runtime: policies with H = 2c stages, an agent
    whose next policy is late keeps acting on the one it has; payload commands retransmitted
    until the step's deadline, a measurement until its detection arrives; histories and policies
    put several times, runtime/redundancy.py), ``single-put`` (that with every zenoh put once,
    ``history_copies = policy_copies = policy_queries = 1``), ``old-payload``
    (``runtime.retry_to_deadline = false``: the payload path before, ``command_retries`` + 1
    transmissions per command and detections re-requested with REQUEST_MESSAGE; every put once)
    and ``no-continue`` (that and ``runtime.continue_policy = false``: the behaviour before
    issue #13 point 6). Per run: steps on the planned policy and on fallback (from the agents'
    own logs), steps the world resolved without a MAV, periods the ground station marginalised,
    the team's true total reward (from the SITL ground truth: beliefs filtered with what the
    world delivered) against the variant's loss-free run and the share of it lost, wall time,
    and whether the replay of the log matches; with ``--seeds N`` also the mean per row.

``--load``
    N MAVs (default 8; the domain with 2 locations by default), c = 1, h = 1 by default,
    step period 0.2 s for ``--minutes`` (default 10): resident memory of every
    process sampled every 10 s (growth after a warm-up), steps the world resolved by its
    deadline (a MAV late: a missed period), policies that came too late (agent fallback), and
    latency percentiles — history-in → policy-out at the ground station, the payload step
    (MAVLink command round trips) at the agents, and the interval between closed steps::

        .venv/bin/python benchmarks/soak.py --loss-table [--seeds 3]
        .venv/bin/python benchmarks/soak.py --load --mavs 8 --minutes 3

``--load --locations 8 --horizon 3 --period-steps 3`` (issue #18): 8 MAVs on 8 locations, the
factored model, ``planner = "auto"`` (JESP's anytime answer: the exact search cannot represent
8^16 joint histories), c = 3; ``--solve-deadline`` and ``--policy-timeout`` set the solve's
deadline and the agents' wait (docs/field.md gives the command measured)::

        .venv/bin/python benchmarks/soak.py --load --mavs 8 --locations 8 --horizon 3 \\
            --period-steps 3 --period 1.0 --solve-deadline 0.5 --policy-timeout 0.9 --minutes 10
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rhodec_mav.mission import PLANNERS  # noqa: E402
from rhodec_mav.runtime.processes import Processes  # noqa: E402
from tests.runtime_harness import (  # noqa: E402
    MISSION,
    agent_rules,
    launch,
    lines,
    true_outcome,
    truth,
)


def rss_mb(pid: int) -> float | None:
    """Resident set size of a process in MB (None if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


# ---- loss table -------------------------------------------------------------------------------


#: The loss table's variants: name → the [runtime] lines added to the mission file.
#: ``continue``: the defaults (policies with continuation stages, H = 2c; an agent whose next
#: policy is late keeps applying the one it has; payload commands retransmitted until the
#: step's deadline). ``old-payload``: the payload path before (a fixed number of transmissions,
#: REQUEST_MESSAGE re-requests). ``no-continue``: the behaviour before issue #13 point 6 (H = h
#: = c; a late policy is adopted mid-period; otherwise fallback) with the old payload path.
#: ``single-put``: the defaults but every zenoh put once and the agent's policy query at the
#: cadence before (``history_copies = policy_copies = policy_queries = 1``,
#: rhodec_mav/runtime/redundancy.py) — the default runtime before the redundant puts; so are
#: ``old-payload`` and ``no-continue``.
SINGLE_PUT = "history_copies = 1\npolicy_copies = 1\npolicy_queries = 1\n"
VARIANTS = {"continue": "", "single-put": SINGLE_PUT,
            "old-payload": "retry_to_deadline = false\n" + SINGLE_PUT,
            "no-continue": "continue_policy = false\nretry_to_deadline = false\n" + SINGLE_PUT}


def variant_mission(work: Path, variant: str) -> str:
    """The paper's mission file with the variant's [runtime] lines (the table is last)."""
    text = Path(MISSION).read_text()
    path = work / f"mission-{variant}.toml"
    path.write_text(text.rstrip("\n") + "\n" + VARIANTS[variant])
    return str(path)


def loss_run(work: Path, loss: float, steps: int, period: float, seed: int,
             variant: str = "continue") -> dict[str, Any]:
    delay = 2 * period if loss > 0 else 0.0
    z = ["--zenoh-loss", str(loss), "--zenoh-delay", str(delay), "--fault-seed", str(seed)]
    sitl = ["--loss", str(loss), "--delay", str(delay / 2), "--jitter", str(delay / 2),
            "--fault-seed", str(seed)]
    t0 = time.monotonic()
    with Processes() as procs:
        run = launch(procs, work, c=3, steps=steps, period=period, seed=0, sitl_extra=sitl,
                     mission=variant_mission(work, variant),
                     agent_extra=z, gcs_extra=z, step_timeout=0.5, history_timeout=0.3,
                     policy_timeout=0.2, timeout=600)
        assert run.gcs is not None
        code = run.gcs.wait(900)
        for a in run.agents:
            a.wait(60)
    wall = time.monotonic() - t0
    out: dict[str, Any] = {"variant": variant, "loss": loss, "delay_s": delay, "gcs_exit": code,
                           "wall_s": wall}
    if code != 0:
        return out
    summary = run.summary()
    world = true_outcome(work)
    rules = agent_rules(work, 2, steps)
    rep = run.replay()
    out |= {"steps": world["steps"], "policy_steps": rules["policy"],
            "fallback_steps": rules["fallback"], "world_missed_steps": world["missed"],
            "marginalised_periods": len(summary["marginalised_periods"]),
            "true_reward": world["total_reward"], "monitor_reward": summary["total_reward"],
            "replay_ok": rep.returncode == 0 and "everything matches the log" in rep.stdout}
    return out


def loss_table(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every variant at every loss rate and fault seed (variants interleaved, so both see the
    same machine load); the loss-free run once per variant (no fault is drawn)."""
    rows = []
    base = tempfile.mkdtemp(prefix="rhodec-soak-loss-")
    seeds = list(range(args.seed, args.seed + args.seeds))
    for loss in args.losses:
        for seed in seeds if loss > 0 else seeds[:1]:
            for variant in args.variants:
                work = Path(base) / f"{variant}-loss{int(loss * 100)}-seed{seed}"
                work.mkdir()
                r = loss_run(work, loss, args.steps, args.period, seed, variant)
                r["fault_seed"] = seed
                rows.append(r)
                print(json.dumps(r), flush=True)
    refs = {r["variant"]: r["true_reward"] for r in rows if r["loss"] == 0 and "true_reward" in r}
    print()
    print(f"{args.steps}-step mission (c = 3, h = 3), step period {args.period:g} s, zenoh + "
          f"MAVLink loss, delays up to 2 periods, fault seeds {', '.join(map(str, seeds))}; "
          f"'continue': the default (policies of H = 2c stages, a late policy continued; "
          f"payload commands retransmitted to the step's deadline; redundant zenoh puts), "
          f"'single-put': that with history_copies = policy_copies = policy_queries = 1 "
          f"(every put once), 'old-payload': "
          f"runtime.retry_to_deadline = false (the payload path before), 'no-continue': "
          f"that and runtime.continue_policy = false (H = h, fallback). 'lost': share of the "
          f"variant's loss-free reward lost.")
    print("| variant | loss | seed | steps | on policy | on fallback | world missed | "
          "marginalised | true reward | vs loss-free | lost | replay | wall s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|---:|")
    for r in rows:
        if "true_reward" not in r:
            print(f"| {r['variant']} | {r['loss']:.0%} | {r['fault_seed']} | FAILED (gcs exit "
                  f"{r['gcs_exit']}) |")
            continue
        ref = refs.get(r["variant"])
        diff = "" if ref is None else f"{r['true_reward'] - ref:+.3f}"
        lost = "" if ref is None else f"{100 * (ref - r['true_reward']) / abs(ref):.1f} %"
        print(f"| {r['variant']} | {r['loss']:.0%} | {r['fault_seed']} | {r['steps']} | "
              f"{r['policy_steps']} | {r['fallback_steps']} | {r['world_missed_steps']} | "
              f"{r['marginalised_periods']} | {r['true_reward']:.3f} | {diff} | {lost} | "
              f"{'ok' if r['replay_ok'] else 'MISMATCH'} | {r['wall_s']:.1f} |")
    if len(seeds) > 1:
        print()
        print(f"Mean over fault seeds {', '.join(map(str, seeds))}:")
        print("| variant | loss | runs | on policy | world missed | true reward | lost |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for loss in args.losses:
            for variant in args.variants:
                got = [r for r in rows if r["variant"] == variant and r["loss"] == loss
                       and "true_reward" in r]
                if not got:
                    continue
                mean = float(np.mean([r["true_reward"] for r in got]))
                ref = refs.get(variant)
                lost = "" if ref is None else f"{100 * (ref - mean) / abs(ref):.1f} %"
                print(f"| {variant} | {loss:.0%} | {len(got)} | "
                      f"{np.mean([r['policy_steps'] for r in got]):.1f} | "
                      f"{np.mean([r['world_missed_steps'] for r in got]):.1f} | {mean:.3f} | "
                      f"{lost} |")
    return rows


# ---- load -------------------------------------------------------------------------------------


def fleet_mission(work: Path, n: int, locations: int, horizon: int, c: int = 1,
                  planner: str = "maa_star", solve_deadline: float = 0.0) -> Path:
    """The paper's mission file for n MAVs on ``locations`` locations, horizon h, period c,
    the named planner and (if > 0) a fixed solve deadline (``runtime.solve_deadline``)."""
    text = Path(MISSION).read_text()
    positions = [0 if i % 2 == 0 else locations - 1 for i in range(n)]
    text = (text.replace("mav_positions = [0, 3]", f"mav_positions = {positions}")
            .replace("n_locations = 4", f"n_locations = {locations}")
            .replace('name = "two_mav_tracking"', f'name = "fleet_{n}"'))
    text = re.sub(r"^horizon = \d+", f"horizon = {horizon}", text, flags=re.M)
    text = re.sub(r"^communication_period = \d+", f"communication_period = {c}", text,
                  flags=re.M)
    text = re.sub(r'^name = "maa_star"', f'name = "{planner}"', text, flags=re.M)
    if solve_deadline > 0:  # the [runtime] table is last
        text = text.rstrip("\n") + f"\nsolve_deadline = {solve_deadline}\n"
    path = work / f"fleet{n}.toml"
    path.write_text(text)
    return path


def load(args: argparse.Namespace) -> dict[str, Any]:
    work = Path(tempfile.mkdtemp(prefix="rhodec-soak-load-"))
    c = args.period_steps
    mission = fleet_mission(work, args.mavs, args.locations, args.horizon, c, args.planner,
                            args.solve_deadline or 0.0)
    steps = int(args.minutes * 60 / args.period)
    samples: dict[str, list[tuple[float, float]]] = {}
    policy_timeout = args.policy_timeout or 0.5 * args.period
    t0 = time.monotonic()
    with Processes() as procs:
        run = launch(procs, work, c=c, steps=steps, period=args.period, seed=args.seed,
                     mission=str(mission), exact=False, step_timeout=2 * args.period,
                     history_timeout=0.5 * args.period, policy_timeout=policy_timeout,
                     timeout=args.minutes * 60 + 300)
        assert run.gcs is not None
        next_sample = time.monotonic()
        while run.gcs.poll() is None and time.monotonic() - t0 < args.minutes * 60 + 300:
            if time.monotonic() >= next_sample:
                next_sample += 10.0
                for name, proc in procs.procs:
                    r = rss_mb(proc.pid)
                    if r is not None:
                        samples.setdefault(name, []).append((time.monotonic() - t0, r))
            time.sleep(0.5)
        code = run.gcs.wait(60)
        for a in run.agents:
            a.wait(60)
    wall = time.monotonic() - t0
    recs = run.records() if run.log.exists() else []
    policies = [r for r in recs if r["kind"] == "policy"][1:]
    lat = [1000 * r["latency_seconds"] for r in policies if r.get("latency_seconds") is not None]
    solve = [1000 * r["solve_seconds"] for r in policies]
    step_t = [r["t"] for r in recs if r["kind"] == "step"]
    gaps = [1000 * (b - a) for a, b in zip(step_t, step_t[1:], strict=False)]
    world = truth(work)
    deadline_steps = sum(1 for r in world if r["reason"] != "all")
    trig = []
    fallback = 0
    for i in range(1, args.mavs + 1):
        for line in lines(work / f"agent{i}.out"):
            m = re.search(r" step \d+ epoch -?\d+ (\w+): .*\(([\d.]+) ms\)$", line)
            if m:
                trig.append(float(m.group(2)))
                fallback += m.group(1) != "policy"
    warm = args.warmup if args.warmup is not None else max(30.0, 0.2 * args.minutes * 60)
    growth = {}
    for name, ss in samples.items():
        after = [(t, r) for t, r in ss if t >= warm]
        if len(after) >= 2:
            (t_a, a), (t_b, b) = after[0], after[-1]
            per_step = 1024.0 * (b - a) / max(1.0, (t_b - t_a) / args.period)  # KB per step
            growth[name] = (a, b, max(r for _, r in after), per_step, t_a, t_b)
    stats = [r.get("stats", {}) for r in policies]
    auto = {k: sum(1 for s in stats if s.get("auto") == k) for k in
            sorted({str(s.get("auto")) for s in stats if s.get("auto")})}
    fallback_epochs = sum(1 for r in recs if r["kind"] == "solve_error")
    deadline = policies[0].get("deadline") if policies else None
    out = {
        "mavs": args.mavs, "locations": args.locations, "horizon": args.horizon, "c": c,
        "planner": args.planner, "solve_deadline_s": deadline,
        "policy_timeout_s": policy_timeout, "epochs_by_auto": auto,
        "epochs_on_fallback": fallback_epochs,
        "period_s": args.period, "minutes": args.minutes, "steps": steps,
        "gcs_exit": code, "wall_s": wall, "world_steps": len(world),
        "steps_resolved_by_deadline": deadline_steps, "agent_steps_not_on_policy": fallback,
        "policy_latency_ms": {q: pct(lat, q) for q in (50, 95, 99, 100)},
        "solve_ms": {q: pct(solve, q) for q in (50, 95, 99, 100)},
        "payload_step_ms": {q: pct(trig, q) for q in (50, 95, 99, 100)},
        "step_interval_ms": {q: pct(gaps, q) for q in (1, 50, 95, 99, 100)},
        "rss_mb_after_warmup": {k: {"first": round(a, 1), "last": round(b, 1),
                                    "max": round(c, 1), "kb_per_step": round(g, 2),
                                    "first_s": round(ta), "last_s": round(tb)}
                                for k, (a, b, c, g, ta, tb) in growth.items()},
    }
    print(json.dumps(out, indent=1))
    print()
    print(f"{args.mavs} MAVs, c = {c}, h = {args.horizon}, {args.locations} locations, planner "
          f"{args.planner}, step period {args.period:g} s, solve deadline {deadline} s, policy "
          f"timeout {policy_timeout:g} s, {args.minutes:g} min ({steps} steps): ground station "
          f"exit {code}, wall {wall:.0f} s")
    print(f"  epochs planned {len(policies) + 1}: after epoch 0 by 'auto' {auto or '-'}, "
          f"planner failed (fallback published) {fallback_epochs}")
    print(f"  world steps {len(world)}, resolved by the deadline (a MAV late) "
          f"{deadline_steps}; agent steps not on the planned policy {fallback} of "
          f"{len(trig)}")
    for label, key in (("history-in → policy-out (ms)", "policy_latency_ms"),
                       ("solve (ms)", "solve_ms"), ("payload step at the agent (ms)",
                                                    "payload_step_ms"),
                       ("interval between closed steps (ms)", "step_interval_ms")):
        print(f"  {label}: " + ", ".join(f"p{q} {v:.1f}" for q, v in out[key].items()))
    print(f"  resident memory after the {warm:.0f} s warm-up, first / last / max MB:")
    for k, v in out["rss_mb_after_warmup"].items():
        print(f"    {k:8s} {v['first']:7.1f} {v['last']:7.1f} {v['max']:7.1f}  "
              f"(growth {v['last'] - v['first']:+.1f} MB from {v['first_s']} s to "
              f"{v['last_s']} s, {v['kb_per_step']:+.2f} KB per step)")
    return out


def pool(paths: list[str], reference: float | None) -> None:
    """Mean, sample sd and standard error per (variant, loss) over the loss-table rows of
    several ``--json`` outputs (runs of the same code and settings with other seeds);
    ``reference``: the loss-free reward to measure "lost" against (default: the loss-free rows
    found)."""
    rows = [r for p in paths for r in json.loads(Path(p).read_text())["loss_table"]
            if "true_reward" in r]
    refs = [r["true_reward"] for r in rows if r["loss"] == 0]
    ref = reference if reference is not None else (float(np.mean(refs)) if refs else None)
    print(f"Pooled over {', '.join(paths)} (loss-free reference {ref}):")
    print("| variant | loss | runs | seeds | on policy | world missed | true reward | sd | "
          "s.e. | lost |")
    print("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|")
    keys = sorted({(r["loss"], r["variant"]) for r in rows})
    for loss, variant in keys:
        got = [r for r in rows if r["variant"] == variant and r["loss"] == loss]
        tr = np.array([r["true_reward"] for r in got])
        sd = float(tr.std(ddof=1)) if len(tr) > 1 else 0.0
        lost = "" if ref is None else f"{100 * (ref - tr.mean()) / abs(ref):.1f} %"
        seeds = ",".join(str(r["fault_seed"]) for r in got)
        print(f"| {variant} | {loss:.0%} | {len(got)} | {seeds} | "
              f"{np.mean([r['policy_steps'] for r in got]):.1f} | "
              f"{np.mean([r['world_missed_steps'] for r in got]):.1f} | {tr.mean():.3f} | "
              f"{sd:.3f} | {sd / np.sqrt(len(tr)):.3f} | {lost} |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--loss-table", action="store_true", help="the loss/delay table")
    p.add_argument("--losses", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.5])
    p.add_argument("--steps", type=int, default=51, help="steps per loss run (51)")
    p.add_argument("--variants", nargs="+", choices=tuple(VARIANTS),
                   default=["no-continue", "old-payload", "single-put", "continue"],
                   help="loss-table rows: 'continue' (the default runtime), 'single-put' "
                        "(every zenoh put once: history_copies = policy_copies = "
                        "policy_queries = 1), 'old-payload' "
                        "(runtime.retry_to_deadline = false) and 'no-continue' (that and "
                        "runtime.continue_policy = false, the behaviour before issue #13)")
    p.add_argument("--load", action="store_true", help="the fleet load run")
    p.add_argument("--mavs", type=int, default=8)
    p.add_argument("--locations", type=int, default=2)
    p.add_argument("--horizon", type=int, default=1)
    p.add_argument("--period-steps", "--c", dest="period_steps", type=int, default=1,
                   help="--load: communication period c in steps (1)")
    p.add_argument("--planner", default=None,
                   choices=PLANNERS,
                   help="--load: the mission's planner (default maa_star for h = 1, else auto)")
    p.add_argument("--solve-deadline", type=float, default=None,
                   help="--load: fixed solve deadline in s (default 0.8 × the step period)")
    p.add_argument("--warmup", type=float, default=None,
                   help="--load: seconds before memory growth is measured (default 20 %% of "
                        "the run, at least 30 s; the processes' windows fill in about 320 "
                        "steps)")
    p.add_argument("--policy-timeout", type=float, default=None,
                   help="--load: seconds an agent waits for a policy (default half the period)")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--period", type=float, default=None,
                   help="step period (default 0.02 s for the loss table, 0.2 s for the load)")
    p.add_argument("--seed", type=int, default=5, help="first fault seed (5)")
    p.add_argument("--seeds", type=int, default=1,
                   help="fault seeds per lossy loss-table row: --seed … --seed + N − 1 (1)")
    p.add_argument("--json", metavar="PATH", default=None)
    p.add_argument("--pool", nargs="+", metavar="JSON", default=None,
                   help="print the loss table's means over several --json outputs and stop")
    p.add_argument("--reference", type=float, default=None,
                   help="with --pool: the loss-free reward (default: the loss-free rows')")
    args = p.parse_args(argv)
    if args.pool:
        pool(args.pool, args.reference)
        return 0
    if not (args.loss_table or args.load):
        p.error("choose --loss-table and/or --load")
    result: dict[str, Any] = {}
    if args.loss_table:
        period = args.period
        args.period = 0.02 if period is None else period
        result["loss_table"] = loss_table(args)
        args.period = period
    if args.load:
        args.period = 0.2 if args.period is None else args.period
        if args.planner is None:
            args.planner = "maa_star" if args.horizon == 1 else "auto"
        if args.period_steps > args.horizon:
            p.error("--period-steps must be at most --horizon (c ≤ h)")
        result["load"] = load(args)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

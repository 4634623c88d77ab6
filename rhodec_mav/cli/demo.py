"""``rhodec-gcs demo``: the whole running system on loopback, with a live view.

Starts the SITL mock (``rhodec-sitl --mission``), one ``rhodec-agent`` per MAV and the ground
station (``rhodec-gcs run``) as separate processes (:mod:`rhodec_mav.runtime.processes`), runs
the mission, relays the ground station's live view and prints the summary beside a heuristic
policy simulated in-process on the same seed, and the in-process simulator's run of the same
planner (equal joint actions and total with exact solves). On a sector-tracking mission the
comparison is the in-process experiment instead (:func:`sector_report`).

Process faults (issue #13): SIGINT, SIGTERM and SIGHUP to the demo stop every child (SIGTERM to
each by PID, SIGKILL after 3 s) and the demo exits 128 + the signal; a ``kill -9`` of the demo
ends its children through ``PR_SET_PDEATHSIG`` (Linux, :mod:`rhodec_mav.runtime.processes`).
The demo prints its children's PIDs (``demo: processes …``). A child that exits with an error
while the mission runs (an agent whose signing key is missing, the SITL mock, the ground
station) ends the demo at once with that child's error line, exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import IO, Any

import numpy as np

from rhodec_mav.cli.run import RunError, _wrap
from rhodec_mav.missions import DEFAULT_MISSION
from rhodec_mav.runtime.processes import Processes, agent_cmd, free_port, gcs_cmd, start_sitl
from rhodec_mav.runtime.settings import RuntimeSettings


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "demo", help="SITL mock + agents + ground station on loopback, live view",
        description=(
            "Start the SITL mock, one rhodec-agent per MAV and the ground station as separate "
            "processes on loopback (embedded zenoh peers, no router, no configuration), run "
            "the mission, print a live per-step view (step, each MAV's payload and "
            "observation, joint-belief entropy, reward) and a final summary beside a heuristic "
            "policy run in-process on the same seed. Stops every process it started, also on "
            "Ctrl-C."))
    p.add_argument("--mission", metavar="FILE", default=str(DEFAULT_MISSION),
                   help=f"mission TOML file (default {DEFAULT_MISSION.name}: the paper's)")
    p.add_argument("--c", type=int, default=None, metavar="C",
                   help="communication period c (default: the mission's, 3)")
    p.add_argument("--steps", type=int, default=None, help="steps (default: the mission's, 51)")
    p.add_argument("--period", type=float, default=None, metavar="SECONDS",
                   help="seconds per step; 0 = as fast as possible (default: the mission's, 1)")
    p.add_argument("--seed", type=int, default=None, help="world seed (default: the mission's)")
    p.add_argument("--baseline", default="turn_taking_cr",
                   help="heuristic to compare with: cameras_only, fixed_roles_cr, "
                        "fixed_roles_rc, turn_taking_cr (default), turn_taking_rc")
    p.add_argument("--exact", action="store_true", help="exact solves whatever the period")
    p.add_argument("--workdir", metavar="DIR", default=None,
                   help="keep the mission log, ground truth and process logs here "
                        "(mission-log.gcs.log, agent-<i>.log, sitl.log; default: a temporary "
                        "directory, removed afterwards)")
    p.add_argument("--verbose", action="store_true", help="also show the agents' own logs")
    p.set_defaults(func=cmd_demo)


@_wrap
def cmd_demo(args: argparse.Namespace) -> int:
    from rhodec_mav.experiments.simulate import (
        PeriodicPlanner,
        heuristic_controller,
        simulate_episode,
    )
    from rhodec_mav.mission import load_mission, resolve_mission
    from rhodec_mav.planners.base import PlannerError
    from rhodec_mav.runtime.settings import runtime_settings
    from rhodec_mav.runtime.step_resolution import radar_counts
    from rhodec_mav.runtime.summary import format_summary

    mission = load_mission(args.mission)
    cfg = runtime_settings(mission, c=args.c, steps=args.steps, seed=args.seed,
                         step_period=args.period, exact=args.exact)
    sector = mission.domain_kind == "sector_tracking"  # compared with the experiment instead
    if sector:
        from rhodec_mav.runtime.sector_planning import mission_params

        mission_params(mission)  # what the running system cannot run: one line, before starting
    try:
        baseline = None if sector else heuristic_controller(args.baseline, cfg.model)
    except PlannerError as exc:
        raise RunError(f"--baseline: {exc}") from None
    # every child logs at the demo's --log-level / --log-format (rhodec_mav/logs.py)
    log_options = ["--log-level", getattr(args, "log_level", "info"),
                   "--log-format", getattr(args, "log_format", "text")]
    options = ["--c", str(cfg.c), "--steps", str(cfg.steps), "--seed", str(cfg.seed),
               "--step-period", repr(cfg.step_period), *log_options]
    gcs_options = list(options) + (["--exact"] if args.exact else [])
    step_timeout = max(1.0, 3 * cfg.step_period)
    with _workdir(args.workdir) as work, _forward_signals():
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        log = work / "mission-log.jsonl"
        summary_path = work / "summary.json"
        mission_path = str(resolve_mission(args.mission).resolve())
        print(f"demo: mission {cfg.name}, {cfg.steps} steps, c = {cfg.c}, step period "
              f"{cfg.step_period:g} s, seed {cfg.seed}; processes log to {work}", flush=True)
        t_start = time.monotonic()
        with Processes() as procs:
            try:
                sitl_log = open(work / "sitl.log", "w")  # noqa: SIM115 - closed below
                agent_logs = [sitl_log]  # each process's log records (its stderr)
                _sitl, ports = start_sitl(procs, mission_path, cfg.seed, cfg.steps, step_timeout,
                                          work / "ground-truth.jsonl", log_options, sitl_log)
                gcs = procs.start("gcs", gcs_cmd(mission_path, endpoint, log, gcs_options + [
                    "--summary-json", str(summary_path)]), subprocess.PIPE)
                gcs_lines: deque[str] = deque(maxlen=50)
                relay = threading.Thread(target=_relay, args=(gcs.stdout, sys.stdout, gcs_lines),
                                         daemon=True)
                relay.start()
                for i, port in enumerate(ports, 1):
                    fh = open(work / f"agent-{i}.log", "w")  # noqa: SIM115 - closed below
                    agent_logs.append(fh)
                    procs.start(f"agent {i}", agent_cmd(mission_path, i, port, endpoint, [
                        *options, "--mission-key", str(log) + ".key"]), fh)
                print("demo: processes " + ", ".join(f"{name}={proc.pid}" for name, proc
                                                      in procs.procs), flush=True)
                budget = 60.0 + cfg.steps * (cfg.step_period + 1.0)
                code = _wait_for_gcs(procs, gcs, budget, work, gcs_lines)
                relay.join(5.0)
                for name, proc in procs.procs:
                    if name.startswith("agent"):
                        with contextlib.suppress(subprocess.TimeoutExpired):
                            proc.wait(10.0)
            except (KeyboardInterrupt, _Signalled) as exc:
                signum = exc.signum if isinstance(exc, _Signalled) else signal.SIGINT
                print(f"\ndemo: {signal.Signals(signum).name}; stopping every process",
                      file=sys.stderr, flush=True)
                procs.stop_all()
                return 128 + int(signum)
            finally:
                procs.stop_all()
                for fh in locals().get("agent_logs", []):
                    fh.close()
            if args.verbose:
                for i in range(1, len(ports) + 1):
                    print((work / f"agent-{i}.log").read_text(), end="")
        wall = time.monotonic() - t_start
        if code != 0 or not summary_path.exists():
            why = _child_error("gcs", work, gcs_lines)
            raise RunError(f"the ground station exited with status {code}"
                           + (f": {why}" if why else f"; see {work}"))
        summary = json.loads(summary_path.read_text())
        if baseline is None:
            print()
            print(sector_report(cfg, summary, log, work / "ground-truth.jsonl"))
            print()
            print(format_summary(summary))
            print(f"  wall time {wall:.1f} s for {cfg.steps} steps at {cfg.step_period:g} s per "
                  f"step ({cfg.steps / wall:.1f} steps/s)")
            if args.workdir:
                print(f"  mission log: {log} (replay: rhodec-gcs replay {log})")
            return 0
        base = simulate_episode(cfg.model, baseline, cfg.seed, cfg.steps)
        planner = PeriodicPlanner(mission.planner, mission.horizon, cfg.c)
        check = simulate_episode(cfg.model, planner, cfg.seed, cfg.steps)
        obj = cfg.model.objective
        same = (check.joint_actions.tolist() == summary["joint_actions"]
                and abs(check.total(obj) - summary["total_reward"]) <= 1e-9)
        radar, both = radar_counts(cfg.model, base.actions.tolist())
        print()
        print(f"{'':32s}{'rhoDec-POMDP (distributed)':>28s}{args.baseline + ' (in-process)':>28s}")
        rows = [
            (f"total reward ({obj.value})", f"{summary['total_reward']:.4f}",
             f"{base.total(obj):.4f}"),
            ("mean joint-belief entropy (bits)", f"{summary['mean_entropy_bits']:.4f}",
             f"{float(base.entropy_bits[:-1].mean()):.4f}"),
            ("radar uses per MAV", str(summary["radar_uses"]), str(radar)),
            ("steps with both radars", str(summary["interference_steps"]), str(both)),
        ]
        for label, a, b in rows:
            print(f"{label:32s}{a:>28s}{b:>28s}")
        print()
        print(format_summary(summary))
        how = ("exact solves" if cfg.solve_deadline is None else
               f"distributed solves under a {cfg.solve_deadline:g} s deadline, the simulator's "
               "exact")
        print(f"  in-process simulator, same seed and planner: total {check.total(obj):.6f}; "
              f"joint actions and total {'EQUAL' if same else 'DIFFERENT'} ({how})")
        print(f"  wall time {wall:.1f} s for {cfg.steps} steps at {cfg.step_period:g} s per step "
              f"({cfg.steps / wall:.1f} steps/s)")
        if args.workdir:
            print(f"  mission log: {log} (replay: rhodec-gcs replay {log})")
    return 0


@contextlib.contextmanager
def _workdir(path: str | None) -> Iterator[Path]:
    if path:
        p = Path(path)
        p.mkdir(parents=True, exist_ok=True)
        for name in ("mission-log.jsonl", "summary.json"):
            with contextlib.suppress(FileNotFoundError):
                (p / name).unlink()
        yield p
    else:
        with tempfile.TemporaryDirectory(prefix="rhodec-demo-") as tmp:
            yield Path(tmp)


class _Signalled(BaseException):
    """SIGTERM or SIGHUP reached the demo (raised in the main thread, like KeyboardInterrupt)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _forward_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`_Signalled` in the main thread, so the demo stops its
    children (``finally: stop_all``) and exits 128 + signal; the previous handlers come back
    afterwards."""
    def handler(signum: int, frame: object) -> None:
        raise _Signalled(signum)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _child_error(name: str, work: Path, gcs_lines: deque[str]) -> str:
    """The last error line a child wrote (its log file, or the relayed ground-station
    output), or '' when there is none."""
    lines: list[str] = list(gcs_lines) if name == "gcs" else []
    if name.startswith("agent"):
        path = work / f"agent-{name.split()[-1]}.log"
        with contextlib.suppress(OSError):
            with open(path, encoding="utf-8", errors="replace") as fh:
                lines = list(deque(fh, maxlen=50))
    errors = [ln.strip() for ln in lines if "error" in ln.lower()]
    return errors[-1] if errors else (lines[-1].strip() if lines else "")


def _wait_for_gcs(procs: Processes, gcs: subprocess.Popen[Any], budget: float, work: Path,
                  gcs_lines: deque[str]) -> int:
    """Wait up to ``budget`` s for the ground station; a child that exits with an error first
    (an agent that cannot start, the SITL mock) is a :class:`RunError` with its error line."""
    end = time.monotonic() + budget
    while True:
        try:
            return gcs.wait(0.2)
        except subprocess.TimeoutExpired:
            pass
        for name, proc in procs.procs:
            code = proc.poll()
            if proc is not gcs and code not in (None, 0):
                why = _child_error(name, work, gcs_lines) or (
                    "see its output above" if name == "sitl" else f"see {work}")
                raise RunError(f"{name} exited with status {code}: {why}")
        if time.monotonic() >= end:
            raise RunError(f"the mission did not finish within {budget:g} s")


def _relay(src: IO[str] | None, dst: IO[str], keep: deque[str] | None = None,
           records: IO[str] | None = None) -> None:
    """Copy the ground station's output (its stdout and stderr, one pipe) to ``dst``: the live
    view, without the summary block (the demo prints it itself); its log records go to
    ``records`` (default ``sys.stderr``), so ``dst`` carries the view alone. Every line is
    also kept in ``keep`` (the error line of a failed run)."""
    from rhodec_mav.log_formats import RECORD_LINE

    if src is None:
        return
    for line in src:
        if keep is not None:
            keep.append(line)
        if RECORD_LINE.match(line):
            out = records if records is not None else sys.stderr
            out.write(line)
            out.flush()
            continue
        if line.startswith("distributed run:") or line.startswith("  "):
            if not line.startswith(("  plan", "  MAV", "  KF")):
                continue  # the summary block: the demo prints it itself
        dst.write(line)
        dst.flush()



def sector_report(settings: RuntimeSettings, summary: dict[str, Any], log_path: Any,  # noqa: ANN401
                truth_path: Any) -> str:  # noqa: ANN401
    """``rhodec-gcs demo`` on a sector mission: the running system against the in-process
    experiment (experiments/sectors.py, ρDec-POMDP and sweep) on the same seed and target.

    Over the steps t = 1..K the ground station's KF covers (K = (number of closed periods)·c):
    mean differential entropy of the KF position estimate (nats), steps with interference
    (some observer's data corrupted, from the mock's ground truth) and with overlapping
    sectors, Σ_t ‖μ_t − x_t‖² against the true position (m²), detections fed to the KF. Both
    the in-process ρDec-POMDP and the running agents observe "detected inside the chosen
    sector" (before the KF's gate; docs/sector_tracking.md), so with exact solves and every
    step on its policy the first two rows agree up to the float32 detection points; the
    in-process run solves exactly, the running ground station under its deadline when the
    step period is > 0."""
    from rhodec_mav.experiments.sectors import POLICY_LABELS, run_seed
    from rhodec_mav.runtime.mission_log import read_log
    from rhodec_mav.runtime.sector_planning import mission_params

    c = settings.c
    records, _ = read_log(log_path)
    kf: dict[int, tuple[list[float], float]] = {}
    for r in records:
        st = r.get("model_state") if r["kind"] == "period" else None
        if st:
            t0 = int(r["period"]) * c
            for j, (m, h) in enumerate(zip(st["step_means"], st["step_entropy_nats"],
                                           strict=True)):
                kf[t0 + j + 1] = (m, float(h))
    truth: dict[int, dict[str, Any]] = {}
    with open(truth_path, encoding="utf-8") as fh:
        for line in fh:
            d = json.loads(line)
            if d.get("kind") == "step":
                truth[int(d["step"])] = d
    K = max(kf, default=0)
    if K == 0:
        return "sector tracking: no planning period closed; nothing to compare"
    ts = range(1, K + 1)
    sse = sum(float(np.sum((np.asarray(kf[t][0]) - np.asarray(truth[t - 1]["target"])) ** 2))
              for t in ts)
    rows = [("running system (distributed)", float(np.mean([kf[t][1] for t in ts])),
             sum(any(truth[t]["corrupted"]) for t in range(K)),
             sum(float(truth[t]["overlap"]) > 0.0 for t in range(K)), sse,
             int(summary.get("model", {}).get("fixes", 0)))]
    params = replace(mission_params(settings.mission), steps=settings.steps)
    for name, ep in run_seed(params, settings.seed, ("rho", "sweep"), settings.steps).items():
        rows.append((f"in-process {POLICY_LABELS[name]}", float(np.mean(ep.entropy[1:K + 1])),
                     int(np.sum(ep.interference[:K])), int(np.sum(ep.overlap[:K])),
                     float(np.sum((ep.means[1:K + 1] - np.asarray(
                         [truth[t - 1]["target"] for t in ts])) ** 2)),
                     int(np.sum(ep.fed[:K]))))
    how = ("exact" if settings.solve_deadline is None
           else f"under a {settings.solve_deadline:g} s deadline")
    lines = [f"sector tracking, seed {settings.seed}, steps 1..{K} (the ground station's KF; "
             f"same target and sensor draws for every row)",
             f"{'':44s}{'mean H [nats]':>14s}{'interference':>14s}{'overlap':>9s}"
             f"{'SSE vs true [m²]':>18s}{'fixes':>7s}"]
    for label, h, inter, over, e, fixes in rows:
        lines.append(f"{label:44s}{h:>14.3f}{inter:>14d}{over:>9d}{e:>18.3f}{fixes:>7d}")
    lines.append(
        f"solve per planning step (running ground station, {how}): n = {summary['solves']}, "
        f"median {summary['solve_ms_median']:.0f} ms, p95 {summary.get('solve_ms_p95', 0):.0f} "
        f"ms, max {summary['solve_ms_max']:.0f} ms; model build median "
        f"{summary.get('model', {}).get('build_ms_median', float('nan')):.0f} ms; step period "
        f"{settings.step_period:g} s")
    lines.append("(every row observes 'detected inside the chosen sector', before the KF's "
                 "gate; the rows agree when every step is on an exact policy)")
    return "\n".join(lines)

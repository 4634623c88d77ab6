"""``rhodec-gcs run | replay | status | demo``: the ground station and the one-command demo.

* ``run`` — the planner service (:mod:`rhodec_mav.runtime.ground_station`) on an embedded
  zenoh peer, with the durable mission log;
* ``replay LOG`` — recompute every belief and reward of a run from its log and print the same
  summary;
* ``status`` — ask a running ground station for its agents, epochs and last packets;
* ``demo`` — start the SITL mock, one agent per MAV and the ground station as separate
  processes on loopback, run the mission and print a live view and a summary beside a
  heuristic policy on the same seed.

``python -m rhodec_mav.cli.run sitl …`` runs the SITL mock as a process (used by ``demo`` and
the tests): it prints one JSON line ``{"ports": [...]}`` with the vehicles' UDP ports when
they are up, and stops when the mission is over or on SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from rhodec_mav.missions import DEFAULT_MISSION

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


class RunError(RuntimeError):
    """A user-facing failure of run/replay/status/demo (one line, no traceback)."""


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from rhodec_mav.runtime.agent import add_run_options

    p = subparsers.add_parser(
        "run", help="run the ground-station planner service",
        description=(
            "The ground-station planner service: subscribes to the agents' histories, updates "
            "the joint belief every c steps (marginalising exactly over a missing history with "
            "that agent's policy), re-solves the rhoDec-POMDP and publishes each agent's local "
            "policy with a new epoch. Answers policy queries of restarting agents and status "
            "queries. Writes a durable mission log (JSON Lines, flushed per record, fsync'd "
            "per batch of events)."))
    p.add_argument("--mission", required=True, metavar="FILE", help="mission TOML file")
    _zenoh_options(p, listen_default=True)
    p.add_argument("--log", metavar="PATH", default=None,
                   help="mission log to write (default runs/<mission>-<date-time>.jsonl); "
                        "if it exists and is this mission's, unfinished, the ground station "
                        "resumes from it (restart after a crash)")
    add_run_options(p)
    p.add_argument("--exact", action="store_true",
                   help="solve exactly even when the step period is > 0 (default: the solve "
                        "deadline is 80%% of the step period, or runtime.solve_deadline)")
    p.add_argument("--quiet", action="store_true", help="no live per-step view")
    p.add_argument("--summary-json", metavar="PATH", default=None,
                   help="also write the final summary as JSON to PATH")
    p.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                   help="give up after this long (default: scaled from steps and period)")
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser(
        "replay", help="recompute beliefs and rewards from a mission log",
        description=("Re-decode every packet of a mission log, recompute the joint beliefs of "
                     "every period and step and the rewards, check them against the logged "
                     "values and print the same summary as 'run'. Exit status 1 if anything "
                     "differs."))
    p.add_argument("log", metavar="LOG", help="mission log written by 'rhodec-gcs run'")
    p.add_argument("--mission", metavar="FILE", default=None,
                   help="mission file (default: the one named in the log)")
    p.set_defaults(func=cmd_replay)

    p = subparsers.add_parser(
        "status", help="show the live agents of a running mission",
        description="Ask a running ground station for its agents: liveliness, policy epoch, "
                    "last step, last history and the age of the last packet.")
    p.add_argument("--mission", required=True, metavar="FILE", help="mission TOML file")
    _zenoh_options(p, listen_default=False)
    p.add_argument("--timeout", type=float, default=2.0, metavar="SECONDS",
                   help="how long to wait for answers (default 2)")
    p.set_defaults(func=cmd_status)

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
                        "(default: a temporary directory, removed afterwards)")
    p.add_argument("--verbose", action="store_true", help="also show the agents' own logs")
    p.set_defaults(func=cmd_demo)


def _zenoh_options(p: argparse.ArgumentParser, listen_default: bool) -> None:
    if listen_default:
        p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                       help=f"zenoh endpoint to listen on (default {DEFAULT_ENDPOINT}); "
                            "repeatable")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to" + (" (default: none)" if listen_default
                                                          else f" (default {DEFAULT_ENDPOINT})")
                   + "; repeatable")
    p.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="zenoh JSON5 config file (TLS, user/password, access control, "
                        "router/client); default: the mission's runtime.zenoh_config, else "
                        "peer mode, the endpoints given, multicast scouting off")


def _errors() -> tuple[type[BaseException], ...]:
    from rhodec_mav.runtime.mission_log import MissionLogError
    from rhodec_mav.runtime.transport import TransportError

    return (RunError, MissionLogError, TransportError)


def _wrap(fn: Any) -> Any:  # noqa: ANN401
    def inner(args: argparse.Namespace) -> int:
        try:
            return int(fn(args) or 0)
        except _errors() as exc:
            print(f"rhodec-gcs: error: {exc}", file=sys.stderr)
            return 2

    return inner


# ---- run ------------------------------------------------------------------------------------


def _settings(args: argparse.Namespace, mission_path: str) -> Any:  # noqa: ANN401
    from rhodec_mav.mission import load_mission
    from rhodec_mav.runtime.ground_station import runtime_settings

    mission = load_mission(mission_path)
    return runtime_settings(
        mission, c=args.c, steps=args.steps, seed=args.seed, step_period=args.step_period,
        policy_timeout=args.policy_timeout, history_timeout=args.history_timeout,
        exact=getattr(args, "exact", False), startup_timeout=args.startup_timeout,
        zenoh_loss=args.zenoh_loss, zenoh_delay=args.zenoh_delay, fault_seed=args.fault_seed)


@_wrap
def cmd_run(args: argparse.Namespace) -> int:
    from rhodec_mav.mission import MissionError
    from rhodec_mav.runtime.ground_station import GroundStation, format_summary
    from rhodec_mav.runtime.mission_log import MissionLog
    from rhodec_mav.runtime.transport import ZenohTransport, with_faults

    s = _settings(args, args.mission)
    zcfg = args.zenoh_config if args.zenoh_config is not None else str(
        s.mission.runtime["zenoh_config"])
    listen = args.listen if args.listen is not None else ([] if zcfg else [DEFAULT_ENDPOINT])
    log_path = Path(args.log) if args.log else Path("runs") / (
        f"{s.name}-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    timeout = args.timeout
    if timeout is None:
        timeout = s.startup_timeout + s.steps * (s.step_period + 1.0) + 60.0
    stop = threading.Event()
    records = None
    if log_path.exists() and log_path.stat().st_size > 0:
        # a restart: rebuild from the log of this mission and carry on writing it
        log, records, problems = MissionLog.resume(log_path, sync="batch")
        for p in problems:
            print(f"rhodec-gcs: warning: {p} (cut off)", file=sys.stderr)
    else:
        log = MissionLog(log_path, sync="batch")
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        with log, \
                ZenohTransport(listen, args.connect, zcfg or None) as zt, \
                with_faults(zt, s.zenoh_loss, s.zenoh_delay, s.fault_seed, "gcs") as t:
            gs = GroundStation(s, t, log, view=None if args.quiet else sys.stdout)
            if not args.quiet:
                how = ("exact" if s.solve_deadline is None
                       else f"deadline {s.solve_deadline:g} s")
                print(f"ground station of mission {s.name}: listening on "
                      f"{', '.join(listen) or '(config file)'}; log {log_path}; c = {s.c}, "
                      f"{s.steps} steps, step period {s.step_period:g} s, solve "
                      f"{how}",
                      flush=True)
            if records is None:
                gs.start()
            else:
                try:
                    gs.resume(records)
                except MissionError as exc:
                    raise RunError(f"{log_path}: {exc}") from None
                records = []  # rebuilt; the ground station keeps no copy of the log
                if not args.quiet:
                    print(f"resumed from {log_path}: epoch {gs.epoch}, next period "
                          f"{gs.next_period}, next step {gs.next_step}", flush=True)
            try:
                summary = gs.run(timeout=timeout, stop=stop)
            finally:
                gs.close()
    except KeyboardInterrupt:
        print("rhodec-gcs: interrupted", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    if summary is None:
        why = "stopped" if stop.is_set() else f"mission not over after {timeout:g} s"
        print(f"rhodec-gcs: {why} at step {gs.next_step} of {s.steps}; log {log_path}",
              file=sys.stderr)
        return 1
    print(format_summary(summary), flush=True)
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(summary, indent=1))
    return 0


# ---- replay -----------------------------------------------------------------------------------


def replay(log_path: str | Path, mission_path: str | None = None
           ) -> tuple[dict[str, Any], dict[str, Any], list[str]]:
    """Recompute a run from its log: (summary, checks, problems).

    ``checks`` has ``periods``, ``steps`` (counts recomputed), ``max_belief_diff``,
    ``max_rho_diff`` and ``matches`` (every recomputed value equals the logged one to 1e-12).
    """
    from rhodec_mav.mission import load_mission
    from rhodec_mav.policy import JointPolicy
    from rhodec_mav.runtime import messages as msg
    from rhodec_mav.runtime.ground_station import camera_actions, runtime_settings, summarise
    from rhodec_mav.runtime.joint_belief import period_belief, step_belief
    from rhodec_mav.runtime.mission_log import read_log
    from rhodec_mav.runtime.model_provider import make_provider

    records, problems = read_log(log_path)
    header = records[0]
    path = mission_path or header.get("mission_file")
    if not path:
        raise RunError(f"{log_path}: the log names no mission file; pass --mission")
    mission = load_mission(path)
    if mission.name != header["mission"]:
        raise RunError(f"{path} is mission {mission.name!r}, the log is {header['mission']!r}")
    s = runtime_settings(mission, c=header["c"], steps=header["steps"], seed=header["seed"],
                         step_period=header["step_period"], exact=True)
    model = s.model
    if model.describe() != header["model"]:
        raise RunError(f"{path} describes another model than the log: {model.describe()}")
    limits = s.limits
    by_seq = {r["seq"]: r for r in records}
    provider = make_provider(s)  # the model of each epoch (re-mapped per planning step)

    def packet(seq: int | None, kind: str) -> Any:  # noqa: ANN401
        if seq is None:
            return None
        rec = by_seq[seq]
        return msg.decode(rec["packet"].encode(), limits, expect=kind, key=rec["key"])

    policies: dict[int, JointPolicy] = {}
    plans: list[dict[str, Any]] = []
    beliefs = {0: provider.step_prior(0, np.array(model.b0, dtype=float))}
    max_db = 0.0
    max_dkf = 0.0
    max_drho = 0.0
    periods = 0
    marginalised: list[tuple[int, tuple[int, ...]]] = []
    rejected: dict[str, int] = {}
    late = 0
    step_beliefs = [beliefs[0]]
    actions: list[tuple[int, ...]] = []
    observations: list[tuple[int | None, ...]] = []
    rules: list[tuple[str, ...]] = []
    camera = camera_actions(model)
    seen_steps: dict[int, int] = {}
    seen_periods: dict[int, int] = {}
    seen_epochs: dict[int, int] = {}
    restarts = 0
    seqs = [int(r["seq"]) for r in records]
    for r in records:
        kind = r["kind"]
        if kind == "step":
            seen_steps[r["step"]] = seen_steps.get(r["step"], 0) + 1
        elif kind == "period":
            seen_periods[r["period"]] = seen_periods.get(r["period"], 0) + 1
        elif kind == "policy":
            seen_epochs[r["epoch"]] = seen_epochs.get(r["epoch"], 0) + 1
        elif kind == "restart":
            restarts += 1
        if kind == "step" and seen_steps[r["step"]] > 1:
            continue  # reported below; the first record of a step counts
        if kind == "packet" and not r["accepted"]:
            rejected[r["reason"]] = rejected.get(r["reason"], 0) + 1
        elif kind == "late":
            late += 1
        elif kind == "policy":
            policies[r["epoch"]] = JointPolicy.from_dict(r["policy"], "log policy")
            if r["epoch"] in beliefs:
                max_db = max(max_db, float(np.abs(beliefs[r["epoch"]] - r["belief"]).max()))
            plans.append({"solve_seconds": r["solve_seconds"],
                          "latency_seconds": r["latency_seconds"],
                          "latency_excl_solve_seconds": r["latency_excl_solve_seconds"]})
        elif kind == "period":
            k = r["period"]
            hist: list[list[tuple[int, int | None]] | None] = []
            for a in range(1, model.n_agents + 1):
                pkt = packet(r["used"][str(a)], "history")
                hist.append(None if pkt is None else
                            [(e.action, e.observation) for e in pkt.entries])
            pols = list(policies[k].local)
            if r.get("note"):
                hist = [None if h is None else [(a, None) for a, _ in h] for h in hist]
            res = period_belief(provider.model(k), beliefs[k], pols, hist, s.c)
            beliefs[k + 1] = res.belief
            max_db = max(max_db, float(np.abs(res.belief - np.asarray(r["belief"])).max()))
            state = r.get("model_state")
            if state is not None:  # the provider's state (sector KF) recomputed from packets
                fed = {int(a): (packet(q, "history"), q) for a, q in state["packets"].items()}
                beliefs[k + 1], again = provider.next_epoch(k, res.belief, fed)
                max_dkf = max(max_dkf, *(float(np.abs(np.asarray(again[key], dtype=float)
                                                      - np.asarray(state[key])).max())
                                         for key in ("mean", "cov", "anchor")))
                max_db = max(max_db, float(np.abs(beliefs[k + 1] - r["plan_belief"]).max()))
            if res.missing:
                marginalised.append((k, tuple(m + 1 for m in res.missing)))
            periods += 1
        elif kind == "step":
            t = r["step"]
            acts, obs, rl = [], [], []
            subs = r.get("from_history") or {}
            for a in range(1, model.n_agents + 1):
                pkt = packet(r["used"][str(a)], "status")
                if pkt is None and str(a) in subs:
                    hp = packet(subs[str(a)], "history")
                    e = hp.entries[t - hp.start_step]
                    acts.append(e.action)
                    obs.append(e.observation)
                    rl.append(e.rule)
                elif pkt is None:
                    acts.append(camera[a - 1])
                    obs.append(None)
                    rl.append("silent")
                else:
                    acts.append(pkt.action)
                    obs.append(pkt.observation)
                    rl.append(pkt.rule)
            m_t = provider.model(t // s.c) or model
            b = step_beliefs[t] = provider.step_prior(t, step_beliefs[t])
            max_db = max(max_db, float(np.abs(b - np.asarray(r["belief"])).max()))
            rho = float(m_t.rho(b, m_t.joint_action(acts)))
            max_drho = max(max_drho, abs(rho - r["rho"]))
            post, _ = step_belief(m_t, b, acts, obs)
            step_beliefs.append(post)
            actions.append(tuple(acts))
            observations.append(tuple(obs))
            rules.append(tuple(rl))
    if not actions:
        raise RunError(f"{log_path}: no step was recorded")
    summary = summarise(model, s, step_beliefs, actions, observations, plans, marginalised,
                        rejected, late, rules)
    if extra := provider.summary():
        summary["model"] = extra
    closed = sorted(seen_steps)
    duplicates = {
        "steps": sorted(k for k, v in seen_steps.items() if v > 1),
        "periods": sorted(k for k, v in seen_periods.items() if v > 1),
        "epochs": sorted(k for k, v in seen_epochs.items() if v > 1),
        "seq": sum(1 for i in range(1, len(seqs)) if seqs[i] <= seqs[i - 1]),
    }
    missing = {
        "steps": sorted(set(range(closed[-1] + 1)) - set(closed)) if closed else [],
        "periods": sorted(set(range(max(seen_periods) + 1)) - set(seen_periods))
        if seen_periods else [],
        "epochs": sorted(set(range(max(seen_epochs) + 1)) - set(seen_epochs))
        if seen_epochs else [],
    }
    intact = not any(duplicates.values()) and not any(missing.values())
    checks = {"periods": periods, "steps": len(actions), "max_belief_diff": max_db,
              "max_rho_diff": max_drho, "max_model_state_diff": max_dkf,
              "matches": max_db <= 1e-12 and max_drho <= 1e-12 and max_dkf <= 1e-12 and intact,
              "complete": len(actions) == s.steps, "duplicates": duplicates,
              "missing": missing, "intact": intact, "restarts": restarts}
    logged = [r for r in records if r["kind"] == "summary"]
    if logged:
        checks["summary_matches"] = (
            abs(logged[-1]["summary"]["total_reward"] - summary["total_reward"]) <= 1e-12
            and logged[-1]["summary"]["joint_actions"] == summary["joint_actions"])
    return summary, checks, problems


@_wrap
def cmd_replay(args: argparse.Namespace) -> int:
    from rhodec_mav.runtime.ground_station import format_summary

    summary, checks, problems = replay(args.log, args.mission)
    for p in problems:
        print(f"rhodec-gcs: warning: {p}", file=sys.stderr)
    print(format_summary(summary, title="replay"))
    ok = checks["matches"] and checks.get("summary_matches", True)
    if not checks["intact"]:
        print(f"  log records duplicated: {checks['duplicates']}; missing: {checks['missing']}")
    if checks["restarts"]:
        print(f"  the ground station was restarted {checks['restarts']} time(s) from this log; "
              "no step, period or policy record is missing or duplicated")
    if "model" in summary:
        print(f"  model states (sector KF) recomputed from the logged history packets: max "
              f"|difference| {checks['max_model_state_diff']:.3g}")
    print(f"  recomputed {checks['periods']} period beliefs and {checks['steps']} steps: max "
          f"|belief difference| {checks['max_belief_diff']:.3g}, max |rho difference| "
          f"{checks['max_rho_diff']:.3g}; "
          + ("everything matches the log" if ok else "MISMATCH with the log")
          + ("" if checks["complete"] else " (the run did not finish)"))
    return 0 if ok else 1


# ---- status -----------------------------------------------------------------------------------


@_wrap
def cmd_status(args: argparse.Namespace) -> int:
    from rhodec_mav.mission import load_mission
    from rhodec_mav.runtime import messages as msg
    from rhodec_mav.runtime.transport import ZenohTransport

    mission = load_mission(args.mission)
    keys = msg.Keys(mission.name)
    zcfg = args.zenoh_config if args.zenoh_config is not None else str(
        mission.runtime["zenoh_config"])
    connect = args.connect or ([] if zcfg else [DEFAULT_ENDPOINT])
    limits = msg.Limits(mission.name, mission.model.n_agents)
    with ZenohTransport([], connect, zcfg or None) as t:
        # the session needs a moment to connect and learn the remote declarations
        end = time.monotonic() + max(args.timeout, 0.1)
        alive: list[str] = []
        replies: list[tuple[str, bytes]] = []
        while time.monotonic() < end:
            step = min(0.5, max(0.05, end - time.monotonic()))
            replies = t.query(keys.gcs_status, timeout=step)
            if replies:
                alive = t.alive(keys.all_alive, timeout=step)
                break
            time.sleep(0.05)
    status = None
    for key, payload in replies:
        try:
            status = msg.decode(payload, limits, expect="gcs_status")
        except msg.PacketError as err:
            print(f"  rejected reply on {key}: {err}")
    if status is None:
        print(f"mission {mission.name}: no ground station answered on "
              f"{', '.join(connect) or 'the configured endpoints'} within {args.timeout:g} s")
        return 1
    assert isinstance(status, msg.GcsStatusPacket)
    live = [a for a, v in sorted(status.agents.items(), key=lambda kv: int(kv[0]))
            if v.get("alive")]
    print(f"mission {mission.name}: ground station up, epoch {status.epoch}, last closed "
          f"step {status.last_step}; agents alive (liveliness): {', '.join(live) or 'none'}")
    print(f"  rejected packets {sum(status.rejected.values())} "
          f"({', '.join(f'{k} {v}' for k, v in status.rejected.items() if v) or 'none'}); "
          f"tokens seen from here: {', '.join(k.rsplit('/', 1)[1] for k in alive) or 'none'}")
    print(f"  {'agent':>5} {'alive':>5} {'epoch':>5} {'step':>5} {'history':>7} {'rule':>8} "
          f"{'packets':>7} {'age s':>6}")
    for aid, v in sorted(status.agents.items(), key=lambda kv: int(kv[0])):
        age = "-" if v.get("age") is None else f"{v['age']:.2f}"
        print(f"  {aid:>5} {'yes' if v.get('alive') else 'no':>5} {v.get('epoch', -1):>5} "
              f"{v.get('last_step', -1):>5} {v.get('last_history_period', -1):>7} "
              f"{v.get('rule', '') or '-':>8} {v.get('packets', 0):>7} {age:>6}")
    return 0


# ---- processes ---------------------------------------------------------------------------------


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A currently free loopback port (TCP by default)."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def python_cmd(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def stop_process(proc: subprocess.Popen[Any], grace: float = 3.0) -> None:
    """Stop one child by its PID: SIGTERM, then SIGKILL after ``grace`` seconds."""
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(grace)


class Processes:
    """Children of one demo/test run; :meth:`stop_all` stops each by its PID."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen[Any]]] = []

    def start(self, name: str, cmd: list[str], stdout: IO[Any] | int | None,
              stderr: IO[Any] | int | None = subprocess.STDOUT,
              extra_env: dict[str, str] | None = None) -> subprocess.Popen[Any]:
        """Start one child (its own session) with this environment plus ``extra_env``."""
        env = dict(os.environ) | (extra_env or {})
        env["PYTHONUNBUFFERED"] = "1"
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                    else "")
        proc = subprocess.Popen(cmd, stdout=stdout, stderr=stderr, env=env,
                                start_new_session=True, text=True)
        self.procs.append((name, proc))
        return proc

    def stop_all(self) -> None:
        for _, proc in reversed(self.procs):
            stop_process(proc)

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def read_ready_line(proc: subprocess.Popen[Any], timeout: float) -> dict[str, Any]:
    """The SITL process's first stdout line (JSON), within ``timeout`` seconds."""
    result: dict[str, Any] = {}

    def reader() -> None:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        with contextlib.suppress(json.JSONDecodeError):
            result.update(json.loads(line))

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    th.join(timeout)
    if "ports" not in result:
        raise RunError(f"the SITL mock did not come up within {timeout:g} s "
                       f"(exit status {proc.poll()})")
    return result


def start_sitl(procs: Processes, mission: str, seed: int, steps: int, step_timeout: float,
               ground_truth: Path | None = None, extra: Sequence[str] = ()
               ) -> tuple[subprocess.Popen[Any], list[int]]:
    cmd = python_cmd("rhodec_mav.cli.run", "sitl", "--mission", mission, "--seed", str(seed),
                     "--steps", str(steps), "--step-timeout", str(step_timeout), *extra)
    if ground_truth is not None:
        cmd += ["--ground-truth", str(ground_truth)]
    proc = procs.start("sitl", cmd, subprocess.PIPE, None)
    ready = read_ready_line(proc, 20.0)
    return proc, [int(p) for p in ready["ports"]]


def agent_cmd(mission: str, agent: int, mav_port: int, gcs_endpoint: str,
              options: Sequence[str]) -> list[str]:
    return python_cmd("rhodec_mav.runtime.agent", "--mission", mission, "--agent", str(agent),
                      "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--connect", gcs_endpoint,
                      *options)


def gcs_cmd(mission: str, endpoint: str, log: Path, options: Sequence[str]) -> list[str]:
    return python_cmd("rhodec_mav.cli.main", "run", "--mission", mission, "--listen", endpoint,
                      "--log", str(log), *options)


# ---- demo ---------------------------------------------------------------------------------


@_wrap
def cmd_demo(args: argparse.Namespace) -> int:
    from rhodec_mav.experiments.simulate import (
        PeriodicPlanner,
        heuristic_controller,
        simulate_episode,
    )
    from rhodec_mav.mission import load_mission, resolve_mission
    from rhodec_mav.planners.base import PlannerError
    from rhodec_mav.runtime.ground_station import format_summary, runtime_settings

    mission = load_mission(args.mission)
    s = runtime_settings(mission, c=args.c, steps=args.steps, seed=args.seed,
                         step_period=args.period, exact=args.exact)
    sector = mission.domain_kind == "sector_tracking"  # compared with the experiment instead
    if sector:
        from rhodec_mav.runtime.sector_planning import mission_params

        mission_params(mission)  # what the running system cannot run: one line, before starting
    try:
        baseline = None if sector else heuristic_controller(args.baseline, s.model)
    except PlannerError as exc:
        raise RunError(f"--baseline: {exc}") from None
    options = ["--c", str(s.c), "--steps", str(s.steps), "--seed", str(s.seed),
               "--step-period", repr(s.step_period)]
    gcs_options = list(options) + (["--exact"] if args.exact else [])
    step_timeout = max(1.0, 3 * s.step_period)
    with _workdir(args.workdir) as work:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        log = work / "mission-log.jsonl"
        summary_path = work / "summary.json"
        mission_path = str(resolve_mission(args.mission).resolve())
        print(f"demo: mission {s.name}, {s.steps} steps, c = {s.c}, step period "
              f"{s.step_period:g} s, seed {s.seed}; processes log to {work}", flush=True)
        t_start = time.monotonic()
        with Processes() as procs:
            try:
                _sitl, ports = start_sitl(procs, mission_path, s.seed, s.steps, step_timeout,
                                          work / "ground-truth.jsonl")
                gcs = procs.start("gcs", gcs_cmd(mission_path, endpoint, log, gcs_options + [
                    "--summary-json", str(summary_path)]), subprocess.PIPE)
                relay = threading.Thread(target=_relay, args=(gcs.stdout, sys.stdout),
                                         daemon=True)
                relay.start()
                agent_logs = []
                for i, port in enumerate(ports, 1):
                    fh = open(work / f"agent-{i}.log", "w")  # noqa: SIM115 - closed below
                    agent_logs.append(fh)
                    procs.start(f"agent {i}", agent_cmd(mission_path, i, port, endpoint, options),
                                fh)
                budget = 60.0 + s.steps * (s.step_period + 1.0)
                try:
                    code = gcs.wait(budget)
                except subprocess.TimeoutExpired:
                    raise RunError(f"the mission did not finish within {budget:g} s") from None
                relay.join(5.0)
                for name, proc in procs.procs:
                    if name.startswith("agent"):
                        with contextlib.suppress(subprocess.TimeoutExpired):
                            proc.wait(10.0)
            except KeyboardInterrupt:
                print("\ndemo: interrupted; stopping every process", file=sys.stderr, flush=True)
                procs.stop_all()
                return 130
            finally:
                procs.stop_all()
                for fh in locals().get("agent_logs", []):
                    fh.close()
            if args.verbose:
                for i in range(1, len(ports) + 1):
                    print((work / f"agent-{i}.log").read_text(), end="")
        wall = time.monotonic() - t_start
        if code != 0 or not summary_path.exists():
            raise RunError(f"the ground station exited with status {code}; see {work}")
        summary = json.loads(summary_path.read_text())
        if baseline is None:
            from rhodec_mav.runtime.sector_planning import demo_report

            print()
            print(demo_report(s, summary, log, work / "ground-truth.jsonl"))
            print()
            print(format_summary(summary))
            print(f"  wall time {wall:.1f} s for {s.steps} steps at {s.step_period:g} s per step "
                  f"({s.steps / wall:.1f} steps/s)")
            if args.workdir:
                print(f"  mission log: {log} (replay: rhodec-gcs replay {log})")
            return 0
        base = simulate_episode(s.model, baseline, s.seed, s.steps)
        check = simulate_episode(s.model, PeriodicPlanner(mission.planner, mission.horizon, s.c),
                                 s.seed, s.steps)
        obj = s.model.objective
        same = (check.joint_actions.tolist() == summary["joint_actions"]
                and abs(check.total(obj) - summary["total_reward"]) <= 1e-9)
        names = s.model.action_names or ()
        radar = [int(sum(1 for a in base.actions if names and names[i][a[i]] == "radar"))
                 for i in range(s.model.n_agents)]
        both = int(sum(1 for a in base.actions if names and all(
            names[i][a[i]] == "radar" for i in range(s.model.n_agents))))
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
        how = ("exact solves" if s.solve_deadline is None else
               f"distributed solves under a {s.solve_deadline:g} s deadline, the simulator's exact")
        print(f"  in-process simulator, same seed and planner: total {check.total(obj):.6f}; "
              f"joint actions and total {'EQUAL' if same else 'DIFFERENT'} ({how})")
        print(f"  wall time {wall:.1f} s for {s.steps} steps at {s.step_period:g} s per step "
              f"({s.steps / wall:.1f} steps/s)")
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


def _relay(src: IO[str] | None, dst: IO[str]) -> None:
    if src is None:
        return
    for line in src:
        if line.startswith("distributed run:") or line.startswith("  "):
            if not line.startswith(("  plan", "  MAV", "  KF")):
                continue  # the summary block: the demo prints it itself
        dst.write(line)
        dst.flush()


# ---- the SITL mock as a process -----------------------------------------------------------


def sitl_main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m rhodec_mav.cli.run sitl",
        description="Run the SITL mock (one shared lockstep world, one MAVLink vehicle per MAV "
                    "on loopback UDP) as a process. Prints {\"ports\": [...]} once up.")
    p.add_argument("--mission", required=True, metavar="FILE")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--step-timeout", type=float, default=1.0, metavar="SECONDS",
                   help="a step resolves this long after its first action without the MAVs "
                        "that have not acted (default 1)")
    p.add_argument("--ground-truth", metavar="PATH", default=None)
    p.add_argument("--signing-key", metavar="FILE", default=None)
    p.add_argument("--linger", type=float, default=3.0, metavar="SECONDS",
                   help="keep answering this long after the last step (default 3)")
    p.add_argument("--loss", type=float, default=0.0,
                   help="MAVLink datagram loss probability, both directions, every MAV")
    p.add_argument("--delay", type=float, default=0.0, metavar="SECONDS",
                   help="delay of every outgoing MAVLink datagram")
    p.add_argument("--jitter", type=float, default=0.0, metavar="SECONDS",
                   help="extra uniform [0, JITTER) delay of every outgoing datagram")
    p.add_argument("--fault-seed", type=int, default=None,
                   help="seed of the MAVLink faults (default: the world seed)")
    from rhodec_mav.mission import MissionError, load_mission
    from sitl_mock.mission import SitlMission

    p.add_argument("--toggle-mav", type=int, default=1, metavar="SYS",
                   help="SIGUSR1 takes this MAV down (it goes silent, as if killed), SIGUSR2 "
                        "brings it back (default 1)")
    args = p.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
    key = None
    if args.signing_key:
        from rhodec_mav.runtime.signing import load_key

        key = load_key(args.signing_key)
    steps = mission.steps if args.steps is None else args.steps
    seed = mission.seed if args.seed is None else args.seed
    from sitl_mock.faults import LinkFaults, MavFaults

    try:
        link = LinkFaults(args.loss, args.delay, args.jitter)
    except ValueError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
    faults = {i: MavFaults(link=link) for i in range(1, mission.model.n_agents + 1)}
    kinds: dict[str, Any] = {}
    if mission.domain_kind == "sector_tracking":  # target + gimbal sensors (sitl_mock/sector.py)
        from rhodec_mav.domains.sector_tracking import SectorTrackingParams
        from sitl_mock.sector import SectorVehicle, SectorWorld

        kinds = {"vehicle_class": SectorVehicle, "world": SectorWorld(
            SectorTrackingParams.from_mapping(mission.domain_params), seed,
            step_timeout=args.step_timeout, n_steps=steps, ground_truth=args.ground_truth)}
    sitl = SitlMission(mission.model, seed, step_timeout=args.step_timeout, n_steps=steps,
                       ground_truth=args.ground_truth, signing_key=key,
                       heartbeat_interval=0.2, faults=faults, fault_seed=args.fault_seed,
                       **kinds)
    if 1 <= args.toggle_mav <= len(sitl.vehicles):
        mav = sitl.vehicle(args.toggle_mav)

        def down(*_: object) -> None:
            mav.down = True

        def up(*_: object) -> None:
            mav.down = False

        signal.signal(signal.SIGUSR1, down)
        signal.signal(signal.SIGUSR2, up)
    with sitl:
        print(json.dumps({"ports": [port for _, port in sitl.addresses]}), flush=True)
        end_of_life: float | None = None
        while not stop.is_set():
            if sitl.world.done and end_of_life is None:
                end_of_life = time.monotonic() + args.linger
            if end_of_life is not None and time.monotonic() >= end_of_life:
                break
            stop.wait(0.05)
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "sitl":
        sys.exit(sitl_main(sys.argv[2:]))
    print("usage: python -m rhodec_mav.cli.run sitl --mission FILE ...", file=sys.stderr)
    sys.exit(2)

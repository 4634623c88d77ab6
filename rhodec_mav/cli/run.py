"""``rhodec-gcs run | replay | status``: the ground station's command line.

* ``run`` — the planner service (:mod:`rhodec_mav.runtime.ground_station`) on an embedded
  zenoh peer, with the durable mission log;
* ``replay LOG`` — verify a run from its log (:mod:`rhodec_mav.runtime.replay`): recompute
  every belief and reward from the logged packets, compare, print the same summary;
* ``status`` — ask a running ground station for its agents, epochs and last packets.

``rhodec-gcs demo`` is :mod:`rhodec_mav.cli.demo`.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

log = logging.getLogger(__name__)


class RunError(RuntimeError):
    """A user-facing failure of run/replay/status/demo (one line, no traceback)."""


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from rhodec_mav.runtime.settings import add_run_options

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
    p.add_argument("--mission-key", metavar="FILE", default=None,
                   help="the mission key (HMAC-SHA256 of every packet; give the same file to "
                        "every agent, --mission-key); default LOG.key next to the log, created "
                        "(mode 0600) at the first start and read again at a restart")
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
    from rhodec_mav.runtime.mission_key import MissionKeyError
    from rhodec_mav.runtime.mission_log import MissionLogError
    from rhodec_mav.runtime.processes import ProcessError
    from rhodec_mav.runtime.replay import LogVerificationError
    from rhodec_mav.runtime.transport import TransportError

    return (RunError, MissionLogError, TransportError, ProcessError, LogVerificationError,
            MissionKeyError)


def _wrap(fn: Any) -> Any:  # noqa: ANN401
    """``fn`` with the runtime's user-facing errors turned into one line and exit status 2."""

    def inner(args: argparse.Namespace) -> int:
        try:
            return int(fn(args) or 0)
        except _errors() as exc:
            print(f"rhodec-gcs: error: {exc}", file=sys.stderr)
            return 2

    return inner


# ---- run ------------------------------------------------------------------------------------


def gcs_log_path(mission_log: Path) -> Path:
    """The ground station's own log file beside the mission log ``x.jsonl``: ``x.gcs.log``."""
    return mission_log.with_name(mission_log.stem + ".gcs.log")


def _settings(args: argparse.Namespace, mission_path: str) -> Any:  # noqa: ANN401
    from rhodec_mav.mission import load_mission
    from rhodec_mav.runtime.settings import settings_from_args

    return settings_from_args(load_mission(mission_path), args,
                              exact=getattr(args, "exact", False))


@_wrap
def cmd_run(args: argparse.Namespace) -> int:
    from rhodec_mav.mission import MissionError
    from rhodec_mav.runtime.ground_station import GroundStation
    from rhodec_mav.runtime.mission_log import MissionLog
    from rhodec_mav.runtime.summary import format_summary
    from rhodec_mav.runtime.transport import ZenohTransport, with_faults

    s = _settings(args, args.mission)
    zcfg = args.zenoh_config if args.zenoh_config is not None else str(
        s.mission.runtime["zenoh_config"])
    listen = args.listen if args.listen is not None else ([] if zcfg else [DEFAULT_ENDPOINT])
    log_path = Path(args.log) if args.log else Path("runs") / (
        f"{s.name}-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    from rhodec_mav.logs import setup_from_args

    # the ground station's own log, next to the mission log: <log-stem>.gcs.log (none beside
    # a mission log that is not a regular file, e.g. /dev/full: --log-file names one)
    special = log_path.exists() and not log_path.is_file()
    setup_from_args(args, default_file=None if special else gcs_log_path(log_path))
    timeout = args.timeout
    if timeout is None:
        timeout = s.startup_timeout + s.steps * (s.step_period + 1.0) + 60.0
    stop = threading.Event()
    records = None
    from rhodec_mav.runtime.mission_key import (
        PacketAuth,
        key_path_for_log,
        load_key,
        load_or_create_key,
    )

    if not args.mission_key and special:
        raise RunError(f"--log {log_path} is not a regular file, so the mission key cannot go "
                       "next to it: give --mission-key FILE")
    key_path = Path(args.mission_key) if args.mission_key else key_path_for_log(log_path)
    restart = log_path.is_file() and log_path.stat().st_size > 0
    # a restarted ground station proves it is the same one with the key of its first start
    key = load_key(key_path) if restart else load_or_create_key(key_path)[0]
    if restart:
        # a restart: rebuild from the log of this mission and carry on writing it
        log, records, problems = MissionLog.resume(log_path, sync="batch")
        for p in problems:
            log.warning("%s (cut off)", p)
    else:
        log = MissionLog(log_path, sync="batch")
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    previous_hup = signal.signal(signal.SIGHUP, lambda *_: stop.set())
    try:
        with log, \
                ZenohTransport(listen, args.connect, zcfg or None) as zt, \
                with_faults(zt, s.zenoh_loss, s.zenoh_delay, s.fault_seed, "gcs") as t:
            gs = GroundStation(s, t, log, view=None if args.quiet else sys.stdout,
                               auth=PacketAuth(key))
            if not args.quiet:
                how = ("exact" if s.solve_deadline is None
                       else f"deadline {s.solve_deadline:g} s")
                print(f"ground station of mission {s.name}: listening on "
                      f"{', '.join(listen) or '(config file)'}; log {log_path}; mission key "
                      f"{key_path}; c = {s.c}, "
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
        signal.signal(signal.SIGHUP, previous_hup)
    lost = log.state()
    incomplete = bool(lost["pending"] or lost["dropped"])  # reported by MissionLog.close
    if summary is None:
        if not incomplete:
            why = "stopped" if stop.is_set() else f"mission not over after {timeout:g} s"
            log.error("%s at step %d of %d; log %s", why, gs.next_step, s.steps, log_path,
                      extra={"step": gs.next_step})
        return 1
    print(format_summary(summary), flush=True)
    if incomplete and not args.summary_json:
        return 1
    if args.summary_json:
        try:
            Path(args.summary_json).write_text(json.dumps(summary, indent=1))
        except OSError as exc:
            raise RunError(f"--summary-json {args.summary_json}: cannot write "
                           f"({exc.strerror or exc})") from None
    return 1 if incomplete else 0  # the summary is written (from memory) even so


# ---- replay -----------------------------------------------------------------------------------


@_wrap
def cmd_replay(args: argparse.Namespace) -> int:
    from rhodec_mav.runtime.replay import format_verification, verify_log
    from rhodec_mav.runtime.summary import format_summary

    summary, checks, problems = verify_log(args.log, args.mission)
    for p in problems:
        log.warning("%s", p)
    print(format_summary(summary, title="replay"))
    for line in format_verification(summary, checks):
        print(line)
    return 0 if checks["matches"] and checks.get("summary_matches", True) else 1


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
    if status.log is not None:
        print("  mission log: " + (f"DEGRADED (writes fail; {status.log['pending']} record(s) "
                                   "kept in memory, retried)" if status.log["degraded"]
                                   else "ok"))
    if (line := stalls_line(status.stalls)) is not None:
        print(line)
    print(f"  {'agent':>5} {'alive':>5} {'epoch':>5} {'step':>5} {'history':>7} {'rule':>8} "
          f"{'packets':>7} {'age s':>6}")
    for aid, v in sorted(status.agents.items(), key=lambda kv: int(kv[0])):
        age = "-" if v.get("age") is None else f"{v['age']:.2f}"
        print(f"  {aid:>5} {'yes' if v.get('alive') else 'no':>5} {v.get('epoch', -1):>5} "
              f"{v.get('last_step', -1):>5} {v.get('last_history_period', -1):>7} "
              f"{v.get('rule', '') or '-':>8} {v.get('packets', 0):>7} {age:>6}")
    return 0


def stalls_line(stalls: dict[str, float] | None) -> str | None:
    """The status line of the ground station's own stalls (its ``stalls`` field), or None
    when it reports none (or is too old to report them)."""
    if not stalls or not stalls["count"]:
        return None
    return (f"  ground station stalls: {stalls['count']:g} (its process did not run; longest "
            f"{stalls['longest_s']:.2f} s; {stalls['skipped_s']:.2f} s not counted by its "
            "deadlines)")

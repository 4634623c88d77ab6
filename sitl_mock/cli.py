"""``rhodec-sitl``: run N simulated MAVs on loopback UDP, one shared lockstep world.

Without ``--mission`` the world is the paper's MAV tracking domain (``--mavs``,
``--topology``). With ``--mission FILE`` it is the mission's: its model and team for the MAV
tracking mission (or any mission whose MAVs have the actions camera and radar), the simulated
target and gimbal sensors of :mod:`sitl_mock.sector` for the sector-tracking mission; the seed
and steps default to the mission's. A mission it cannot simulate is refused in one line
(exit 2). In mission mode the first line on stdout is ``{"ports": [p1, …]}`` (the vehicles'
UDP ports, for the process that started it), and the vehicles keep answering ``--linger``
seconds after the last step. SIGUSR1 takes MAV ``--toggle-mav`` down (silent, as if killed),
SIGUSR2 brings it back.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.errors import bounded_int, finite_float, one_line_error
from rhodec_mav.mission import Mission, MissionError, load_mission
from rhodec_mav.model import ModelError
from rhodec_mav.runtime.signing import SigningKeyError, load_key
from rhodec_mav.runtime.stall_clock import StallClock
from rhodec_mav.runtime.world_check import mission_world_hash
from sitl_mock.faults import LinkFaults, MavFaults, PayloadFault, parse_mav_list
from sitl_mock.mission import SitlMission

log = logging.getLogger("sitl_mock.cli")

#: Most MAVs one mock simulates (MAVLink system ids are 1..255).
MAX_MAVS = 255

EPILOG = """\
examples:
  rhodec-sitl --seed 7 --steps 50 --ground-truth truth.jsonl
      MAV i listens on 127.0.0.1:(14560 + i); point agent i at udpout:127.0.0.1:1456<i>
  rhodec-sitl --base-port 0 --peer 1=127.0.0.1:14550
      ephemeral ports (printed), MAV 1 also sends to a client listening on udpin:...:14550
  rhodec-sitl --loss 0.2 --delay 0.01 --duplicate 0.05 --silent-at 2:10 --camera-fault 1:deny
  rhodec-sitl --mission missions/sector_tracking.toml --base-port 0
      the mission's world (here the sector-tracking target and gimbal sensors); prints
      {"ports": [...]} first
fault values name MAVLink system ids (1-based); payload faults: deny, silent, in_progress.
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rhodec-sitl",
        description="SITL mock of the rhoDec-POMDP MAV tracking mission: N MAVLink 2 vehicles "
        "(autopilot + camera + radar relay) sharing one seeded lockstep world.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--mission", default=None, metavar="FILE",
                   help="simulate this mission's world and team (module docstring); the seed "
                        "and steps default to the mission's")
    p.add_argument("--mavs", type=bounded_int(1, MAX_MAVS), default=None,
                   help="number of MAVs (default 2, the paper's; not with --mission)")
    p.add_argument("--seed", type=bounded_int(0, 2**63 - 1), default=None,
                   help="world seed (default: the mission's, else 0)")
    p.add_argument("--steps", type=bounded_int(1, 10**9), default=None,
                   help="mission length (default: the mission's; without --mission unbounded)")
    p.add_argument("--step-timeout", type=finite_float(0.0, 3600.0), default=2.0,
                   help="seconds after the first action of a step at which it resolves without "
                   "the missing MAVs (default 2; 0 = immediately)")
    p.add_argument("--topology", choices=("ring", "line"), default=None,
                   help="target motion of the MAV tracking domain (default ring; not with "
                        "--mission)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--base-port", type=bounded_int(0, 65535), default=14560,
                   help="MAV i listens on base-port + i (default 14560); 0 = ephemeral ports")
    p.add_argument("--peer", action="append", default=[], metavar="SYS=HOST:PORT",
                   help="also send MAV SYS's traffic to HOST:PORT (for udpin clients); repeatable")
    p.add_argument("--ground-truth", default=None, metavar="FILE",
                   help="write the ground truth (JSON Lines: header, one line per step)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (32 raw bytes, 64 hex chars or a passphrase)")
    p.add_argument("--heartbeat", type=finite_float(0.0, 3600.0, lo_open=True), default=1.0,
                   help="HEARTBEAT interval s (1)")
    p.add_argument("--fault-seed", type=bounded_int(0, 2**63 - 1), default=None,
                   help="seed of link faults (= --seed)")
    p.add_argument("--loss", type=finite_float(0.0, 1.0), default=0.0,
                   help="datagram loss probability, all MAVs")
    p.add_argument("--delay", type=finite_float(0.0, 60.0), default=0.0,
                   help="outgoing delay s, all MAVs")
    p.add_argument("--jitter", type=finite_float(0.0, 60.0), default=0.0,
                   help="extra uniform delay s, all MAVs")
    p.add_argument("--duplicate", type=finite_float(0.0, 1.0), default=0.0,
                   help="duplication probability")
    p.add_argument("--silent-at", default="", metavar="SYS:STEP[,...]",
                   help="MAV SYS goes silent when the world reaches STEP")
    p.add_argument("--camera-fault", default="", metavar="SYS:KIND[,...]",
                   help="camera of SYS answers deny / silent / in_progress")
    p.add_argument("--radar-fault", default="", metavar="SYS:KIND[,...]",
                   help="radar (relay + measurement) of SYS answers deny / silent / in_progress")
    p.add_argument("--duration", type=finite_float(0.0, 10**7, lo_open=True), default=None,
                   help="stop after this many seconds (default: at the end of --steps or Ctrl-C)")
    p.add_argument("--linger", type=finite_float(0.0, 3600.0), default=None, metavar="SECONDS",
                   help="keep answering this long after the last step (default 3 with "
                        "--mission, else 0)")
    p.add_argument("--toggle-mav", type=bounded_int(1, 255), default=1, metavar="SYS",
                   help="SIGUSR1 takes this MAV down (it goes silent, as if killed), SIGUSR2 "
                        "brings it back (default 1)")
    from rhodec_mav.logs import add_log_options

    add_log_options(p)
    one_line_error(p)
    return p


def _faults(args: argparse.Namespace, n_mavs: int) -> dict[int, MavFaults]:
    link = LinkFaults(args.loss, args.delay, args.jitter, args.duplicate)
    silent = {k: int(v) for k, v in parse_mav_list(args.silent_at).items()}
    camera = {k: PayloadFault(v) for k, v in parse_mav_list(args.camera_fault).items()}
    radar = {k: PayloadFault(v) for k, v in parse_mav_list(args.radar_fault).items()}
    return {
        sysid: MavFaults(
            link=link,
            silent_at_step=silent.get(sysid),
            camera=camera.get(sysid, PayloadFault.NONE),
            radar=radar.get(sysid, PayloadFault.NONE),
        )
        for sysid in range(1, n_mavs + 1)
    }


def _peers(values: Sequence[str]) -> dict[int, list[tuple[str, int]]]:
    out: dict[int, list[tuple[str, int]]] = {}
    for v in values:
        sysid, _, addr = v.partition("=")
        host, _, port = addr.rpartition(":")
        out.setdefault(int(sysid), []).append((host or "127.0.0.1", int(port)))
    return out


def mission_world(mission: Mission, seed: int, steps: int | None, step_timeout: float,
                  ground_truth: str | None) -> dict[str, Any]:
    """The :class:`SitlMission` keywords of ``mission``'s world (``world``, ``world_clock``
    and ``vehicle_class`` for the sector-tracking mission, none for a camera/radar mission);
    raises :class:`MissionError` for a mission the mock cannot simulate."""
    if mission.domain_kind == "sector_tracking":  # target + gimbal sensors (sitl_mock/sector.py)
        from rhodec_mav.domains.sector_tracking import SectorTrackingParams
        from sitl_mock.sector import SectorVehicle, SectorWorld

        clock = StallClock(name="the SITL world")
        return {"vehicle_class": SectorVehicle, "world_clock": clock, "world": SectorWorld(
            SectorTrackingParams.from_mapping(mission.domain_params), seed,
            step_timeout=step_timeout, n_steps=steps, ground_truth=ground_truth,
            clock=clock.now)}
    names = mission.model.action_names or ()
    for i in range(mission.model.n_agents):
        got = tuple(names[i]) if i < len(names) else ()
        if got != ("camera", "radar"):
            raise MissionError(
                f"mission {mission.name}: the SITL mock simulates MAVs with the actions "
                f"(camera, radar) and the sector-tracking mission; MAV {i + 1} has "
                f"{got or 'unnamed actions'}")
    return {}


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from rhodec_mav.logs import setup_from_args

    try:
        setup_from_args(args)
    except OSError as exc:
        print(f"rhodec-sitl: error: --log-file: {exc}", file=sys.stderr)
        return 2
    mission = None
    if args.mission is not None:
        if args.mavs is not None or args.topology is not None:
            parser.error("--mavs and --topology come from the mission file with --mission")
        try:
            mission = load_mission(args.mission)
            n_mavs = mission.model.n_agents
            seed = mission.seed if args.seed is None else args.seed
            steps = mission.steps if args.steps is None else args.steps
            kinds = mission_world(mission, seed, steps, args.step_timeout, args.ground_truth)
            kinds["world_hash"] = mission_world_hash(mission)
        except (MissionError, OSError) as exc:
            why = str(exc)
            if str(args.mission).endswith(".dpomdp"):  # a model, not a mission
                why = (f"{args.mission} is a .dpomdp model, not a mission file: the SITL mock "
                       "simulates MAV tracking and sector-tracking missions (TOML)")
            print(f"rhodec-sitl: error: {why}", file=sys.stderr)
            return 2
        model = mission.model
    else:
        n_mavs = 2 if args.mavs is None else args.mavs
        seed = 0 if args.seed is None else args.seed
        steps = args.steps
        kinds = {}
        positions = None
        if n_mavs != 2:
            from rhodec_mav.domains.mav_tracking import spread_positions

            positions = spread_positions(n_mavs)
        try:
            model = mav_tracking_model(topology=args.topology or "ring", mav_positions=positions)
        except ModelError as exc:
            print(f"rhodec-sitl: error: --mavs {n_mavs}: {exc}", file=sys.stderr)
            return 2
    if args.base_port and args.base_port + n_mavs > 65535:
        print(f"rhodec-sitl: error: --base-port {args.base_port}: MAV {n_mavs} would listen on "
              f"port {args.base_port + n_mavs} > 65535", file=sys.stderr)
        return 2
    try:
        faults = _faults(args, n_mavs)
        peers = _peers(args.peer)
        key = load_key(args.signing_key) if args.signing_key else None
    except (ValueError, SigningKeyError, OSError) as exc:
        parser.error(str(exc))
    ports = [0 if args.base_port == 0 else args.base_port + i for i in range(1, n_mavs + 1)]
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        sitl = SitlMission(
            model, seed, ports=ports, peers=peers, faults=faults,
            fault_seed=args.fault_seed, signing_key=key,
            step_timeout=args.step_timeout if args.step_timeout > 0 else 0.0,
            n_steps=steps, ground_truth=args.ground_truth,
            heartbeat_interval=args.heartbeat, host=args.host, **kinds,
        )
    except OSError as exc:
        print(f"rhodec-sitl: cannot bind: {exc}", file=sys.stderr)
        return 2
    if 1 <= args.toggle_mav <= len(sitl.vehicles):
        mav = sitl.vehicle(args.toggle_mav)
        signal.signal(signal.SIGUSR1, lambda *_: setattr(mav, "down", True))
        signal.signal(signal.SIGUSR2, lambda *_: setattr(mav, "down", False))
    linger = args.linger if args.linger is not None else (3.0 if mission is not None else 0.0)
    with sitl:
        if mission is not None:
            print(json.dumps({"ports": [port for _, port in sitl.addresses]}), flush=True)
        for v in sitl.vehicles:
            host, port = v.address
            print(f"MAV {v.system_id}: MAVLink system {v.system_id} on udp {host}:{port} "
                  f"(agent: udpout:{host}:{port})", flush=True)
        if sitl.world_hash:
            print(f"world model {sitl.world_hash} (parameters RDEC_MHASH0..3)", flush=True)
        log.info("%d MAVs on %s, seed %d, world model %s", len(sitl.vehicles),
                  ", ".join(f"{h}:{p}" for h, p in sitl.addresses), seed, sitl.world_hash)
        end = None if args.duration is None else time.monotonic() + args.duration
        end_of_life: float | None = None
        while not stop.is_set():
            if sitl.world.done and end_of_life is None:
                end_of_life = time.monotonic() + linger
            if end_of_life is not None and time.monotonic() >= end_of_life:
                break
            if end is not None and time.monotonic() >= end:
                break
            stop.wait(0.05 if mission is not None else 0.1)
        print(f"rhodec-sitl: stopped at step {sitl.world.step}", flush=True)
        log.info("stopped at step %d", sitl.world.step, extra={"step": sitl.world.step})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

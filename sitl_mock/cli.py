"""``rhodec-sitl``: run N simulated MAVs of the MAV tracking domain on loopback UDP."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Sequence

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.runtime.signing import SigningKeyError, load_key
from sitl_mock.faults import LinkFaults, MavFaults, PayloadFault, parse_mav_list
from sitl_mock.mission import SitlMission

EPILOG = """\
examples:
  rhodec-sitl --seed 7 --steps 50 --ground-truth truth.jsonl
      MAV i listens on 127.0.0.1:(14560 + i); point agent i at udpout:127.0.0.1:1456<i>
  rhodec-sitl --base-port 0 --peer 1=127.0.0.1:14550
      ephemeral ports (printed), MAV 1 also sends to a client listening on udpin:...:14550
  rhodec-sitl --loss 0.2 --delay 0.01 --duplicate 0.05 --silent-at 2:10 --camera-fault 1:deny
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
    p.add_argument("--mavs", type=int, default=2, help="number of MAVs (default 2, the paper's)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    p.add_argument("--steps", type=int, default=None, help="mission length; unbounded if absent")
    p.add_argument("--step-timeout", type=float, default=2.0,
                   help="seconds after the first action of a step at which it resolves without "
                   "the missing MAVs (default 2; 0 = immediately)")
    p.add_argument("--topology", choices=("ring", "line"), default="ring")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--base-port", type=int, default=14560,
                   help="MAV i listens on base-port + i (default 14560); 0 = ephemeral ports")
    p.add_argument("--peer", action="append", default=[], metavar="SYS=HOST:PORT",
                   help="also send MAV SYS's traffic to HOST:PORT (for udpin clients); repeatable")
    p.add_argument("--ground-truth", default=None, metavar="FILE",
                   help="write the ground truth (JSON Lines: header, one line per step)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (32 raw bytes, 64 hex chars or a passphrase)")
    p.add_argument("--heartbeat", type=float, default=1.0, help="HEARTBEAT interval s (1)")
    p.add_argument("--fault-seed", type=int, default=None, help="seed of link faults (= --seed)")
    p.add_argument("--loss", type=float, default=0.0, help="datagram loss probability, all MAVs")
    p.add_argument("--delay", type=float, default=0.0, help="outgoing delay s, all MAVs")
    p.add_argument("--jitter", type=float, default=0.0, help="extra uniform delay s, all MAVs")
    p.add_argument("--duplicate", type=float, default=0.0, help="duplication probability")
    p.add_argument("--silent-at", default="", metavar="SYS:STEP[,...]",
                   help="MAV SYS goes silent when the world reaches STEP")
    p.add_argument("--camera-fault", default="", metavar="SYS:KIND[,...]",
                   help="camera of SYS answers deny / silent / in_progress")
    p.add_argument("--radar-fault", default="", metavar="SYS:KIND[,...]",
                   help="radar (relay + measurement) of SYS answers deny / silent / in_progress")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many seconds (default: at the end of --steps or Ctrl-C)")
    return p


def _faults(args: argparse.Namespace) -> dict[int, MavFaults]:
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
        for sysid in range(1, args.mavs + 1)
    }


def _peers(values: Sequence[str]) -> dict[int, list[tuple[str, int]]]:
    out: dict[int, list[tuple[str, int]]] = {}
    for v in values:
        sysid, _, addr = v.partition("=")
        host, _, port = addr.rpartition(":")
        out.setdefault(int(sysid), []).append((host or "127.0.0.1", int(port)))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        faults = _faults(args)
        peers = _peers(args.peer)
        key = load_key(args.signing_key) if args.signing_key else None
    except (ValueError, SigningKeyError) as exc:
        parser.error(str(exc))

    positions = None
    if args.mavs != 2:
        from rhodec_mav.domains.mav_tracking import spread_positions

        positions = spread_positions(args.mavs)
    model = mav_tracking_model(topology=args.topology, mav_positions=positions)
    ports = [0 if args.base_port == 0 else args.base_port + i for i in range(1, args.mavs + 1)]
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        mission = SitlMission(
            model, args.seed, ports=ports, peers=peers, faults=faults,
            fault_seed=args.fault_seed, signing_key=key,
            step_timeout=args.step_timeout if args.step_timeout > 0 else 0.0,
            n_steps=args.steps, ground_truth=args.ground_truth,
            heartbeat_interval=args.heartbeat, host=args.host,
        )
    except OSError as exc:
        print(f"rhodec-sitl: cannot bind: {exc}", file=sys.stderr)
        return 2
    with mission:
        for v in mission.vehicles:
            host, port = v.address
            print(f"MAV {v.system_id}: MAVLink system {v.system_id} on udp {host}:{port} "
                  f"(agent: udpout:{host}:{port})", flush=True)
        end = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set() and not mission.world.done:
            if end is not None and time.monotonic() >= end:
                break
            stop.wait(0.1)
        print(f"rhodec-sitl: stopped at step {mission.world.step}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The command line of ``rhodec-agent`` (:func:`main`, also ``python -m
rhodec_mav.runtime.agent``): its arguments (:func:`build_parser`), the payload controller of a
vehicle link (:func:`make_payload`) and the process around one :class:`.agent.Agent`."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

from rhodec_mav.runtime.agent import MAV_COMP_ID_ONBOARD_COMPUTER, Agent, AgentError
from rhodec_mav.runtime.links import parse_link
from rhodec_mav.runtime.payload import PayloadController, PayloadError
from rhodec_mav.runtime.settings import add_run_options, settings_from_args

log = logging.getLogger("rhodec_mav.runtime.agent")  # the agent's logger, as before the split


def build_parser() -> argparse.ArgumentParser:
    from rhodec_mav.errors import bounded_int, finite_float

    p = argparse.ArgumentParser(
        prog="rhodec-agent",
        description=(
            "One MAV of a rhodec-mav mission: applies its local rhoDec-POMDP decision rules to "
            "its own observation history, switches camera/radar over MAVLink, publishes its "
            "history every c steps and receives new policies from the ground station over "
            "zenoh. Logs one line per step."),
    )
    p.add_argument("--mission", required=True, metavar="FILE", help="mission TOML file")
    p.add_argument("--agent", required=True, type=int, metavar="N",
                   help="this agent's id in the mission, 1..n")
    p.add_argument("--mavlink", required=True, metavar="LINK",
                   help="vehicle link: udpin:HOST:PORT (the vehicle sends to us), "
                        "udpout:HOST:PORT (we send first), tcp:HOST:PORT, tcpin:HOST:PORT, a "
                        "serial device /dev/ttyUSB0[:BAUD], or a MAVSDK URL (udpin://…)")
    p.add_argument("--baud", type=int, default=None,
                   help="serial baud rate when LINK gives none (default 57600)")
    p.add_argument("--system-id", type=int, default=None, metavar="ID",
                   help="the vehicle's MAVLink system id (MAV_SYS_ID / SYSID_THISMAV; "
                        "default: the agent number); the agent speaks as this system")
    p.add_argument("--component-id", type=int, default=MAV_COMP_ID_ONBOARD_COMPUTER,
                   metavar="ID", help="the agent's own MAVLink component id (default 191, "
                   "MAV_COMP_ID_ONBOARD_COMPUTER)")
    p.add_argument("--radar-component", type=int, default=1, metavar="ID",
                   help="component that switches the radar relay and measures (default 1, "
                        "the autopilot; e.g. a companion radar process on PX4)")
    p.add_argument("--command-timeout", type=finite_float(0.0, 3600.0, lo_open=True),
                   default=None, metavar="SECONDS",
                   help="wait for one COMMAND_ACK before retransmitting (default: the "
                        "mission's runtime.command_timeout)")
    p.add_argument("--command-retries", type=bounded_int(0, 1000), default=None, metavar="N",
                   help="retransmissions of a command after the first (default: the mission's "
                        "runtime.command_retries)")
    p.add_argument("--backend", choices=("pymavlink", "mavsdk"), default=None,
                   help="payload-control backend (default: the mission's runtime.mavlink_backend)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (the ground "
                        "station's); repeatable")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on; repeatable (default: none)")
    p.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="zenoh JSON5 config file (TLS, user/password, router/client mode); "
                        "default: the mission's runtime.zenoh_config, else peer mode with the "
                        "endpoints given and multicast scouting off")
    add_run_options(p)
    p.add_argument("--mission-key", metavar="FILE", default=None,
                   help="the mission key file the ground station wrote (by default next to its "
                        "log: LOG.key); required — only policies signed with it are adopted, "
                        "and this agent's packets are signed with it (waits up to "
                        "--startup-timeout for the file)")
    p.add_argument("--signing-key", metavar="FILE", default=None,
                   help="MAVLink 2 signing key file (default: the mission's runtime.signing_key)")
    p.add_argument("--heartbeat-timeout", type=finite_float(0.0, 3600.0, lo_open=True),
                   default=3.0, metavar="SECONDS",
                   help="report the vehicle's link LOST after this long without its "
                        "HEARTBEAT (default 3)")
    p.add_argument("--quiet", action="store_true", help="do not log one line per step")
    from rhodec_mav.logs import add_log_options

    add_log_options(p)
    p.add_argument("--log-dir", metavar="DIR", default=None,
                   help="also log to DIR/agent-<N>.log (e.g. the mission log's directory; "
                        "--log-file names the file instead)")
    from rhodec_mav.errors import one_line_error

    one_line_error(p)  # a bad argument: one line, exit 2 (no usage block)
    return p


def make_payload(backend: str, connection: str, agent: int, mission_runtime: dict[str, Any],
                 signing_key: str | None, heartbeat_timeout: float = 3.0,
                 domain_kind: str = "mav_tracking", *, system_id: int | None = None,
                 component_id: int = MAV_COMP_ID_ONBOARD_COMPUTER, baud: int | None = None,
                 radar_component: int = 1,
                 command_timeout: float | None = None, command_retries: int | None = None,
                 ) -> PayloadController:
    """The payload controller of agent ``agent`` on link ``connection``.

    Parameters
    ----------
    backend: "pymavlink" or "mavsdk"; signing (``signing_key``, a key file) needs pymavlink.
    system_id: the vehicle's MAVLink system id (default ``agent``); the agent speaks as that
        system with ``component_id`` (default 191, the onboard computer).
    baud: serial baud rate when ``connection`` names none.
    radar_component: the component that switches relay 0 and measures (default 1, autopilot).
    command_timeout, command_retries: per-attempt ACK wait (s) and retransmissions; default the
        mission's ``runtime.command_timeout`` / ``command_retries``, used as given (attempts =
        retries + 1); with the mission's ``runtime.retry_to_deadline`` (default true) a step's
        commands are retransmitted until the step's deadline while the link is up, the
        retries bounding them only while it is lost.
    """
    timeout = float(mission_runtime["command_timeout"] if command_timeout is None
                    else command_timeout)
    retries = int(mission_runtime["command_retries"] if command_retries is None
                  else command_retries)
    if not timeout > 0:
        raise AgentError(f"command timeout {timeout:g} s must be positive")
    if retries < 0:
        raise AgentError(f"command retries {retries} must be ≥ 0")
    sysid = agent if system_id is None else int(system_id)
    kw: dict[str, Any] = dict(command_timeout=timeout, command_attempts=retries + 1,
                              signing_key_file=signing_key or None,
                              heartbeat_timeout=heartbeat_timeout, source_component=component_id,
                              baud=baud, radar_component=radar_component,
                              retry_to_deadline=bool(mission_runtime.get("retry_to_deadline",
                                                                         True)))
    if domain_kind == "sector_tracking":  # a gimbal-pointed detector (docs/mavlink.md)
        if backend != "pymavlink":
            raise AgentError("the sector-tracking mission needs --backend pymavlink")
        from rhodec_mav.runtime.sector_payload import SectorPayload

        return SectorPayload(connection, sysid, **kw)
    if backend == "mavsdk":
        from rhodec_mav.runtime.mavsdk_backend import SIGNING_UNSUPPORTED, MavsdkPayload

        if signing_key:
            raise AgentError(SIGNING_UNSUPPORTED)
        return MavsdkPayload(connection, sysid, component_id=component_id, baud=baud,
                             radar_component=radar_component,
                             heartbeat_timeout=heartbeat_timeout)
    from rhodec_mav.runtime.mavlink_backend import MavlinkPayload

    return MavlinkPayload(connection, sysid, **kw)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    from pathlib import Path

    from rhodec_mav.errors import user_errors
    from rhodec_mav.logs import setup_from_args
    from rhodec_mav.mission import load_mission
    from rhodec_mav.runtime.signing import SigningKeyError
    from rhodec_mav.runtime.transport import TransportError, ZenohTransport, with_faults

    errors = (*user_errors(), AgentError, TransportError, PayloadError, SigningKeyError,
              ValueError)
    try:
        setup_from_args(args, default_file=None if args.log_dir is None
                        else Path(args.log_dir) / f"agent-{args.agent}.log")
        mission = load_mission(args.mission)
        settings = settings_from_args(mission, args)
        backend = args.backend or str(mission.runtime["mavlink_backend"])
        key = args.signing_key if args.signing_key is not None else str(
            mission.runtime["signing_key"])
        zcfg = args.zenoh_config if args.zenoh_config is not None else str(
            mission.runtime["zenoh_config"])
        if not 1 <= args.agent <= mission.model.n_agents:
            raise AgentError(f"--agent {args.agent} is not one of 1..{mission.model.n_agents}")
        for flag, ident in (("--system-id", args.system_id),
                            ("--component-id", args.component_id),
                            ("--radar-component", args.radar_component)):
            if ident is not None and not 1 <= ident <= 255:
                raise AgentError(f"{flag} {ident} is not a MAVLink id 1..255")
        link = parse_link(args.mavlink, args.baud) if "://" not in args.mavlink else None
        payload = make_payload(backend, args.mavlink, args.agent, mission.runtime, key,
                               args.heartbeat_timeout, mission.domain_kind,
                               system_id=args.system_id, component_id=args.component_id,
                               baud=args.baud, radar_component=args.radar_component,
                               command_timeout=args.command_timeout,
                               command_retries=args.command_retries)
        if args.mission_key is None:
            raise AgentError("no --mission-key FILE: give the mission key the ground station "
                             "wrote next to its log (LOG.key)")
        from rhodec_mav.runtime.mission_key import wait_for_key

        mission_key = wait_for_key(args.mission_key, args.startup_timeout, stop.is_set)
        log.info("agent %d: MAVLink system %d on %s (%s)", args.agent, payload.system_id,
                 link or args.mavlink, backend, extra={"agent": args.agent})
        try:
            payload.connect(timeout=min(10.0, args.startup_timeout))
            with ZenohTransport(args.listen, args.connect, zcfg or None) as zt, \
                    with_faults(zt, settings.zenoh_loss, settings.zenoh_delay,
                                settings.fault_seed, f"agent-{args.agent}") as transport:
                agent = Agent(settings, args.agent, transport, payload, out=None, stop=stop,
                              key=mission_key)
                agent.step_lines = not args.quiet
                agent.run()
        finally:
            payload.close()
    except errors as exc:
        print(f"rhodec-agent: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rhodec-agent: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A process outside the mission that tries to steer a MAV over MAVLink (used by the tests).

``python -m tests.mav_intruder --port P [--key FILE] [--seconds S] [--system 1]`` sends, for S
seconds of its own running (a stall of the host does not count:
:class:`~rhodec_mav.runtime.stall_clock.StallClock`), radar-relay on/off, radar measurements
and camera captures to MAV ``system`` of the SITL mock on 127.0.0.1:P — signed with the key
file if one is given, unsigned otherwise — and prints one JSON line: how many commands it
sent, the COMMAND_ACK results it got back (by result name), and how many detections and
heartbeats it heard.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from rhodec_mav.runtime.protocol import (  # noqa: E402
    AUTOPILOT_COMPONENT,
    CAMERA_COMPONENT,
    MAV_CMD_RADAR_MEASURE,
    MAV_RESULT_NAMES,
)
from rhodec_mav.runtime.signing import load_key  # noqa: E402
from rhodec_mav.runtime.stall_clock import StallClock  # noqa: E402

MAV_CMD_DO_SET_RELAY = 181
MAV_CMD_IMAGE_START_CAPTURE = 2000


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--system", type=int, default=1)
    p.add_argument("--key", default=None, help="signing key file (default: unsigned)")
    p.add_argument("--seconds", type=float, default=1.0)
    args = p.parse_args(argv)
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{args.port}", source_system=250,
                                      source_component=190, dialect="common")
    if args.key:
        conn.setup_signing(load_key(args.key), sign_outgoing=True)
    acks: Counter[str] = Counter()
    heard: Counter[str] = Counter()
    sent = 0
    clock = StallClock(name="the MAVLink intruder", warn_after=float("inf")).start()
    end = clock.now() + args.seconds
    n = 0
    while clock.now() < end and n < 100_000:
        n += 1
        sysid = args.system
        conn.mav.heartbeat_send(18, 8, 0, 0, 4)
        conn.mav.command_long_send(sysid, AUTOPILOT_COMPONENT, MAV_CMD_DO_SET_RELAY, 0,
                                   0, float(n % 2), 0, 0, 0, 0, 0)
        conn.mav.command_long_send(sysid, AUTOPILOT_COMPONENT, MAV_CMD_RADAR_MEASURE, 0,
                                   float(10_000 + n), 0, 0, 0, 0, 0, 0)
        conn.mav.command_long_send(sysid, CAMERA_COMPONENT, MAV_CMD_IMAGE_START_CAPTURE, 0,
                                   0, 0, 1, float(10_000 + n), 0, 0, 0)
        sent += 3
        stop = time.monotonic() + 0.02
        while time.monotonic() < stop:
            m = conn.recv_match(blocking=True, timeout=0.005)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "COMMAND_ACK":
                acks[MAV_RESULT_NAMES.get(int(m.result), str(m.result))] += 1
            elif kind in ("HEARTBEAT", "DEBUG_VECT"):
                heard[kind] += 1
    clock.stop()
    conn.close()
    print(json.dumps({"sent": sent, "acks": dict(acks), "heard": dict(heard),
                      "signed": bool(args.key)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

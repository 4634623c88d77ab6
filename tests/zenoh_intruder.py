"""A zenoh peer outside the mission that tries to steer or derail it (used by the fault tests).

``python -m tests.zenoh_intruder (--listen EP | --connect EP) --packets FILE [--seconds S]
[--every DT] [--answer-policies]`` reads FILE — JSON lines ``{"key": K, "payload": TEXT}`` —
and puts every payload on its key every DT seconds for S seconds of its own running (a stall
of the host does not count: :class:`~rhodec_mav.runtime.stall_clock.StallClock`, as the
mission's processes count their deadlines); with ``--answer-policies``
it also declares a queryable on every ``…/policy`` key of the file (answering with that
payload) and a liveliness token on ``rhodec/<m>/alive/gcs`` — what a process that took the
ground station's endpoint while it was down would do. Prints one JSON line: how many puts.
"""

from __future__ import annotations

import argparse
import json
import time

from rhodec_mav.runtime.stall_clock import StallClock
from rhodec_mav.runtime.transport import ZenohTransport


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--listen", action="append", default=[])
    p.add_argument("--connect", action="append", default=[])
    p.add_argument("--packets", required=True)
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--every", type=float, default=0.1)
    p.add_argument("--answer-policies", action="store_true")
    args = p.parse_args(argv)
    packets = [json.loads(x) for x in open(args.packets) if x.strip()]
    puts = 0
    with ZenohTransport(args.listen, args.connect) as t:
        handles = []
        if args.answer_policies:
            for pk in packets:
                if pk["key"].endswith("/policy"):
                    body = pk["payload"].encode()
                    handles.append(t.queryable(pk["key"], lambda k, q, b=body: b))
            mission_root = packets[0]["key"].split("/agent/")[0]
            handles.append(t.declare_token(f"{mission_root}/alive/gcs"))
        clock = StallClock(name="the zenoh intruder", warn_after=float("inf")).start()
        end = clock.now() + args.seconds
        for _ in range(int(args.seconds / max(args.every, 0.01)) + 1):
            if clock.now() >= end:
                break
            for pk in packets:
                t.put(pk["key"], pk["payload"].encode())
                puts += 1
            time.sleep(args.every)
        clock.stop()
        for h in handles:
            h.undeclare()
    print(json.dumps({"puts": puts}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

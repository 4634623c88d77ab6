"""Command round-trip latency (send COMMAND_LONG → final COMMAND_ACK) per payload backend.

Runs one SITL mock MAV on loopback and times N MAV_CMD_DO_SET_RELAY commands (alternating
on/off) and N full camera steps (capture → detection) per backend.

    .venv/bin/python benchmarks/mavlink_latency.py [--n 200]
"""

from __future__ import annotations

import argparse
import statistics
import time

from rhodec_mav.domains.mav_tracking import mav_tracking_model
from rhodec_mav.runtime.mavlink_backend import MavlinkPayload
from rhodec_mav.runtime.mavsdk_backend import MavsdkPayload
from rhodec_mav.runtime.payload import PayloadController
from sitl_mock.mission import SitlMission


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def bench(name: str, make: type[PayloadController], url: str, n: int) -> None:
    model = mav_tracking_model(mav_positions=(0.0,))  # one MAV: steps never wait for others
    with SitlMission(model, seed=1, step_timeout=None, heartbeat_interval=0.2) as mission:
        h, p = mission.addresses[0]
        c = make(url.format(host=h, port=p), 1)
        try:
            c.connect(5)
            cmd, step = [], []
            for k in range(n):
                t = time.perf_counter()
                c.set_radar(k % 2 == 0)
                cmd.append(time.perf_counter() - t)
            c._radar_on = False
            c.set_radar(False)
            for _ in range(n):
                t = time.perf_counter()
                c.trigger(0)
                step.append(time.perf_counter() - t)
        finally:
            c.close()
    for what, xs in (("DO_SET_RELAY round trip", cmd), ("camera step (capture→detection)", step)):
        print(f"| {name:9s} | {what:32s} | {n:5d} | {1e3 * statistics.median(xs):8.3f} | "
              f"{1e3 * pct(xs, 0.95):8.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    args = ap.parse_args()
    print("| backend   | operation                        |     n | median ms|   p95 ms |")
    print("|-----------|----------------------------------|-------|----------|----------|")
    bench("pymavlink", MavlinkPayload, "udpout:{host}:{port}", args.n)
    bench("mavsdk", MavsdkPayload, "udpout://{host}:{port}", args.n)


if __name__ == "__main__":
    main()

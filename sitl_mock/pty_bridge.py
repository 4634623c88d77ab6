"""A serial port for a mock vehicle: a pseudo-terminal bridged to the vehicle's UDP port.

A real autopilot is often reached over a serial line (a telemetry radio, a TELEM port at
921 600 baud). To try that path on one machine, :class:`PtyBridge` opens a pseudo-terminal pair
(``os.openpty``; the slave end, e.g. ``/dev/pts/5``, is what the client opens as its serial
device) and copies bytes both ways between the master end and a UDP socket that talks to one
mock vehicle (``rhodec-sitl``'s MAV i on 127.0.0.1:14560 + i). The MAVLink byte stream passes
unchanged; the vehicle learns the bridge's UDP address as a peer from the first datagram.

A pseudo-terminal carries any baud rate the client sets (``termios`` stores it; no bits are
clocked), so ``--mavlink /dev/pts/5:921600`` exercises the serial code path at that setting
without throttling. When the client does not read, bytes the terminal cannot buffer are
dropped (as a serial line overruns) rather than blocking the bridge.

Command line::

    python -m sitl_mock.pty_bridge --udp 127.0.0.1:14561 [--duration S]

prints ``serial: /dev/pts/N`` and bridges until interrupted (or ``--duration`` seconds).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import signal
import socket
import sys
import threading
import time
import tty
from collections.abc import Sequence

Address = tuple[str, int]


class PtyBridge:
    """Pseudo-terminal ↔ UDP byte bridge to ``target`` (host, port); a context manager.

    :attr:`path` is the serial device to open; :attr:`to_udp` / :attr:`to_pty` count the bytes
    moved, :attr:`dropped` the bytes the terminal had no room for.
    """

    def __init__(self, target: Address, host: str = "127.0.0.1") -> None:
        self.target = (str(target[0]), int(target[1]))
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line editing: a byte pipe until the client opens
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.setblocking(False)
        self.to_udp = 0
        self.to_pty = 0
        self.dropped = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> PtyBridge:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="pty-bridge", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.master, self.sock], [], [], 0.05)
            except (OSError, ValueError):
                return
            if self.master in ready:
                for _ in range(64):  # bounded per wake-up
                    try:
                        data = os.read(self.master, 4096)
                    except (BlockingIOError, OSError):
                        break
                    if not data:
                        break
                    with contextlib.suppress(OSError):
                        self.sock.sendto(data, self.target)
                        self.to_udp += len(data)
            if self.sock in ready:
                for _ in range(64):
                    try:
                        data, _addr = self.sock.recvfrom(65535)
                    except (BlockingIOError, OSError):
                        break
                    try:
                        n = os.write(self.master, data)
                    except (BlockingIOError, OSError):
                        n = 0
                    self.to_pty += n
                    self.dropped += len(data) - n

    def close(self) -> None:
        """Stop the thread and close the terminal and the socket (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.master = self.slave = -1
        self.sock.close()

    def __enter__(self) -> PtyBridge:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sitl_mock.pty_bridge",
                                description="Serve a mock vehicle's UDP port as a serial "
                                "device (pseudo-terminal).")
    p.add_argument("--udp", required=True, metavar="HOST:PORT",
                   help="the vehicle's UDP address, e.g. 127.0.0.1:14561")
    p.add_argument("--duration", type=float, default=None, help="stop after SECONDS")
    args = p.parse_args(argv)
    host, _, port = args.udp.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        p.error(f"--udp {args.udp!r}: expected HOST:PORT with a port 1..65535")
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with PtyBridge((host, int(port))) as bridge:
        print(f"serial: {bridge.path}", flush=True)
        end = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set() and (end is None or time.monotonic() < end):
            stop.wait(0.1)
        print(f"bridged {bridge.to_udp} bytes to UDP, {bridge.to_pty} to the terminal",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

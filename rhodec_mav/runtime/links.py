"""MAVLink link strings: parse, check, and write them for pymavlink and for MAVSDK.

Accepted forms (pymavlink style, MAVSDK URL style, or a bare serial device):

=========================== ================================= ==============================
link                        meaning                           MAVSDK URL
=========================== ================================= ==============================
``udpin:HOST:PORT``         listen on UDP (the vehicle sends  ``udpin://HOST:PORT``
(``udp:``, ``udpin://``)    to us; e.g. PX4 SITL → 14540)
``udpout:HOST:PORT``        send to the vehicle first         ``udpout://HOST:PORT``
(``udpout://``)
``tcp:HOST:PORT``           TCP client (ArduPilot SITL 5760)  ``tcpout://HOST:PORT``
(``tcpout://``, ``tcp://``)
``tcpin:HOST:PORT``         TCP server                        ``tcpin://HOST:PORT``
``/dev/ttyUSB0``            serial port at ``--baud``         ``serial:///dev/ttyUSB0:BAUD``
``/dev/ttyUSB0:921600``     serial port at 921 600 baud
(``,921600``, ``serial:``)
=========================== ================================= ==============================

Checks (each a one-line :class:`LinkError`): a known scheme, a host, a port in 1 … 65535, a
baud rate that is a positive whole number (and the same in the string and ``--baud`` when both
give one), and — for a serial device under ``/dev`` — that the device exists.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

#: Baud rate of a serial link when neither the link string nor ``--baud`` gives one (the
#: usual SiK telemetry-radio and autopilot TELEM port default).
DEFAULT_BAUD = 57600

_NET = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpout": "tcp",
        "tcpin": "tcpin"}
_MAVSDK = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}


class LinkError(ValueError):
    """A link string that cannot be used (the message names the problem)."""


@dataclass(frozen=True)
class Link:
    """One MAVLink link: ``kind`` udpin / udpout / tcp / tcpin / serial, with ``host`` and
    ``port`` (network) or ``device`` and ``baud`` (serial)."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def serial(self) -> bool:
        return self.kind == "serial"

    def pymavlink(self) -> str:
        """The pymavlink connection string (the baud rate goes separately: :attr:`baud`)."""
        if self.serial:
            return self.device
        return f"{self.kind}:{self.host}:{self.port}"

    def mavsdk(self) -> str:
        """The MAVSDK connection URL."""
        if self.serial:
            return f"serial://{self.device}:{self.baud}"
        return f"{_MAVSDK[self.kind]}://{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.serial:
            return f"serial {self.device} at {self.baud} baud"
        return f"{self.kind} {self.host}:{self.port}"


def _baud(text: str, where: str) -> int:
    try:
        b = int(text)
    except ValueError:
        raise LinkError(f"bad baud rate {text!r} in {where!r} (a whole number, e.g. 921600)"
                        ) from None
    if b <= 0:
        raise LinkError(f"bad baud rate {b} in {where!r} (must be positive)")
    return b


def parse_link(text: str, baud: int | None = None, *, check_device: bool = True) -> Link:
    """Parse link string ``text`` (module docstring); ``baud``: the ``--baud`` option.

    ``check_device``: refuse a ``/dev/…`` serial device that does not exist. Raises
    :class:`LinkError`.
    """
    raw = text.strip()
    if not raw:
        raise LinkError("empty MAVLink link string")
    if baud is not None and baud <= 0:
        raise LinkError(f"bad --baud {baud} (must be positive)")
    scheme, sep, rest = raw.partition(":")
    scheme = scheme.lower()
    if sep and rest.startswith("//"):
        rest = rest[2:]
    spec = None
    if scheme == "serial" and sep:
        spec = rest
    elif raw.startswith("/") or raw.upper().startswith("COM"):
        spec = raw
    if spec is not None:
        device, given = spec, None
        for mark in (",", ":"):
            head, found, tail = spec.rpartition(mark)
            if found and tail.isdigit():
                device, given = head, _baud(tail, raw)
                break
        if not device:
            raise LinkError(f"no serial device in {raw!r}")
        if given is not None and baud is not None and given != baud:
            raise LinkError(f"{raw!r} says {given} baud but --baud says {baud}")
        rate = given or baud or DEFAULT_BAUD
        if check_device and device.startswith("/dev/") and not os.path.exists(device):
            raise LinkError(f"serial device {device} does not exist ({raw!r})")
        return Link("serial", device=device, baud=rate)
    if not sep or scheme not in _NET:
        raise LinkError(f"unknown MAVLink link {raw!r}: use udpin:HOST:PORT, udpout:HOST:PORT, "
                        f"tcp:HOST:PORT, tcpin:HOST:PORT or a serial device /dev/…[:BAUD]")
    host, colon, port_text = rest.rpartition(":")
    if not colon or not host:
        raise LinkError(f"{raw!r} needs HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkError(f"bad port {port_text!r} in {raw!r} (1..65535)") from None
    if not 1 <= port <= 65535:
        raise LinkError(f"bad port {port} in {raw!r} (1..65535)")
    return Link(_NET[scheme], host=host, port=port)

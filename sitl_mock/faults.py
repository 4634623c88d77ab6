"""Seeded fault injection for the SITL mock: packet loss, delay, duplication, silence.

Link faults act on whole UDP datagrams of one mock MAV, in both directions for loss
(an incoming datagram is dropped before parsing, an outgoing one is not sent) and on outgoing
datagrams for delay and duplication. Every decision is drawn from a ``random.Random`` seeded
with (fault seed, MAV, direction), so the loss *pattern* — the sequence of keep/drop decisions
— is reproducible; which message meets which decision depends on the traffic order.

Payload faults make one payload misbehave: ``deny`` answers every command to it with
MAV_RESULT_DENIED; ``silent`` never answers (no ACK, no detection). The camera payload is
component 100; the radar payload is the autopilot's relay 0 and its measurement command.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from enum import StrEnum


class PayloadFault(StrEnum):
    """How a payload misbehaves."""

    NONE = "none"
    DENY = "deny"
    SILENT = "silent"
    IN_PROGRESS = "in_progress"  # answer IN_PROGRESS first, then the final ACK


@dataclass(frozen=True)
class LinkFaults:
    """Datagram-level faults of one MAV's link.

    ``loss``: probability that a datagram (either direction) is dropped; ``delay``: seconds
    added to every outgoing datagram; ``jitter``: extra uniform [0, jitter) delay;
    ``duplicate``: probability that an outgoing datagram is sent twice.
    """

    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    duplicate: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {v}")
        for name in ("delay", "jitter"):
            v = getattr(self, name)
            if v < 0.0:
                raise ValueError(f"{name} must be ≥ 0, got {v}")


@dataclass(frozen=True)
class MavFaults:
    """All faults of one mock MAV.

    ``silent_at_step``: from the moment the world reaches this step the MAV sends and
    answers nothing (as if it crashed); ``camera`` / ``radar``: payload faults.
    """

    link: LinkFaults = field(default_factory=LinkFaults)
    silent_at_step: int | None = None
    camera: PayloadFault = PayloadFault.NONE
    radar: PayloadFault = PayloadFault.NONE


class LinkShaper:
    """Seeded keep/drop/duplicate/delay decisions for one MAV's datagrams."""

    def __init__(self, faults: LinkFaults, seed: int, mav: int) -> None:
        self.faults = faults
        self._rx = random.Random(f"rhodec-sitl/{seed}/{mav}/rx")
        self._tx = random.Random(f"rhodec-sitl/{seed}/{mav}/tx")
        self.dropped_rx = 0
        self.dropped_tx = 0
        self.duplicated = 0

    def keep_incoming(self) -> bool:
        """Decide whether the next incoming datagram is delivered."""
        if self.faults.loss > 0.0 and self._rx.random() < self.faults.loss:
            self.dropped_rx += 1
            return False
        return True

    def outgoing(self) -> list[float]:
        """Delays (seconds) of the copies of the next outgoing datagram; [] = dropped."""
        f = self.faults
        if f.loss > 0.0 and self._tx.random() < f.loss:
            self.dropped_tx += 1
            return []
        copies = 1
        if f.duplicate > 0.0 and self._tx.random() < f.duplicate:
            copies = 2
            self.duplicated += 1
        out = []
        for _ in range(copies):
            extra = self._tx.random() * f.jitter if f.jitter > 0.0 else 0.0
            out.append(f.delay + extra)
        return out


def parse_mav_list(text: str) -> dict[int, str]:
    """Parse ``"2"`` / ``"2:5"`` style CLI values into {system id: value-or-empty}."""
    out: dict[int, str] = {}
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        key, _, value = part.partition(":")
        out[int(key)] = value
    return out

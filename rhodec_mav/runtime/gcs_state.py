"""What the ground station keeps about each agent and about the periods and steps still open
(:mod:`.ground_station`); closed ones are in the mission log."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from rhodec_mav.runtime import messages as msg


@dataclass
class AgentView:
    """One agent as the ground station sees it: liveliness, the newest epoch and step its
    statuses name, the newest period it sent a history of, when its last packet came, the rule
    of its last status and how many packets it sent."""

    alive: bool = False
    epoch: int = -1
    last_step: int = -1
    last_history_period: int = -1
    last_packet: float | None = None
    last_rule: str = ""
    packets: int = 0

    def status(self, now: float) -> dict[str, Any]:
        """The agent's entry of a :class:`.messages.GcsStatusPacket` at clock time ``now``."""
        return {"alive": self.alive, "epoch": self.epoch, "last_step": self.last_step,
                "last_history_period": self.last_history_period, "rule": self.last_rule,
                "packets": self.packets,
                "age": None if self.last_packet is None else round(now - self.last_packet, 3)}


@dataclass
class OpenPeriod:
    """A period not closed yet: agent id → (its history packet, log seq), when the first sign
    that the period is over came and when its last history arrived."""

    histories: dict[int, tuple[msg.HistoryPacket, int]] = field(default_factory=dict)
    first_seen: float | None = None
    last_arrival: float | None = None


@dataclass
class OpenStep:
    """A step the monitor has not closed: agent id → (its status packet, log seq), and when the
    step was first seen."""

    statuses: dict[int, tuple[msg.StatusPacket, int]] = field(default_factory=dict)
    first_seen: float | None = None

"""Why a packet of the running system is rejected (:data:`REJECT_REASONS`), the error that
carries the reason (:class:`PacketError`) and the receivers' count of rejections
(:class:`RejectCounter`); re-exported by :mod:`.messages`."""

from __future__ import annotations

from dataclasses import dataclass, field

#: Why a packet was rejected (counters use these names).
REJECT_REASONS = ("malformed", "version", "wrong_mission", "unknown_agent", "key_mismatch",
                  "stale", "wrong_instance", "unauthenticated", "implausible_step", "replayed")


class PacketError(ValueError):
    """A packet that must be rejected; ``reason`` is one of :data:`REJECT_REASONS`."""

    def __init__(self, reason: str, message: str) -> None:
        assert reason in REJECT_REASONS, reason
        self.reason = reason
        super().__init__(message)


@dataclass
class RejectCounter:
    """Counts rejected packets by reason (and remembers the last few messages)."""

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_REASONS, 0))
    last: list[str] = field(default_factory=list)

    def add(self, err: PacketError, key: str = "") -> None:
        self.counts[err.reason] = self.counts.get(err.reason, 0) + 1
        self.last.append(f"{key}: {err}" if key else str(err))
        del self.last[:-10]

    @property
    def total(self) -> int:
        return sum(self.counts.values())

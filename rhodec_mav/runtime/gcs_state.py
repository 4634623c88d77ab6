"""What the ground station keeps about each agent and about the periods and steps still open
(:mod:`.ground_station`); closed ones are in the mission log. Also the mission log's state as
the ground station reports it (:func:`log_state`, :func:`flag_log`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.mission_key import PacketAuth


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


class Arrival(NamedTuple):
    """When a packet arrived: on the wall clock (latencies, plausibility, ages) and on the
    deadline clock (:class:`.stall_clock.StallClock`: what ``history_timeout`` counts)."""

    wall: float
    deadline: float


@dataclass
class OpenPeriod:
    """A period not closed yet: agent id → (its history packet, log seq), when the first sign
    that the period is over came (deadline clock) and when its last history arrived (wall
    clock)."""

    histories: dict[int, tuple[msg.HistoryPacket, int]] = field(default_factory=dict)
    first_seen: float | None = None
    last_arrival: float | None = None


@dataclass
class OpenStep:
    """A step the monitor has not closed: agent id → (its status packet, log seq), and when the
    step was first seen (deadline clock)."""

    statuses: dict[int, tuple[msg.StatusPacket, int]] = field(default_factory=dict)
    first_seen: float | None = None


# ---- admission: plausibility and replays (issue #13) -------------------------------------------


@dataclass
class Plausibility:
    """Which steps, periods and epochs a packet may name at the ground station's clock time.

    With step period Δ > 0 and the mission started (epoch 0 published) at clock time t₀, no
    agent can be past step ``max_step(now)`` = ⌊1.25 (now − t₀)/Δ⌋ + c + 2 (agents pace their
    steps at Δ and the world waits for them; the 25 % and c + 2 steps are slack for clock
    jitter and a period boundary). Before the start only steps < c + 2 are plausible. A packet
    may not name an epoch the station has not published. Δ = 0 ("as fast as possible") bounds
    no step.

    Parameters
    ----------
    c, step_period : the run's c and Δ
    started_at : clock time of the mission start (None: not started)
    """

    c: int
    step_period: float
    started_at: float | None = None

    def max_step(self, now: float) -> int | None:
        """The last plausible step at ``now`` (None: unbounded)."""
        if self.step_period <= 0:
            return None
        if self.started_at is None:
            return self.c + 1
        return int(1.25 * max(0.0, now - self.started_at) / self.step_period) + self.c + 2

    def check(self, pkt: msg.HistoryPacket | msg.StatusPacket, now: float, epoch: int) -> None:
        """Raise :class:`.messages.PacketError` (``implausible_step``) for a packet that names
        a step beyond :meth:`max_step` or an epoch beyond ``epoch`` (the station's newest)."""
        last = pkt.step if isinstance(pkt, msg.StatusPacket) else pkt.end_step - 1
        bound = self.max_step(now)
        if bound is not None and last > bound:
            raise msg.PacketError("implausible_step", f"agent {pkt.agent} claims step {last}; "
                                  f"at most step {bound} can have happened by now")
        if pkt.epoch > epoch:
            raise msg.PacketError("implausible_step", f"agent {pkt.agent} claims epoch "
                                  f"{pkt.epoch}; the newest published is {epoch}")


@dataclass
class ReplayGuard:
    """Per agent and incarnation the sequence numbers already accepted (the newest ``window``
    of each): a packet whose (agent, incarnation, seq) was seen is a replay."""

    window: int = 4096
    seen: dict[tuple[int, int], set[int]] = field(default_factory=dict)

    def fresh(self, agent: int, incarnation: int, seq: int) -> bool:
        """Record (agent, incarnation, seq); False if it was already seen."""
        got = self.seen.setdefault((agent, incarnation), set())
        if seq in got:
            return False
        got.add(seq)
        if len(got) > self.window:
            for s in sorted(got)[: len(got) - self.window]:
                got.discard(s)
        if len(self.seen) > 64:  # restarted agents: keep the newest incarnations only
            for k in sorted(self.seen, key=lambda k: k[1])[: len(self.seen) - 64]:
                del self.seen[k]
        return True


# ---- presence: who is there, and the grace after a restart (issue #13) ------------------------


@dataclass
class Presence:
    """Evidence about the agents for the ground station's deadlines.

    * **Every agent has left** only on evidence: no token is up, the last loss was at least
      ``linger`` seconds ago, and each agent's token was seen and then lost while this
      process was up — or the ones never seen have been absent for ``startup_timeout``
      seconds since this process started (the mission ended, or they never came). The
      absence of packets during the station's own outage is no evidence.
    * **Grace after a restart**: a restarted station closes nothing by deadline (no step or
      period "silent") until every agent's token is back (or ``startup_timeout`` has passed)
      and then ``grace`` more seconds — the time for the agents' re-sent histories (they
      re-send on seeing the station's token again, and at their next period boundary).

    Parameters
    ----------
    n : agents 1..n
    since : clock time this process started serving
    resumed : whether it is a restart
    startup_timeout, grace, linger : seconds (above)
    """

    n: int
    since: float
    resumed: bool = False
    startup_timeout: float = 30.0
    grace: float = 1.0
    linger: float = 1.0
    up: dict[int, bool] = field(default_factory=dict)
    seen: set[int] = field(default_factory=set)
    lost_at: float | None = None
    all_up_at: float | None = None

    def on_alive(self, agent: int, alive: bool, now: float) -> None:
        """Agent ``agent``'s token appeared (``alive``) or vanished at ``now``."""
        self.up[agent] = alive
        if alive:
            self.seen.add(agent)
            if self.all_up_at is None and len(self.seen) == self.n:
                self.all_up_at = now
        else:
            self.lost_at = now

    def all_left(self, now: float) -> bool:
        """Every agent has left (class docstring)."""
        if any(self.up.values()):
            return False
        if self.lost_at is not None and now - self.lost_at < self.linger:
            return False
        # every agent seen (and lost since), or the unseen ones absent since the start
        return len(self.seen) == self.n or now - self.since >= self.startup_timeout

    def deadlines_open(self, now: float) -> bool:
        """Whether steps and periods may close by deadline (not within a restart's grace)."""
        if not self.resumed:
            return True
        back = self.all_up_at if self.all_up_at is not None else (
            self.since + self.startup_timeout)
        return now >= min(back, self.since + self.startup_timeout) + self.grace


# ---- the mission log's state (issue #13) -------------------------------------------------------


def log_state(log: object) -> dict[str, Any]:
    """The mission log's state (issue #13): degraded while writes fail, records pending."""
    state = getattr(log, "state", None)
    return state() if state is not None else {"degraded": False, "pending": 0}


def flag_log(payload: bytes | None, log: object, limits: msg.Limits,
             signer: PacketAuth | None) -> bytes | None:
    """A policy packet, flagged ``log.degraded`` while the mission log cannot be written."""
    if payload is None or getattr(log, "degraded", None) is None:
        return payload
    pkt = msg.decode(payload, limits)  # re-signed: the flag is covered by the MAC
    return msg.encode(dataclasses.replace(pkt, log_degraded=True), signer)


def preview(payload: Any) -> str:  # noqa: ANN401
    """The first 1024 bytes of a rejected packet, as text (for the mission log)."""
    raw = payload if isinstance(payload, bytes | bytearray) else str(payload).encode()
    return bytes(raw[:1024]).decode("utf-8", errors="backslashreplace")

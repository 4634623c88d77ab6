"""``rhodec-agent``: one process per MAV (design.md §5).

Each step k the agent

1. at a period boundary (k ≡ 0 mod c, k > 0) publishes its history of the period that just
   ended, then waits up to ``policy_timeout`` for the policy of epoch k/c;
2. picks its action: the current policy's decision rule δ_j (j = k − the policy's start step)
   applied to its own observations since that start step — also past its period when the next
   policy is late (the policy has H ≥ h stages; a late policy is switched to at the next
   period boundary) — or, when the policy has run out, when an own observation the rule depends
   on is missing, or when it has no policy, the mission's ``fallback`` rule;
3. waits for the step period, triggers the payload (``PayloadController.trigger``: radar relay,
   measurement command, detection) and records the observation — a step the world resolved
   without it is recorded as camera without an observation;
4. publishes a status packet and logs one line.

Start and restart are the same: the agent asks the ground station (queryable) for its current
policy and begins at that policy's start step. The vehicle books every measurement for the
world's current step, so an agent that is late (or restarted mid-period) learns from the
payload where the world is (``StepMissed`` moves the payload's step counter) and carries on from
there: the steps it missed count as camera without observation, the step its measurement was
booked for used its action but delivered no observation to it. A freshly started process marks
the steps before its first booked one as *unknown* (it may have acted in them before it went
down), so the ground station marginalises that period instead of trusting a guess. With the
policy's own observations of the period incomplete, the agent applies the fallback rule until
the next policy starts. It declares its liveliness token once its vehicle and subscriptions are
up.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, TextIO

from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.mission_key import PacketAuth
from rhodec_mav.runtime.payload import (
    CommandRejected,
    PayloadController,
    PayloadError,
    StepMissed,
)
from rhodec_mav.runtime.redundancy import Repeater, copy_interval, put_copies, query_times
from rhodec_mav.runtime.settings import (
    RuntimeSettings,
    camera_actions,
)
from rhodec_mav.runtime.stall_clock import StallClock
from rhodec_mav.runtime.step_resolution import rule_memory
from rhodec_mav.runtime.transport import Transport, undeclare_all
from rhodec_mav.runtime.world_check import (
    WorldReport,
    mismatch_message,
    mission_world_hash,
    read_vehicle_hash,
    world_key,
)

log = logging.getLogger("rhodec_mav.runtime.agent")  # also when run as __main__

TEMPORARILY_REJECTED = 1
#: Inbox key of the ground station's liveliness events (not a zenoh key: no "/" prefix).
GCS_TOKEN_EVENT = "<gcs-token>"
#: MAV_COMP_ID_ONBOARD_COMPUTER: the component the agent speaks as by default.
MAV_COMP_ID_ONBOARD_COMPUTER = 191


class AgentError(RuntimeError):
    """The agent cannot run (no policy at start, no vehicle)."""


class Agent:
    """Agent ``agent_id`` (1-based = MAVLink system id) of a run (module docstring)."""

    def __init__(
        self,
        settings: RuntimeSettings,
        agent_id: int,
        transport: Transport,
        payload: PayloadController,
        *,
        out: TextIO | None = sys.stdout,
        stop: threading.Event | None = None,
        clock: Callable[[], float] = time.monotonic,
        query_timeout: float = 0.25,
        key: bytes | None = None,
    ) -> None:
        n = settings.model.n_agents
        if not 1 <= agent_id <= n:
            raise AgentError(f"agent id {agent_id} is not one of 1..{n} of mission "
                             f"{settings.name}")
        self.settings = settings
        self.id = agent_id
        self.i = agent_id - 1
        self.model = settings.model
        self.transport = transport
        self.payload = payload
        self.out = out
        self.stop = stop or threading.Event()
        self.clock = clock  # wall clock: step pacing, how long a step took
        # the waits' deadlines (policy, ground station, world): skip this process's own stalls
        self.deadline_clock = StallClock(clock, name=f"agent {agent_id}")
        payload.clock = self.deadline_clock.now  # the payload's deadlines too (payload.py)
        self.query_timeout = query_timeout
        self.keys = settings.keys
        self.limits = settings.limits
        self.rejects = msg.RejectCounter()
        self.camera = camera_actions(self.model)[self.i]
        self.policy: msg.PolicyPacket | None = None
        self.pending: dict[int, msg.PolicyPacket] = {}
        self.answered = False  # a policy query of this process was answered with a policy
        #: the last policy packet said the ground station's mission log is degraded
        self.gcs_log_degraded = False
        self._memo: dict[tuple[int, int], int] = {}  # (epoch, stage) → observations used
        self.entries: dict[int, msg.HistoryEntry | None] = {}
        self.reports: dict[int, msg.SensorReport] = {}  # sensor reports (sector mission)
        self.first_step: int | None = None
        self.fresh = True  # no step acted yet by this process
        self.seq = 0
        self._inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self._handles: list[Any] = []
        self.steps_done = 0
        self.last_history = -1
        self.log_lines: deque[str] = deque(maxlen=256)  # the last lines logged (bounded)
        self.step_lines = True  # log one line per step (rhodec-agent --quiet: False)
        self.world_read_timeout = 0.5  # per attempt, reading the vehicle's world hash
        # who may steer (mission_key.py): with the mission key only policies whose MAC
        # verifies are adopted, of the instance pinned by the first one, from the ground
        # station's highest incarnation; None: unauthenticated (in-process tests)
        self.key = key
        self.instance: str | None = None
        self.incarnation = time.time_ns() // 1_000_000
        self.gcs_incarnation = -1
        self.gcs_lost = False  # the ground station's token vanished (resend when it is back)
        # redundant puts and queries (redundancy.py): k copies of each period's history
        rt = settings.mission.runtime
        self.history_copies = int(rt.get("history_copies", 1))  # type: ignore[call-overload]
        self.policy_queries = int(rt.get("policy_queries", 1))  # type: ignore[call-overload]
        self.repeater = Repeater(f"agent-{agent_id}-copies", clock)

    # ---- messages ---------------------------------------------------------------------------
    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq - 1

    @property
    def signer(self) -> PacketAuth | None:
        """What this agent signs its histories and statuses with (None: unsigned)."""
        if self.key is None:
            return None
        return PacketAuth(self.key, self.instance, self.incarnation)

    def _receive(self, key: str, payload: bytes) -> bool:
        """Handle one inbox item; True if it was a valid policy packet for this agent (kept
        or ignored as older than the one in hand)."""
        if key == GCS_TOKEN_EVENT:
            self._on_gcs_alive(payload == b"up")
            return False
        try:
            auth = None if self.key is None else PacketAuth(self.key, self.instance)
            pkt = msg.decode(payload, self.limits, expect="policy", key=key, auth=auth)
        except msg.PacketError as err:
            self.rejects.add(err, key)
            self._say(f"rejected packet on {key}: {err.reason}: {err}", logging.WARNING)
            return False
        assert isinstance(pkt, msg.PolicyPacket)
        if pkt.agent != self.id:
            return False
        if pkt.log_degraded != self.gcs_log_degraded:  # issue #13: told by the policy packets
            self.gcs_log_degraded = pkt.log_degraded
            self._say("the ground station's mission log cannot be written; it keeps planning"
                      if pkt.log_degraded else "the ground station's mission log is writable")
        if self.key is not None:
            if pkt.incarnation < self.gcs_incarnation:
                return  # an earlier incarnation of the ground station (before its restart)
            if pkt.incarnation > self.gcs_incarnation:
                # the ground station (re)started: follow it, whatever epoch it is at
                if self.gcs_incarnation >= 0:
                    self._say(f"ground station incarnation {pkt.incarnation} (restarted); "
                              f"re-attached at its epoch {pkt.epoch}")
                self.gcs_incarnation = pkt.incarnation
                self.instance = pkt.instance  # pinned by the first authenticated policy
                self.pending = {e: p for e, p in self.pending.items()
                                if p.incarnation == pkt.incarnation}
                self.pending[pkt.epoch] = pkt
                return True
        if self.policy is not None and pkt.epoch <= self.policy.epoch and \
                pkt.incarnation <= self.policy.incarnation:
            return True
        if pkt.epoch not in self.pending:
            self.pending[pkt.epoch] = pkt
        return True

    #: Longest wait (s) at the end of the mission for a ground station whose token vanished:
    #: a station that finished the mission leaves too, and the agent cannot tell the two apart.
    LINGER_FOR_GCS = 10.0

    def _linger_for_gcs(self, timeout: float) -> None:
        """Mission over while the ground station is down: wait up to ``timeout`` s for its
        token to come back (:meth:`_on_gcs_alive` then re-sends every unacknowledged history)
        — what it missed is only on this agent."""
        if not self.gcs_lost or self.key is None:
            return
        self._say(f"mission over with the ground station down; waiting up to {timeout:g} s "
                  "for it to re-send the histories it missed")
        end = self.deadline_clock.now() + timeout
        for _ in range(int(timeout / 0.05) + 1):
            if not self.gcs_lost or self.stop.is_set() or self.deadline_clock.now() >= end:
                break
            try:
                key, payload = self._inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            self._receive(key, payload)
        if not self.gcs_lost:
            self.stop.wait(0.5)  # the re-sent histories on their way before the session closes

    def _on_gcs_alive(self, alive: bool) -> None:
        """The ground station's liveliness token appeared or vanished: when it is back after
        a loss (a restart), send every unacknowledged history again at once."""
        if not alive:
            self.gcs_lost = True
            self._say("ground station DOWN (liveliness)")
            return
        if not self.gcs_lost:
            return
        self.gcs_lost = False
        resend = self.resend_periods(self.last_history + 1) if self.last_history >= 0 else []
        self._say(f"ground station up again (liveliness); re-sending histories of periods "
                  f"{resend or 'none'}")
        for p in resend:
            self.publish_history(p, resend=True)

    def _drain(self) -> None:
        for _ in range(1000):
            try:
                key, payload = self._inbox.get_nowait()
            except queue.Empty:
                return
            self._receive(key, payload)

    def _query_policy(self) -> bool:
        """Ask the ground station's queryable for this agent's policy; True if it answered
        with one (the station answers from its current state: the epoch in force)."""
        try:
            replies = self.transport.query(self.keys.policy(self.id), b"",
                                           timeout=self.query_timeout)
        except Exception as exc:  # noqa: BLE001 - the transport may be going down
            self._say(f"policy query failed: {exc}", logging.WARNING)
            return False
        answered = False
        for key, payload in replies:
            answered = self._receive(key, payload) or answered
        self.answered = self.answered or answered
        return answered

    def _start_policy(self, timeout: float) -> bool:
        """(Re)start: wait up to ``timeout`` s for a policy, then adopt the *current* one.

        A policy put that reaches a freshly started process is not necessarily current: it
        may be a late redundant copy (redundancy.py: ``policy_timeout / (2 k)`` after the
        first) or a delayed packet of an epoch that is already over, while the station is
        epochs further on. Only the station's answer to the policy query comes from its
        current state. So unless a query answered already, the agent queries at once (up
        to ``runtime.policy_queries`` times, back to back, until one answers) and adopts the
        newest epoch (of the station's highest incarnation) among the answer and what it
        received; older ones are dropped, and any that arrive later are refused
        (:meth:`_receive`: not newer than the policy in hand). Without any answer (every
        reply lost) it starts with the newest epoch it received. Returns False if no policy
        came within ``timeout``."""
        if not self._wait_policy(0, timeout):
            return False
        for _ in range(max(1, self.policy_queries)):
            if self.answered or self.stop.is_set() or self._query_policy():
                break
        self._drain()
        self._adopt(max(p.start_step for p in self.pending.values()))
        return self.policy is not None

    def _adopt(self, step: int) -> None:
        """Switch to the newest received policy whose start step has come.

        With ``runtime.continue_policy`` (default) a policy is switched to only at a period
        boundary (step ≡ 0 mod c) or when the agent has none: one that arrives after its start
        step waits for the next boundary, and until then the agent keeps applying the stages
        of the policy it has (:meth:`decide`). So within a period an agent follows one policy,
        and the epoch in its status and history packets says which. It is then adopted at stage
        j = step − its start step (its rules are functions of the agent's own observations
        since that start, which it has). Without it (the old behaviour) a late policy is
        adopted at once, mid-period.
        """
        if (self.policy is not None and step % self.settings.c != 0
                and self.settings.mission.runtime.get("continue_policy", True)):
            return
        ready = [e for e, p in self.pending.items() if p.start_step <= step]
        if not ready:
            return
        best = max(ready, key=lambda e: (self.pending[e].incarnation, e))
        self.policy = self.pending[best]
        for e in [e for e in self.pending if e <= best]:
            del self.pending[e]

    def _wait_policy(self, start_step: int, timeout: float) -> bool:
        """Wait until a policy starting at ``start_step`` (or later epoch) is in hand."""
        clock = self.deadline_clock.now
        end = clock() + timeout
        first, every = query_times(timeout, self.policy_queries)
        next_query = clock() + first
        while not self.stop.is_set():
            self._drain()
            if any(p.start_step >= start_step for p in self.pending.values()) or (
                    self.policy is not None and self.policy.start_step >= start_step):
                return True
            now = clock()
            if now >= end:
                return False
            if now >= next_query:
                self._query_policy()
                if start_step > 0 and start_step % self.settings.c == 0:
                    # the history may have been lost: send it again with the query
                    self.publish_history(start_step // self.settings.c - 1, resend=True)
                next_query = now + every
                continue
            try:
                key, payload = self._inbox.get(timeout=min(0.02, max(0.0, end - now)))
            except queue.Empty:
                continue
            self._receive(key, payload)
        return False

    # ---- deciding ---------------------------------------------------------------------------
    def decide(self, step: int) -> tuple[int, str]:
        """(action, rule) at ``step`` (module docstring).

        Rule ``policy``: stage j = step − s of the policy in force (start step s, H stages) if
        j < H and every own observation the rule depends on is known (:meth:`_memory`; all
        since s in general) — also past the period the policy was planned for, when the next
        one is late (its continuation stages, :mod:`.epoch_planning`); rule ``fallback``: the
        mission's fallback rule otherwise."""
        p = self.policy
        if p is not None:
            j = step - p.start_step
            if 0 <= j < p.horizon:
                m = self._memory(p, j)
                own = [self.entries.get(t) for t in range(step - m, step)]
                if all(e is not None and e.observation is not None for e in own):
                    h = 0
                    for e in own:
                        assert e is not None and e.observation is not None
                        h = h * p.n_observations + e.observation
                    return int(p.rules[j][h]), "policy"
        return self.fallback_action(step), "fallback"

    def _memory(self, p: msg.PolicyPacket, j: int) -> int:
        """The fewest last observations m that δ_j of ``p`` depends on: the smallest m with
        δ_j(z_1..z_j) = δ_j(z_{j−m+1}..z_j) for every history, i.e. rules[j][h] =
        rules[j][h mod |Z|^m] (the history index has the oldest observation most significant).
        A missing own observation older than that does not keep the agent off the policy:
        the rule is the same whatever it was (the continuation stages of
        :mod:`.epoch_planning` depend only on the observations since their block started;
        a rule that ignores the history has m = 0). Without ``runtime.continue_policy``
        (the old behaviour) m = j: every observation since the policy's start is needed."""
        key = (p.epoch, j)
        got = self._memo.get(key)
        if got is not None:
            return got
        m = (rule_memory(p.rules[j], p.n_observations, j)
             if self.settings.mission.runtime.get("continue_policy", True) else j)
        if len(self._memo) > 4096:
            self._memo.clear()
        self._memo[key] = m
        return m

    def fallback_action(self, step: int) -> int:
        name = self.settings.mission.fallback
        if name == "first_action":
            return int(self.policy.rules[0][0]) if self.policy is not None else self.camera
        from rhodec_mav.planners.baselines import heuristic_actions

        return int(heuristic_actions(self.model, name, step)[self.i])

    # ---- acting --------------------------------------------------------------------------------
    def trigger(self, step: int, action: int, rule: str
                ) -> tuple[int, list[tuple[int, msg.HistoryEntry | None]]]:
        """One payload step: (the next step, [(step, entry)] for every step it settled).

        The vehicle books a measurement for the world's *current* step. If that is not
        ``step`` (this agent was late: the world resolved ``step`` … j−1 without it) the
        payload raises :class:`StepMissed` and moves its step counter to j + 1: steps
        ``step`` … j−1 were missed (counted as camera, no observation), and at j the world used
        ``action`` but the observation was not delivered. On the agent's very first step those
        earlier steps are *unknown* instead (before a restart it may have acted in them).
        An entry of ``None`` is an unknown outcome (payload error).
        """
        end = self.deadline_clock.now() + max(5.0, 4 * self.settings.step_period)
        # what the action indices mean in the policy in force (the sector mission's gimbal yaws)
        self.payload.set_action_parameters(self.policy.gimbal_yaw_deg if self.policy else None)
        while True:
            try:
                z = self.payload.trigger(action, step=step)
                return step + 1, [(step, msg.HistoryEntry(step, action, int(z), rule))]
            except StepMissed as exc:
                nxt = max(int(self.payload.next_step), step + 1)
                booked = nxt - 1
                out: list[tuple[int, msg.HistoryEntry | None]] = []
                for t in range(step, booked):
                    out.append((t, None if self.fresh else
                                msg.HistoryEntry(t, self.camera, None, "missed")))
                if booked == step:
                    out.append((step, msg.HistoryEntry(step, self.camera, None, "missed")))
                else:
                    # the vehicle booked our measurement for a later step: the world used our
                    # action there, and the observation of that step is ours to keep
                    z = exc.observation if exc.booked == booked else None
                    a = exc.action if exc.booked == booked and exc.action is not None else action
                    out.append((booked, msg.HistoryEntry(booked, int(a), z, "missed")))
                return nxt, out
            except CommandRejected as exc:
                if exc.result == TEMPORARILY_REJECTED and self.deadline_clock.now() < end \
                        and not self.stop.is_set():
                    time.sleep(0.01)  # the world is not at this step yet
                    continue
                self._say(f"step {step}: payload rejected the step: {exc}", logging.WARNING,
                          step=step)
                return step + 1, [(step, None)]
            except PayloadError as exc:
                self._say(f"step {step}: payload error: {exc}", logging.WARNING, step=step)
                return step + 1, [(step, None)]

    #: At every period boundary the histories of this many earlier periods are sent again
    #: (a lost history, or one sent while the ground station was down, gets more chances; the
    #: ground station ignores copies it already has).
    RESEND_PERIODS = 2

    #: Unacknowledged histories sent again at most (periods back).
    MAX_RESEND = 30

    def resend_periods(self, newest: int) -> list[int]:
        """Earlier periods whose history goes out again with period ``newest``'s: the last
        :data:`RESEND_PERIODS`, and every period the ground station has not acknowledged — a
        policy of epoch e means periods < e are closed — e.g. while it was down."""
        acked = self.policy.epoch if self.policy is not None else 0
        lo = max(0, newest - self.MAX_RESEND, self.first_step // self.settings.c
                 if self.first_step is not None else 0)
        return [p for p in range(lo, newest)
                if p >= acked or p >= newest - self.RESEND_PERIODS]

    def _on_link(self, event: object, system: int) -> None:
        self._say(f"MAVLink link to MAV {system} {str(event).upper()}"
                  + (" (no HEARTBEAT)" if str(event) == "lost" else ""),
                  logging.WARNING if str(event) == "lost" else logging.INFO)

    def publish_history(self, period: int, resend: bool = False, copies: int = 1) -> None:
        """Put the history packet of ``period`` (if any step of it is known); ``copies`` > 1:
        that many packets (each its own seq, the same entries), ``history_timeout / (2 k)``
        apart, the later ones from :attr:`repeater`'s thread (redundancy.py)."""
        c = self.settings.c
        start = period * c
        entries = tuple(self.entries.get(t) for t in range(start, start + c))
        if all(e is None for e in entries):
            return
        epoch = -1
        if self.policy is not None:
            epoch = self.policy.epoch
        reports = tuple(self.reports.get(t) if e is not None else None
                        for t, e in zip(range(start, start + c), entries, strict=True))
        pkt = msg.HistoryPacket(self.settings.name, self.id, self._next_seq(), period, start,
                                start + c, epoch, entries, time.time(),
                                reports if any(r is not None for r in reports) else None)
        payloads = [msg.encode(pkt, self.signer)] + [
            msg.encode(dataclasses.replace(pkt, seq=self._next_seq()), self.signer)
            for _ in range(copies - 1)]
        key = self.keys.history(self.id)
        put_copies(lambda p: self.transport.put(key, p), payloads,
                   copy_interval(self.settings.history_timeout, copies), self.repeater)
        self.last_history = max(self.last_history, period)
        if resend:
            return
        known = sum(e is not None for e in entries)
        self._say(f"published history of period {period} (steps {start}..{start + c - 1}, "
                  f"{known}/{c} known)")

    def publish_status(self, entry: msg.HistoryEntry) -> None:
        pkt = msg.StatusPacket(self.settings.name, self.id, self._next_seq(), entry.step,
                               self.policy.epoch if self.policy else -1, entry.action,
                               entry.observation, entry.rule, time.time())
        self.transport.put(self.keys.status(self.id), msg.encode(pkt, self.signer))

    def _say(self, line: str, level: int = logging.INFO, **fields: Any) -> None:  # noqa: ANN401
        """Log ``line`` (logger ``rhodec_mav.runtime.agent``, with ``agent`` and ``fields`` as
        structured fields) and, when the agent has an ``out`` stream, print it there too."""
        text = f"agent {self.id}: {line}"
        self.log_lines.append(text)
        log.log(level, text, extra={"agent": self.id, **fields})
        if self.out is not None:
            print(text, file=self.out, flush=True)

    # ---- the run -----------------------------------------------------------------------------
    def start(self) -> None:
        """Subscribe, answer the world query (world_check.py), declare the liveliness token.

        Raises :class:`AgentError` (naming both hashes) when the vehicle simulates another
        world than the mission's, once the ground station has asked for the report or
        ``startup_timeout`` has passed; the token is never declared then."""
        self.deadline_clock.start()
        on_link = getattr(self.payload, "on_link_event", None)
        if on_link is not None:
            on_link(self._on_link)
        self._handles.append(self.transport.subscribe(
            self.keys.policy(self.id), lambda k, p: self._inbox.put((k, p))))
        mine = mission_world_hash(self.settings.mission)
        theirs = read_vehicle_hash(self.payload, who=f"agent {self.id}'s vehicle",
                                   timeout=self.world_read_timeout)
        report = WorldReport(self.id, theirs, mine).encode()
        asked = threading.Event()

        def answer(key: str, payload: bytes) -> bytes:
            asked.set()
            return report

        self._handles.append(self.transport.queryable(world_key(self.keys.root, self.id), answer))
        if theirs is not None and theirs != mine:
            line = mismatch_message(self.settings.name, "the vehicle", theirs, mine)
            self._say(f"{line}; waiting for the ground station to ask (up to "
                      f"{self.settings.startup_timeout:g} s)", logging.ERROR)
            end = self.deadline_clock.now() + self.settings.startup_timeout
            while not asked.is_set() and not self.stop.is_set() and \
                    self.deadline_clock.now() < end:
                asked.wait(0.05)
            self.stop.wait(0.3)  # let the reply go out before the session closes
            raise AgentError(line)
        if theirs is not None:
            self._say(f"the vehicle simulates this mission's world model {theirs}",
                      logging.DEBUG)
        self._handles.append(self.transport.subscribe_liveliness(
            self.keys.gcs_alive,
            lambda k, alive: self._inbox.put((GCS_TOKEN_EVENT, b"up" if alive else b""))))
        self._handles.append(self.transport.declare_token(self.keys.alive(self.id)))

    def close(self) -> None:
        self.repeater.close()
        undeclare_all(self._handles)
        self.deadline_clock.stop()

    def run(self) -> int:
        """Fly the mission; returns the number of steps acted."""
        try:
            self.start()
            return self._run()
        finally:
            self.close()

    def _run(self) -> int:
        cfg = self.settings
        self._say(f"waiting for a policy from the ground station (up to {cfg.startup_timeout:g} s)")
        if not self._start_policy(cfg.startup_timeout):
            if self.stop.is_set():
                return 0
            raise AgentError(f"no policy from the ground station within {cfg.startup_timeout:g} s "
                             f"(is 'rhodec-gcs run' up and reachable?)")
        assert self.policy is not None
        k = self.policy.start_step
        self.first_step = k
        self._say(f"starting at step {k} with policy epoch {self.policy.epoch}")
        behind = False
        last_start: float | None = None
        boundary = k  # boundaries up to here are handled
        names = self.model.action_names[self.i] if self.model.action_names else ()
        onames = self.model.observation_names[self.i] if self.model.observation_names else ()
        while k < cfg.steps and not self.stop.is_set():
            self._drain()
            # every period boundary passed since the last step: publish its history
            for b in range(boundary + 1, k + 1):
                if b % cfg.c == 0:
                    self.publish_history(b // cfg.c - 1, copies=self.history_copies)
                    for p in self.resend_periods(b // cfg.c - 1):
                        self.publish_history(p, resend=True)
            boundary = k
            if k % cfg.c == 0 and k > self.first_step and not behind:
                if not self._wait_policy(k, cfg.policy_timeout):
                    self._say(f"step {k}: no policy of epoch {k // cfg.c} within "
                              f"{cfg.policy_timeout:g} s; continuing", logging.WARNING, step=k)
            self._adopt(k)
            action, rule = self.decide(k)
            if cfg.step_period > 0 and last_start is not None and not behind:
                delay = last_start + cfg.step_period - self.clock()
                if delay > 0:
                    self.stop.wait(delay)
            last_start = self.clock()
            nxt, settled = self.trigger(k, action, rule)
            self.fresh = False
            behind = False
            for t, entry in settled:
                if t >= cfg.steps:
                    continue
                self.entries[t] = entry
                if (report := self.payload.sensor_report(t)) is not None:
                    self.reports[t] = report
                if entry is not None:
                    self.publish_status(entry)
                    behind = behind or entry.rule == "missed"
                self.steps_done += 1
                if entry is None:
                    desc = "outcome unknown"
                else:
                    a = names[entry.action] if names else str(entry.action)
                    z = ("-" if entry.observation is None else
                         (onames[entry.observation] if onames else str(entry.observation)))
                    desc = f"{a} z={z}"
                epoch = self.policy.epoch if self.policy else -1
                if self.step_lines:
                    self._say(f"step {t} epoch {epoch} {rule if entry is None else entry.rule}: "
                              f"{desc} ({1000 * (self.clock() - last_start):.1f} ms)",
                              step=t, epoch=epoch)
            k = nxt
            # bounded memory: nothing older than the resend window is needed again
            for t in [t for t in self.entries if t < k - cfg.c * (self.MAX_RESEND + 2)]:
                del self.entries[t]
                self.reports.pop(t, None)
        if k >= cfg.steps and not self.stop.is_set():
            for b in range(boundary + 1, cfg.steps + 1):
                if b % cfg.c == 0:
                    self.publish_history(b // cfg.c - 1, copies=self.history_copies)
            # the last histories once more (nothing acknowledges them: no policy follows)
            for back in range(self.RESEND_PERIODS + 1):
                if self.stop.wait(0.05):
                    break
                if (cfg.steps - cfg.steps % cfg.c) // cfg.c - 1 - back >= 0:
                    self.publish_history((cfg.steps - cfg.steps % cfg.c) // cfg.c - 1 - back,
                                         resend=True)
            self._linger_for_gcs(min(cfg.startup_timeout, self.LINGER_FOR_GCS))
        self._say(f"mission over after step {k - 1}; rejected packets: "
                  f"{self.rejects.total}")
        return self.steps_done


if __name__ == "__main__":  # ``python -m rhodec_mav.runtime.agent``: the command line
    # run agent_cli as __main__ (runpy, not an import: agent_cli imports this module, and
    # importing rhodec_mav.runtime.agent must never import agent_cli)
    import runpy

    runpy.run_module("rhodec_mav.runtime.agent_cli", run_name="__main__", alter_sys=True)

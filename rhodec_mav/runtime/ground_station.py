"""The ground-station planner service (``rhodec-gcs run``; design.md §5).

Protocol, with c the communication period, T the mission's steps and epoch k the policy that
starts at step kc:

1. Start: plan epoch 0 from b0; once every agent's liveliness token is seen (or
   ``startup_timeout`` passes) publish it — so all MAVs start together and none misses step 0.
2. Period k (steps kc … kc+c−1) closes when every agent's history of period k is in, or
   ``history_timeout`` seconds after the first sign that the period is over (the first history
   of period k or the first status of a step ≥ (k+1)c). A missing or incomplete history is
   marginalised exactly with that agent's epoch-k policy (:mod:`.joint_belief`); then
   b_{(k+1)c} is known, the ρDec-POMDP of horizon h is solved from it (with the solve
   deadline; exact when there is none) and epoch k+1 is published, one local policy per agent.
   Only periods that end before T are planned for.
3. A queryable on ``…/agent/<i>/policy`` answers an agent that restarts with its current policy;
   one on ``…/gcs/status`` answers ``rhodec-gcs status``.
4. A monitor closes every step t (all statuses in, or ``history_timeout`` after the step was
   first seen): the true joint action (a silent agent counts as camera, as in the world), the
   observations received (undelivered ones summed out), b_t, its entropy and ρ(b_t, a_t). This
   is the live view and the mission's reward; it is independent of the planning belief.
5. Everything received and computed goes to the durable :class:`.MissionLog`; the run ends
   when the monitor has closed step T−1, with a summary (:func:`.summary.format_summary`).

Memory is bounded, whatever the mission's length: the process keeps only what it still needs
— the planning belief and joint policy of the open period, the monitor's current joint belief,
the packets of periods and steps still open, a window of recent history packets and a few
running totals (:attr:`GroundStation.totals`). The per-step history (beliefs, actions,
observations, plans) lives in the mission log; the final summary is computed from the log
(:func:`.summary.history_from_log`), as ``rhodec-gcs replay`` and a restart read it. What a
step and a period are is computed in :mod:`.step_resolution` (shared with
:mod:`.replay`); planning an epoch in :mod:`.epoch_planning`.

Malformed packets, packets for another mission or from an unknown agent are rejected, counted
and logged; nothing a peer sends can stop the service.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TextIO

import numpy as np

from rhodec_mav.model import shannon_entropy
from rhodec_mav.policy import JointPolicy, LocalPolicy
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.epoch_planning import (
    PlannedEpoch,
    fallback_solution,
    policy_packets,
    solve_epoch,
    tail_ahead,
)
from rhodec_mav.runtime.gcs_state import (
    AgentView,
    Arrival,
    OpenPeriod,
    OpenStep,
    Plausibility,
    Presence,
    ReplayGuard,
    flag_log,
    log_state,
    preview,
)
from rhodec_mav.runtime.mission_key import PacketAuth, new_instance
from rhodec_mav.runtime.mission_log import MemoryLog, MissionLog
from rhodec_mav.runtime.providers import make_provider
from rhodec_mav.runtime.redundancy import PolicyPublisher
from rhodec_mav.runtime.settings import RuntimeSettings, camera_actions
from rhodec_mav.runtime.stall_clock import StallClock
from rhodec_mav.runtime.step_resolution import (
    ContinuationMemory,
    StepTotals,
    advance_monitor,
    close_period_belief,
    known_history,
    resolve_step,
)
from rhodec_mav.runtime.summary import (
    count_resends,
    format_plan,
    format_step,
    history_from_log,
    summarise,
)
from rhodec_mav.runtime.transport import Transport, undeclare_all
from rhodec_mav.runtime.world_check import WorldCheck, mission_world_hash

_BITS = shannon_entropy(2.0)

log = logging.getLogger(__name__)

#: Test hook, inert unless set: with ``RHODEC_GCS_KILL_AFTER_PERIOD=k`` in its environment the
#: ground station SIGKILLs itself right after writing the ``period`` record of period k and
#: before the ``policy`` record of epoch k + 1 (the crash window of
#: tests/e2e/test_crash_recovery.py). Never set it in the field.
KILL_AFTER_PERIOD_ENV = "RHODEC_GCS_KILL_AFTER_PERIOD"


# ---- the service -----------------------------------------------------------------------------


class GroundStation:
    """One mission's planner service on a :class:`Transport` (module docstring).

    ``view``: a stream for the live per-step view (None: quiet); ``log``: the mission log
    (None: no log file — the records are kept in a :class:`.MemoryLog`, which grows with the
    mission; for unit tests). Call :meth:`run` (blocks until the mission is over or
    ``timeout`` seconds pass; returns the summary) or drive it with :meth:`poll`.

    State (bounded; module docstring): ``plan_beliefs`` / ``plan_policies`` hold the planning
    belief and joint policy of the open period (and the next epoch's once planned),
    ``monitor_belief`` the monitor's joint belief b_t at its next step t, ``totals`` the running
    counts (:class:`.step_resolution.StepTotals`); the history is read back from ``log``.
    """

    def __init__(
        self,
        settings: RuntimeSettings,
        transport: Transport,
        log: MissionLog | None = None,
        *,
        view: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
        auth: PacketAuth | None = None,
    ) -> None:
        self.settings = settings
        self.model = settings.model
        # the model of each epoch and the belief it is planned from (model_provider.py)
        self.provider = make_provider(settings)
        self.transport = transport
        self.log: MissionLog | MemoryLog = MemoryLog() if log is None else log
        self.view = view
        self.clock = clock  # wall clock: solve times, latencies, plausibility; deadlines:
        self.deadline_clock = StallClock(clock, name="the ground station")  # (stall_clock.py)
        self.keys = settings.keys
        self.limits = settings.limits
        self.n = self.model.n_agents
        self.rejects = msg.RejectCounter()
        self.late = self.duplicates = 0
        self.agents = {i: AgentView() for i in range(1, self.n + 1)}
        self._deadlines = True  # steps and periods may close by deadline (_timers)
        self._events: queue.SimpleQueue[tuple[str, str, Any, float]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._policy_packets: dict[int, bytes] = {}
        self.publisher = PolicyPublisher(transport, settings, clock)  # k copies (redundancy.py)
        self._started = False
        self._seq = 0
        self._t0 = self.deadline_clock.now()
        # planning state: only the open period's (closed ones are in the log)
        self.epoch = -1
        self.plan_beliefs: dict[int, np.ndarray] = {0: np.array(self.model.b0, dtype=float)}
        self.plan_policies: dict[int, JointPolicy] = {}
        self.periods: dict[int, OpenPeriod] = {}
        self.next_period = 0
        # monitor state: the joint belief b_t at the next step t to close
        self.steps: dict[int, OpenStep] = {}
        self.next_step = 0
        self.monitor_belief = np.array(self.model.b0, dtype=float)
        self.totals = StepTotals()
        self.summary: dict[str, Any] | None = None
        kill = os.environ.get(KILL_AFTER_PERIOD_ENV, "").strip()
        self._kill_after_period = int(kill) if kill.lstrip("-").isdigit() else None
        self._camera = camera_actions(self.model)
        self._handles: list[Any] = []
        self._hist_index: dict[tuple[int, int], tuple[msg.HistoryPacket, int]] = {}
        # who may steer (mission_key.py): the key, this mission's instance id (set by start or
        # resume) and this process's incarnation; None: no authentication (in-process tests)
        self.auth = auth
        self.instance = ""
        self.incarnation = 1
        self.conflicts = 0
        cfg = settings
        self.plausible = Plausibility(cfg.c, cfg.step_period)
        self.replays = ReplayGuard()
        self.presence = Presence(self.n, self._t0, startup_timeout=cfg.startup_timeout,
                                 grace=cfg.history_timeout + cfg.c * cfg.step_period + 1.0,
                                 linger=max(2 * cfg.history_timeout, 1.0))
        # which rules an agent flew a period on when its next policy was late (bounded)
        self.continuation = ContinuationMemory(settings)
        self._tail: tuple[int, JointPolicy] | None = None  # next epoch's, planned ahead
        self._last_publish: float | None = None
        self.resumed: dict[str, Any] | None = None
        # epoch 0, planned at start, published once every agent is up (_timers)
        self._epoch0: PlannedEpoch | None = None
        # the vehicles' world must simulate this mission's model (world_check.py)
        self.world_check = WorldCheck(transport, self.keys.root, settings.name, self.n,
                                      mission_world_hash(settings.mission), clock=clock)

    # ---- wiring ------------------------------------------------------------------------------
    def _declare(self) -> None:
        """Subscribe to histories, statuses and liveliness; declare the queryables and token."""
        t = self.transport
        self._handles += [
            t.subscribe(self.keys.all_histories, lambda k, p: self._push("history", k, p)),
            t.subscribe(self.keys.all_statuses, lambda k, p: self._push("status", k, p)),
            t.subscribe_liveliness(self.keys.all_alive, lambda k, a: self._push("alive", k, a)),
            t.queryable(self.keys.all_policies, self._answer_policy),
            t.queryable(self.keys.gcs_status, self._answer_status),
            t.declare_token(self.keys.gcs_alive),
        ]

    def _record_step(self, t: int, acts: Sequence[int], obs: Sequence[int | None],
                     rules: Sequence[str]) -> tuple[np.ndarray, float]:
        """Advance the monitor's joint belief b_t → b_{t+1} on step t's actions and observations
        (:func:`.step_resolution.advance_monitor`) and count the step in the totals; returns
        (b_t, ρ(b_t, a_t)). The step itself goes to the log (caller)."""
        b, rho, self.monitor_belief = advance_monitor(
            self.provider, self.model, self.settings.c, t, self.monitor_belief, acts, obs)
        self.totals.add_step(t, rho, self.model.discount, rules)
        return b, rho

    @property
    def signer(self) -> PacketAuth | None:
        """What this process signs its packets with (None: unsigned)."""
        if self.auth is None:
            return None
        return PacketAuth(self.auth.key, self.instance, self.incarnation)

    def _signed(self, packets: dict[int, bytes]) -> dict[int, bytes]:
        """``packets`` (encoded unsigned) with this process's instance, incarnation and MAC."""
        if self.auth is None:
            return packets
        return {a: msg.encode(msg.decode(p, self.limits), self.signer)
                for a, p in packets.items()}

    def start(self) -> None:
        """Subscribe, declare the queryables and the token, plan epoch 0."""
        if self.auth is not None:
            self.instance = self.auth.instance or new_instance()
        self.deadline_clock.start()
        self.log.write("header", **self.settings.log_header(self.instance))
        self._declare()
        self._epoch0 = self._plan(0, self.plan_beliefs[0], reason="start", ready_at=self.clock())

    def resume(self, records: list[dict[str, Any]]) -> None:
        """Rebuild the state of a killed ground station from its mission log's ``records``
        (call instead of :meth:`start`; the log must be reopened with
        :meth:`.MissionLog.resume`).

        Restored: the current epoch's joint policy and policy packets (so restarting agents get
        their current policy), the planning belief of the open period, the monitor's joint
        belief after its last closed step (recomputed step by step from b0) and the totals,
        the history and status packets of periods and steps still open, reject and late
        counters. The agents' histories republished at the next boundaries (and the history
        entries that stand in for statuses lost while this process was down) fill in the rest.
        Raises :class:`MissionError` for a log of another mission or a finished one."""
        from rhodec_mav.runtime.gcs_resume import resume_station

        self.deadline_clock.start()
        resume_station(self, records)

    def _maybe_open(self, pkt: msg.HistoryPacket | msg.StatusPacket) -> bool:
        """Whether a packet read from the log at :meth:`resume` can still matter: a status of
        a step the monitor has not closed, a history of a period not closed or in the window
        the live service keeps (:meth:`_from_history`, duplicate detection)."""
        if isinstance(pkt, msg.StatusPacket):
            return pkt.step >= self.next_step
        return pkt.period >= min(self.next_period, self.next_step // self.settings.c - 1)

    def _prune_planning(self) -> None:
        """Forget the planning beliefs and joint policies of closed periods (they are in the
        log); what is left is the open period's and, once planned, the next epoch's."""
        k = self.next_period
        for d in (self.plan_beliefs, self.plan_policies):
            for e in [e for e in d if e < k]:
                del d[e]

    def _push(self, kind: str, key: str, payload: Any) -> None:  # noqa: ANN401
        self._events.put((kind, key, payload, Arrival(self.clock(), self.deadline_clock.now())))

    def close(self) -> None:
        self.publisher.close()
        undeclare_all(self._handles)
        self.deadline_clock.stop()

    # ---- queryables (transport threads) --------------------------------------------------
    def _answer_policy(self, key: str, payload: bytes) -> bytes | None:
        try:
            agent = self.keys.agent_of(key, "policy")
        except msg.PacketError:
            return None
        with self._lock:
            if not self._started:
                return None
            return flag_log(self._policy_packets.get(agent), self.log, self.limits,
                            self.signer)

    def _answer_status(self, key: str, payload: bytes) -> bytes | None:
        now = self.clock()
        with self._lock:
            agents = {str(i): v.status(now) for i, v in self.agents.items()}
            pkt = msg.GcsStatusPacket(self.settings.name, self._next_seq(), self.epoch,
                                      self.next_step - 1, agents, dict(self.rejects.counts),
                                      log=log_state(self.log), stalls=self.deadline_clock.seen())
        return msg.encode(pkt, self.signer)

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq - 1

    # ---- main loop --------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.summary is not None

    def run(self, timeout: float | None = None, stop: threading.Event | None = None
            ) -> dict[str, Any] | None:
        """Serve until the mission is over, ``timeout`` seconds pass or ``stop`` is set."""
        end = None if timeout is None else self.clock() + timeout
        while not self.done:
            if stop is not None and stop.is_set():
                break
            if end is not None and self.clock() >= end:
                break
            self.poll(0.02)
        return self.summary

    def poll(self, wait: float = 0.0) -> None:
        """Handle queued events (waiting up to ``wait`` s for the first), then the timers."""
        try:
            ev = self._events.get(timeout=wait) if wait > 0 else self._events.get_nowait()
        except queue.Empty:
            ev = None
        count = 0
        while ev is not None and count < 10_000:
            self._handle(*ev)
            count += 1
            try:
                ev = self._events.get_nowait()
            except queue.Empty:
                ev = None
        self._timers()
        self.log.sync()

    def _handle(self, kind: str, key: str, payload: Any, at: Arrival) -> None:  # noqa: ANN401
        if kind == "alive":
            self._on_alive(key, bool(payload))
            return
        try:
            verify = None if self.auth is None else PacketAuth(self.auth.key, self.instance)
            pkt = msg.decode(payload, self.limits, expect=kind, key=key, auth=verify)
            if isinstance(pkt, msg.HistoryPacket | msg.StatusPacket):
                self._admit(pkt, at)
        except msg.PacketError as err:
            self.rejects.add(err, key)
            self.log.write("packet", key=key, accepted=False, reason=err.reason,
                           error=str(err), raw=preview(payload))
            log.warning("rejected packet on %s: %s: %s", key, err.reason, err,
                        extra={"reason": err.reason})
            return
        seq = self.log.write("packet", key=key, accepted=True,
                             packet=bytes(payload).decode("utf-8"))
        with self._lock:
            view = self.agents[pkt.agent]
            view.last_packet = at.wall
            view.packets += 1
        if isinstance(pkt, msg.HistoryPacket):
            self._on_history(pkt, seq, at)
        elif isinstance(pkt, msg.StatusPacket):
            self._on_status(pkt, seq, at)

    def _admit(self, pkt: msg.HistoryPacket | msg.StatusPacket, at: Arrival) -> None:
        """Plausibility (:class:`.gcs_state.Plausibility`) and, for authenticated packets,
        replays (:class:`.gcs_state.ReplayGuard`); raises :class:`.messages.PacketError`."""
        self.plausible.check(pkt, at.wall, self.epoch)
        if self.auth is not None and not self.replays.fresh(pkt.agent, pkt.incarnation,
                                                            pkt.seq):
            raise msg.PacketError("replayed", f"agent {pkt.agent} packet seq {pkt.seq} of "
                                  f"incarnation {pkt.incarnation} was already received")

    def _on_alive(self, key: str, alive: bool) -> None:
        try:
            agent = self.keys.agent_of(key, "alive")
        except msg.PacketError:
            return  # the ground station's own token, or a foreign one
        if not 1 <= agent <= self.n:
            self.rejects.add(msg.PacketError("unknown_agent", f"liveliness of agent {agent}"), key)
            return
        with self._lock:
            self.agents[agent].alive = alive
        self.presence.on_alive(agent, alive, self.deadline_clock.now())
        self.log.write("alive", agent=agent, alive=alive)
        with self._lock:
            again = self._policy_packets.get(agent) if alive and self._started else None
        if again is not None:  # re-announce: an agent that (re)appears gets its current policy
            self.transport.put(self.keys.policy(agent), again)
        if self.view is not None:
            self._say(f"  MAV{agent} {'up' if alive else 'DOWN'} (liveliness)", agent=agent)

    def _on_history(self, pkt: msg.HistoryPacket, seq: int, at: Arrival) -> None:
        with self._lock:
            self.agents[pkt.agent].last_history_period = max(
                self.agents[pkt.agent].last_history_period, pkt.period)
        prev = self._hist_index.get((pkt.agent, pkt.period))
        if prev is not None and prev[0].entries == pkt.entries:
            self.duplicates += 1  # a copy the agent sent again (it cannot know we have it)
            return
        if prev is not None and prev[0].complete and pkt.complete:
            # two authenticated, complete and different histories of one period: counted and
            # logged; the first stays (what the period may already have been closed with)
            self.conflicts += 1
            self.log.write("conflict", agent=pkt.agent, period=pkt.period, kept=prev[1],
                           packet_seq=seq)
            return
        if (prev is None or (pkt.complete and not prev[0].complete)) and \
                pkt.period >= self.next_step // self.settings.c - 1:  # older: pruned (_close_step…)
            self._hist_index[(pkt.agent, pkt.period)] = (pkt, seq)
        # a history of period k says steps up to its end are over (for the monitor)
        self._mark_steps_seen(min(pkt.end_step, self.settings.steps) - 1, at.deadline)
        if pkt.period < self.next_period:
            self._late(seq, "history of a closed period")
            return
        per = self.periods.setdefault(pkt.period, OpenPeriod())
        if pkt.agent in per.histories and (per.histories[pkt.agent][0].complete
                                           or not pkt.complete):
            self.duplicates += 1
            return
        per.histories[pkt.agent] = (pkt, seq)
        per.last_arrival = at.wall
        if per.first_seen is None:
            per.first_seen = at.deadline

    def _late(self, seq: int, why: str) -> None:
        self.late += 1
        self.log.write("late", packet_seq=seq, why=why)

    def _on_status(self, pkt: msg.StatusPacket, seq: int, at: Arrival) -> None:
        with self._lock:
            v = self.agents[pkt.agent]
            v.last_step = max(v.last_step, pkt.step)
            v.epoch = max(v.epoch, pkt.epoch)
            v.last_rule = pkt.rule
        # a status of step t says every period ending at or before t is over
        k_over = pkt.step // self.settings.c - 1
        for k in range(self.next_period, k_over + 1):
            per = self.periods.setdefault(k, OpenPeriod())
            if per.first_seen is None:
                per.first_seen = at.deadline
        self.continuation.status(pkt)
        if pkt.step < self.next_step or pkt.step >= self.settings.steps:
            self._late(seq, "status of a closed step")
            return
        self._mark_steps_seen(pkt.step, at.deadline)
        st = self.steps[pkt.step]
        if pkt.agent in st.statuses:
            self.duplicates += 1
            return
        st.statuses[pkt.agent] = (pkt, seq)

    def _mark_steps_seen(self, last: int, at: float) -> None:
        for t in range(self.next_step, min(last, self.settings.steps - 1) + 1):
            st = self.steps.setdefault(t, OpenStep())
            if st.first_seen is None:
                st.first_seen = at

    def _from_history(self, agent: int, t: int) -> tuple[msg.HistoryEntry, int] | None:
        """Agent ``agent``'s entry for step ``t`` from a history packet (a substitute for a
        lost status packet), with the packet's log seq."""
        got = self._hist_index.get((agent, t // self.settings.c))
        if got is None:
            return None
        pkt, seq = got
        e = pkt.entries[t - pkt.start_step] if pkt.start_step <= t < pkt.end_step else None
        return None if e is None else (e, seq)

    # ---- timers: start barrier, periods, steps ----------------------------------------------
    def _timers(self) -> None:
        # deadlines on the deadline clock, a period's ready time (its latency) on the wall clock
        wall, now = self.clock(), self.deadline_clock.now()
        if not self._started:
            self.world_check.poll(wall)  # raises WorldMismatch: refuse to start
            with self._lock:
                all_alive = all(v.alive for v in self.agents.values())
            if all_alive or now - self._t0 >= self.settings.startup_timeout:
                assert self._epoch0 is not None, "start() or resume() plans epoch 0"
                self.world_check.finish()
                self._publish_epoch(self._epoch0)
                self._epoch0 = None
        self._deadlines = self.presence.deadlines_open(now)
        if self._started and self.next_step < self.settings.steps and \
                self.presence.all_left(now):
            # every agent has left, on evidence (gcs_state.Presence: mission over for them, or
            # all crashed): what is still open closes with the agents counted as silent
            self._deadlines = True
            self._mark_steps_seen(self.settings.steps - 1, now - self.settings.history_timeout)
        for _ in range(1000):
            if not self._close_period_if_ready(now, wall):
                break
        for _ in range(10_000):
            if not self._close_step_if_ready(now):
                break

    def _close_period_if_ready(self, now: float, wall: float) -> bool:
        k = self.next_period
        if (k + 1) * self.settings.c >= self.settings.steps or k not in self.plan_policies:
            return False
        per = self.periods.get(k)
        if per is None or per.first_seen is None:
            return False
        complete = [a for a, (p, _) in per.histories.items() if p.complete]
        if len(complete) == self.n:
            reason, ready_at = "all", per.last_arrival or wall
        elif self._deadlines and now >= per.first_seen + self.settings.history_timeout:
            reason, ready_at = "deadline", wall
        else:
            return False
        self._close_period(k, per, reason, ready_at)
        return True

    def _close_period(self, k: int, per: OpenPeriod, reason: str, ready_at: float) -> None:
        c = self.settings.c
        prior = self.plan_beliefs[k]
        joint = self.plan_policies[k]
        used: dict[str, int | None] = {}
        histories = []
        for a in range(1, self.n + 1):
            got = per.histories.get(a)
            histories.append(known_history(None if got is None else got[0]))
            used[str(a)] = None if histories[-1] is None or got is None else got[1]
        pols: list[LocalPolicy | None] = list(joint.local)
        assumed = self.continuation.assume(self.provider.model(k) or self.model, k,
                                           per.histories, histories, pols)
        res, note = close_period_belief(self.provider.model(k), prior, pols, histories, c)
        missing = tuple(m + 1 for m in res.missing)
        if missing:
            self.totals.marginalised_periods += 1
        post = res.belief
        # the provider may re-map: epoch k+1's model and the belief it is planned from
        plan_b, state = self.provider.next_epoch(k, post, per.histories)
        self.plan_beliefs[k + 1] = plan_b
        self.next_period = k + 1
        self.periods.pop(k, None)
        planned = self._plan(k + 1, plan_b, reason=reason, ready_at=ready_at, missing=missing)
        self._prune_planning()
        # _publish_epoch writes the period and policy records (flushed to the OS) before the
        # puts and leaves the fsync off the history-in -> policy-out path (poll → sync); a
        # kill between the two records is covered by resume (tests/e2e/test_crash_recovery.py).
        self._publish_epoch(planned, period_record={
            "period": k, "start_step": k * c, "reason": reason, "used": used,
            "missing": list(missing), "prior": prior, "belief": post,
            "probability": res.probability, "note": note,
            **({"assumed": assumed} if assumed else {}), **({} if state is None else {
                "model_state": state, "plan_belief": plan_b})})

    def _plan(self, epoch: int, belief: np.ndarray, *, reason: str, ready_at: float,
              missing: tuple[int, ...] = ()) -> PlannedEpoch:
        """Solve epoch ``epoch`` from ``belief`` (:func:`.epoch_planning.solve_epoch`) and
        encode its policy packets; :meth:`_publish_epoch` logs and sends it."""
        t0 = self.clock()
        with self._lock:
            slowest = min(v.last_step for v in self.agents.values())
        if epoch > 0 and slowest >= epoch * self.settings.c + self.settings.mission.horizon:
            # catching up (after a restart): every agent is past this epoch's last decision
            # rule, nobody can fly it — the fallback rule stands in for it, without a solve
            sol, error = fallback_solution(self.settings, epoch, belief, RuntimeError(
                f"epoch {epoch} is over (every agent is at step {slowest} or later): not "
                "solved")), None
        else:
            tail = self._tail[1] if self._tail is not None and self._tail[0] == epoch else None
            sol, error = solve_epoch(self.settings, self.provider, epoch, belief, tail,
                                     previous=self.plan_policies.get(epoch - 1))
        if error is not None:
            log.warning("planner failed for epoch %d (%s); publishing the fallback", epoch, error,
                        extra={"epoch": epoch})
            if self.view is not None:
                self._say(f"  planner failed for epoch {epoch} ({error}); publishing the fallback")
            self.log.write("solve_error", epoch=epoch, error=f"{type(error).__name__}: {error}")
        solve_s = self.clock() - t0
        self.plan_policies[epoch] = self.continuation.policies[epoch] = sol.policy
        start = epoch * self.settings.c
        with self._lock:
            self._policy_packets.update(self._signed(policy_packets(
                self.settings, self.provider, epoch, start, sol.policy, sol.value,
                self._next_seq)))
        record = {"epoch": epoch, "start_step": start, "value": float(sol.value),
                  "upper_bound": float(sol.upper_bound), "solve_seconds": solve_s,
                  "ready_at": ready_at, "reason": reason, "missing": list(missing),
                  "stats": dict(sol.stats)}
        self.totals.solves += 1
        return PlannedEpoch(epoch, belief, sol, record)

    def _publish_epoch(self, planned: PlannedEpoch,
                       period_record: dict[str, Any] | None = None) -> None:
        """Log the ``period`` record (if any) and the ``policy`` record of ``planned``, then put
        its policy packets."""
        with self._lock:
            packets = dict(self._policy_packets)
            self._started = True
        if self.plausible.started_at is None:
            self.plausible.started_at = self.clock()
        # The records go to the log (flushed to the OS, survives a kill -9) before the puts, so
        # a restarted ground station never re-plans an epoch the agents already have; the
        # fsync follows off this path (poll → sync).
        out = self.clock()
        e, belief, sol, record = planned.epoch, planned.belief, planned.solution, planned.record
        self.epoch = e
        latency = out - record["ready_at"]
        record["latency_seconds"] = latency
        record["latency_excl_solve_seconds"] = max(0.0, latency - record["solve_seconds"])
        if period_record is not None:
            self.log.write("period", **period_record)
            if period_record["period"] == self._kill_after_period:  # test hook (inert if unset)
                os.kill(os.getpid(), signal.SIGKILL)
        self.log.write("policy", epoch=e, start_step=record["start_step"], belief=belief,
                       policy=sol.policy.to_dict(self.model), value=sol.value,
                       upper_bound=sol.upper_bound, reason=record["reason"],
                       missing=record["missing"], stats=record["stats"],
                       solve_seconds=record["solve_seconds"], latency_seconds=latency,
                       latency_excl_solve_seconds=record["latency_excl_solve_seconds"],
                       deadline=self.settings.solve_deadline)
        for agent, payload in sorted(packets.items()):
            self.publisher.put(agent, flag_log(payload, self.log, self.limits,  # type: ignore[arg-type]
                                               self.signer))
        if self.view is not None:
            self._say(format_plan(e, record, sol.value, self.settings.c), epoch=e)
            extra = self.provider.view(e)
            if extra:
                self._say(extra)
        # epoch e+1's continuation stages, planned now, off the history-in → policy-out path
        # (epoch_planning.tail_ahead)
        interval, self._last_publish = out - (self._last_publish or out), out
        with self._lock:
            slowest = min(v.last_step for v in self.agents.values())
        self._tail = tail_ahead(self.settings, self.provider.model(e) or self.model, e,
                                sol.policy, belief, slowest=slowest, interval=interval)

    def _close_step_if_ready(self, now: float) -> bool:
        t = self.next_step
        if t >= self.settings.steps:
            return False
        st = self.steps.get(t)
        if st is None or st.first_seen is None or self.provider.model(t // self.settings.c) is None:
            return False  # (the monitor waits for the model of the step's epoch)
        known = sum(1 for a in range(1, self.n + 1)
                    if a in st.statuses or self._from_history(a, t) is not None)
        if known < self.n and (not self._deadlines
                               or now < st.first_seen + self.settings.history_timeout):
            return False
        step = resolve_step(self.n, self._camera, st.statuses.get,
                            lambda agent: self._from_history(agent, t))
        acts, obs, rules = step.actions, step.observations, step.rules
        b, rho = self._record_step(t, acts, obs, rules)
        ent = float(_BITS(b))
        self.log.write("step", step=t, used=step.used, from_history=step.from_history,
                       actions=list(acts), observations=list(obs), rules=list(rules), belief=b,
                       entropy_bits=ent, rho=rho)
        if self.view is not None:
            self._say(format_step(self.model, t, acts, obs, rules, ent, rho), step=t)
        self.steps.pop(t, None)
        self.next_step = t + 1
        if self.next_step % self.settings.c == 0:  # bounded memory: histories the monitor is past
            oldest = self.next_step // self.settings.c - 1
            for key in [k for k in self._hist_index if k[1] < oldest]:
                del self._hist_index[key]
        if self.next_step >= self.settings.steps:
            self._finish()
        return True

    def _finish(self) -> None:
        """The summary, from the per-step history read back from the log (this process does
        not keep it) and the final joint belief b_T it holds."""
        h = history_from_log(self.log)
        if len(h.actions) != self.totals.steps or len(h.plans) != self.totals.solves:
            log.warning("the mission log %s has %d step and %d policy records, this process "
                        "counted %d and %d", self.log.path, len(h.actions), len(h.plans),
                        self.totals.steps, self.totals.solves)
        self.summary = summarise(
            self.model, self.settings, [*h.beliefs, self.monitor_belief], h.actions,
            h.observations, h.plans, h.marginalised, dict(self.rejects.counts), self.late,
            h.rules, resends=count_resends(self.log))
        if extra := self.provider.summary():
            self.summary["model"] = extra
        self.log.write("summary", summary=self.summary)
        self.deadline_clock.stop()  # no deadline is left

    def _say(self, line: str, level: int = logging.INFO, **fields: Any) -> None:  # noqa: ANN401
        """A line of the live view: printed on ``view`` (stdout) and logged (logger
        ``rhodec_mav.runtime.ground_station``, ``fields`` as structured fields) to the log
        file only — the console has it on stdout already (rhodec_mav/logs.py)."""
        assert self.view is not None
        print(line, file=self.view, flush=True)
        log.log(level, line.strip(), extra={"view": True, **fields})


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

import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TextIO

import numpy as np

from rhodec_mav.mission import MissionError
from rhodec_mav.model import shannon_entropy
from rhodec_mav.policy import JointPolicy, LocalPolicy
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.epoch_planning import PlannedEpoch, policy_packets, solve_epoch
from rhodec_mav.runtime.gcs_state import AgentView, OpenPeriod, OpenStep
from rhodec_mav.runtime.mission_log import LOG_VERSION, MemoryLog, MissionLog
from rhodec_mav.runtime.providers import make_provider
from rhodec_mav.runtime.settings import RuntimeSettings, camera_actions
from rhodec_mav.runtime.step_resolution import (
    StepTotals,
    advance_monitor,
    close_period_belief,
    known_history,
    resolve_step,
)
from rhodec_mav.runtime.summary import count_resends, format_step, history_from_log, summarise
from rhodec_mav.runtime.transport import Transport, undeclare_all

_BITS = shannon_entropy(2.0)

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
    ) -> None:
        self.settings = settings
        self.model = settings.model
        # the model of each epoch and the belief it is planned from (model_provider.py)
        self.provider = make_provider(settings)
        self.transport = transport
        self.log: MissionLog | MemoryLog = MemoryLog() if log is None else log
        self.view = view
        self.clock = clock
        self.keys = settings.keys
        self.limits = settings.limits
        self.n = self.model.n_agents
        self.rejects = msg.RejectCounter()
        self.late = 0
        self.duplicates = 0
        self.agents = {i: AgentView() for i in range(1, self.n + 1)}
        self._events: queue.SimpleQueue[tuple[str, str, Any, float]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._policy_packets: dict[int, bytes] = {}
        self._started = False
        self._seq = 0
        self._t0 = clock()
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
        self._all_gone_since: float | None = None
        self.resumed: dict[str, Any] | None = None
        # epoch 0, planned at start, published once every agent is up (_timers)
        self._epoch0: PlannedEpoch | None = None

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

    def start(self) -> None:
        """Subscribe, declare the queryables and the token, plan epoch 0."""
        self._log_header()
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
        from rhodec_mav.policy import JointPolicy

        head = records[0]
        mine_by_key = {"mission": self.settings.name, "c": self.settings.c,
                       "steps": self.settings.steps, "seed": self.settings.seed}
        for key, mine in mine_by_key.items():
            if head.get(key) != mine:
                raise MissionError(f"the existing mission log is for {key} = {head.get(key)!r}, "
                                   f"this run has {mine!r}; use a new --log path")
        if any(r["kind"] == "summary" for r in records):
            raise MissionError("the existing mission log is of a finished mission; use a new "
                               "--log path")
        # accepted packets of periods and steps that may still be open, pruned as the log's
        # period and step records close them (the state stays bounded on a long log)
        packets: list[tuple[int, msg.HistoryPacket | msg.StatusPacket]] = []
        kept = 256
        for r in records:
            kind = r["kind"]
            if kind == "packet":
                if r["accepted"]:
                    try:
                        pkt = msg.decode(r["packet"].encode(), self.limits, key=r["key"])
                    except msg.PacketError:
                        continue
                    if isinstance(pkt, msg.HistoryPacket | msg.StatusPacket):
                        packets.append((int(r["seq"]), pkt))
                    if len(packets) > 2 * kept:
                        packets = [x for x in packets if self._maybe_open(x[1])]
                        kept = max(256, len(packets))
                else:
                    self.rejects.counts[r["reason"]] = self.rejects.counts.get(r["reason"], 0) + 1
            elif kind == "late":
                self.late += 1
            elif kind == "policy":
                e = int(r["epoch"])
                pol = JointPolicy.from_dict(r["policy"], "mission log policy")
                if e >= self.next_period:  # older epochs' periods are closed: not needed
                    self.plan_policies[e] = pol
                self.epoch = max(self.epoch, e)
                self.totals.solves += 1
                with self._lock:
                    self._policy_packets.update(policy_packets(
                        self.settings, self.provider, e, int(r["start_step"]), pol,
                        float(r["value"] or 0.0), self._next_seq))
            elif kind == "period":
                k = int(r["period"])
                self.provider.restore(k + 1, r.get("model_state"))
                self.plan_beliefs[k + 1] = np.asarray(r.get("plan_belief", r["belief"]),
                                                      dtype=float)
                self.next_period = max(self.next_period, k + 1)
                self._prune_planning()
                if r["missing"]:
                    self.totals.marginalised_periods += 1
            elif kind == "step":
                t = int(r["step"])
                if t != self.next_step:
                    continue
                acts = [int(a) for a in r["actions"]]
                obs = [None if z is None else int(z) for z in r["observations"]]
                self._record_step(t, acts, obs, r["rules"])
                self.next_step = t + 1
        now = self.clock()
        # the packets of what is still open, as if they had just arrived (no new log records)
        for seq, pkt in packets:
            if not self._maybe_open(pkt):
                continue
            if isinstance(pkt, msg.HistoryPacket):
                prev = self._hist_index.get((pkt.agent, pkt.period))
                if prev is None or (pkt.complete and not prev[0].complete):
                    self._hist_index[(pkt.agent, pkt.period)] = (pkt, seq)
                if pkt.period >= self.next_period:
                    per = self.periods.setdefault(pkt.period, OpenPeriod())
                    if pkt.agent not in per.histories:
                        per.histories[pkt.agent] = (pkt, seq)
                        per.first_seen = per.last_arrival = now
            elif (isinstance(pkt, msg.StatusPacket)
                  and self.next_step <= pkt.step < self.settings.steps):
                st = self.steps.setdefault(pkt.step, OpenStep())
                st.statuses.setdefault(pkt.agent, (pkt, seq))
                st.first_seen = now
                with self._lock:
                    v = self.agents[pkt.agent]
                    v.last_step = max(v.last_step, pkt.step)
                    v.epoch = max(v.epoch, pkt.epoch)
        self.resumed = {"epoch": self.epoch, "next_period": self.next_period,
                        "next_step": self.next_step, "records": len(records)}
        self._prune_planning()
        self._declare()
        self.log.write("restart", **self.resumed)
        if self.epoch < 0:  # killed before epoch 0 went out: start as new
            self._epoch0 = self._plan(0, self.plan_beliefs[0], reason="start", ready_at=now)
            return
        with self._lock:
            self._started = True
        if self.epoch < self.next_period:
            # killed between the period record and its policy record: nobody has that epoch
            k = self.next_period
            self._publish_epoch(self._plan(k, self.plan_beliefs[k], reason="resume", ready_at=now))
            return
        # the current epoch again, for agents that missed it while this process was down
        for agent, payload in sorted(self._policy_packets.items()):
            self.transport.put(self.keys.policy(agent), payload)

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
        self._events.put((kind, key, payload, self.clock()))

    def close(self) -> None:
        undeclare_all(self._handles)

    # ---- queryables (transport threads) --------------------------------------------------
    def _answer_policy(self, key: str, payload: bytes) -> bytes | None:
        try:
            agent = self.keys.agent_of(key, "policy")
        except msg.PacketError:
            return None
        with self._lock:
            if not self._started:
                return None
            return self._policy_packets.get(agent)

    def _answer_status(self, key: str, payload: bytes) -> bytes | None:
        now = self.clock()
        with self._lock:
            agents = {str(i): v.status(now) for i, v in self.agents.items()}
            pkt = msg.GcsStatusPacket(self.settings.name, self._next_seq(), self.epoch,
                                      self.next_step - 1, agents, dict(self.rejects.counts))
        return msg.encode(pkt)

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

    def _handle(self, kind: str, key: str, payload: Any, at: float) -> None:  # noqa: ANN401
        if kind == "alive":
            self._on_alive(key, bool(payload))
            return
        try:
            pkt = msg.decode(payload, self.limits, expect=kind, key=key)
        except msg.PacketError as err:
            self.rejects.add(err, key)
            self.log.write("packet", key=key, accepted=False, reason=err.reason,
                           error=str(err), raw=_preview(payload))
            return
        seq = self.log.write("packet", key=key, accepted=True,
                             packet=bytes(payload).decode("utf-8"))
        with self._lock:
            view = self.agents[pkt.agent]
            view.last_packet = at
            view.packets += 1
        if isinstance(pkt, msg.HistoryPacket):
            self._on_history(pkt, seq, at)
        elif isinstance(pkt, msg.StatusPacket):
            self._on_status(pkt, seq, at)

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
        self.log.write("alive", agent=agent, alive=alive)
        if self.view is not None:
            self._say(f"  MAV{agent} {'up' if alive else 'DOWN'} (liveliness)")

    def _on_history(self, pkt: msg.HistoryPacket, seq: int, at: float) -> None:
        with self._lock:
            self.agents[pkt.agent].last_history_period = max(
                self.agents[pkt.agent].last_history_period, pkt.period)
        prev = self._hist_index.get((pkt.agent, pkt.period))
        if prev is not None and prev[0].entries == pkt.entries:
            self.duplicates += 1  # a copy the agent sent again (it cannot know we have it)
            return
        if prev is None or (pkt.complete and not prev[0].complete):
            self._hist_index[(pkt.agent, pkt.period)] = (pkt, seq)
        # a history of period k says steps up to its end are over (for the monitor)
        self._mark_steps_seen(min(pkt.end_step, self.settings.steps) - 1, at)
        if pkt.period < self.next_period:
            self._late(seq, "history of a closed period")
            return
        per = self.periods.setdefault(pkt.period, OpenPeriod())
        if pkt.agent in per.histories:
            self.duplicates += 1
            return
        per.histories[pkt.agent] = (pkt, seq)
        per.last_arrival = at
        if per.first_seen is None:
            per.first_seen = at

    def _late(self, seq: int, why: str) -> None:
        self.late += 1
        self.log.write("late", packet_seq=seq, why=why)

    def _on_status(self, pkt: msg.StatusPacket, seq: int, at: float) -> None:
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
                per.first_seen = at
        if pkt.step < self.next_step or pkt.step >= self.settings.steps:
            self._late(seq, "status of a closed step")
            return
        self._mark_steps_seen(pkt.step, at)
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
        now = self.clock()
        if not self._started:
            with self._lock:
                all_alive = all(v.alive for v in self.agents.values())
            if all_alive or now - self._t0 >= self.settings.startup_timeout:
                assert self._epoch0 is not None, "start() or resume() plans epoch 0"
                self._publish_epoch(self._epoch0)
                self._epoch0 = None
        if self._started and self.next_step < self.settings.steps:
            with self._lock:
                anyone = any(v.alive for v in self.agents.values())
            if anyone:
                self._all_gone_since = None
            elif self._all_gone_since is None:
                self._all_gone_since = now
            elif now - self._all_gone_since >= max(2 * self.settings.history_timeout, 1.0):
                # every agent has left (mission over for them, or all crashed): what is
                # still open closes with the agents counted as silent
                self._mark_steps_seen(self.settings.steps - 1, now - self.settings.history_timeout)
        for _ in range(1000):
            if not self._close_period_if_ready(now):
                break
        for _ in range(10_000):
            if not self._close_step_if_ready(now):
                break

    def _close_period_if_ready(self, now: float) -> bool:
        k = self.next_period
        if (k + 1) * self.settings.c >= self.settings.steps or k not in self.plan_policies:
            return False
        per = self.periods.get(k)
        if per is None or per.first_seen is None:
            return False
        complete = [a for a, (p, _) in per.histories.items() if p.complete]
        if len(complete) == self.n:
            reason, ready_at = "all", per.last_arrival or now
        elif now >= per.first_seen + self.settings.history_timeout:
            reason, ready_at = "deadline", now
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
            "probability": res.probability, "note": note, **({} if state is None else {
                "model_state": state, "plan_belief": plan_b})})

    def _plan(self, epoch: int, belief: np.ndarray, *, reason: str, ready_at: float,
              missing: tuple[int, ...] = ()) -> PlannedEpoch:
        """Solve epoch ``epoch`` from ``belief`` (:func:`.epoch_planning.solve_epoch`) and
        encode its policy packets; :meth:`_publish_epoch` logs and sends it."""
        t0 = self.clock()
        sol, error = solve_epoch(self.settings, self.provider, epoch, belief)
        if error is not None:
            if self.view is not None:
                self._say(f"  planner failed for epoch {epoch} ({error}); publishing the "
                          "fallback")
            self.log.write("solve_error", epoch=epoch, error=f"{type(error).__name__}: {error}")
        solve_s = self.clock() - t0
        self.plan_policies[epoch] = sol.policy
        start = epoch * self.settings.c
        with self._lock:
            self._policy_packets.update(policy_packets(
                self.settings, self.provider, epoch, start, sol.policy, sol.value,
                self._next_seq))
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
            self.transport.put(self.keys.policy(agent), payload)
        if self.view is not None:
            miss = (f", marginalised over MAV{'/MAV'.join(map(str, record['missing']))}"
                    if record["missing"] else "")
            self._say(f"  plan epoch {e} for steps {record['start_step']}.."
                      f"{record['start_step'] + self.settings.c - 1}: value {sol.value:.4f}, solve "
                      f"{1000 * record['solve_seconds']:.1f} ms, history-in→policy-out "
                      f"{1000 * latency:.1f} ms ({record['reason']}{miss})")
            extra = self.provider.view(e)
            if extra:
                self._say(extra)

    def _close_step_if_ready(self, now: float) -> bool:
        t = self.next_step
        if t >= self.settings.steps:
            return False
        st = self.steps.get(t)
        if st is None or st.first_seen is None or self.provider.model(t // self.settings.c) is None:
            return False  # (the monitor waits for the model of the step's epoch)
        known = sum(1 for a in range(1, self.n + 1)
                    if a in st.statuses or self._from_history(a, t) is not None)
        if known < self.n and now < st.first_seen + self.settings.history_timeout:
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
            self._say(format_step(self.model, t, acts, obs, rules, ent, rho))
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
            print(f"rhodec-gcs: warning: the mission log {self.log.path} has "
                  f"{len(h.actions)} step and {len(h.plans)} policy records, this process "
                  f"counted {self.totals.steps} and {self.totals.solves}", file=sys.stderr)
        self.summary = summarise(
            self.model, self.settings, [*h.beliefs, self.monitor_belief], h.actions,
            h.observations, h.plans, h.marginalised, dict(self.rejects.counts), self.late,
            h.rules, resends=count_resends(self.log))
        if extra := self.provider.summary():
            self.summary["model"] = extra
        self.log.write("summary", summary=self.summary)

    def _say(self, line: str) -> None:
        assert self.view is not None
        print(line, file=self.view, flush=True)

    def _log_header(self) -> None:
        m, cfg = self.settings.mission, self.settings
        self.log.write(
            "header", log_version=LOG_VERSION, mission=m.name,
            mission_file=str(m.path.resolve()) if m.path else None, horizon=m.horizon,
            c=cfg.c, steps=cfg.steps, seed=cfg.seed, objective=m.objective.value,
            model=self.model.describe(), b0=self.model.b0, step_period=cfg.step_period,
            policy_timeout=cfg.policy_timeout, history_timeout=cfg.history_timeout,
            solve_deadline=cfg.solve_deadline, planner=m.planner_name,
            heuristic=m.heuristic, fallback=m.fallback)


def _preview(payload: Any) -> str:  # noqa: ANN401
    raw = payload if isinstance(payload, bytes | bytearray) else str(payload).encode()
    return bytes(raw[:1024]).decode("utf-8", errors="backslashreplace")

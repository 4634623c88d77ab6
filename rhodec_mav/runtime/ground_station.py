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
   when the monitor has closed step T−1, with a summary (:func:`format_summary`).

Memory is bounded, whatever the mission's length: the process keeps only what it still needs
— the planning belief and joint policy of the open period, the monitor's current joint belief,
the packets of periods and steps still open, a window of recent history packets and a few
running totals (:attr:`GroundStation.totals`). The per-step history (beliefs, actions,
observations, plans) lives in the mission log; the final summary is computed from the log
(:func:`history_from_log`), as ``rhodec-gcs replay`` and a restart read it.

Malformed packets, packets for another mission or from an unknown agent are rejected, counted
and logged; nothing a peer sends can stop the service.
"""

from __future__ import annotations

import dataclasses
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from rhodec_mav.belief import ZeroProbabilityHistory
from rhodec_mav.mission import Mission, MissionError
from rhodec_mav.model import Objective, RhoDecPOMDP, shannon_entropy
from rhodec_mav.policy import JointPolicy, LocalPolicy
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.joint_belief import period_belief, step_belief
from rhodec_mav.runtime.mission_log import LOG_VERSION, MemoryLog, MissionLog, iter_records
from rhodec_mav.runtime.model_provider import make_provider
from rhodec_mav.runtime.transport import Transport, undeclare_all

_BITS = shannon_entropy(2.0)

#: Test hook, inert unless set: with ``RHODEC_GCS_KILL_AFTER_PERIOD=k`` in its environment the
#: ground station SIGKILLs itself right after writing the ``period`` record of period k and
#: before the ``policy`` record of epoch k + 1 (the crash window of
#: tests/test_faults_crash.py). Never set it in the field.
KILL_AFTER_PERIOD_ENV = "RHODEC_GCS_KILL_AFTER_PERIOD"


# ---- settings shared by every runtime process ---------------------------------------------------


@dataclass(frozen=True)
class RuntimeSettings:
    """What every process of one run must agree on (mission file + command-line overrides).

    ``solve_deadline``: seconds per solve, ``None`` = exact. By default it follows the step
    period (80 % of it) when the period is > 0 and ``exact`` is not asked for (design.md §5);
    the mission's ``runtime.solve_deadline`` (> 0) overrides that.
    """

    mission: Mission
    c: int
    steps: int
    seed: int
    step_period: float
    policy_timeout: float
    history_timeout: float
    solve_deadline: float | None
    startup_timeout: float = 30.0
    zenoh_loss: float = 0.0
    zenoh_delay: float = 0.0
    fault_seed: int = 0

    @property
    def model(self) -> RhoDecPOMDP:
        return self.mission.model

    @property
    def name(self) -> str:
        return self.mission.name

    @property
    def limits(self) -> msg.Limits:
        m = self.model
        return msg.Limits(self.name, m.n_agents, m.n_actions, m.n_observations, self.c)

    @property
    def keys(self) -> msg.Keys:
        return msg.Keys(self.name)


def runtime_settings(
    mission: Mission,
    *,
    c: int | None = None,
    steps: int | None = None,
    seed: int | None = None,
    step_period: float | None = None,
    policy_timeout: float | None = None,
    history_timeout: float | None = None,
    exact: bool = False,
    startup_timeout: float = 30.0,
    zenoh_loss: float | None = None,
    zenoh_delay: float | None = None,
    fault_seed: int | None = None,
) -> RuntimeSettings:
    """Apply command-line overrides to a mission; raises :class:`MissionError` on bad values."""
    rt = mission.runtime
    c = mission.communication_period if c is None else int(c)
    if not 1 <= c <= mission.horizon:
        raise MissionError(f"communication period c = {c} must satisfy 1 ≤ c ≤ horizon = "
                           f"{mission.horizon}")
    steps = mission.steps if steps is None else int(steps)
    if steps < 1:
        raise MissionError(f"steps must be ≥ 1, got {steps}")
    period = float(rt["step_period"]) if step_period is None else float(step_period)  # type: ignore[arg-type]
    for name, v in (("step period", period), ("policy timeout", policy_timeout),
                    ("history timeout", history_timeout), ("startup timeout", startup_timeout)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise MissionError(f"{name} must be a number ≥ 0, got {v}")
    configured = float(rt["solve_deadline"])  # type: ignore[arg-type]
    deadline: float | None
    if configured > 0:
        deadline = configured
    elif exact or period <= 0:
        deadline = None
    else:
        deadline = 0.8 * period
    mission = dataclasses.replace(mission, communication_period=c, steps=steps,
                                  seed=mission.seed if seed is None else int(seed))
    msg.Keys(mission.name)  # the name must fit a key expression
    loss = float(rt.get("zenoh_loss", 0.0) if zenoh_loss is None else zenoh_loss)  # type: ignore[arg-type]
    zdelay = float(rt.get("zenoh_delay", 0.0) if zenoh_delay is None else zenoh_delay)  # type: ignore[arg-type]
    if not (math.isfinite(loss) and 0 <= loss < 1):
        raise MissionError(f"zenoh loss must be in [0, 1), got {loss}")
    if not (math.isfinite(zdelay) and zdelay >= 0):
        raise MissionError(f"zenoh delay must be a number ≥ 0, got {zdelay}")
    return RuntimeSettings(
        mission=mission, c=c, steps=steps, seed=mission.seed, step_period=period,
        policy_timeout=float(rt["policy_timeout"]) if policy_timeout is None else policy_timeout,  # type: ignore[arg-type]
        history_timeout=(float(rt["history_timeout"]) if history_timeout is None  # type: ignore[arg-type]
                         else history_timeout),
        solve_deadline=deadline, startup_timeout=startup_timeout,
        zenoh_loss=loss, zenoh_delay=zdelay,
        fault_seed=mission.seed if fault_seed is None else int(fault_seed),
    )


def camera_actions(model: RhoDecPOMDP) -> tuple[int, ...]:
    """Per agent the index of its ``camera`` action (what the world counts an absent MAV as);
    action 0 for models without one."""
    out = []
    for names in model.action_names or ((),) * model.n_agents:
        out.append(names.index("camera") if "camera" in names else 0)
    return tuple(out)


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    return float(np.percentile(np.asarray(values), q))


# ---- the service -----------------------------------------------------------------------------


@dataclass
class _AgentView:
    alive: bool = False
    epoch: int = -1
    last_step: int = -1
    last_history_period: int = -1
    last_packet: float | None = None
    last_rule: str = ""
    packets: int = 0


@dataclass
class _Period:
    histories: dict[int, tuple[msg.HistoryPacket, int]] = field(default_factory=dict)
    first_seen: float | None = None
    last_arrival: float | None = None


@dataclass
class _Step:
    statuses: dict[int, tuple[msg.StatusPacket, int]] = field(default_factory=dict)
    first_seen: float | None = None


@dataclass
class _Totals:
    """Running aggregates the ground station keeps instead of the per-step history (which is
    in the mission log): closed steps, steps on the planned policy and on fallback (as the
    summary counts them), Σ_t γ^t ρ(b_t, a_t) over the closed steps (the monitor's reward so
    far; the total reward of the paper objective once the mission is over), solves and
    marginalised periods."""

    steps: int = 0
    policy_steps: int = 0
    fallback_steps: int = 0
    discounted_rho: float = 0.0
    solves: int = 0
    marginalised_periods: int = 0

    def add_step(self, t: int, rho: float, discount: float, rules: Any) -> None:  # noqa: ANN401
        self.steps += 1
        self.discounted_rho += discount**t * rho
        self.policy_steps += all(r == "policy" for r in rules)
        self.fallback_steps += any(r in ("fallback", "missed", "silent") for r in rules)


class GroundStation:
    """One mission's planner service on a :class:`Transport` (module docstring).

    ``view``: a stream for the live per-step view (None: quiet); ``log``: the mission log
    (None: no log file — the records are kept in a :class:`.MemoryLog`, which grows with the
    mission; for unit tests). Call :meth:`run` (blocks until the mission is over or
    ``timeout`` seconds pass; returns the summary) or drive it with :meth:`poll`.

    State (bounded; module docstring): ``beliefs`` / ``policies`` hold the planning belief and
    joint policy of the open period (and the next epoch's once planned), ``belief`` the
    monitor's joint belief b_t at its next step t, ``totals`` the running counts; the history
    is read back from ``log``.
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
        self.s = settings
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
        self.agents = {i: _AgentView() for i in range(1, self.n + 1)}
        self._events: queue.SimpleQueue[tuple[str, str, Any, float]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._policy_packets: dict[int, bytes] = {}
        self._started = False
        self._seq = 0
        self._t0 = clock()
        # planning state: only the open period's (closed ones are in the log)
        self.epoch = -1
        self.beliefs: dict[int, np.ndarray] = {0: np.array(self.model.b0, dtype=float)}
        self.policies: dict[int, JointPolicy] = {}
        self.periods: dict[int, _Period] = {}
        self.next_period = 0
        # monitor state: the joint belief b_t at the next step t to close
        self.steps: dict[int, _Step] = {}
        self.next_step = 0
        self.belief = np.array(self.model.b0, dtype=float)
        self.totals = _Totals()
        self.summary: dict[str, Any] | None = None
        kill = os.environ.get(KILL_AFTER_PERIOD_ENV, "").strip()
        self._kill_after_period = int(kill) if kill.lstrip("-").isdigit() else None
        self._camera = camera_actions(self.model)
        self._handles: list[Any] = []
        self._hist_index: dict[tuple[int, int], tuple[msg.HistoryPacket, int]] = {}
        self._all_gone_since: float | None = None
        self.resumed: dict[str, Any] | None = None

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

    def _record_step(self, t: int, acts: list[int], obs: list[int | None],
                     rules: Any) -> tuple[np.ndarray, float]:  # noqa: ANN401
        """Advance the monitor's joint belief b_t → b_{t+1} on step t's actions and observations
        (ignoring observations that are impossible under the model) and count the step in the
        totals; returns (b_t, ρ(b_t, a_t)). The step itself goes to the log (caller)."""
        model = self.provider.model(t // self.s.c) or self.model
        b = self.provider.step_prior(t, self.belief)
        rho = float(model.rho(b, model.joint_action(acts)))
        try:
            post, _ = step_belief(model, b, acts, obs)
        except ZeroProbabilityHistory:
            post, _ = step_belief(model, b, acts, [None] * self.n)
        self.belief = post
        self.totals.add_step(t, rho, self.model.discount, rules)
        return b, rho

    def start(self) -> None:
        """Subscribe, declare the queryables and the token, plan epoch 0."""
        if self.log is not None:
            self._log_header()
        self._declare()
        self._plan(0, self.beliefs[0], reason="start", ready_at=self.clock())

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
        for key, mine in (("mission", self.s.name), ("c", self.s.c), ("steps", self.s.steps),
                          ("seed", self.s.seed)):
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
                    self.policies[e] = pol
                self.epoch = max(self.epoch, e)
                self.totals.solves += 1
                with self._lock:
                    for i, lp in enumerate(pol.local):
                        self._policy_packets[i + 1] = msg.encode(msg.PolicyPacket(
                            self.s.name, i + 1, self._next_seq(), e, int(r["start_step"]),
                            lp.n_observations, tuple(tuple(int(x) for x in rr) for rr in lp.rules),
                            float(r["value"] or 0.0), time.time(),
                            **self.provider.policy_fields(e, i + 1)))
            elif kind == "period":
                k = int(r["period"])
                self.provider.restore(k + 1, r.get("model_state"))
                self.beliefs[k + 1] = np.asarray(r.get("plan_belief", r["belief"]), dtype=float)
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
                    per = self.periods.setdefault(pkt.period, _Period())
                    if pkt.agent not in per.histories:
                        per.histories[pkt.agent] = (pkt, seq)
                        per.first_seen = per.last_arrival = now
            elif isinstance(pkt, msg.StatusPacket) and self.next_step <= pkt.step < self.s.steps:
                st = self.steps.setdefault(pkt.step, _Step())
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
        if self.log is not None:
            self.log.write("restart", **self.resumed)
        if self.epoch < 0:  # killed before epoch 0 went out: start as new
            self._plan(0, self.beliefs[0], reason="start", ready_at=now)
            return
        with self._lock:
            self._started = True
        if self.epoch < self.next_period:
            # killed between the period record and its policy record: nobody has that epoch
            k = self.next_period
            self._plan(k, self.beliefs[k], reason="resume", ready_at=now)
            self._publish_epoch(k)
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
        return pkt.period >= min(self.next_period, self.next_step // self.s.c - 1)

    def _prune_planning(self) -> None:
        """Forget the planning beliefs and joint policies of closed periods (they are in the
        log); what is left is the open period's and, once planned, the next epoch's."""
        k = self.next_period
        for d in (self.beliefs, self.policies):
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
            agents = {
                str(i): {"alive": v.alive, "epoch": v.epoch, "last_step": v.last_step,
                         "last_history_period": v.last_history_period, "rule": v.last_rule,
                         "packets": v.packets,
                         "age": None if v.last_packet is None else round(now - v.last_packet, 3)}
                for i, v in self.agents.items()
            }
            pkt = msg.GcsStatusPacket(self.s.name, self._next_seq(), self.epoch,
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
        if self.log is not None:
            self.log.sync()

    def _handle(self, kind: str, key: str, payload: Any, at: float) -> None:  # noqa: ANN401
        if kind == "alive":
            self._on_alive(key, bool(payload))
            return
        try:
            pkt = msg.decode(payload, self.limits, expect=kind, key=key)
        except msg.PacketError as err:
            self.rejects.add(err, key)
            if self.log is not None:
                self.log.write("packet", key=key, accepted=False, reason=err.reason,
                               error=str(err), raw=_preview(payload))
            return
        seq = -1
        if self.log is not None:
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
        if self.log is not None:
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
        self._mark_steps_seen(min(pkt.end_step, self.s.steps) - 1, at)
        if pkt.period < self.next_period:
            self._late(seq, "history of a closed period")
            return
        per = self.periods.setdefault(pkt.period, _Period())
        if pkt.agent in per.histories:
            self.duplicates += 1
            return
        per.histories[pkt.agent] = (pkt, seq)
        per.last_arrival = at
        if per.first_seen is None:
            per.first_seen = at

    def _late(self, seq: int, why: str) -> None:
        self.late += 1
        if self.log is not None:
            self.log.write("late", packet_seq=seq, why=why)

    def _on_status(self, pkt: msg.StatusPacket, seq: int, at: float) -> None:
        with self._lock:
            v = self.agents[pkt.agent]
            v.last_step = max(v.last_step, pkt.step)
            v.epoch = max(v.epoch, pkt.epoch)
            v.last_rule = pkt.rule
        # a status of step t says every period ending at or before t is over
        k_over = pkt.step // self.s.c - 1
        for k in range(self.next_period, k_over + 1):
            per = self.periods.setdefault(k, _Period())
            if per.first_seen is None:
                per.first_seen = at
        if pkt.step < self.next_step or pkt.step >= self.s.steps:
            self._late(seq, "status of a closed step")
            return
        self._mark_steps_seen(pkt.step, at)
        st = self.steps[pkt.step]
        if pkt.agent in st.statuses:
            self.duplicates += 1
            return
        st.statuses[pkt.agent] = (pkt, seq)

    def _mark_steps_seen(self, last: int, at: float) -> None:
        for t in range(self.next_step, min(last, self.s.steps - 1) + 1):
            st = self.steps.setdefault(t, _Step())
            if st.first_seen is None:
                st.first_seen = at

    def _from_history(self, agent: int, t: int) -> tuple[msg.HistoryEntry, int] | None:
        """Agent ``agent``'s entry for step ``t`` from a history packet (a substitute for a
        lost status packet), with the packet's log seq."""
        got = self._hist_index.get((agent, t // self.s.c))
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
            if all_alive or now - self._t0 >= self.s.startup_timeout:
                self._publish_epoch(0)
        if self._started and self.next_step < self.s.steps:
            with self._lock:
                anyone = any(v.alive for v in self.agents.values())
            if anyone:
                self._all_gone_since = None
            elif self._all_gone_since is None:
                self._all_gone_since = now
            elif now - self._all_gone_since >= max(2 * self.s.history_timeout, 1.0):
                # every agent has left (mission over for them, or all crashed): what is
                # still open closes with the agents counted as silent
                self._mark_steps_seen(self.s.steps - 1, now - self.s.history_timeout)
        for _ in range(1000):
            if not self._close_period_if_ready(now):
                break
        for _ in range(10_000):
            if not self._close_step_if_ready(now):
                break

    def _close_period_if_ready(self, now: float) -> bool:
        k = self.next_period
        if (k + 1) * self.s.c >= self.s.steps or k not in self.policies:
            return False
        per = self.periods.get(k)
        if per is None or per.first_seen is None:
            return False
        complete = [a for a, (p, _) in per.histories.items() if p.complete]
        if len(complete) == self.n:
            reason, ready_at = "all", per.last_arrival or now
        elif now >= per.first_seen + self.s.history_timeout:
            reason, ready_at = "deadline", now
        else:
            return False
        self._close_period(k, per, reason, ready_at)
        return True

    def _close_period(self, k: int, per: _Period, reason: str, ready_at: float) -> None:
        c = self.s.c
        prior = self.beliefs[k]
        joint = self.policies[k]
        histories: list[list[tuple[int, int | None]] | None] = []
        used: dict[str, int | None] = {}
        for a in range(1, self.n + 1):
            got = per.histories.get(a)
            if got is not None and got[0].complete:
                histories.append([(e.action, e.observation) for e in got[0].entries if e])
                used[str(a)] = got[1]
            else:
                histories.append(None)
                used[str(a)] = None
        pols: list[LocalPolicy | None] = list(joint.local)
        note = ""
        try:
            res = period_belief(self.provider.model(k), prior, pols, histories, c)
        except ZeroProbabilityHistory:
            # The known observations are impossible under the assumed policies (an agent that
            # did not follow them): keep only the actions, forget the observations.
            blind = [None if h is None else [(a, None) for a, _ in h] for h in histories]
            res = period_belief(self.provider.model(k), prior, pols, blind, c)
            note = "observations inconsistent with the missing agents' policies: dropped"
        missing = tuple(m + 1 for m in res.missing)
        if missing:
            self.totals.marginalised_periods += 1
        post = res.belief
        # the provider may re-map: epoch k+1's model and the belief it is planned from
        plan_b, state = self.provider.next_epoch(k, post, per.histories)
        self.beliefs[k + 1] = plan_b
        self.next_period = k + 1
        self.periods.pop(k, None)
        self._plan(k + 1, plan_b, reason=reason, ready_at=ready_at, missing=missing)
        self._prune_planning()
        # _publish_epoch writes the period and policy records (flushed to the OS) before the
        # puts and leaves the fsync off the history-in -> policy-out path (poll → sync); a
        # kill between the two records is covered by resume (test_faults_crash.py).
        self._publish_epoch(k + 1, period_record={
            "period": k, "start_step": k * c, "reason": reason, "used": used,
            "missing": list(missing), "prior": prior, "belief": post,
            "probability": res.probability, "note": note, **({} if state is None else {
                "model_state": state, "plan_belief": plan_b})})

    def _plan(self, epoch: int, belief: np.ndarray, *, reason: str, ready_at: float,
              missing: tuple[int, ...] = ()) -> None:
        from rhodec_mav.planners import solve

        # Epoch 0 is planned before any agent waits for it: always exactly.
        deadline = None if epoch == 0 else self.s.solve_deadline
        t0 = self.clock()
        try:
            sol = solve(self.s.mission.planner(), self.provider.model(epoch),
                        self.s.mission.horizon, belief, deadline=deadline)
        except Exception as exc:  # noqa: BLE001 - the service must go on: plan the fallback
            sol = self._fallback_solution(epoch, belief, exc)
        solve_s = self.clock() - t0
        self.policies[epoch] = sol.policy
        start = epoch * self.s.c
        with self._lock:
            for i, lp in enumerate(sol.policy.local):
                pkt = msg.PolicyPacket(
                    self.s.name, i + 1, self._next_seq(), epoch, start, lp.n_observations,
                    tuple(tuple(int(x) for x in r) for r in lp.rules), float(sol.value),
                    time.time(), **self.provider.policy_fields(epoch, i + 1))
                self._policy_packets[i + 1] = msg.encode(pkt)
        record = {"epoch": epoch, "start_step": start, "value": float(sol.value),
                  "upper_bound": float(sol.upper_bound), "solve_seconds": solve_s,
                  "ready_at": ready_at, "reason": reason, "missing": list(missing),
                  "stats": {k: v for k, v in sol.stats.items()}}
        self.totals.solves += 1
        self._pending_log = (epoch, belief, sol, record)

    def _fallback_solution(self, epoch: int, belief: np.ndarray, exc: Exception) -> Any:  # noqa: ANN401
        """The mission's fallback rule as the epoch's policy when the planner fails."""
        from rhodec_mav.planners.base import Solution
        from rhodec_mav.planners.baselines import heuristic_policy
        from rhodec_mav.policy import constant_policy, evaluate

        h = self.s.mission.horizon
        name = self.s.mission.fallback
        if name == "first_action":
            pol = constant_policy(self.model, h, camera_actions(self.model))
        else:
            pol = heuristic_policy(self.model, name, h, epoch * self.s.c)
        value = float(evaluate(self.model, pol, belief))
        if self.view is not None:
            self._say(f"  planner failed for epoch {epoch} ({exc}); publishing the fallback")
        if self.log is not None:
            self.log.write("solve_error", epoch=epoch, error=f"{type(exc).__name__}: {exc}")
        return Solution(pol, value, float("inf"), {"error": str(exc), "fallback": name},
                        self.model.objective.value, "fallback", h)

    def _publish_epoch(self, epoch: int, period_record: dict[str, Any] | None = None) -> None:
        with self._lock:
            packets = dict(self._policy_packets)
            self._started = True
        # The records go to the log (flushed to the OS, survives a kill -9) before the puts, so
        # a restarted ground station never re-plans an epoch the agents already have; the
        # fsync follows off this path (poll → sync).
        out = self.clock()
        self.epoch = epoch
        e, belief, sol, record = self._pending_log
        latency = out - record["ready_at"]
        record["latency_seconds"] = latency
        record["latency_excl_solve_seconds"] = max(0.0, latency - record["solve_seconds"])
        if self.log is not None and period_record is not None:
            self.log.write("period", **period_record)
            if period_record["period"] == self._kill_after_period:  # test hook (inert if unset)
                os.kill(os.getpid(), signal.SIGKILL)
        if self.log is not None:
            self.log.write("policy", epoch=e, start_step=record["start_step"], belief=belief,
                           policy=sol.policy.to_dict(self.model), value=sol.value,
                           upper_bound=sol.upper_bound, reason=record["reason"],
                           missing=record["missing"], stats=record["stats"],
                           solve_seconds=record["solve_seconds"], latency_seconds=latency,
                           latency_excl_solve_seconds=record["latency_excl_solve_seconds"],
                           deadline=self.s.solve_deadline)
        for agent, payload in sorted(packets.items()):
            self.transport.put(self.keys.policy(agent), payload)
        if self.view is not None:
            miss = (f", marginalised over MAV{'/MAV'.join(map(str, record['missing']))}"
                    if record["missing"] else "")
            self._say(f"  plan epoch {e} for steps {record['start_step']}.."
                      f"{record['start_step'] + self.s.c - 1}: value {sol.value:.4f}, solve "
                      f"{1000 * record['solve_seconds']:.1f} ms, history-in→policy-out "
                      f"{1000 * latency:.1f} ms ({record['reason']}{miss})")
            extra = self.provider.view(e)
            if extra:
                self._say(extra)

    def _close_step_if_ready(self, now: float) -> bool:
        t = self.next_step
        if t >= self.s.steps:
            return False
        st = self.steps.get(t)
        if st is None or st.first_seen is None or self.provider.model(t // self.s.c) is None:
            return False  # (the monitor waits for the model of the step's epoch)
        known = sum(1 for a in range(1, self.n + 1)
                    if a in st.statuses or self._from_history(a, t) is not None)
        if known < self.n and now < st.first_seen + self.s.history_timeout:
            return False
        acts: list[int] = []
        obs: list[int | None] = []
        rules: list[str] = []
        used: dict[str, int | None] = {}
        from_history: dict[str, int] = {}
        for a in range(1, self.n + 1):
            got = st.statuses.get(a)
            sub = self._from_history(a, t) if got is None else None
            if got is None and sub is not None:
                e, hseq = sub
                acts.append(e.action)
                obs.append(e.observation)
                rules.append(e.rule)
                used[str(a)] = None
                from_history[str(a)] = hseq
            elif got is None:
                acts.append(self._camera[a - 1])
                obs.append(None)
                rules.append("silent")
                used[str(a)] = None
            else:
                p = got[0]
                acts.append(p.action)
                obs.append(p.observation)
                rules.append(p.rule)
                used[str(a)] = got[1]
        b, rho = self._record_step(t, acts, obs, rules)
        ent = float(_BITS(b))
        if self.log is not None:
            self.log.write("step", step=t, used=used, from_history=from_history,
                           actions=acts, observations=obs, rules=rules, belief=b,
                           entropy_bits=ent, rho=rho)
        if self.view is not None:
            self._say(format_step(self.model, t, acts, obs, rules, ent, rho))
        self.steps.pop(t, None)
        self.next_step = t + 1
        if self.next_step % self.s.c == 0:  # bounded memory: histories the monitor is past
            oldest = self.next_step // self.s.c - 1
            for key in [k for k in self._hist_index if k[1] < oldest]:
                del self._hist_index[key]
        if self.next_step >= self.s.steps:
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
            self.model, self.s, [*h.beliefs, self.belief], h.actions, h.observations, h.plans,
            h.marginalised, dict(self.rejects.counts), self.late, h.rules)
        if extra := self.provider.summary():
            self.summary["model"] = extra
        if self.log is not None:
            self.log.write("summary", summary=self.summary)

    def _say(self, line: str) -> None:
        assert self.view is not None
        print(line, file=self.view, flush=True)

    def _log_header(self) -> None:
        assert self.log is not None
        m = self.s.mission
        self.log.write(
            "header", log_version=LOG_VERSION, mission=m.name,
            mission_file=str(m.path.resolve()) if m.path else None, horizon=m.horizon,
            c=self.s.c, steps=self.s.steps, seed=self.s.seed, objective=m.objective.value,
            model=self.model.describe(), b0=self.model.b0, step_period=self.s.step_period,
            policy_timeout=self.s.policy_timeout, history_timeout=self.s.history_timeout,
            solve_deadline=self.s.solve_deadline, planner=m.planner_name,
            heuristic=m.heuristic, fallback=m.fallback)


def _preview(payload: Any) -> str:  # noqa: ANN401
    raw = payload if isinstance(payload, bytes | bytearray) else str(payload).encode()
    return bytes(raw[:1024]).decode("utf-8", errors="backslashreplace")


# ---- views and summaries ----------------------------------------------------------------------


def _name(names: tuple[tuple[str, ...], ...] | None, agent: int, idx: int | None) -> str:
    if idx is None:
        return "-"
    if names and agent < len(names) and 0 <= idx < len(names[agent]):
        return names[agent][idx]
    return str(idx)


def format_step(model: RhoDecPOMDP, t: int, acts: list[int] | tuple[int, ...],
                obs: list[int | None] | tuple[int | None, ...], rules: list[str] | tuple[str, ...],
                entropy: float, rho: float) -> str:
    parts = [f"step {t:3d}"]
    for i, (a, z, r) in enumerate(zip(acts, obs, rules, strict=True)):
        tag = "" if r == "policy" else f"[{r}]"
        parts.append(f"MAV{i + 1} {_name(model.action_names, i, a):6s} z="
                     f"{_name(model.observation_names, i, z):3s}{tag}")
    parts.append(f"H(b)={entropy:6.3f} bits")
    parts.append(f"rho={rho:8.4f}")
    return " | ".join(parts)


def episode_total(model: RhoDecPOMDP, beliefs: np.ndarray, joint_actions: np.ndarray,
                  objective: Objective) -> tuple[float, np.ndarray, np.ndarray]:
    """(total, expected_reward[t], uncertainty[t]) with the in-process simulator's formulas."""
    T = len(joint_actions)
    uncertainty = np.asarray(model.g(beliefs), dtype=float)
    expected = (np.einsum("ts,st->t", beliefs[:T], model.R[:, joint_actions]) if T
                else np.zeros(0))
    w = model.discount ** np.arange(T)
    total = float(np.dot(w, expected))
    if objective.per_step:
        total -= model.alpha * float(np.dot(w, uncertainty[:T]))
    if objective.terminal:
        total -= model.alpha * model.discount**T * float(uncertainty[T])
    return total, expected, uncertainty


@dataclass
class LoggedHistory:
    """The per-step history of a run as its mission log has it (:func:`history_from_log`):
    b_t, actions, observations and rules of every closed step (the first record of a step
    counts), every policy record's solve and latency figures, the marginalised periods."""

    beliefs: list[np.ndarray] = field(default_factory=list)
    actions: list[tuple[int, ...]] = field(default_factory=list)
    observations: list[tuple[int | None, ...]] = field(default_factory=list)
    rules: list[tuple[str, ...]] = field(default_factory=list)
    plans: list[dict[str, Any]] = field(default_factory=list)
    marginalised: list[tuple[int, tuple[int, ...]]] = field(default_factory=list)


def history_from_log(log: str | Path | MissionLog | MemoryLog) -> LoggedHistory:
    """Read the per-step history back from a mission log (streamed: only the step, period and
    policy records are parsed, one at a time). The ground station's summary is computed from
    it; ``rhodec-gcs replay`` recomputes the same values from the packets instead."""
    h = LoggedHistory()
    seen: set[int] = set()
    for r in iter_records(log, ("step", "period", "policy")):
        kind = r["kind"]
        if kind == "step":
            t = int(r["step"])
            if t in seen:
                continue
            seen.add(t)
            h.beliefs.append(np.asarray(r["belief"], dtype=float))
            h.actions.append(tuple(int(a) for a in r["actions"]))
            h.observations.append(tuple(None if z is None else int(z)
                                        for z in r["observations"]))
            h.rules.append(tuple(str(x) for x in r["rules"]))
        elif kind == "policy":
            h.plans.append({k: r.get(k) for k in (
                "epoch", "start_step", "value", "upper_bound", "solve_seconds",
                "latency_seconds", "latency_excl_solve_seconds", "reason", "missing")})
        elif r["missing"]:
            h.marginalised.append((int(r["period"]), tuple(int(m) for m in r["missing"])))
    return h


def summarise(model: RhoDecPOMDP, s: RuntimeSettings, beliefs: list[np.ndarray],
              actions: list[tuple[int, ...]], observations: list[tuple[int | None, ...]],
              plans: list[dict[str, Any]], marginalised: list[tuple[int, tuple[int, ...]]],
              rejected: dict[str, int], late: int, rules: list[tuple[str, ...]]
              ) -> dict[str, Any]:
    B = np.asarray(beliefs)
    joint = np.array([model.joint_action(a) for a in actions], dtype=int)
    total, expected, _ = episode_total(model, B, joint, model.objective)
    ent = np.asarray(_BITS(B), dtype=float)
    names = model.action_names or ()
    radar = [sum(1 for a in actions if names and names[i][a[i]] == "radar")
             for i in range(model.n_agents)]
    both = sum(1 for a in actions if names and all(names[i][a[i]] == "radar"
                                                    for i in range(model.n_agents)))
    solves = [p["solve_seconds"] for p in plans]
    lat = [p["latency_seconds"] for p in plans[1:] if "latency_seconds" in p]
    lat_ex = [p["latency_excl_solve_seconds"] for p in plans[1:]
              if "latency_excl_solve_seconds" in p]
    return {
        "mission": s.name, "steps": len(actions), "c": s.c, "seed": s.seed,
        "objective": model.objective.value,
        "total_reward": total,
        "expected_reward": float(expected.sum()),
        "mean_entropy_bits": float(ent[:-1].mean()) if len(ent) > 1 else float("nan"),
        "final_entropy_bits": float(ent[-1]),
        "radar_uses": radar, "interference_steps": both,
        "joint_actions": joint.tolist(),
        "actions": [list(a) for a in actions],
        "observations": [list(z) for z in observations],
        "policy_steps": sum(1 for r in rules if all(x == "policy" for x in r)),
        "fallback_steps": sum(1 for r in rules if any(x in ("fallback", "missed", "silent")
                                                       for x in r)),
        "solves": len(plans),
        "solve_ms_median": 1000 * percentile(solves, 50),
        "solve_ms_p95": 1000 * percentile(solves, 95),
        "solve_ms_max": 1000 * max(solves) if solves else float("nan"),
        "latency_ms_median": 1000 * percentile(lat, 50),
        "latency_ms_p95": 1000 * percentile(lat, 95),
        "latency_excl_solve_ms_median": 1000 * percentile(lat_ex, 50),
        "latency_excl_solve_ms_p95": 1000 * percentile(lat_ex, 95),
        "marginalised_periods": [[k, list(m)] for k, m in marginalised],
        "rejected": {k: v for k, v in rejected.items() if v},
        "late_packets": late,
    }


def format_summary(summary: dict[str, Any], title: str = "distributed run") -> str:
    s = summary
    lines = [
        f"{title}: mission {s['mission']}, {s['steps']} steps, c = {s['c']}, seed {s['seed']}",
        f"  total reward ({s['objective']}): {s['total_reward']:.6f}",
        f"  expected state reward: {s['expected_reward']:.4f}; mean entropy "
        f"{s['mean_entropy_bits']:.4f} bits, final {s['final_entropy_bits']:.4f} bits",
        f"  radar uses per MAV: {s['radar_uses']}; both radars (interference): "
        f"{s['interference_steps']} steps",
        f"  steps on policy: {s['policy_steps']}, with fallback/missed/silent: "
        f"{s['fallback_steps']}",
        f"  solves: {s['solves']} (median {s['solve_ms_median']:.2f} ms, p95 "
        f"{s.get('solve_ms_p95', float('nan')):.2f} ms, max {s['solve_ms_max']:.2f} ms)",
        f"  history-in -> policy-out: median {s['latency_ms_median']:.2f} ms, p95 "
        f"{s['latency_ms_p95']:.2f} ms (excluding the solve: median "
        f"{s['latency_excl_solve_ms_median']:.2f} ms, p95 {s['latency_excl_solve_ms_p95']:.2f} ms)",
        f"  periods marginalised over a missing history: "
        f"{', '.join(_marg(k, m) for k, m in s['marginalised_periods']) or 'none'}",
        f"  rejected packets: {s['rejected'] or 'none'}; late packets: {s['late_packets']}",
        *s.get("model", {}).get("lines", []),
    ]
    return "\n".join(lines)


def _marg(k: int, missing: list[int]) -> str:
    return f"{k} (MAV{'/MAV'.join(map(str, missing))})"


def print_summary(summary: dict[str, Any], out: TextIO = sys.stdout) -> None:
    print(format_summary(summary), file=out, flush=True)

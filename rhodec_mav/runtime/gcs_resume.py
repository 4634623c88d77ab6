"""A restarted ground station's state, rebuilt from its mission log
(:meth:`.ground_station.GroundStation.resume`; docs/field.md, "Crashes are survived")."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rhodec_mav.mission import MissionError
from rhodec_mav.runtime import messages as msg
from rhodec_mav.runtime.epoch_planning import policy_packets
from rhodec_mav.runtime.gcs_state import OpenPeriod, OpenStep
from rhodec_mav.runtime.mission_key import new_instance


def resume_station(gs: Any, records: list[dict[str, Any]]) -> None:  # noqa: ANN401
    """Rebuild the ground station ``gs`` (a ``GroundStation``, not imported: no import cycle)
    from ``records`` and serve again (see ``GroundStation.resume``); the
    same mission instance, one incarnation more, deadlines held for the restart's grace
    (:class:`.gcs_state.Presence`)."""
    from rhodec_mav.policy import JointPolicy

    head = records[0]
    mine_by_key = {"mission": gs.settings.name, "c": gs.settings.c,
                   "steps": gs.settings.steps, "seed": gs.settings.seed}
    for key, mine in mine_by_key.items():
        if head.get(key) != mine:
            raise MissionError(f"the existing mission log is for {key} = {head.get(key)!r}, "
                               f"this run has {mine!r}; use a new --log path")
    if any(r["kind"] == "summary" for r in records):
        raise MissionError("the existing mission log is of a finished mission; use a new "
                           "--log path")
    # the same mission instance, one incarnation more (mission_key.py)
    gs.instance = str(head.get("instance") or (new_instance() if gs.auth else ""))
    gs.incarnation = 2 + sum(1 for r in records if r["kind"] == "restart")
    started = next((r for r in records if r["kind"] == "policy" and r["epoch"] == 0), None)
    if started is not None:  # the mission's start on this process's clock
        gs.plausible.started_at = gs.clock() - max(0.0, time.time() - float(started["t"]))
    gs.presence.resumed = True
    # accepted packets of periods and steps that may still be open, pruned as the log's
    # period and step records close them (the state stays bounded on a long log)
    packets: list[tuple[int, msg.HistoryPacket | msg.StatusPacket]] = []
    kept = 256
    for r in records:
        kind = r["kind"]
        if kind == "packet":
            if r["accepted"]:
                try:
                    pkt = msg.decode(r["packet"].encode(), gs.limits, key=r["key"])
                except msg.PacketError:
                    continue
                if isinstance(pkt, msg.HistoryPacket | msg.StatusPacket):
                    packets.append((int(r["seq"]), pkt))
                    gs.replays.fresh(pkt.agent, pkt.incarnation, pkt.seq)
                if len(packets) > 2 * kept:
                    packets = [x for x in packets if gs._maybe_open(x[1])]
                    kept = max(256, len(packets))
            else:
                gs.rejects.counts[r["reason"]] = gs.rejects.counts.get(r["reason"], 0) + 1
        elif kind == "late":
            gs.late += 1
        elif kind == "policy":
            e = int(r["epoch"])
            pol = JointPolicy.from_dict(r["policy"], "mission log policy")
            if e >= gs.next_period:  # older epochs' periods are closed: not needed
                gs.plan_policies[e] = pol
            gs.continuation.policies[e] = pol
            gs.epoch = max(gs.epoch, e)
            gs.totals.solves += 1
            with gs._lock:
                gs._policy_packets.update(gs._signed(policy_packets(
                    gs.settings, gs.provider, e, int(r["start_step"]), pol,
                    float(r["value"] or 0.0), gs._next_seq)))
        elif kind == "period":
            k = int(r["period"])
            gs.provider.restore(k + 1, r.get("model_state"))
            gs.plan_beliefs[k + 1] = np.asarray(r.get("plan_belief", r["belief"]),
                                                  dtype=float)
            gs.next_period = max(gs.next_period, k + 1)
            gs._prune_planning()
            if r["missing"]:
                gs.totals.marginalised_periods += 1
        elif kind == "step":
            t = int(r["step"])
            if t != gs.next_step:
                continue
            acts = [int(a) for a in r["actions"]]
            obs = [None if z is None else int(z) for z in r["observations"]]
            gs._record_step(t, acts, obs, r["rules"])
            gs.next_step = t + 1
    now, wall = gs.deadline_clock.now(), gs.clock()
    # the packets of what is still open, as if they had just arrived (no new log records)
    for seq, pkt in packets:
        if not gs._maybe_open(pkt):
            continue
        if isinstance(pkt, msg.HistoryPacket):
            prev = gs._hist_index.get((pkt.agent, pkt.period))
            if prev is None or (pkt.complete and not prev[0].complete):
                gs._hist_index[(pkt.agent, pkt.period)] = (pkt, seq)
            if pkt.period >= gs.next_period:
                per = gs.periods.setdefault(pkt.period, OpenPeriod())
                if pkt.agent not in per.histories:
                    per.histories[pkt.agent] = (pkt, seq)
                    per.first_seen, per.last_arrival = now, wall
        elif (isinstance(pkt, msg.StatusPacket)
              and gs.next_step <= pkt.step < gs.settings.steps):
            st = gs.steps.setdefault(pkt.step, OpenStep())
            st.statuses.setdefault(pkt.agent, (pkt, seq))
            st.first_seen = now
            with gs._lock:
                v = gs.agents[pkt.agent]
                v.last_step = max(v.last_step, pkt.step)
                v.epoch = max(v.epoch, pkt.epoch)
    gs.resumed = {"epoch": gs.epoch, "next_period": gs.next_period,
                  "next_step": gs.next_step, "records": len(records),
                  "incarnation": gs.incarnation}
    gs.presence.since = now
    pl = gs.plausible
    if pl.started_at is not None and pl.step_period > 0:
        # a wall clock stepped back since the start must not make the steps already logged
        # implausible: the bound admits at least those
        pl.started_at = min(pl.started_at, wall - gs.next_step * pl.step_period / 1.25)
    gs._prune_planning()
    gs._declare()
    gs.log.write("restart", **gs.resumed)
    if gs.epoch < 0:  # killed before epoch 0 went out: start as new
        gs._epoch0 = gs._plan(0, gs.plan_beliefs[0], reason="start", ready_at=wall)
        return
    with gs._lock:
        gs._started = True
    if gs.epoch < gs.next_period:
        # killed between the period record and its policy record: nobody has that epoch
        k = gs.next_period
        gs._publish_epoch(gs._plan(k, gs.plan_beliefs[k], reason="resume", ready_at=wall))
        return
    # the current epoch again, for agents that missed it while this process was down
    for agent, payload in sorted(gs._policy_packets.items()):
        gs.transport.put(gs.keys.policy(agent), payload)

"""Every zenoh key expression and every packet of the running system (design.md §5).

Key expressions (``<m>`` the mission name, ``<i>`` the 1-based agent id = MAVLink system id):

==========================================  =======================================================
``rhodec/<m>/agent/<i>/history``            agent i → ground station, one :class:`HistoryPacket`
                                            per communication period (every c steps)
``rhodec/<m>/agent/<i>/status``             agent i → anyone, one :class:`StatusPacket` per step
``rhodec/<m>/agent/<i>/policy``             ground station → agent i, :class:`PolicyPacket`; the
                                            ground station's queryable on the same key answers
                                            an agent that restarts with its current policy
``rhodec/<m>/alive/<i>``                    liveliness token of agent i
``rhodec/<m>/gcs/status``                   queryable: :class:`GcsStatusPacket` (``rhodec-gcs
                                            status``)
``rhodec/<m>/alive/gcs``                    liveliness token of the ground station
==========================================  =======================================================

Optional, versioned fields (the sector-tracking mission; absent in every other mission, so
packets without them stay valid): a history's ``detections`` = ``{"version": 1, "reports":
[null | {"yaw_deg": ψ, "point": null | [x, y]}, …]}`` (one report per entry, a report only
where the entry is known, a point only where the entry has an observation) and a policy's
``gimbal`` = ``{"version": 1, "yaw_deg": [ψ_0, …, ψ_{n−1}]}`` (the gimbal yaw of each action
index of this epoch). Another version is rejected with reason ``version``.

Packets are UTF-8 JSON objects with ``schema = "rhodec-mav/runtime"``, ``schema_version``,
``kind``, ``mission``, ``agent`` (1-based; 0 for the ground station), ``seq`` (per sender, counts
up from 0) and the kind's own fields. :func:`decode` is strict: a wrong type, a missing or
unknown field, an out-of-range value, another mission, an agent id outside 1..n or a key that
does not match the packet's agent raises :class:`PacketError` with a ``reason`` (one of
:data:`REJECT_REASONS`) that receivers count; it never raises anything else.

Authentication (:mod:`.mission_key`, docs/field.md): a packet of the running system also
carries ``instance`` (the mission instance id), ``incarnation`` (the sender's) and ``mac``
(HMAC-SHA256 with the mission key); :func:`decode` with ``auth`` requires and checks them
(reasons ``unauthenticated``, ``wrong_instance``). The ground station adds its own checks
after decoding: ``implausible_step`` (a step, period or epoch the station's clock and the step
period rule out) and ``replayed`` (a sequence number the sender already used).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rhodec_mav.runtime.keys import Keys  # noqa: F401  (re-exported: msg.Keys)
from rhodec_mav.runtime.mission_key import PacketAuth
from rhodec_mav.runtime.rejects import (  # noqa: F401  (re-exported: msg.PacketError, …)
    REJECT_REASONS,
    PacketError,
    RejectCounter,
)

SCHEMA = "rhodec-mav/runtime"
SCHEMA_VERSION = 1
#: Largest packet accepted (bytes); larger payloads are rejected before parsing.
MAX_PACKET_BYTES = 4 * 1024 * 1024

GCS_AGENT_ID = 0

KINDS = ("history", "status", "policy", "gcs_status")


# ---- packets ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class HistoryEntry:
    """What agent i did at one step: the action the world counted and the observation it got.

    ``observation`` is ``None`` when the step was missed (the world resolved it without this
    agent, counting it as camera — design.md §5). An entry of ``None`` in a history (the whole
    entry) means the agent does not know what happened at that step (it was down).
    """

    step: int
    action: int
    observation: int | None
    rule: str = "policy"  # policy | fallback | replay | missed

    def to_json(self) -> dict[str, Any]:
        return {"step": self.step, "action": self.action, "observation": self.observation,
                "rule": self.rule}


RULES = ("policy", "fallback", "replay", "missed")

#: Version of the optional ``detections`` field of a history packet and of the optional
#: ``gimbal`` field of a policy packet (the sector-tracking mission, docs/sector_tracking.md).
#: Absent fields keep a packet valid for every mission; a present one must have this version.
SENSOR_FIELD_VERSION = 1
#: Largest |coordinate| (m) or |yaw| (deg) accepted in those fields.
MAX_SENSOR_VALUE = 1e6


@dataclass(frozen=True)
class SensorReport:
    """What agent i's sensor reported at one step (sector mission): the gimbal yaw it was
    pointed at (degrees, MAVLink convention: clockwise from North, as ACKed by the vehicle)
    and the detection position (x, y) in metres in the mission frame, or ``None`` when it
    detected nothing."""

    yaw_deg: float
    point: tuple[float, float] | None = None

    def to_json(self) -> dict[str, Any]:
        return {"yaw_deg": self.yaw_deg,
                "point": None if self.point is None else list(self.point)}


@dataclass(frozen=True)
class HistoryPacket:
    """Agent ``agent``'s local history of period ``period``: steps ``start_step`` …
    ``end_step − 1`` (``end_step − start_step`` = c). ``entries[j]`` is the step
    ``start_step + j`` (or ``None`` if the agent does not know it); ``epoch`` is the epoch of
    the policy the agent was following at the period's start (−1: none)."""

    mission: str
    agent: int
    seq: int
    period: int
    start_step: int
    end_step: int
    epoch: int
    entries: tuple[HistoryEntry | None, ...]
    sent_at: float = 0.0
    detections: tuple[SensorReport | None, ...] | None = None
    instance: str = ""
    incarnation: int = 0
    kind: str = field(default="history", init=False)

    @property
    def complete(self) -> bool:
        return all(e is not None for e in self.entries)

    def to_json(self) -> dict[str, Any]:
        out = _envelope(self) | {
            "period": self.period, "start_step": self.start_step, "end_step": self.end_step,
            "epoch": self.epoch, "sent_at": self.sent_at,
            "entries": [None if e is None else e.to_json() for e in self.entries],
        }
        if self.detections is not None:  # optional (sector mission); absent = old packets
            out["detections"] = {
                "version": SENSOR_FIELD_VERSION,
                "reports": [None if r is None else r.to_json() for r in self.detections]}
        return out


@dataclass(frozen=True)
class StatusPacket:
    """One step of agent ``agent``: ``action`` at ``step``, the ``observation`` it received
    (``None``: missed), the ``rule`` that chose the action and the policy ``epoch``."""

    mission: str
    agent: int
    seq: int
    step: int
    epoch: int
    action: int
    observation: int | None
    rule: str
    sent_at: float = 0.0
    instance: str = ""
    incarnation: int = 0
    kind: str = field(default="status", init=False)

    def to_json(self) -> dict[str, Any]:
        return _envelope(self) | {
            "step": self.step, "epoch": self.epoch, "action": self.action,
            "observation": self.observation, "rule": self.rule, "sent_at": self.sent_at,
        }


@dataclass(frozen=True)
class PolicyPacket:
    """Agent ``agent``'s local policy of epoch ``epoch``, starting at step ``start_step``:
    ``rules[t][h]`` is the action at step ``start_step + t`` after own observation history
    index h (h_{t+1} = h_t·|Z_i| + z, policy.py). ``value`` is the joint policy's planned
    value; ``issued_at`` the ground station's wall clock."""

    mission: str
    agent: int
    seq: int
    epoch: int
    start_step: int
    n_observations: int
    rules: tuple[tuple[int, ...], ...]
    value: float = 0.0
    issued_at: float = 0.0
    gimbal_yaw_deg: tuple[float, ...] | None = None
    instance: str = ""
    incarnation: int = 0
    #: the ground station's mission log cannot be written (optional field ``log``)
    log_degraded: bool = False
    kind: str = field(default="policy", init=False)

    @property
    def horizon(self) -> int:
        return len(self.rules)

    def to_json(self) -> dict[str, Any]:
        out = _envelope(self) | {
            "epoch": self.epoch, "start_step": self.start_step,
            "n_observations": self.n_observations, "rules": [list(r) for r in self.rules],
            "value": self.value, "issued_at": self.issued_at,
        }
        if self.gimbal_yaw_deg is not None:  # optional (sector mission): yaw of each action
            out["gimbal"] = {"version": SENSOR_FIELD_VERSION,
                             "yaw_deg": list(self.gimbal_yaw_deg)}
        if self.log_degraded:
            out["log"] = {"version": LOG_FIELD_VERSION, "degraded": True}
        return out


@dataclass(frozen=True)
class GcsStatusPacket:
    """The ground station's view (answer to the ``gcs/status`` query): per agent id, a dict
    with ``alive``, ``epoch``, ``last_step``, ``last_history_period``, ``age`` (s since the
    last packet); plus the current epoch, the last step seen and the reject counters."""

    mission: str
    seq: int
    epoch: int
    last_step: int
    agents: dict[str, dict[str, Any]]
    rejected: dict[str, int]
    agent: int = GCS_AGENT_ID
    instance: str = ""
    incarnation: int = 0
    #: optional ``log`` field: ``{"degraded": bool, "pending": records not yet written}``
    log: dict[str, Any] | None = None
    #: optional ``stalls`` field: the station's own stalls that its deadlines skipped
    #: (:class:`.stall_clock.StallClock`), ``{"count": n, "skipped_s": s, "longest_s": s}``
    stalls: dict[str, Any] | None = None
    kind: str = field(default="gcs_status", init=False)

    def to_json(self) -> dict[str, Any]:
        out = _envelope(self) | {
            "epoch": self.epoch, "last_step": self.last_step, "agents": self.agents,
            "rejected": self.rejected,
        }
        if self.log is not None:
            out["log"] = {"version": LOG_FIELD_VERSION, "degraded": bool(self.log["degraded"]),
                          "pending": int(self.log["pending"])}
        if self.stalls is not None:
            out["stalls"] = {"version": SENSOR_FIELD_VERSION, "count": int(self.stalls["count"]),
                             "skipped_s": round(float(self.stalls["skipped_s"]), 3),
                             "longest_s": round(float(self.stalls["longest_s"]), 3)}
        return out


Packet = HistoryPacket | StatusPacket | PolicyPacket | GcsStatusPacket


def _envelope(p: Packet) -> dict[str, Any]:
    out = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "kind": p.kind,
           "mission": p.mission, "agent": p.agent, "seq": p.seq}
    if p.instance:  # authenticated packets (mission_key.py); absent in unsigned ones
        out |= {"instance": p.instance, "incarnation": p.incarnation}
    return out


def encode(packet: Packet, auth: PacketAuth | None = None) -> bytes:
    """The wire form of a packet (compact UTF-8 JSON); with ``auth`` it carries the mission
    instance id, the sender's incarnation and the HMAC (:mod:`.mission_key`)."""
    d = packet.to_json()
    if auth is not None:
        d |= {"instance": auth.instance or "", "incarnation": auth.incarnation}
        d = json.loads(json.dumps(d, allow_nan=False))  # the values as the receiver parses them
        d["mac"] = auth.mac(d)
    return json.dumps(d, separators=(",", ":"), allow_nan=False).encode()


# ---- strict decoding -------------------------------------------------------------------------


def _bad(msg: str) -> PacketError:
    return PacketError("malformed", msg)


def _int(d: Mapping[str, Any], key: str, lo: int | None = None, hi: int | None = None) -> int:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise _bad(f"field {key!r} must be an integer, got {v!r:.40}")
    if lo is not None and v < lo:
        raise _bad(f"field {key!r} = {v} is below {lo}")
    if hi is not None and v > hi:
        raise _bad(f"field {key!r} = {v} is above {hi}")
    return v


def _opt_int(d: Mapping[str, Any], key: str, lo: int, hi: int) -> int | None:
    if d.get(key, 0) is None:
        if key not in d:
            raise _bad(f"field {key!r} is missing")
        return None
    return _int(d, key, lo, hi)


def _float(d: Mapping[str, Any], key: str) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _bad(f"field {key!r} must be a finite number, got {v!r:.40}")
    return float(v)


def _str(d: Mapping[str, Any], key: str, allowed: Sequence[str] | None = None) -> str:
    v = d.get(key)
    if not isinstance(v, str):
        raise _bad(f"field {key!r} must be a string, got {v!r:.40}")
    if allowed is not None and v not in allowed:
        raise _bad(f"field {key!r} = {v!r:.40} is not one of {', '.join(allowed)}")
    return v


def _fields(d: Mapping[str, Any], allowed: set[str], optional: frozenset[str] = frozenset()
            ) -> None:
    extra = set(d) - allowed - optional
    if extra:
        raise _bad(f"unknown field(s) {', '.join(sorted(map(str, extra)))[:80]}")
    missing = allowed - set(d)
    if missing:
        raise _bad(f"missing field(s) {', '.join(sorted(missing))}")


_ENVELOPE = {"schema", "schema_version", "kind", "mission", "agent", "seq"}
_FIELDS = {
    "history": _ENVELOPE | {"period", "start_step", "end_step", "epoch", "sent_at", "entries"},
    "status": _ENVELOPE | {"step", "epoch", "action", "observation", "rule", "sent_at"},
    "policy": _ENVELOPE | {"epoch", "start_step", "n_observations", "rules", "value",
                           "issued_at"},
    "gcs_status": _ENVELOPE | {"epoch", "last_step", "agents", "rejected"},
}
#: Fields a packet may carry or leave out (module docstring): the authentication fields
#: (required by a receiver that checks them, :func:`decode` ``auth``) and the sensor fields.
_AUTH_FIELDS = frozenset({"instance", "incarnation", "mac"})
_OPTIONAL = {"history": frozenset({"detections"}) | _AUTH_FIELDS,
             "policy": frozenset({"gimbal", "log"}) | _AUTH_FIELDS,
             "status": _AUTH_FIELDS, "gcs_status": frozenset({"log", "stalls"}) | _AUTH_FIELDS}
#: Version of the optional ``log`` field (policy and gcs_status packets, issue #13): the
#: ground station's mission log state, ``{"version": 1, "degraded": bool[, "pending": n]}``.
LOG_FIELD_VERSION = 1

#: Bounds that keep a decoded packet usable (steps, epochs, policy sizes).
MAX_STEP = 10**9
MAX_RULE_ENTRIES = 1 << 20


@dataclass(frozen=True)
class Limits:
    """What the receiver knows about the mission, for range checks.

    ``n_agents``: agent ids 1..n are known; ``n_actions[i]`` / ``n_observations[i]`` bound
    agent i+1's actions and observations; ``period`` is c (a history spans exactly c steps)."""

    mission: str
    n_agents: int
    n_actions: tuple[int, ...] = ()
    n_observations: tuple[int, ...] = ()
    period: int | None = None


def decode(payload: bytes | bytearray | memoryview | str, limits: Limits,
           expect: str | None = None, key: str | None = None,
           auth: PacketAuth | None = None) -> Packet:
    """Strictly decode one packet for the mission in ``limits``.

    ``expect``: the kind required (None: any); ``key``: the zenoh key it arrived on — its agent
    id must equal the packet's; ``auth``: check the authentication (:mod:`.mission_key`) — a
    packet without it is ``unauthenticated``, one of another instance than ``auth.instance``
    (when set) ``wrong_instance``, one whose MAC does not verify ``unauthenticated``.
    Raises :class:`PacketError` and nothing else.
    """
    try:
        return _decode(payload, limits, expect, key, auth)
    except PacketError:
        raise
    except Exception as exc:  # noqa: BLE001 - a decoder must never crash its process
        raise PacketError("malformed", f"undecodable packet ({type(exc).__name__})") from None


def _decode(payload: bytes | bytearray | memoryview | str, limits: Limits,
            expect: str | None, key: str | None, auth: PacketAuth | None) -> Packet:
    raw = payload.encode() if isinstance(payload, str) else bytes(payload)
    if len(raw) > MAX_PACKET_BYTES:
        raise _bad(f"packet of {len(raw)} bytes exceeds {MAX_PACKET_BYTES}")
    try:
        d = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise _bad(f"not UTF-8 JSON ({type(exc).__name__})") from None
    if not isinstance(d, dict):
        raise _bad("packet is not a JSON object")
    if d.get("schema") != SCHEMA:
        raise _bad(f"field 'schema' must be {SCHEMA!r}")
    if d.get("schema_version") != SCHEMA_VERSION:
        raise PacketError("version", f"schema_version {d.get('schema_version')!r:.20} is not "
                          f"{SCHEMA_VERSION}")
    kind = _str(d, "kind", KINDS)
    if expect is not None and kind != expect:
        raise _bad(f"expected a {expect} packet, got {kind}")
    _fields(d, _FIELDS[kind], _OPTIONAL.get(kind, frozenset()))
    mission = _str(d, "mission")
    if mission != limits.mission:
        raise PacketError("wrong_mission", f"packet for mission {mission!r:.60}, this is "
                          f"{limits.mission!r}")
    agent = _int(d, "agent")
    seq = _int(d, "seq", 0)
    if kind == "gcs_status":
        if agent != GCS_AGENT_ID:
            raise PacketError("unknown_agent", f"gcs_status from agent {agent}")
        agents = d["agents"]
        rejected = d["rejected"]
        if not isinstance(agents, dict) or not all(isinstance(v, dict) for v in agents.values()):
            raise _bad("field 'agents' must map agent ids to objects")
        if not isinstance(rejected, dict) or not all(
                isinstance(v, int) and not isinstance(v, bool) for v in rejected.values()):
            raise _bad("field 'rejected' must map reasons to counts")
        instance, incarnation = _authenticate(d, auth)
        log = _log_field(d["log"], {"version", "degraded", "pending"}) if "log" in d else None
        stalls = _stalls_field(d["stalls"]) if "stalls" in d else None
        return GcsStatusPacket(mission, seq, _int(d, "epoch", -1), _int(d, "last_step", -1),
                               dict(agents), dict(rejected), instance=instance,
                               incarnation=incarnation, log=log, stalls=stalls)
    if not 1 <= agent <= limits.n_agents:
        raise PacketError("unknown_agent", f"agent id {agent} is not one of 1..{limits.n_agents}")
    if key is not None:
        try:
            key_agent = Keys(limits.mission).agent_of(key, kind)
        except PacketError:
            raise
        if key_agent != agent:
            raise PacketError("key_mismatch", f"packet of agent {agent} on the key of agent "
                              f"{key_agent}")
    # (after the cheap structural checks, so their reasons stay what they were)
    instance, incarnation = _authenticate(d, auth)
    tag = {"instance": instance, "incarnation": incarnation}
    n_act = limits.n_actions[agent - 1] if limits.n_actions else 1 << 30
    n_obs = limits.n_observations[agent - 1] if limits.n_observations else 1 << 30
    if kind == "status":
        return StatusPacket(
            mission, agent, seq, _int(d, "step", 0, MAX_STEP), _int(d, "epoch", -1, MAX_STEP),
            _int(d, "action", 0, n_act - 1), _opt_int(d, "observation", 0, n_obs - 1),
            _str(d, "rule", RULES), _float(d, "sent_at"), **tag)
    if kind == "history":
        start = _int(d, "start_step", 0, MAX_STEP)
        end = _int(d, "end_step", start + 1, MAX_STEP)
        period = _int(d, "period", 0, MAX_STEP)
        if limits.period is not None:
            c = limits.period
            if end - start != c or start != period * c:
                raise _bad(f"history of period {period} must span steps {period * c}.."
                           f"{period * c + c - 1}, got {start}..{end - 1}")
        entries_raw = d["entries"]
        if not isinstance(entries_raw, list) or len(entries_raw) != end - start:
            raise _bad(f"field 'entries' must be a list of {end - start} entries")
        entries: list[HistoryEntry | None] = []
        for j, e in enumerate(entries_raw):
            if e is None:
                entries.append(None)
                continue
            if not isinstance(e, dict):
                raise _bad(f"entries[{j}] must be an object or null")
            _fields(e, {"step", "action", "observation", "rule"})
            step = _int(e, "step")
            if step != start + j:
                raise _bad(f"entries[{j}].step is {step}, expected {start + j}")
            entries.append(HistoryEntry(step, _int(e, "action", 0, n_act - 1),
                                        _opt_int(e, "observation", 0, n_obs - 1),
                                        _str(e, "rule", RULES)))
        detections = _detections(d["detections"], entries) if "detections" in d else None
        return HistoryPacket(mission, agent, seq, period, start, end,
                             _int(d, "epoch", -1, MAX_STEP), tuple(entries), _float(d, "sent_at"),
                             detections, **tag)
    # policy
    n_o = _int(d, "n_observations", 1, n_obs if limits.n_observations else None)
    if limits.n_observations and n_o != n_obs:
        raise _bad(f"policy for {n_o} observations, agent {agent} has {n_obs}")
    rules_raw = d["rules"]
    if not isinstance(rules_raw, list) or not rules_raw:
        raise _bad("field 'rules' must be a non-empty list of decision rules")
    rules: list[tuple[int, ...]] = []
    total = 0
    for t, r in enumerate(rules_raw):
        total += n_o**t
        if total > MAX_RULE_ENTRIES:
            raise _bad("policy too large")
        if not isinstance(r, list) or len(r) != n_o**t:
            raise _bad(f"rules[{t}] must list {n_o}^{t} = {n_o**t} actions")
        for a in r:
            if isinstance(a, bool) or not isinstance(a, int) or not 0 <= a < n_act:
                raise _bad(f"rules[{t}] holds {a!r:.20}, not an action 0..{n_act - 1}")
        rules.append(tuple(r))
    gimbal = _gimbal(d["gimbal"], n_act if limits.n_actions else None) if "gimbal" in d else None
    log = _log_field(d["log"], {"version", "degraded"}) if "log" in d else None
    return PolicyPacket(mission, agent, seq, _int(d, "epoch", 0, MAX_STEP),
                        _int(d, "start_step", 0, MAX_STEP), n_o, tuple(rules),
                        _float(d, "value"), _float(d, "issued_at"), gimbal,
                        log_degraded=bool(log and log["degraded"]), **tag)


def _authenticate(d: Mapping[str, Any], auth: PacketAuth | None) -> tuple[str, int]:
    """(instance, incarnation) of a packet; with ``auth`` they and the MAC are checked."""
    present = _AUTH_FIELDS & set(d)
    if auth is None and not present:
        return "", 0
    if present != _AUTH_FIELDS:
        if auth is not None:
            raise PacketError("unauthenticated", "packet without the mission's authentication")
        raise _bad(f"authentication fields {', '.join(sorted(_AUTH_FIELDS))} come together")
    instance = _str(d, "instance")
    incarnation = _int(d, "incarnation", 0, 1 << 62)
    if len(instance) > 64 or not isinstance(d["mac"], str) or len(d["mac"]) != 64:
        raise _bad("malformed authentication fields")
    if auth is not None:
        if auth.instance is not None and instance != auth.instance:
            raise PacketError("wrong_instance", f"packet of mission instance {instance!r:.20}, "
                              f"this is {auth.instance!r}")
        if not auth.verifies(d):
            raise PacketError("unauthenticated", "packet MAC does not verify with the mission "
                              "key")
    return instance, incarnation


def _log_field(v: object, fields: set[str]) -> dict[str, Any]:
    """The optional ``log`` field (LOG_FIELD_VERSION): ``degraded`` a bool, ``pending`` ≥ 0."""
    if not isinstance(v, dict):
        raise _bad("field 'log' must be an object")
    if v.get("version") != LOG_FIELD_VERSION or type(v.get("version")) is not int:
        raise PacketError("version", f"log.version {v.get('version')!r:.20} is not "
                          f"{LOG_FIELD_VERSION}")
    _fields(v, fields)
    if not isinstance(v["degraded"], bool):
        raise _bad("field 'log.degraded' must be true or false")
    out: dict[str, Any] = {"degraded": v["degraded"]}
    if "pending" in fields:
        out["pending"] = _int(v, "pending", 0)
    return out


def _stalls_field(v: object) -> dict[str, Any]:
    """The optional ``stalls`` field of a gcs_status packet: ``count`` ≥ 0 and two finite
    durations ≥ 0, in seconds."""
    d = _versioned(v, "stalls", {"version", "count", "skipped_s", "longest_s"})
    out: dict[str, Any] = {"count": _int(d, "count", 0)}
    for key in ("skipped_s", "longest_s"):
        out[key] = _float(d, key)
        if out[key] < 0:
            raise _bad(f"field 'stalls.{key}' must be ≥ 0, got {out[key]!r:.20}")
    return out


def _versioned(v: object, name: str, fields: set[str]) -> Mapping[str, Any]:
    """An optional field's object: exactly ``fields``, ``version`` = SENSOR_FIELD_VERSION."""
    if not isinstance(v, dict):
        raise _bad(f"field {name!r} must be an object")
    ver = v.get("version", SENSOR_FIELD_VERSION)
    if type(ver) is not int or ver != SENSOR_FIELD_VERSION:
        raise PacketError("version", f"{name}.version {v['version']!r:.20} is not "
                          f"{SENSOR_FIELD_VERSION}")
    _fields(v, fields)
    return v


def _sensor_value(d: Mapping[str, Any], key: str, where: str) -> float:
    x = _float(d, key)
    if abs(x) > MAX_SENSOR_VALUE:
        raise _bad(f"{where}.{key} = {x:.6g} is out of range")
    return x


def _detections(v: object, entries: Sequence[HistoryEntry | None]
                ) -> tuple[SensorReport | None, ...]:
    """The optional ``detections`` field of a history (module docstring)."""
    d = _versioned(v, "detections", {"version", "reports"})
    reports = d["reports"]
    if not isinstance(reports, list) or len(reports) != len(entries):
        raise _bad(f"field 'detections.reports' must be a list of {len(entries)} reports")
    out: list[SensorReport | None] = []
    for j, (r, e) in enumerate(zip(reports, entries, strict=True)):
        where = f"detections.reports[{j}]"
        if r is None:
            out.append(None)
            continue
        if not isinstance(r, dict):
            raise _bad(f"{where} must be an object or null")
        if e is None:
            raise _bad(f"{where}: a report for a step the agent does not know")
        _fields(r, {"yaw_deg", "point"})
        yaw = _sensor_value(r, "yaw_deg", where)
        p = r["point"]
        point: tuple[float, float] | None = None
        if p is not None:
            if e.observation is None:
                raise _bad(f"{where}: a detection point for a step without an observation")
            if not isinstance(p, list) or len(p) != 2:
                raise _bad(f"{where}.point must be [x, y] or null")
            xy = {"x": p[0], "y": p[1]}
            point = (_sensor_value(xy, "x", where), _sensor_value(xy, "y", where))
        out.append(SensorReport(yaw, point))
    return tuple(out)


def _gimbal(v: object, n_actions: int | None) -> tuple[float, ...]:
    """The optional ``gimbal`` field of a policy: one yaw (deg) per action index."""
    d = _versioned(v, "gimbal", {"version", "yaw_deg"})
    yaws = d["yaw_deg"]
    n = n_actions if n_actions is not None else (len(yaws) if isinstance(yaws, list) else -1)
    if not isinstance(yaws, list) or len(yaws) != n or not 1 <= n <= 1024:
        raise _bad(f"field 'gimbal.yaw_deg' must list one yaw per action ({n_actions})")
    out = []
    for j, y in enumerate(yaws):
        if isinstance(y, bool) or not isinstance(y, int | float) or not math.isfinite(y) \
                or abs(y) > 360.0:
            raise _bad(f"gimbal.yaw_deg[{j}] = {y!r:.20} is not an angle in [-360, 360]")
        out.append(float(y))
    return tuple(out)


def _reject_constant(name: str) -> None:
    raise _bad(f"non-finite number {name}")

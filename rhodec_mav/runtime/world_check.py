"""Does the vehicles' world simulate this mission's model? The world-hash exchange.

A ground station planning one model against a SITL world that simulates another would run
silently wrong. So the three processes exchange a *world hash*:

1. **SITL → agent (MAVLink).** ``rhodec-sitl`` publishes the hash of the world it simulates as
   four read-only autopilot parameters ``RDEC_MHASH0`` … ``RDEC_MHASH3`` (:data:`HASH_PARAMS`),
   24 bits each (96 bits = the first :data:`HASH_HEX` hex digits of the SHA-256). Each is a
   whole number 0 … 2²⁴ − 1 in a ``MAV_PARAM_TYPE_REAL32``, which a float32 holds exactly and
   which reads the same under the C-cast and the byte-wise parameter encodings (every mock
   parameter is REAL32 for that reason, :mod:`sitl_mock.params`).
2. **Agent.** At start, after the vehicle's heartbeat, the agent reads them with
   ``PARAM_REQUEST_READ`` (``read_params`` of the pymavlink backend, bounded: a few attempts
   of a fraction of a second; the MAVSDK backend's through its Param plugin). A vehicle that
   does not answer (a real autopilot has no such parameter) is *no hash*: the check is
   skipped with a logged warning and the agent flies as before. The agent answers the queryable
   ``rhodec/<m>/agent/<i>/world`` (:func:`world_key`) with a :class:`WorldReport` — its
   vehicle's hash (or null) and its own mission's — before it declares its liveliness token.
   If the vehicle's hash differs from its own mission's, it does not declare the token: it
   keeps answering until the ground station has asked (or ``startup_timeout`` passes) and
   exits with one line naming both hashes (exit 2).
3. **Ground station.** Until it publishes epoch 0 it queries each agent's world key not yet
   answered every :attr:`WorldCheck.interval` s; a report whose vehicle hash differs from the
   hash of its own mission refuses the start: :class:`WorldMismatch` (one line naming both
   hashes, ``rhodec-gcs run`` exits 2). An agent that reports no hash, or is alive and never
   answers, is logged as a warning (check skipped for it).

What the hash covers (:func:`world_hash`): what the simulated world draws from — the agents'
action and observation counts, the transition model T, the observation model O and the
initial belief b0 (float64 little-endian bytes), plus, for a mission whose world is more than
the discrete model (sector tracking: the target and gimbal-sensor parameters), the mission's
domain parameters. The rewards, α, the objective, the horizon, c and the runtime settings are
the planner's and are not part of it: a mission that changes only them runs against the same
world. The seed is not part of it either (``rhodec-sitl --seed`` picks a draw of the same
world).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rhodec_mav.mission import Mission, MissionError
from rhodec_mav.model import RhoDecPOMDP, tensor_bytes

log = logging.getLogger(__name__)

#: The autopilot parameters that carry the world hash, most significant word first.
HASH_PARAMS = ("RDEC_MHASH0", "RDEC_MHASH1", "RDEC_MHASH2", "RDEC_MHASH3")
#: Bits per parameter (a float32 holds every integer below 2**24 exactly).
WORD_BITS = 24
#: Hex digits of the world hash (len(HASH_PARAMS) * WORD_BITS / 4).
HASH_HEX = len(HASH_PARAMS) * WORD_BITS // 4


class WorldMismatch(MissionError):
    """The vehicles' world simulates another model than the mission (one line, exit 2)."""


def world_hash(model: RhoDecPOMDP, extra: Mapping[str, Any] | None = None) -> str:
    """The world hash of ``model`` (module docstring): the first :data:`HASH_HEX` hex digits of

        SHA-256("rhodec-world/1" ‖ json([n_actions, n_observations]) ‖ shape·bytes of T, O, b0
                ‖ json(extra, sorted keys))

    Parameters
    ----------
    model: the world's discrete model.
    extra: what else the world simulates (the sector mission's domain parameters); None for a
        world that is its model.
    """
    h = hashlib.sha256(b"rhodec-world/1")
    h.update(json.dumps([list(model.n_actions), list(model.n_observations)]).encode())
    for key in ("T", "O", "b0"):  # a sparse T / factored O streamed per joint action
        for chunk in tensor_bytes(model, key):
            h.update(chunk)
    if extra is not None:
        h.update(json.dumps(extra, sort_keys=True, default=str).encode())
    return h.hexdigest()[:HASH_HEX]


def mission_world_hash(mission: Mission) -> str:
    """The world hash of ``mission``: :func:`world_hash` of its model, with its domain
    parameters for the sector-tracking mission (whose world is the continuous target and
    gimbal sensors)."""
    extra = None
    if mission.domain_kind == "sector_tracking":
        extra = {"kind": mission.domain_kind, "params": dict(mission.domain_params)}
    return world_hash(mission.model, extra)


def hash_words(h: str) -> tuple[int, ...]:
    """The :data:`HASH_PARAMS` values of hash ``h`` (24-bit integers, most significant
    first)."""
    step = WORD_BITS // 4
    return tuple(int(h[i * step:(i + 1) * step], 16) for i in range(len(HASH_PARAMS)))


def hash_from_words(values: Sequence[float]) -> str | None:
    """The hash the :data:`HASH_PARAMS` values ``values`` carry; None unless there are four
    whole numbers in 0 … 2²⁴ − 1."""
    if len(values) != len(HASH_PARAMS):
        return None
    out = []
    for v in values:
        if not math.isfinite(v) or v != int(v) or not 0 <= v < 2 ** WORD_BITS:
            return None
        out.append(f"{int(v):0{WORD_BITS // 4}x}")
    return "".join(out)


def world_key(root: str, agent: int | str) -> str:
    """``rhodec/<m>/agent/<i>/world`` (``root`` = ``Keys.root``; ``agent`` "*" for all)."""
    return f"{root}/agent/{agent}/world"


@dataclass(frozen=True)
class WorldReport:
    """An agent's answer on its world key: its vehicle's world hash (None: the vehicle offers
    none) and its own mission's."""

    agent: int
    vehicle_hash: str | None
    mission_hash: str

    def encode(self) -> bytes:
        return json.dumps({"kind": "world", "agent": self.agent,
                           "vehicle_hash": self.vehicle_hash,
                           "mission_hash": self.mission_hash}).encode()

    @staticmethod
    def decode(payload: bytes, n_agents: int) -> WorldReport | None:
        """The report in ``payload``; None if it is not a well-formed report of agent 1..n."""
        try:
            d = json.loads(bytes(payload).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            return None
        if not isinstance(d, dict) or d.get("kind") != "world":
            return None
        agent, vh, mh = d.get("agent"), d.get("vehicle_hash"), d.get("mission_hash")
        ok = (isinstance(agent, int) and not isinstance(agent, bool) and 1 <= agent <= n_agents
              and (vh is None or _is_hash(vh)) and _is_hash(mh))
        return WorldReport(agent, vh, mh) if ok else None


def _is_hash(x: object) -> bool:
    return isinstance(x, str) and len(x) == HASH_HEX and all(c in "0123456789abcdef" for c in x)


def mismatch_message(mission: str, who: str, vehicle_hash: str, mission_hash: str) -> str:
    """The one line that refuses a start (names both hashes)."""
    return (f"mission {mission}: {who} simulates world model {vehicle_hash}, this mission's "
            f"model is {mission_hash}; refusing to start (run rhodec-sitl --mission with this "
            f"mission file)")


def read_vehicle_hash(payload: object, timeout: float = 0.5, attempts: int = 3,
                      who: str = "the vehicle") -> str | None:
    """The world hash ``payload``'s vehicle offers (its :data:`HASH_PARAMS`), or None with a
    logged warning when it offers none (no ``read_params`` in the backend, no answer, or
    values that are not a hash)."""
    read = getattr(payload, "read_params", None)
    if read is None:
        log.warning("%s: this payload backend cannot read parameters; world-model check "
                    "skipped", who)
        return None
    try:
        values = read(HASH_PARAMS, timeout=timeout, attempts=attempts)
    except Exception as exc:  # noqa: BLE001 - a vehicle's answer never stops the agent here
        log.warning("%s: reading %s failed (%s); world-model check skipped", who,
                    HASH_PARAMS[0], exc)
        return None
    got = hash_from_words([values[n] for n in HASH_PARAMS if n in values])
    if got is None:
        log.warning("%s offers no world-model hash (parameters %s..%s not answered: a real "
                    "vehicle?); world-model check skipped", who, HASH_PARAMS[0], HASH_PARAMS[-1])
    return got


class WorldCheck:
    """The ground station's side (module docstring, 3): call :meth:`poll` until the start and
    :meth:`finish` just before publishing epoch 0.

    Parameters
    ----------
    transport: the ground station's transport (``query``).
    root: the mission's key root; mission: its name (for the messages).
    n_agents: agents 1..n; expected: the mission's world hash.
    interval: seconds between queries; query_timeout: how long one query waits.
    """

    def __init__(self, transport: Any, root: str, mission: str, n_agents: int,  # noqa: ANN401
                 expected: str, *, interval: float = 0.5, query_timeout: float = 0.3,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.transport = transport
        self.root = root
        self.mission = mission
        self.n = n_agents
        self.expected = expected
        self.interval = interval
        self.query_timeout = query_timeout
        self.clock = clock
        self.reports: dict[int, WorldReport] = {}
        self._next = 0.0

    def _query(self) -> None:
        replies: list[tuple[str, bytes]] = []
        for a in range(1, self.n + 1):  # one key each: replies carry concrete keys
            if a in self.reports:
                continue
            try:
                replies += self.transport.query(world_key(self.root, a),
                                                timeout=self.query_timeout)
            except Exception as exc:  # noqa: BLE001 - a failed query is retried next poll
                log.debug("world query of agent %d failed: %s", a, exc)
        for _key, payload in replies:
            rep = WorldReport.decode(payload, self.n)
            if rep is None or rep.agent in self.reports:
                continue
            self.reports[rep.agent] = rep
            if rep.vehicle_hash is not None and rep.vehicle_hash != self.expected:
                raise WorldMismatch(mismatch_message(
                    self.mission, f"agent {rep.agent}'s vehicle", rep.vehicle_hash,
                    self.expected))
            if rep.vehicle_hash is None:
                log.warning("agent %d's vehicle offers no world-model hash; world-model check "
                            "skipped for it", rep.agent, extra={"agent": rep.agent})
            else:
                log.debug("agent %d's vehicle simulates this mission's world model %s",
                         rep.agent, rep.vehicle_hash, extra={"agent": rep.agent})

    def poll(self, now: float | None = None) -> None:
        """Query the agents' reports when :attr:`interval` has passed; raises
        :class:`WorldMismatch` on a vehicle that simulates another world."""
        now = self.clock() if now is None else now
        if len(self.reports) < self.n and now >= self._next:
            self._next = now + self.interval
            self._query()

    def finish(self) -> None:
        """One last query for the agents not heard from; log a warning for each still
        missing (its check is skipped). Raises :class:`WorldMismatch` like :meth:`poll`."""
        if len(self.reports) < self.n:
            self._query()
        for a in range(1, self.n + 1):
            if a not in self.reports:
                log.warning("agent %d did not report its vehicle's world-model hash; "
                            "world-model check skipped for it", a, extra={"agent": a})

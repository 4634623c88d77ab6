"""The mock autopilot's parameters and the server side of the MAVLink parameter protocol.

Parameter protocol (https://mavlink.io/en/services/parameter.html), as served by the autopilot
(component 1; requests to component 0 are answered by it too, the camera has no parameters):

* ``PARAM_REQUEST_LIST`` → one ``PARAM_VALUE`` per parameter, ``param_index`` 0 … N − 1,
  ``param_count`` N, in a fixed order (the table below).
* ``PARAM_REQUEST_READ`` → the ``PARAM_VALUE`` of ``param_index`` (≥ 0) or, with
  ``param_index`` = −1, of ``param_id``; an unknown name or index gets no reply (the spec's
  behaviour; the client times out).
* ``PARAM_SET`` → the new value is applied and broadcast in a ``PARAM_VALUE``. A value that is
  refused — read-only parameter, out of range, not finite — leaves the parameter unchanged and
  the *current* value is broadcast (the spec: "whether successful or not, the recipient should
  broadcast the current value"), followed by a ``STATUSTEXT`` (severity WARNING) naming why.

Every parameter is ``MAV_PARAM_TYPE_REAL32``. Why: a REAL32 value is the same under both
encodings a ground station may assume (C cast, as ArduPilot and MAVProxy do, and byte-wise, as
PX4 and MAVSDK for a non-ArduPilot autopilot do), so every client reads the same numbers; the
integer-valued settings (fault kinds, flags) are whole numbers in a float.

The table (writable settings change the vehicle's behaviour at once):

=============== ===== ================================================================
name            rw    meaning
=============== ===== ================================================================
MAV_SYS_ID      ro    MAVLink system id of the vehicle (MAV index + 1)
RDEC_N_MAVS     ro    MAVs in the shared world
RDEC_STEP       ro    the world's current step (changes as the mission runs)
RDEC_CAM_COMP   ro    component id of the camera (100)
RDEC_RADAR_RLY  ro    relay instance that powers the radar (0)
RDEC_SIGNING    ro    1: MAVLink 2 signing required (unsigned traffic is dropped)
RDEC_HOVER_AGL  ro    hover height above home, m
RDEC_CAM_FAULT  rw    camera payload fault: 0 none, 1 deny, 2 silent, 3 in_progress
RDEC_RAD_FAULT  rw    radar payload fault (relay 0 and MAV_CMD_USER_1), same codes
RDEC_INPROG_S   rw    seconds from IN_PROGRESS to the final ACK (fault 3), 0 … 10
RDEC_SILENT_AT  rw    world step from which the vehicle is silent; −1 never
RDEC_LOSS       rw    datagram loss probability, both directions, 0 … 0.99
RDEC_DELAY      rw    delay added to every outgoing datagram, s, 0 … 10
RDEC_JITTER     rw    extra uniform delay [0, RDEC_JITTER) s, 0 … 10
RDEC_DUP        rw    probability an outgoing datagram is sent twice, 0 … 0.99
RDEC_GPS_FAIL   rw    1: GPS failed (GPS_RAW_INT fix 0, SYS_STATUS GPS unhealthy)
RDEC_BATT_PCT   rw    battery remaining, %, 0 … 100 (SYS_STATUS, BATTERY_STATUS)
RDEC_MHASH0..3  ro    the world-model hash, 24 bits each, most significant first (whole
                      numbers 0 … 2²⁴ − 1; rhodec_mav/runtime/world_check.py); present
                      when the mission gives the world a hash (rhodec-sitl always does)
=============== ===== ================================================================

The writable entries are the fault-injection and sensor settings of ``rhodec-sitl`` (its
``--loss`` … ``--radar-fault`` flags set their initial values); like those flags they are for
tests. The world's model (locations, sensor model, seed) is not a parameter: it is fixed for
the mission, and changing it under a running ground station would make its plans wrong; only
its hash is published (read-only), so that the agents and the ground station can refuse a
world that simulates another model.
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from rhodec_mav.runtime.protocol import AUTOPILOT_COMPONENT  # noqa: E402
from sitl_mock.faults import LinkFaults, PayloadFault  # noqa: E402

#: MAV_PARAM_TYPE_REAL32.
PARAM_TYPE_REAL32 = 9

#: Longest parameter name (PARAM_VALUE.param_id is char[16], NUL-terminated when shorter).
PARAM_ID_LEN = 16


def float32(x: float) -> float:
    """``x`` rounded to IEEE 754 single precision (the wire type of every value)."""
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


class ParamRefused(ValueError):
    """A PARAM_SET that leaves the parameter unchanged (the message says why)."""


@dataclass
class Param:
    """One parameter.

    ``get`` reads the live value; ``set`` (absent: read-only) applies a new one (it may raise
    ``ValueError`` to refuse); ``lo`` / ``hi`` the accepted range; ``integer``: only whole
    numbers; ``doc`` one line.
    """

    name: str
    get: Callable[[], float]
    doc: str
    set: Callable[[float], None] | None = None
    lo: float = -math.inf
    hi: float = math.inf
    integer: bool = False

    @property
    def readonly(self) -> bool:
        return self.set is None


class ParamTable:
    """An ordered set of :class:`Param` (index = position, as PARAM_VALUE numbers them)."""

    def __init__(self) -> None:
        self._params: list[Param] = []
        self._index: dict[str, int] = {}

    def add(self, param: Param) -> None:
        """Append ``param`` (names are unique and at most 16 characters)."""
        if len(param.name) > PARAM_ID_LEN or not param.name:
            raise ValueError(f"parameter name {param.name!r} must have 1..16 characters")
        if param.name in self._index:
            raise ValueError(f"parameter {param.name} is defined twice")
        self._index[param.name] = len(self._params)
        self._params.append(param)

    def __len__(self) -> int:
        return len(self._params)

    def __iter__(self) -> Iterator[Param]:
        return iter(self._params)

    def names(self) -> list[str]:
        return [p.name for p in self._params]

    def find(self, name: str | None = None, index: int = -1) -> tuple[int, Param] | None:
        """(index, param) by ``index`` ≥ 0, else by ``name``; None if there is none."""
        if index >= 0:
            return (index, self._params[index]) if index < len(self._params) else None
        if name is None:
            return None
        i = self._index.get(name)
        return None if i is None else (i, self._params[i])

    def value(self, name: str) -> float:
        found = self.find(name)
        if found is None:
            raise KeyError(name)
        return float32(found[1].get())

    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value`` (float32-rounded); returns the value now in force.

        Raises :class:`KeyError` for an unknown name and :class:`ParamRefused` (the parameter
        is unchanged) for a read-only one, a value out of range, not finite or not whole where
        a whole number is needed.
        """
        found = self.find(name)
        if found is None:
            raise KeyError(name)
        p = found[1]
        v = float32(value)
        if p.set is None:
            raise ParamRefused(f"{name} is read-only")
        if not math.isfinite(v):
            raise ParamRefused(f"{name}: {v} is not a finite number")
        if not p.lo <= v <= p.hi:
            raise ParamRefused(f"{name}: {v:g} is outside {p.lo:g}..{p.hi:g}")
        if p.integer and v != int(v):
            raise ParamRefused(f"{name}: {v:g} is not a whole number")
        try:
            p.set(v)
        except ValueError as exc:
            raise ParamRefused(f"{name}: {exc}") from exc
        return float32(p.get())


def param_id(raw: object) -> str:
    """The parameter name of a PARAM_* message field (bytes or str, NUL-padded)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]



#: Payload fault kinds by parameter code (RDEC_CAM_FAULT / RDEC_RAD_FAULT).
FAULT_CODES = ("none", "deny", "silent", "in_progress")


class ParamHost(Protocol):
    """What :func:`vehicle_params` reads and sets on a mock vehicle."""

    system_id: int
    world: Any
    signed: bool
    hover_agl: float
    faults: Any
    in_progress_delay: float
    gps_fail: bool
    battery_pct: float

    def set_link_faults(self, link: Any) -> None: ...
    def set_payload_fault(self, payload: str, kind: Any) -> None: ...
    def set_silent_at(self, step: int | None) -> None: ...


def vehicle_params(v: ParamHost) -> ParamTable:
    """The parameter table of mock vehicle ``v`` (module docstring); the setters call the
    vehicle's own ``set_*`` methods or set its sensor attributes."""
    t = ParamTable()

    def ro(name: str, get: Callable[[], float], doc: str) -> None:
        t.add(Param(name, get, doc))

    def link(pname: str, field: str, hi: float, doc: str) -> None:
        def set_(x: float) -> None:
            v.set_link_faults(replace(v.faults.link, **{field: x}))

        t.add(Param(pname, lambda: float(getattr(v.faults.link, field)), doc, set_, 0.0, hi))

    def fault(pname: str, payload: str, doc: str) -> None:
        def get() -> float:
            return float(FAULT_CODES.index(str(getattr(v.faults, payload))))

        def set_(x: float) -> None:
            v.set_payload_fault(payload, PayloadFault(FAULT_CODES[int(x)]))

        t.add(Param(pname, get, doc, set_, 0, len(FAULT_CODES) - 1, integer=True))

    def set_attr(name: str, cast: Callable[[float], object]) -> Callable[[float], None]:
        return lambda x: setattr(v, name, cast(x))

    def get_silent() -> float:
        k = v.faults.silent_at_step
        return -1.0 if k is None else float(k)

    ro("MAV_SYS_ID", lambda: float(v.system_id), "MAVLink system id")
    ro("RDEC_N_MAVS", lambda: float(v.world.n_mavs), "MAVs in the world")
    ro("RDEC_STEP", lambda: float(v.world.step), "the world's current step")
    ro("RDEC_CAM_COMP", lambda: 100.0, "camera component id")
    ro("RDEC_RADAR_RLY", lambda: 0.0, "relay instance of the radar")
    ro("RDEC_SIGNING", lambda: float(v.signed), "1: MAVLink 2 signing required")
    ro("RDEC_HOVER_AGL", lambda: float(v.hover_agl), "hover height above home, m")
    fault("RDEC_CAM_FAULT", "camera", "camera fault 0 none 1 deny 2 silent 3 in_progress")
    fault("RDEC_RAD_FAULT", "radar", "radar fault 0 none 1 deny 2 silent 3 in_progress")
    t.add(Param("RDEC_INPROG_S", lambda: float(v.in_progress_delay),
                "IN_PROGRESS to final ACK, s", set_attr("in_progress_delay", float), 0.0, 10.0))
    t.add(Param("RDEC_SILENT_AT", get_silent, "silent from this step, -1 never",
                lambda x: v.set_silent_at(None if x < 0 else int(x)), -1, 2**24, integer=True))
    link("RDEC_LOSS", "loss", 0.99, "datagram loss probability")
    link("RDEC_DELAY", "delay", 10.0, "outgoing delay, s")
    link("RDEC_JITTER", "jitter", 10.0, "extra uniform delay, s")
    link("RDEC_DUP", "duplicate", 0.99, "duplication probability")
    t.add(Param("RDEC_GPS_FAIL", lambda: float(v.gps_fail), "1: GPS failed",
                set_attr("gps_fail", bool), 0, 1, integer=True))
    t.add(Param("RDEC_BATT_PCT", lambda: float(v.battery_pct), "battery remaining, %",
                set_attr("battery_pct", float), 0.0, 100.0))
    whash = getattr(v.world, "world_hash", None)
    if whash:
        from rhodec_mav.runtime.world_check import HASH_PARAMS, hash_words

        for pname, word in zip(HASH_PARAMS, hash_words(whash), strict=True):
            ro(pname, lambda w=word: float(w), "world-model hash, 24 bits")
    return t


class ParamProtocolMixin:
    """The parameter protocol of :class:`sitl_mock.vehicle.MockVehicle` (module docstring;
    mixed into it: uses its ``params`` table, ``_send``, ``_text``, ``faults`` and
    ``_shaper``), and the setters the table calls."""

    def _param_value(self, index: int) -> None:
        found = self.params.find(index=index)
        if found is None:
            return
        p = found[1]
        self._send(AUTOPILOT_COMPONENT, mavlink.MAVLink_param_value_message(
            p.name.encode(), float(p.get()), PARAM_TYPE_REAL32, len(self.params), index))

    def _param_message(self, msg: mavlink.MAVLink_message) -> None:
        mtype = msg.get_type()
        if mtype == "PARAM_REQUEST_LIST":
            for i in range(len(self.params)):
                self._param_value(i)
        elif mtype == "PARAM_REQUEST_READ":
            found = self.params.find(param_id(msg.param_id), int(msg.param_index))
            if found is not None:
                self._param_value(found[0])
        elif mtype == "PARAM_SET":
            name = param_id(msg.param_id)
            found = self.params.find(name)
            if found is None:
                return  # unknown: no PARAM_VALUE (the client times out), as the spec says
            try:
                self.params.set(name, float(msg.param_value))
            except ParamRefused as exc:
                self._text(mavlink.MAV_SEVERITY_WARNING, f"param refused: {exc}")
            self._param_value(found[0])

    def set_payload_fault(self, payload: str, kind: PayloadFault) -> None:
        """Change the fault of ``payload`` ("camera" or "radar") now (parameter
        RDEC_CAM_FAULT / RDEC_RAD_FAULT); announced with a STATUSTEXT."""
        if payload not in ("camera", "radar"):
            raise ValueError(f"no payload {payload!r}")
        before = getattr(self.faults, payload)
        self.faults = replace(self.faults, **{payload: PayloadFault(kind)})
        if before is not kind:
            self._text(mavlink.MAV_SEVERITY_WARNING if kind is not PayloadFault.NONE
                       else mavlink.MAV_SEVERITY_INFO, f"RDEC: {payload} payload fault {kind}")

    def set_link_faults(self, link: LinkFaults) -> None:
        """Replace the link faults (loss, delay, jitter, duplication) from now on."""
        self.faults = replace(self.faults, link=link)
        self._shaper.faults = link

    def set_silent_at(self, step: int | None) -> None:
        """Go silent from world step ``step`` on (None: never)."""
        self.faults = replace(self.faults, silent_at_step=step)

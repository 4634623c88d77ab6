"""Telemetry of the mock autopilot: the messages a ground station expects, their rates, and the
message-interval commands.

Streams (autopilot, component 1, unless noted) and their default intervals — in the range
ArduPilot's and PX4's defaults for a telemetry link; each can be changed per message with
``MAV_CMD_SET_MESSAGE_INTERVAL`` (param1 = message id, param2 = interval µs; 0 = back to the
default, −1 = off; intervals below 10 ms are raised to 10 ms: the mock streams at most 100 Hz)
and read with ``MAV_CMD_GET_MESSAGE_INTERVAL`` (→ ``MESSAGE_INTERVAL``, −1 = off):

==================== ========== ======================================================
message              default    content
==================== ========== ======================================================
HEARTBEAT            1 s        MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_GENERIC, armed, active;
                                the camera (component 100) sends its own with it
SYS_STATUS           1 s        sensors present / enabled / healthy (:data:`SENSORS`),
                                battery voltage and remaining
SYSTEM_TIME          1 s        Unix time (µs) and boot time (ms)
EXTENDED_SYS_STATE   1 s        landed state IN_AIR (the vehicle hovers on station)
RELAY_STATUS         1 s        relay 0 (radar power) present and on/off; also on change
GPS_RAW_INT          0.5 s      3-D fix, 12 satellites, HDOP 0.8 (no fix: RDEC_GPS_FAIL = 1)
GLOBAL_POSITION_INT  0.25 s     station of MAV i: home + (i − 1)·0.0005° east, 20 m AGL
ATTITUDE             0.1 s      level, heading north, no rotation
HOME_POSITION        2 s        the station's ground point (MSL altitude of home)
BATTERY_STATUS       1 s        one 3-cell LiPo, 4.2 V per cell, remaining RDEC_BATT_PCT
==================== ========== ======================================================

A peer the vehicle has not heard from before gets every stream at once.
``MAV_CMD_REQUEST_MESSAGE`` sends any of these once (plus AUTOPILOT_VERSION), the vehicle
answers ``TIMESYNC`` requests (tc1 = 0) with tc1 = its clock in ns and ts1 echoed, and sends
``STATUSTEXT`` for payload faults (module :mod:`sitl_mock.vehicle`).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from rhodec_mav.runtime.protocol import AUTOPILOT_COMPONENT  # noqa: E402
from sitl_mock.faults import PayloadFault  # noqa: E402

_log = logging.getLogger("sitl_mock.vehicle")

M = mavlink
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
#: Sensors the mock autopilot reports present and enabled in SYS_STATUS (all healthy; the GPS
#: unless RDEC_GPS_FAIL; PREARM_CHECK healthy = the pre-arm checks pass). The geofence bit is
#: not present and not enabled, but *healthy* (no breach) — the convention of ArduPilot, which
#: ground stations such as MAVProxy read: a cleared health bit there is announced as
#: "fence breach".
SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)

#: Default stream intervals (s) by message id; ``None`` = not streamed unless asked for.
DEFAULT_INTERVALS: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_RELAY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    M.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}

#: Shortest stream interval (s): SET_MESSAGE_INTERVAL asking for less gets this.
MIN_INTERVAL = 0.01

#: Battery: cells and full-cell voltage (mV) of the simulated 3S LiPo, hover current (cA).
CELLS, CELL_MV, HOVER_CURRENT_CA = 3, 4200, 1200


class Streams:
    """Per-message periodic sending: interval (s, or ``None`` = off) and next due time.

    ``defaults`` maps message id → default interval. :meth:`due` returns the ids due at
    ``now`` and schedules their next transmission ``interval`` later (catching up at most one
    interval, so a stalled loop does not burst).
    """

    def __init__(self, defaults: dict[int, float | None], now: float | None = None) -> None:
        t = time.monotonic() if now is None else now
        self.defaults = dict(defaults)
        self.interval: dict[int, float | None] = dict(defaults)
        self._next: dict[int, float] = {mid: t for mid in defaults}

    def set(self, message_id: int, interval: float | None, now: float | None = None) -> None:
        """Stream ``message_id`` every ``interval`` s from now on (None: stop)."""
        t = time.monotonic() if now is None else now
        if interval is not None:
            interval = max(MIN_INTERVAL, float(interval))
        self.interval[message_id] = interval
        self._next[message_id] = t + (interval or 0.0)

    def reset(self, message_id: int, now: float | None = None) -> None:
        """Back to the default interval (off if the message has none)."""
        self.set(message_id, self.defaults.get(message_id), now)
        if self.defaults.get(message_id) is None:
            self.interval.pop(message_id, None)

    def kick(self, now: float | None = None) -> None:
        """Make every stream due now (a new peer gets the whole picture at once)."""
        t = time.monotonic() if now is None else now
        for mid in self._next:
            self._next[mid] = t

    def due(self, now: float) -> list[int]:
        out = []
        for mid, iv in self.interval.items():
            if iv is None:
                continue
            nxt = self._next.get(mid, now)
            if nxt <= now:
                out.append(mid)
                nxt += iv
                self._next[mid] = nxt if nxt > now else now + iv
        return out

    def next_wake(self) -> float | None:
        times = [self._next[m] for m, iv in self.interval.items() if iv is not None]
        return min(times) if times else None


def interval_us(interval: float | None) -> int:
    """MESSAGE_INTERVAL.interval_us of a stream: −1 off, else µs."""
    return -1 if interval is None else int(round(interval * 1e6))


def interval_from_command(param2: float, default: float | None) -> float | None:
    """The stream interval (s, None = off) SET_MESSAGE_INTERVAL's param2 (µs) asks for.

    −1 → off; 0 → ``default``; > 0 → param2·1e-6 s. Raises ValueError for anything else.
    """
    if not math.isfinite(param2):
        raise ValueError("interval is not a number")
    if param2 == -1:
        return None
    if param2 == 0:
        return default
    if param2 < 0:
        raise ValueError(f"interval {param2:g} µs")
    return param2 * 1e-6


class Telemetry:
    """Builds the autopilot's telemetry messages for one vehicle.

    ``system_id``; ``position()`` → (lat 1e7°, lon 1e7°, alt MSL mm, relative alt mm);
    ``home()`` → (lat, lon, alt MSL mm) of the ground point; ``boot_ms()``; ``gps_ok()`` and
    ``battery_pct()`` read the vehicle's sensor settings.
    """

    def __init__(self, position: Callable[[], tuple[int, int, int, int]],
                 home: Callable[[], tuple[int, int, int]], boot_ms: Callable[[], int],
                 gps_ok: Callable[[], bool], battery_pct: Callable[[], float]) -> None:
        self.position = position
        self.home = home
        self.boot_ms = boot_ms
        self.gps_ok = gps_ok
        self.battery_pct = battery_pct

    def heartbeat(self) -> mavlink.MAVLink_message:
        # Generic autopilot: the standard base-mode flags only (no custom mode), so a ground
        # station shows the mode as it is and does not decode an autopilot's private modes.
        base = (M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                | M.MAV_MODE_FLAG_GUIDED_ENABLED)
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC, base,
                                           0, M.MAV_STATE_ACTIVE, 3)

    def sensors(self) -> tuple[int, int, int]:
        """(present, enabled, healthy) bit masks of SYS_STATUS."""
        health = SENSORS | M.MAV_SYS_STATUS_GEOFENCE
        if not self.gps_ok():
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        return SENSORS, SENSORS, health

    def sys_status(self) -> mavlink.MAVLink_message:
        present, enabled, health = self.sensors()
        pct = int(round(self.battery_pct()))
        return M.MAVLink_sys_status_message(present, enabled, health, 250, CELLS * CELL_MV,
                                            HOVER_CURRENT_CA, pct, 0, 0, 0, 0, 0, 0)

    def system_time(self) -> mavlink.MAVLink_message:
        return M.MAVLink_system_time_message(int(time.time() * 1e6), self.boot_ms())

    def extended_sys_state(self) -> mavlink.MAVLink_message:
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED,
                                                    M.MAV_LANDED_STATE_IN_AIR)

    def gps_raw_int(self) -> mavlink.MAVLink_message:
        lat, lon, alt, _ = self.position()
        if self.gps_ok():
            return M.MAVLink_gps_raw_int_message(
                self.boot_ms() * 1000, M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, 80, 120, 0, 0, 12,
                alt + 48_000, 500, 800, 100, 0, 0)
        return M.MAVLink_gps_raw_int_message(self.boot_ms() * 1000, M.GPS_FIX_TYPE_NO_FIX, 0, 0,
                                             0, 65535, 65535, 65535, 65535, 0)

    def global_position_int(self) -> mavlink.MAVLink_message:
        lat, lon, alt, rel = self.position()
        return M.MAVLink_global_position_int_message(self.boot_ms(), lat, lon, alt, rel, 0, 0,
                                                     0, 0)

    def attitude(self) -> mavlink.MAVLink_message:
        return M.MAVLink_attitude_message(self.boot_ms(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def home_position(self) -> mavlink.MAVLink_message:
        lat, lon, alt = self.home()
        return M.MAVLink_home_position_message(lat, lon, alt, 0.0, 0.0, 0.0,
                                               [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                               int(time.time() * 1e6))

    def battery_status(self) -> mavlink.MAVLink_message:
        cells = [CELL_MV] * CELLS + [65535] * (10 - CELLS)
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells,
            HOVER_CURRENT_CA, -1, -1, int(round(self.battery_pct())))

    def builders(self) -> dict[int, Callable[[], mavlink.MAVLink_message]]:
        """Message id → builder, for the autopilot's streams that need no other state."""
        return {
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
        }


def timesync_reply(msg: mavlink.MAVLink_message, now_ns: int) -> mavlink.MAVLink_message | None:
    """The reply to a TIMESYNC request (tc1 = 0): tc1 = our clock (ns), ts1 echoed; None for
    a reply (tc1 ≠ 0), which needs no answer."""
    if int(msg.tc1) != 0:
        return None
    return M.MAVLink_timesync_message(now_ns, int(msg.ts1))


def statustext(severity: int, text: str) -> mavlink.MAVLink_message:
    """STATUSTEXT of at most 50 characters (longer text is cut)."""
    return M.MAVLink_statustext_message(severity, text.encode()[:50])


class StreamsMixin:
    """Streams, REQUEST_MESSAGE targets, message intervals and STATUSTEXT of
    :class:`sitl_mock.vehicle.MockVehicle` (mixed into it: uses its ``streams``,
    ``_telemetry``, ``_send``, ``_ack``, ``faults`` and its ``_send_*`` methods)."""

    def _senders(self) -> dict[int, Callable[[], None]]:
        """Message id → send it now, for every message the autopilot streams or sends on
        REQUEST_MESSAGE (subclasses extend it)."""
        out: dict[int, Callable[[], None]] = {
            mid: (lambda b=build: self._send(AUTOPILOT_COMPONENT, b()))
            for mid, build in self._telemetry.builders().items()
        }
        out[mavlink.MAVLINK_MSG_ID_HEARTBEAT] = self._send_heartbeats
        out[mavlink.MAVLINK_MSG_ID_SYS_STATUS] = self._send_sys_status
        out[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] = self._send_position
        out[mavlink.MAVLINK_MSG_ID_RELAY_STATUS] = self._send_relay_status
        out[mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION] = self._send_autopilot_version
        return out

    def _stream(self, message_id: int) -> None:
        if self._sender_map is None:
            self._sender_map = self._senders()
        send = self._sender_map.get(message_id)
        if send is not None:
            send()

    def _text(self, severity: int, text: str, key: str | None = None,
              min_interval: float = 1.0) -> None:
        """STATUSTEXT from the autopilot; with ``key``, at most one per ``min_interval`` s."""
        if key is not None:
            now = time.monotonic()
            if now - self._last_text.get(key, -math.inf) < min_interval:
                return
            self._last_text[key] = now
        # the same text in the mock's log (MAV_SEVERITY ≤ 4 = warning or worse)
        _log.log(logging.WARNING if severity <= 4 else logging.INFO, "MAV %d: %s",
                 getattr(self, "system_id", 0), text)
        self._send(AUTOPILOT_COMPONENT, statustext(severity, text))

    def _fault_texts(self) -> None:
        """STATUSTEXT (WARNING) for each payload fault in force."""
        for name, kind in (("camera", self.faults.camera), ("radar", self.faults.radar)):
            if kind is not PayloadFault.NONE:
                self._text(mavlink.MAV_SEVERITY_WARNING, f"RDEC: {name} payload fault {kind}")

    def _message_interval(self, command: int, p: tuple[float, ...], src: tuple[int, int],
                          ack_command: int | None = None) -> int:
        """SET_MESSAGE_INTERVAL (p1 = message id, p2 = µs: −1 off, 0 default) and
        GET_MESSAGE_INTERVAL (p1 = message id) → ACK (of ``ack_command``, default
        ``command``) and MESSAGE_INTERVAL, for the messages of :meth:`_senders`. The interval
        applies to every peer (the spec scopes it to the link it came on; the mock has one
        socket)."""
        C = AUTOPILOT_COMPONENT
        ack = command if ack_command is None else ack_command
        mid = int(p[0]) if math.isfinite(p[0]) else -1
        if self._sender_map is None:
            self._sender_map = self._senders()
        if mid not in self._sender_map:
            self._ack(C, ack, UNSUPPORTED, src)
            return UNSUPPORTED
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            try:
                iv = interval_from_command(p[1], self.streams.defaults.get(mid))
            except ValueError:
                self._ack(C, ack, DENIED, src)
                return DENIED
            if p[1] == 0:
                self.streams.reset(mid)
            else:
                self.streams.set(mid, iv)
        self._ack(C, ack, ACCEPTED, src)
        self._send(C, mavlink.MAVLink_message_interval_message(
            mid, interval_us(self.streams.interval.get(mid))))
        return ACCEPTED

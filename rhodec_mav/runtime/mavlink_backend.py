"""Payload control over pymavlink (the default backend).

Link strings (:mod:`rhodec_mav.runtime.links`): ``udpin:0.0.0.0:14550`` (listen; the vehicle
sends to us), ``udpout:192.168.1.10:14555`` (we send first), ``tcp:127.0.0.1:5760``,
``tcpin:0.0.0.0:5760``, ``/dev/ttyUSB0:921600`` or ``/dev/ttyUSB0`` with ``baud`` (serial;
pyserial). The agent speaks as the vehicle's own system (``source_system`` = ``system_id``)
with component 191 (MAV_COMP_ID_ONBOARD_COMPUTER), as a companion computer does. One reader
thread owns the
receive side; it routes COMMAND_ACK, DEBUG_VECT detections, HEARTBEAT and RELAY_STATUS,
sends our own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) at ``gcs_heartbeat_interval`` and
supervises the vehicle's heartbeat (link lost after ``heartbeat_timeout`` s of silence,
regained on the next HEARTBEAT). With ``signing_key`` (32 bytes) every outgoing message is
signed and unsigned or wrongly signed incoming messages are dropped by the parser.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Sequence
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from rhodec_mav.runtime.links import DEFAULT_BAUD, parse_link  # noqa: E402
from rhodec_mav.runtime.payload import (  # noqa: E402
    CommandRejected,
    CommandTimeout,
    ConnectionTimeout,
    Detection,
    DetectionTimeout,
    PayloadController,
    PayloadError,
)
from rhodec_mav.runtime.protocol import (  # noqa: E402
    AUTOPILOT_COMPONENT,
    CAMERA,
    CAMERA_COMPONENT,
    DETECTION_NAME,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_IMAGE_START_CAPTURE,
    MAV_CMD_RADAR_MEASURE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MSG_ID_DEBUG_VECT,
    RADAR_RELAY,
)
from rhodec_mav.runtime.signing import load_key  # noqa: E402

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_COMP_ID_ONBOARD_COMPUTER = 191


class MavlinkPayload(PayloadController):
    """:class:`PayloadController` over a pymavlink connection to MAVLink system ``system_id``.

    ``connection``: a link string (:func:`~rhodec_mav.runtime.links.parse_link`; raises
    :class:`~rhodec_mav.runtime.links.LinkError` for a bad one, :class:`PayloadError` when it
    cannot be opened); ``baud``: serial baud rate when the string gives none (default 57600);
    ``source_system`` / ``source_component``: our own MAVLink ids (default: the vehicle's
    system id / 191 onboard computer); ``radar_component``: the component that switches the
    radar relay and measures (default 1, the autopilot's relay 0; another id when a companion
    process serves the radar, e.g. on PX4, which has no DO_SET_RELAY); ``signing_key`` (bytes) or
    ``signing_key_file``; ``detection_retry``: seconds to wait for a detection before it is
    requested again (``retry_to_deadline`` false); ``in_progress_timeout``: how long an
    IN_PROGRESS command may take to send its final ACK; ``retry_to_deadline`` (default True, the
    mission's ``runtime.retry_to_deadline``): a command given a deadline — every command of a
    step — is retransmitted every ``command_timeout`` until that deadline while the vehicle is
    heard from (any of its messages within ``heartbeat_timeout``; ``command_attempts`` bounds it
    otherwise, and for commands without a deadline), and the measurement command is
    retransmitted until its detection arrives (the vehicle answers a retransmission with the
    same ACK and, once the step has resolved, the detection again); False: the behaviour before,
    ``command_attempts`` transmissions and the detection re-requested with REQUEST_MESSAGE every
    ``detection_retry``. Remaining keywords: see :class:`PayloadController`.
    """

    def __init__(
        self,
        connection: str,
        system_id: int = 1,
        *,
        source_system: int | None = None,
        source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        radar_component: int = AUTOPILOT_COMPONENT,
        signing_key: bytes | None = None,
        signing_key_file: str | Path | None = None,
        baud: int | None = None,
        gcs_heartbeat_interval: float = 1.0,
        detection_retry: float = 0.1,
        in_progress_timeout: float = 2.0,
        start_step: int = 0,
        command_timeout: float = 0.05,
        command_attempts: int = 20,
        trigger_timeout: float = 5.0,
        heartbeat_timeout: float = 3.0,
        retry_to_deadline: bool = True,
    ) -> None:
        super().__init__(
            system_id, start_step=start_step, command_timeout=command_timeout,
            command_attempts=command_attempts, trigger_timeout=trigger_timeout,
            heartbeat_timeout=heartbeat_timeout,
        )
        if signing_key_file is not None:
            signing_key = load_key(signing_key_file)
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"a MAVLink 2 signing key has 32 bytes, got {len(signing_key)}")
        for name, ident in (("system id", system_id), ("source system", source_system),
                            ("source component", source_component),
                            ("radar component", radar_component)):
            if ident is not None and not 1 <= int(ident) <= 255:
                raise ValueError(f"MAVLink {name} {ident} is not in 1..255")
        self.link = parse_link(connection, baud)
        self.radar_component = int(radar_component)
        self.connection_string = connection
        self.detection_retry = detection_retry
        self.retry_to_deadline = bool(retry_to_deadline)
        self.in_progress_timeout = in_progress_timeout
        self.gcs_heartbeat_interval = gcs_heartbeat_interval
        self.source = (self.system_id if source_system is None else int(source_system),
                       int(source_component))
        try:
            self._conn = mavutil.mavlink_connection(
                self.link.pymavlink(), baud=self.link.baud or DEFAULT_BAUD,
                source_system=self.source[0], source_component=self.source[1],
                dialect="common", autoreconnect=True,
            )
        except OSError as exc:
            raise PayloadError(f"cannot open {self.link}: {exc}") from exc
        if signing_key is not None:
            self._conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None)
        self.signed = signing_key is not None
        self._send_lock = threading.Lock()
        self._acks: dict[tuple[int, int], list[tuple[int, int, float]]] = {}
        self._last_heartbeat: float | None = None
        self._last_heard: float | None = None  # any message of the vehicle's system
        self._reader_tick = self._reader_woke = self.clock()  # the reader's last pass, wake
        self.relay_status: tuple[int, int] | None = None
        self._params: dict[str, float] = {}  # PARAM_VALUEs of the autopilot (read_params)
        self._rejected = 0
        self._stop = threading.Event()
        self._reader = threading.Thread(
            target=self._read_loop, name=f"mavlink-payload-sys{system_id}", daemon=True
        )
        self._reader.start()

    # ---- lifecycle -------------------------------------------------------------------------
    def connect(self, timeout: float = 5.0) -> None:
        end = self.clock() + timeout
        with self._cond:
            while self._last_heartbeat is None:
                left = end - self.clock()
                if left <= 0:
                    raise ConnectionTimeout(
                        f"no HEARTBEAT from system {self.system_id} component "
                        f"{AUTOPILOT_COMPONENT} on {self.connection_string} within {timeout:g} s"
                    )
                self._cond.wait(min(left, 0.05))

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._reader.join(2.0)
        try:
            self._conn.close()
        except OSError:
            pass

    # ---- sending -------------------------------------------------------------------------------
    def _send_heartbeat(self) -> None:
        with self._send_lock:
            self._conn.mav.heartbeat_send(
                MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 4
            )

    def send_command_long(self, component: int, command: int, params: Sequence[float],
                          confirmation: int = 0) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        with self._send_lock:
            self._conn.mav.command_long_send(
                self.system_id, component, command, confirmation & 0xFF, *p[:7]
            )

    def command(self, component: int, command: int, params: Sequence[float],
                deadline: float | None = None) -> int:
        """Send COMMAND_LONG with retries until a final ACK; returns the number of attempts.

        Retransmits every ``command_timeout`` s with ``confirmation`` = 0, 1, 2, …, up to
        ``command_attempts`` transmissions (or ``deadline``); with ``retry_to_deadline`` and a
        ``deadline``, until the deadline while the vehicle is heard from (:meth:`_may_retry`).
        IN_PROGRESS stops the retransmission and waits up to ``in_progress_timeout`` for the
        final ACK.
        """
        start = self.clock()
        key = (component, command)
        self.stats.commands += 1
        attempts = 0
        with self._cond:
            self._acks[key] = []
        while attempts < self.command_attempts or self._may_retry(deadline):
            if deadline is not None and self.clock() >= deadline and attempts > 0:
                break
            self.send_command_long(component, command, params, attempts)
            attempts += 1
            self.stats.attempts += 1
            if attempts > 1:
                self.stats.retries += 1
            wait_end = self.clock() + self.command_timeout
            if deadline is not None:
                wait_end = min(wait_end, max(deadline, self.clock()))
            with self._cond:
                while True:
                    pending = self._acks.get(key, [])
                    if pending:
                        result, _progress, _t = pending.pop(0)
                        if result == MAV_RESULT_IN_PROGRESS:
                            wait_end = max(wait_end, self.clock() + self.in_progress_timeout)
                            continue
                        self._acks.pop(key, None)
                        self.stats.round_trips.append(self.clock() - start)
                        if result == MAV_RESULT_ACCEPTED:
                            return attempts
                        raise CommandRejected(command, self.system_id, component, result, attempts)
                    left = wait_end - self.clock()
                    if left <= 0:
                        break
                    self._cond.wait(left)
        with self._cond:
            self._acks.pop(key, None)
        raise CommandTimeout(command, self.system_id, component, attempts,
                             self.clock() - start)

    def _may_retry(self, deadline: float | None) -> bool:
        """Retransmit past ``command_attempts``: only to a deadline, and only while the vehicle
        is heard from — any message of its system within ``heartbeat_timeout`` (under heavy
        loss its telemetry still comes when a few HEARTBEATs in a row are lost)."""
        now = self.clock()
        return (self.retry_to_deadline and deadline is not None and now < deadline
                and self._last_heard is not None
                and self._silent_for(self._last_heard, now) < self.heartbeat_timeout)

    def _silent_for(self, last: float, now: float) -> float:
        """Seconds the vehicle has been silent since ``last`` (a time it was heard), as far as
        the reader can tell: none while the reader itself has not run for half the heartbeat
        timeout (this process stalled — CPU load, a paused VM: the vehicle's packets wait in
        the socket, unread), and counted from the reader's wake-up after such a stall, so a
        stall of our own is never taken for a silent vehicle. A vehicle silent past a stall
        is declared lost ``heartbeat_timeout`` after the reader runs again."""
        if now - self._reader_tick > self.heartbeat_timeout / 2:
            return 0.0
        return now - max(last, self._reader_woke)

    def measure_until(self, component: int, command: int, params: Sequence[float], step: int,
                      action: int, deadline: float) -> Detection:
        """The measurement command of ``step``, retransmitted (``confirmation`` 0, 1, 2, …) every
        ``command_timeout`` s until its detection — of ``step``, or of the later step the
        vehicle booked it for — arrives; the detection is the command's result, so a lost ACK
        or a lost detection costs one more transmission, not a separate request. A final ACK
        other than ACCEPTED raises :class:`CommandRejected`; IN_PROGRESS waits up to
        ``in_progress_timeout`` before the next transmission. Without a detection by
        ``deadline`` (or after ``command_attempts`` transmissions when the vehicle is not heard
        from):
        :class:`DetectionTimeout` if the command was ACKed, else :class:`CommandTimeout`."""
        start = self.clock()
        key = (component, command)
        self.stats.commands += 1
        self.stats.detection_requests += 1
        attempts, acked = 0, False
        with self._cond:
            self._acks[key] = []
        try:
            while attempts == 0 or (self.clock() < deadline and (
                    attempts < self.command_attempts or self._may_retry(deadline))):
                self.send_command_long(component, command, params, attempts)
                attempts += 1
                self.stats.attempts += 1
                self.stats.retries += attempts > 1
                wait_end = min(self.clock() + self.command_timeout, deadline)
                with self._cond:
                    while True:
                        det = self._take_detection(step)
                        if det is not None:
                            return det
                        for result, _progress, _t in self._acks.get(key, []):
                            if result == MAV_RESULT_IN_PROGRESS:
                                wait_end = max(wait_end, min(
                                    deadline, self.clock() + self.in_progress_timeout))
                            elif result != MAV_RESULT_ACCEPTED:
                                raise CommandRejected(command, self.system_id, component,
                                                      result, attempts)
                            elif not acked:
                                acked = True
                                self.stats.round_trips.append(self.clock() - start)
                        self._acks[key] = []
                        left = wait_end - self.clock()
                        if left <= 0:
                            break
                        self._cond.wait(left)
        finally:
            with self._cond:
                self._acks.pop(key, None)
        if acked:
            raise DetectionTimeout(self.system_id, step, action, attempts,
                                   self.clock() - start)
        raise CommandTimeout(command, self.system_id, component, attempts,
                             self.clock() - start)

    # ---- the payload operations -------------------------------------------------------------
    def set_radar(self, on: bool, deadline: float | None = None) -> None:
        self.command(self.radar_component, MAV_CMD_DO_SET_RELAY,
                     (RADAR_RELAY, 1.0 if on else 0.0), deadline)

    def measure(self, action: int, step: int, deadline: float) -> Detection:
        if action == CAMERA:
            comp, cmd = CAMERA_COMPONENT, MAV_CMD_IMAGE_START_CAPTURE
            params: tuple[float, ...] = (0.0, 0.0, 1.0, float(step + 1))
        else:
            comp, cmd = self.radar_component, MAV_CMD_RADAR_MEASURE
            params = (float(step + 1),)
        if self.retry_to_deadline:
            return self.measure_until(comp, cmd, params, step, action, deadline)
        return self._detect(
            step, action, deadline,
            send=lambda: self.command(comp, cmd, params, deadline),
            resend=lambda: self.command(
                comp, MAV_CMD_REQUEST_MESSAGE, (MSG_ID_DEBUG_VECT, float(step)), deadline),
        )

    def request_message(self, component: int, message_id: int, timeout: float = 2.0) -> object:
        """MAV_CMD_REQUEST_MESSAGE and wait for the message (returns the pymavlink message)."""
        name = mavutil.mavlink.mavlink_map[message_id].msgname  # type: ignore[attr-defined]
        with self._cond:
            self._wanted = (name, None)
        self.command(component, MAV_CMD_REQUEST_MESSAGE, (float(message_id),))
        end = self.clock() + timeout
        with self._cond:
            while self._wanted[1] is None:
                left = end - self.clock()
                if left <= 0:
                    raise PayloadError(f"{name} from system {self.system_id} component "
                                       f"{component} did not arrive within {timeout:g} s")
                self._cond.wait(left)
            return self._wanted[1]

    _wanted: tuple[str, object | None] = ("", None)

    def read_params(self, names: Sequence[str], timeout: float = 0.5, attempts: int = 3
                    ) -> dict[str, float]:
        """The autopilot's values of the parameters ``names`` (PARAM_REQUEST_READ by name,
        https://mavlink.io/en/services/parameter.html): each missing one is asked again up to
        ``attempts`` times, ``timeout`` s apart; names the vehicle never answers are absent
        from the result (the spec: an unknown name gets no reply). Bounded by
        ``attempts · timeout`` seconds."""
        want = [str(n) for n in names]
        for _ in range(max(1, attempts)):
            with self._cond:
                missing = [n for n in want if n not in self._params]
            if not missing:
                break
            with self._send_lock:
                for n in missing:
                    self._conn.mav.param_request_read_send(
                        self.system_id, AUTOPILOT_COMPONENT, n.encode(), -1)
            end = self.clock() + timeout
            with self._cond:
                while any(n not in self._params for n in missing):
                    left = end - self.clock()
                    if left <= 0:
                        break
                    self._cond.wait(left)
        with self._cond:
            return {n: self._params[n] for n in want if n in self._params}

    @property
    def rejected_messages(self) -> int:
        """Incoming messages dropped for a missing or bad signature (signing on)."""
        sig = self._conn.mav.signing
        return max(self._rejected, int(sig.reject_count) + int(sig.badsig_count))

    # ---- receiving -------------------------------------------------------------------------------
    def _read_loop(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = self.clock()
            if now - self._reader_tick > self.heartbeat_timeout / 2:
                self._reader_woke = now  # the reader was starved: _silent_for
            self._reader_tick = now
            if now >= next_hb:
                next_hb = now + self.gcs_heartbeat_interval
                try:
                    self._send_heartbeat()
                except OSError:
                    pass
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.02)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                time.sleep(0.02)
                continue
            if msg is not None:
                self._dispatch(msg)
            self._supervise()

    def _supervise(self) -> None:
        with self._cond:
            last = self._last_heartbeat
        if last is not None and self.link_up and \
                self._silent_for(last, self.clock()) > self.heartbeat_timeout:
            self._set_link(False)

    def _dispatch(self, msg: object) -> None:
        mtype = msg.get_type()  # type: ignore[attr-defined]
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "signature" in reason.lower():
                self._rejected += 1
            return
        if msg.get_srcSystem() != self.system_id:  # type: ignore[attr-defined]
            return
        self._last_heard = self.clock()
        comp = msg.get_srcComponent()  # type: ignore[attr-defined]
        if mtype == "HEARTBEAT":
            if comp == AUTOPILOT_COMPONENT:
                with self._cond:
                    self._last_heartbeat = self.clock()
                    self._cond.notify_all()
                self._set_link(True)
        elif mtype == "COMMAND_ACK":
            key = (comp, int(msg.command))  # type: ignore[attr-defined]
            with self._cond:
                if key in self._acks:
                    self._acks[key].append((int(msg.result), int(msg.progress), self.clock()))  # type: ignore[attr-defined]
                    self._cond.notify_all()
        elif mtype == "DEBUG_VECT":
            name = msg.name  # type: ignore[attr-defined]
            if isinstance(name, bytes):
                name = name.decode(errors="replace")
            if name.rstrip("\x00") != DETECTION_NAME:
                return
            x, y = float(msg.x), float(msg.y)  # type: ignore[attr-defined]
            if not (math.isfinite(x) and math.isfinite(y)):
                return
            det = Detection(self.system_id, comp, int(msg.time_usec), int(x), int(y))  # type: ignore[attr-defined]
            with self._cond:
                self._detections[det.step] = det
                self._cond.notify_all()
        elif mtype == "RELAY_STATUS":
            self.relay_status = (int(msg.on), int(msg.present))  # type: ignore[attr-defined]
        elif mtype == "PARAM_VALUE" and comp == AUTOPILOT_COMPONENT:
            pid = msg.param_id  # type: ignore[attr-defined]
            if isinstance(pid, bytes):
                pid = pid.decode(errors="replace")
            with self._cond:
                self._params[str(pid).split("\x00", 1)[0]] = float(msg.param_value)  # type: ignore[attr-defined]
                self._cond.notify_all()
        with self._cond:
            if self._wanted[0] == mtype and self._wanted[1] is None:
                self._wanted = (mtype, msg)
                self._cond.notify_all()

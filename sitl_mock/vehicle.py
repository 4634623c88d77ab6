"""One simulated MAV on loopback UDP: autopilot (component 1) + camera (component 100) + radar.

Each :class:`MockVehicle` is MAVLink 2 system ``mav + 1`` on one UDP socket bound to
127.0.0.1 (an ephemeral port by default). It talks to every peer it has heard from plus the
peers it was given (``peers``: addresses it sends to unasked, for clients that listen, e.g. a
``udpin:`` agent or MAVSDK's ``udpin://``). All vehicle state is owned by the vehicle's own
thread; the world's step listener only queues the record and wakes the thread. It is the
server side of the protocols a ground station uses, so MAVProxy, MAVSDK or QGroundControl
accept it as a vehicle (docs/mavlink.md, "The mock as a vehicle"):

* **Autopilot (component 1)**: HEARTBEAT MAV_TYPE_QUADROTOR / MAV_AUTOPILOT_GENERIC and the
  telemetry streams of :mod:`sitl_mock.telemetry` (SYS_STATUS with sensor bits, ATTITUDE,
  GPS_RAW_INT, GLOBAL_POSITION_INT, HOME_POSITION, BATTERY_STATUS, EXTENDED_SYS_STATE,
  SYSTEM_TIME, RELAY_STATUS — on change too), each rate set by SET_MESSAGE_INTERVAL and read by
  GET_MESSAGE_INTERVAL; REQUEST_MESSAGE of any of them or AUTOPILOT_VERSION; TIMESYNC replies;
  the parameter protocol (:mod:`sitl_mock.params`); the mission protocol and FTP NAKs
  (:mod:`sitl_mock.mission_protocol`); STATUSTEXT for payload faults. Commands: DO_SET_RELAY
  (relay 0 = radar power), RADAR_MEASURE (MAV_CMD_USER_1), REQUEST_MESSAGE,
  REQUEST_AUTOPILOT_CAPABILITIES, SET/GET_MESSAGE_INTERVAL; any other → UNSUPPORTED. Commands
  are accepted from any source (a ground station at 255/190, a companion computer speaking as
  the vehicle's own system with component 191).
* **Camera (component 100, MAVLink camera protocol)**: a still camera without video
  (CAMERA_CAP_FLAGS_CAPTURE_IMAGE only): HEARTBEAT type CAMERA; REQUEST_MESSAGE of
  CAMERA_INFORMATION / CAMERA_SETTINGS / STORAGE_INFORMATION / CAMERA_CAPTURE_STATUS /
  CAMERA_IMAGE_CAPTURED (param2 = index), the legacy REQUEST_CAMERA_* commands,
  SET_CAMERA_MODE (image accepted, video DENIED), IMAGE_STOP_CAPTURE (accepted: single
  captures are over when acknowledged), IMAGE_START_CAPTURE (one image, booked for the world's
  current step; param4 = sequence number, a repeated one is the same capture) → COMMAND_ACK,
  then — when the world step resolves — CAMERA_IMAGE_CAPTURED and the DEBUG_VECT ``RDEC_DET``
  detection. REQUEST_MESSAGE(DEBUG_VECT, param2 = step) repeats a detection.
"""

from __future__ import annotations

import heapq
import math
import os
import queue
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from rhodec_mav.runtime.protocol import (  # noqa: E402
    AUTOPILOT_COMPONENT,
    CAMERA,
    CAMERA_COMPONENT,
    DETECTION_NAME,
    MAV_CMD_RADAR_MEASURE,
    NO_OBSERVATION,
    RADAR,
    RADAR_RELAY,
)
from sitl_mock import mission_protocol, telemetry  # noqa: E402
from sitl_mock.camera import CAMERA_COMMANDS, CameraMixin  # noqa: E402
from sitl_mock.faults import LinkShaper, MavFaults, PayloadFault  # noqa: E402
from sitl_mock.params import ParamProtocolMixin, ParamTable, vehicle_params  # noqa: E402
from sitl_mock.world import StepRecord, World, WorldError  # noqa: E402

Address = tuple[str, int]

#: Station of MAV 1 (degrees, metres MSL); MAV i is offset east by (i − 1)·0.0005°.
HOME_LAT, HOME_LON, HOME_ALT, HOVER_AGL = 47.397742, 8.545594, 488.0, 20.0

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
CAPTURE = mavlink.MAV_CMD_IMAGE_START_CAPTURE


@dataclass
class _Capture:
    """A measurement this vehicle has made for a step (camera or radar)."""

    component: int
    action: int
    image_index: int | None = None
    record: StepRecord | None = None


@dataclass
class VehicleStats:
    """Counters for tests: datagrams, commands, signature rejections."""

    rx_datagrams: int = 0
    tx_datagrams: int = 0
    commands: dict[int, int] = field(default_factory=dict)
    acks: dict[int, int] = field(default_factory=dict)  # result -> count
    rejected_signature: int = 0
    bad_data: int = 0
    detections_sent: int = 0
    last_params: dict[int, tuple[float, ...]] = field(default_factory=dict)
    messages: dict[str, int] = field(default_factory=dict)  # non-command messages handled
    last_command_source: tuple[int, int] | None = None


class MockVehicle(CameraMixin, ParamProtocolMixin, telemetry.StreamsMixin):
    """A simulated MAV: MAVLink system ``mav + 1`` with autopilot, camera and radar.

    ``world``: the shared :class:`World`; ``mav``: 0-based agent index; ``host``/``port``:
    the UDP address to bind (port 0 = ephemeral; see :attr:`address`); ``peers``: addresses
    to send to without having heard from them; ``faults``; ``fault_seed``; ``signing_key``:
    32-byte MAVLink 2 secret (then unsigned / wrongly signed traffic is dropped and outgoing
    traffic is signed); ``heartbeat_interval`` / ``telemetry_interval``: default intervals (s)
    of HEARTBEAT and GLOBAL_POSITION_INT (the other streams: :mod:`sitl_mock.telemetry`);
    ``in_progress_delay``: seconds from IN_PROGRESS to the final ACK (fault ``in_progress``).
    Sensor settings (parameters RDEC_GPS_FAIL, RDEC_BATT_PCT): :attr:`gps_fail`,
    :attr:`battery_pct`.
    """

    #: Hover height above home (m).
    hover_agl: float = HOVER_AGL

    def __init__(
        self,
        world: World,
        mav: int,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        peers: Iterable[Address] = (),
        faults: MavFaults | None = None,
        fault_seed: int = 0,
        signing_key: bytes | None = None,
        heartbeat_interval: float = 1.0,
        telemetry_interval: float = 0.25,
        in_progress_delay: float = 0.05,
    ) -> None:
        if not 0 <= mav < world.n_mavs:
            raise ValueError(f"MAV index {mav} out of range for a world of {world.n_mavs}")
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"a MAVLink 2 signing key has 32 bytes, got {len(signing_key)}")
        self.world = world
        self.mav = mav
        self.system_id = mav + 1
        self.faults = faults or MavFaults()
        self.heartbeat_interval = heartbeat_interval
        self.telemetry_interval = telemetry_interval
        self.in_progress_delay = in_progress_delay
        self.stats = VehicleStats()
        self._shaper = LinkShaper(self.faults.link, fault_seed, mav)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.setblocking(False)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._fixed_peers: list[Address] = list(peers)
        self._peers: list[Address] = list(self._fixed_peers)
        self._parser = mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=1)
        self._parser.robust_parsing = True
        self._enc = {
            AUTOPILOT_COMPONENT: mavlink.MAVLink(None, self.system_id, AUTOPILOT_COMPONENT),
            CAMERA_COMPONENT: mavlink.MAVLink(None, self.system_id, CAMERA_COMPONENT),
        }
        if signing_key is not None:
            ts = int((max(time.time(), 1420070400) - 1420070400) * 100_000)
            self._parser.signing.secret_key = signing_key
            self._parser.signing.allow_unsigned_callback = None
            self._parser.signing.timestamp = ts
            for enc in self._enc.values():
                enc.signing.secret_key = signing_key
                enc.signing.sign_outgoing = True
                enc.signing.link_id = self.system_id & 0xFF
                enc.signing.timestamp = ts
        self._delayed: list[tuple[float, int, bytes, Address]] = []
        self._delayed_seq = 0
        self._later: list[tuple[float, int, tuple[int, object]]] = []
        self._resolved: queue.SimpleQueue[StepRecord] = queue.SimpleQueue()
        self._captures: dict[int, _Capture] = {}
        self._booked: dict[tuple[int, int, int, int], int] = {}
        self._relay_on = 0
        self._camera_mode = 0
        self._image_count = 0
        self._images: dict[int, tuple[int, int]] = {}  # image index -> (step, observation)
        self._last_cmd: dict[tuple[int, int, int], tuple[tuple[float, ...], int]] = {}
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.signed = signing_key is not None
        self.gps_fail = False
        self.battery_pct = 100.0
        self._telemetry = telemetry.Telemetry(self._position, self._home, self._boot_ms,
                                              lambda: not self.gps_fail,
                                              lambda: self.battery_pct)
        defaults: dict[int, float | None] = dict(telemetry.DEFAULT_INTERVALS)
        defaults[mavlink.MAVLINK_MSG_ID_HEARTBEAT] = heartbeat_interval
        defaults[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] = telemetry_interval
        self.streams = telemetry.Streams(defaults)
        self.params: ParamTable = vehicle_params(self)
        self._last_text: dict[str, float] = {}
        self._announce_faults = True
        self._sender_map: dict[int, Callable[[], None]] | None = None
        world.add_listener(self._on_resolved)

    # ---- lifecycle -------------------------------------------------------------------------
    @property
    def address(self) -> Address:
        """The (host, port) the vehicle listens on."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def relay_on(self) -> bool:
        return bool(self._relay_on & (1 << RADAR_RELAY))

    #: Set True to take the vehicle down (it sends and answers nothing, as if killed) and
    #: False to bring it back; the world goes on without it meanwhile.
    down: bool = False

    @property
    def silent(self) -> bool:
        k = self.faults.silent_at_step
        return self.down or (k is not None and self.world.step >= k)

    def start(self) -> MockVehicle:
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._run, name=f"sitl-mav{self.system_id}", daemon=True
            )
            self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread and close the sockets (idempotent)."""
        self._stop.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        for s in (self._sock, self._wake_r, self._wake_w):
            s.close()

    def add_peer(self, peer: Address) -> None:
        """Send to ``peer`` from now on (thread-safe enough: list append)."""
        if peer not in self._peers:
            self._peers.append(peer)

    # ---- world callback (any thread) ---------------------------------------------------------
    def _on_resolved(self, record: StepRecord) -> None:
        self._resolved.put(record)
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass

    # ---- main loop ---------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            if self._announce_faults:
                self._announce_faults = False
                self._fault_texts()
            for mid in self.streams.due(now):
                self._stream(mid)
            self.world.tick()
            self._drain_resolved()
            self._run_later(now)
            self._flush_delayed(now)
            wake = [now + 0.05]
            nxt = self.streams.next_wake()
            if nxt is not None:
                wake.append(nxt)
            if self._delayed:
                wake.append(self._delayed[0][0])
            if self._later:
                wake.append(self._later[0][0])
            dl = self.world.deadline()
            if dl is not None:
                wake.append(dl)
            timeout = max(0.0, min(wake) - time.monotonic())
            try:
                ready, _, _ = select.select([self._sock, self._wake_r], [], [], timeout)
            except (OSError, ValueError):
                break
            if self._wake_r in ready:
                try:
                    while self._wake_r.recv(4096):
                        pass
                except (BlockingIOError, OSError):
                    pass
            if self._sock in ready:
                self._receive()

    def _receive(self) -> None:
        for _ in range(256):  # bounded per wake-up
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, OSError):
                return
            self.stats.rx_datagrams += 1
            if self.silent or not self._shaper.keep_incoming():
                continue
            peer = (str(addr[0]), int(addr[1]))
            try:
                msgs = self._parser.parse_buffer(data) or []
            except mavlink.MAVError:
                self.stats.bad_data += 1
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    reason = str(getattr(msg, "reason", ""))
                    if "signature" in reason.lower():
                        self.stats.rejected_signature += 1
                    else:
                        self.stats.bad_data += 1
                    continue
                if peer not in self._peers:
                    self._peers.append(peer)
                    self.streams.kick()
                self._handle(msg)

    # ---- sending -----------------------------------------------------------------------------
    def _send(self, component: int, msg: mavlink.MAVLink_message) -> None:
        if self.silent:
            return
        enc = self._enc[component]
        buf = msg.pack(enc)
        enc.seq = (enc.seq + 1) % 256
        now = time.monotonic()
        for peer in list(self._peers):
            for delay in self._shaper.outgoing():
                if delay <= 0.0:
                    self._sendto(buf, peer)
                else:
                    self._delayed_seq += 1
                    heapq.heappush(self._delayed, (now + delay, self._delayed_seq, buf, peer))

    def _sendto(self, buf: bytes, peer: Address) -> None:
        try:
            self._sock.sendto(buf, peer)
            self.stats.tx_datagrams += 1
        except OSError:
            pass

    def _flush_delayed(self, now: float) -> None:
        while self._delayed and self._delayed[0][0] <= now:
            _, _, buf, peer = heapq.heappop(self._delayed)
            if not self.silent:
                self._sendto(buf, peer)

    def _run_later(self, now: float) -> None:
        while self._later and self._later[0][0] <= now:
            _, _, (kind, payload) = heapq.heappop(self._later)
            if kind == 0:  # final ACK after IN_PROGRESS
                component, command, result, target = payload  # type: ignore[misc]
                self._ack(component, command, result, target)
            elif kind == 1:  # detection of a capture whose step resolved
                self._send_detection(int(payload))  # type: ignore[call-overload]

    def _schedule(self, delay: float, kind: int, payload: object) -> None:
        self._delayed_seq += 1
        heapq.heappush(self._later, (time.monotonic() + delay, self._delayed_seq, (kind, payload)))

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    def _send_heartbeats(self) -> None:
        self._send(AUTOPILOT_COMPONENT, self._telemetry.heartbeat())
        if self.faults.camera is not PayloadFault.SILENT:
            self._send(
                CAMERA_COMPONENT,
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavlink.MAV_STATE_ACTIVE, 3,
                ),
            )

    def _position(self) -> tuple[int, int, int, int]:
        lat = HOME_LAT
        lon = HOME_LON + 0.0005 * self.mav
        return int(lat * 1e7), int(lon * 1e7), int((HOME_ALT + self.hover_agl) * 1000), int(
            self.hover_agl * 1000
        )

    def _home(self) -> tuple[int, int, int]:
        lat, lon, _, _ = self._position()
        return lat, lon, int(HOME_ALT * 1000)

    def _send_position(self) -> None:
        self._send(AUTOPILOT_COMPONENT, self._telemetry.global_position_int())

    def _send_sys_status(self) -> None:
        self._send(AUTOPILOT_COMPONENT, self._telemetry.sys_status())

    def _send_relay_status(self) -> None:
        if self.faults.radar is PayloadFault.SILENT:
            return
        self._send(
            AUTOPILOT_COMPONENT,
            mavlink.MAVLink_relay_status_message(self._boot_ms(), self._relay_on, 1 << RADAR_RELAY),
        )

    def _send_autopilot_version(self) -> None:
        # No FTP, fence or rally capability: the vehicle has no files and no geofence (FTP
        # requests are NAKed all the same, mission lists of every type are empty).
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        )
        self._send(
            AUTOPILOT_COMPONENT,
            mavlink.MAVLink_autopilot_version_message(
                caps, 0x01000000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1000 + self.system_id
            ),
        )

    def _ack(self, component: int, command: int, result: int, target: tuple[int, int],
             progress: int = 0) -> None:
        self.stats.acks[result] = self.stats.acks.get(result, 0) + 1
        self._send(
            component,
            mavlink.MAVLink_command_ack_message(command, result, progress, 0, target[0], target[1]),
        )

    # ---- message handling ----------------------------------------------------------------------
    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        mtype = msg.get_type()
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._handle_command(msg)
            return
        if mtype == "TIMESYNC":
            self._count(mtype)
            reply = telemetry.timesync_reply(msg, time.monotonic_ns())
            if reply is not None:
                self._send(AUTOPILOT_COMPONENT, reply)
            return
        if mtype not in _AUTOPILOT_MESSAGES:
            return
        if getattr(msg, "target_system", 0) not in (0, self.system_id):
            return
        if getattr(msg, "target_component", 0) not in (0, AUTOPILOT_COMPONENT):
            return
        self._count(mtype)
        if mtype.startswith("PARAM_"):
            self._param_message(msg)
        elif mtype == "FILE_TRANSFER_PROTOCOL":
            ftp = mission_protocol.ftp_reply(msg)
            if ftp is not None:
                self._send(AUTOPILOT_COMPONENT, ftp)
        else:
            reply, refused = mission_protocol.mission_reply(msg)
            if reply is not None:
                self._send(AUTOPILOT_COMPONENT, reply)
            if refused:
                self._text(mavlink.MAV_SEVERITY_WARNING, mission_protocol.UPLOAD_REFUSED)

    def _count(self, mtype: str) -> None:
        self.stats.messages[mtype] = self.stats.messages.get(mtype, 0) + 1


    # ---- commands --------------------------------------------------------------------------
    def _handle_command(self, msg: mavlink.MAVLink_message) -> None:
        mtype = msg.get_type()
        if msg.target_system not in (0, self.system_id):
            return
        comp = int(msg.target_component)
        if comp not in (0, AUTOPILOT_COMPONENT, CAMERA_COMPONENT):
            return
        if mtype == "COMMAND_LONG":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
            confirmation = int(msg.confirmation)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                      msg.z)
            confirmation = 0
        command = int(msg.command)
        self.stats.commands[command] = self.stats.commands.get(command, 0) + 1
        self.stats.last_params[command] = params
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self.stats.last_command_source = src
        if comp == 0:
            comp = CAMERA_COMPONENT if command in CAMERA_COMMANDS else AUTOPILOT_COMPONENT
        payload = self._payload_of(comp, command)
        faults = {CAMERA: self.faults.camera, RADAR: self.faults.radar}
        fault = faults.get(payload, PayloadFault.NONE) if payload is not None else PayloadFault.NONE
        if payload is not None and fault is PayloadFault.SILENT:
            return
        if payload is not None and fault is PayloadFault.DENY:
            self._ack(comp, command, DENIED, src)
            name = "camera" if payload == CAMERA else "radar"
            self._text(mavlink.MAV_SEVERITY_WARNING, f"RDEC: {name} fault deny: command "
                       f"{command} denied", key=name)
            return
        # A retransmission (confirmation > 0) of the command just executed is answered with
        # the same result and not executed again (MAVLink command protocol); of a capture,
        # with its detection too (the agent retransmits until the detection arrives).
        key = (src[0], src[1], command)
        last = self._last_cmd.get(key)
        if confirmation > 0 and last is not None and last[0] == params:
            result = last[1]
            self._ack(comp, command, result, src)
            if result == ACCEPTED and command in (MAV_CMD_RADAR_MEASURE, CAPTURE):
                # a capture's result is its detection: send it again once the step resolved
                seq = params[3] if command == CAPTURE else params[0]
                step = None if math.isnan(seq) else self._booked.get((*src, command, int(seq)))
                if step is not None and step in self._captures:
                    self._send_detection(step)
            return
        if comp == CAMERA_COMPONENT:
            result = self._camera_command(command, params, src)
        else:
            result = self._autopilot_command(command, params, src)
        if result is None:
            return
        self._last_cmd[key] = (params, result)

    def _payload_of(self, comp: int, command: int) -> int | None:
        if comp == CAMERA_COMPONENT:
            return CAMERA
        if command in (mavlink.MAV_CMD_DO_SET_RELAY, MAV_CMD_RADAR_MEASURE):
            return RADAR
        return None

    def _autopilot_command(self, command: int, p: tuple[float, ...], src: tuple[int, int]) -> int:
        C = AUTOPILOT_COMPONENT
        if command == mavlink.MAV_CMD_DO_SET_RELAY:
            instance, setting = int(p[0]), int(p[1])
            if instance != RADAR_RELAY or setting not in (0, 1):
                self._ack(C, command, DENIED, src)
                return DENIED
            before = self._relay_on
            if setting:
                self._relay_on |= 1 << instance
            else:
                self._relay_on &= ~(1 << instance)
            self._ack(C, command, ACCEPTED, src)
            if before != self._relay_on:
                self._send_relay_status()
            return ACCEPTED
        if command == MAV_CMD_RADAR_MEASURE:
            if not self.relay_on:
                self._ack(C, command, DENIED, src)
                return DENIED
            return self._capture(C, RADAR, p[0], src, command)
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if int(p[0]) == mavlink.MAVLINK_MSG_ID_DEBUG_VECT:
                return self._request_detection(C, int(p[1]), src)
            if int(p[0]) == mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL:  # p2 = the message id
                return self._message_interval(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, p[1:], src,
                                              ack_command=command)
            if self._sender_map is None:
                self._sender_map = self._senders()
            send = self._sender_map.get(int(p[0]))
            if send is None:
                self._ack(C, command, UNSUPPORTED, src)
                return UNSUPPORTED
            self._ack(C, command, ACCEPTED, src)
            send()
            return ACCEPTED
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(C, command, ACCEPTED, src)
            self._send_autopilot_version()
            return ACCEPTED
        if command in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL):
            return self._message_interval(command, p, src)
        self._ack(C, command, UNSUPPORTED, src)
        return UNSUPPORTED

    def _capture(self, comp: int, action: int, sequence: float, src: tuple[int, int],
                 command: int) -> int:
        """Book a measurement for the world's current step ("now").

        ``sequence`` (IMAGE_START_CAPTURE param4, RADAR_MEASURE param1) ≥ 1 is an idempotency
        key: a capture with a key already booked is the same capture again.
        """
        key = None
        if not math.isnan(sequence) and sequence >= 1:
            key = (src[0], src[1], command, int(sequence))
        step = self._booked.get(key, self.world.step) if key is not None else self.world.step
        existing = self._captures.get(step)
        if existing is not None and existing.action != action:
            self._ack(comp, command, DENIED, src)
            return DENIED
        try:
            res = self.world.act(self.mav, action, step)
        except WorldError:
            self._ack(comp, command, DENIED, src)
            return DENIED
        if key is not None:
            self._booked[key] = step
        cap = existing
        if cap is None:
            cap = _Capture(comp, action)
            if action == CAMERA:
                cap.image_index = self._image_count
                self._image_count += 1
            self._captures[step] = cap
        if res.record is not None:
            cap.record = res.record
        fault = self.faults.camera if action == CAMERA else self.faults.radar
        if fault is PayloadFault.IN_PROGRESS:
            self._ack(comp, command, IN_PROGRESS, src)
            self._schedule(self.in_progress_delay, 0, (comp, command, ACCEPTED, src))
            if cap.record is not None:
                self._schedule(self.in_progress_delay, 1, step)
            return ACCEPTED
        self._ack(comp, command, ACCEPTED, src)
        if cap.record is not None:
            self._send_detection(step)
        return ACCEPTED

    def _request_detection(self, comp: int, step: int, src: tuple[int, int]) -> int:
        """REQUEST_MESSAGE(DEBUG_VECT, param2 = step): repeat the detection of ``step``."""
        C = mavlink.MAV_CMD_REQUEST_MESSAGE
        cap = self._captures.get(step)
        if cap is None or cap.component != comp:
            self._ack(comp, C, DENIED, src)
            return DENIED
        self._ack(comp, C, ACCEPTED, src)
        if cap.record is not None:
            self._send_detection(step)
        return ACCEPTED

    def _drain_resolved(self) -> None:
        for _ in range(1024):
            try:
                rec = self._resolved.get_nowait()
            except queue.Empty:
                return
            cap = self._captures.get(rec.step)
            if cap is not None and cap.record is None:
                cap.record = rec
                self._send_detection(rec.step)
            self._forget_before(rec.step + 1 - self.world.record_window)

    def _forget_before(self, oldest: int) -> None:
        """Bounded memory: drop the captures, capture bookings and image records of steps
        before ``oldest`` (the world's record window; requests for them are DENIED).
        Amortised: runs when a table holds 64 entries more than the window."""
        limit = self.world.record_window + 64
        if len(self._captures) > limit:
            for k in [k for k in self._captures if k < oldest]:
                del self._captures[k]
        if len(self._booked) > limit:
            for key in [key for key, k in self._booked.items() if k < oldest]:
                del self._booked[key]
        if len(self._images) > limit:
            for i in [i for i, (k, _) in self._images.items() if k < oldest]:
                del self._images[i]

    def _send_detection(self, step: int) -> None:
        cap = self._captures[step]
        rec = cap.record
        if rec is None:
            return
        z = rec.delivered[self.mav]
        obs = NO_OBSERVATION if z is None else int(z)
        if cap.action == CAMERA and cap.image_index is not None:
            self._images[cap.image_index] = (step, obs)
            self._send_image_captured(cap.image_index)
        self.stats.detections_sent += 1
        self._send(cap.component, self._detection_message(step, cap, rec, obs))

    def _detection_message(
        self, step: int, cap: _Capture, rec: StepRecord, obs: int
    ) -> mavlink.MAVLink_message:
        """The detection of ``step`` as sent: DEBUG_VECT ``RDEC_DET`` (x = observation,
        y = action) — subclasses send other fields."""
        return mavlink.MAVLink_debug_vect_message(
            DETECTION_NAME.encode(), step, float(obs), float(cap.action), 0.0
        )


#: Messages (other than commands) the autopilot answers.
_AUTOPILOT_MESSAGES = frozenset(
    {
        "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "FILE_TRANSFER_PROTOCOL",
        "MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_REQUEST_INT",
        "MISSION_REQUEST", "MISSION_ITEM_INT", "MISSION_ITEM",
    }
)


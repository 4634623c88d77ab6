"""Payload control over MAVSDK (the ``mavsdk`` package, 4.x native binding).

* Camera steps use the **Camera plugin**: ``Camera.take_photo(100)`` (MAVSDK sends
  MAV_CMD_IMAGE_START_CAPTURE with its own sequence numbers; the vehicle books every new
  capture for the world's current step).
* The radar relay (MAV_CMD_DO_SET_RELAY) and the radar measurement (MAV_CMD_USER_1) are sent
  with **MavlinkDirect** ``send_command`` (MAVSDK retransmits and handles IN_PROGRESS); the
  detection DEBUG_VECT ``RDEC_DET`` is received with ``MavlinkDirect.subscribe_message``.
* A detection that does not arrive in time is re-requested with MAV_CMD_REQUEST_MESSAGE
  (param1 = 250 DEBUG_VECT, param2 = step) to the measuring component.

Connection URLs are MAVSDK's: ``udpin://0.0.0.0:14540`` (listen), ``udpout://host:port``
(send first), ``tcpout://host:port``, ``serial:///dev/ttyUSB0:57600`` — or any link string of
:mod:`rhodec_mav.runtime.links` (translated). MAVSDK speaks as the vehicle's own system with
component 191 (onboard computer), like the pymavlink backend. No server process is involved:
MAVSDK 4 runs in-process (ctypes), and :meth:`close` destroys the instance.

Not supported: MAVLink 2 signing (the MAVSDK 4 Python API has no way to set a signing key — a
key is refused with :class:`PayloadError` rather than flying unsigned), and the mission's
``command_timeout`` / ``command_retries`` (MAVSDK retransmits commands with its own timeouts).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from typing import Any

from rhodec_mav.runtime.links import parse_link
from rhodec_mav.runtime.payload import (
    CommandRejected,
    CommandTimeout,
    ConnectionTimeout,
    Detection,
    PayloadController,
    PayloadError,
)
from rhodec_mav.runtime.protocol import (
    AUTOPILOT_COMPONENT,
    CAMERA,
    CAMERA_COMPONENT,
    DETECTION_NAME,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_IMAGE_START_CAPTURE,
    MAV_CMD_RADAR_MEASURE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_RESULT_ACCEPTED,
    MSG_ID_DEBUG_VECT,
    RADAR_RELAY,
)

#: Why the MAVSDK backend refuses a signing key (one line for the agent's error message).
SIGNING_UNSUPPORTED = ("MAVLink 2 signing is not available with the MAVSDK backend (its Python "
                       "API cannot set a key); use --backend pymavlink for a signed link")

#: MAV_COMP_ID_ONBOARD_COMPUTER: the component a companion computer speaks as.
MAV_COMP_ID_ONBOARD_COMPUTER = 191

# CameraResult names that mean the camera answered (not a transport failure).
_CAMERA_REJECTIONS = {"DENIED": 2, "ERROR": 4, "BUSY": 1, "PROTOCOL_UNSUPPORTED": 3}


def mavsdk_url(connection: str) -> str:
    """A MAVSDK connection URL for a connection string as pymavlink users write it.

    ``udpin:H:P`` / ``udp:H:P`` → ``udpin://H:P``; ``udpout:H:P`` → ``udpout://H:P``;
    ``tcp:H:P`` → ``tcpout://H:P``; ``tcpin:H:P`` → ``tcpin://H:P``; ``/dev/ttyX[,baud]`` →
    ``serial:///dev/ttyX[:baud]``. A string that already has ``://`` is kept as it is.
    """
    if "://" in connection:
        return connection
    scheme, sep, rest = connection.partition(":")
    mapping = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcpout",
               "tcpin": "tcpin"}
    if sep and scheme in mapping:
        return f"{mapping[scheme]}://{rest}"
    if connection.startswith("/dev/") or connection.startswith("COM"):
        device, _, baud = connection.partition(",")
        return f"serial://{device}" + (f":{baud}" if baud else "")
    return connection


class MavsdkPayload(PayloadController):
    """:class:`PayloadController` over MAVSDK 4 for MAVLink system ``system_id``.

    ``connection``: a MAVSDK connection URL, or a pymavlink-style connection string
    (translated by :func:`mavsdk_url`). ``detection_retry``: seconds to wait for a
    detection before re-sending the measurement. MAVSDK owns command retransmission and ACK
    timeouts; errors are mapped to :class:`CommandRejected` / :class:`CommandTimeout`.
    """

    def __init__(
        self,
        connection: str,
        system_id: int = 1,
        *,
        component_id: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        radar_component: int = AUTOPILOT_COMPONENT,
        baud: int | None = None,
        signing_key: bytes | None = None,
        detection_retry: float = 0.2,
        start_step: int = 0,
        trigger_timeout: float = 5.0,
        heartbeat_timeout: float = 3.0,
    ) -> None:
        super().__init__(
            system_id, start_step=start_step, trigger_timeout=trigger_timeout,
            heartbeat_timeout=heartbeat_timeout,
        )
        if signing_key:
            raise PayloadError(SIGNING_UNSUPPORTED)
        for name, ident in (("system id", system_id), ("component id", component_id),
                            ("radar component", radar_component)):
            if not 1 <= int(ident) <= 255:
                raise ValueError(f"MAVLink {name} {ident} is not in 1..255")
        from rhodec_mav.extras import require_extra

        mavsdk = require_extra("mavsdk", "mavsdk", "the MAVSDK payload backend")
        Configuration, Mavsdk = mavsdk.Configuration, mavsdk.Mavsdk  # noqa: N806 - mavsdk's names

        if "://" not in connection:
            connection = parse_link(connection, baud).mavsdk()
        self.connection_string = connection
        self.radar_component = int(radar_component)
        self.detection_retry = detection_retry
        self._closed = False
        config = Configuration.create_manual(int(system_id), int(component_id), True)
        self._sdk = Mavsdk(config)
        self._system: Any = None
        self._camera: Any = None
        self._direct: Any = None
        self._param: Any = None
        try:
            self._sdk.add_any_connection_with_handle(connection)
        except Exception as exc:
            self._sdk.destroy()
            raise PayloadError(f"MAVSDK cannot open {connection!r}: {exc}") from exc

    # ---- lifecycle -------------------------------------------------------------------------
    def connect(self, timeout: float = 5.0) -> None:
        from mavsdk.plugins.camera import Camera
        from mavsdk.plugins.mavlink_direct import MavlinkDirect

        end = self.clock() + timeout
        while self._system is None:
            for system in self._sdk.get_systems():
                if system.get_system_id() == self.system_id and system.has_autopilot():
                    self._system = system
                    break
            if self._system is None:
                if self.clock() >= end:
                    raise ConnectionTimeout(
                        f"MAVSDK found no autopilot with system id {self.system_id} on "
                        f"{self.connection_string} within {timeout:g} s"
                    )
                time.sleep(0.02)
        self._direct = MavlinkDirect(self._system)
        self._direct.subscribe_message("DEBUG_VECT", self._on_debug_vect)
        self._system.subscribe_is_connected(lambda up, *_: self._set_link(bool(up)))
        self._set_link(bool(self._system.is_connected()))
        self._camera = Camera(self._system)
        # The Camera plugin only addresses cameras it has discovered (CAMERA_INFORMATION).
        while not self._camera.camera_list().cameras:
            if self.clock() >= end:
                raise ConnectionTimeout(
                    f"MAVSDK discovered no camera on system {self.system_id} within {timeout:g} s"
                )
            time.sleep(0.02)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._sdk.destroy()

    # ---- commands ------------------------------------------------------------------------------
    def command(self, component: int, command: int, params: tuple[float, ...]) -> None:
        """COMMAND_LONG through MavlinkDirect.send_command (MAVSDK retransmits)."""
        from mavsdk.plugins.mavlink_direct import MavlinkDirectError, MavlinkMessage

        fields: dict[str, Any] = {
            "target_system": self.system_id,
            "target_component": component,
            "command": command,
            "confirmation": 0,
        }
        p = list(params) + [0.0] * (7 - len(params))
        for i, v in enumerate(p[:7]):
            fields[f"param{i + 1}"] = float(v)
        msg = MavlinkMessage(
            message_name="COMMAND_LONG", system_id=0, component_id=0,
            target_system_id=self.system_id, target_component_id=component,
            fields_json=json.dumps(fields),
        )
        start = self.clock()
        self.stats.commands += 1
        self.stats.attempts += 1
        try:
            ack = self._direct.send_command(msg)
        except MavlinkDirectError as exc:
            raise CommandTimeout(command, self.system_id, component, 1,
                                 self.clock() - start) from exc
        self.stats.round_trips.append(self.clock() - start)
        result = int(json.loads(ack.fields_json or "{}").get("result", -1))
        if result != MAV_RESULT_ACCEPTED:
            raise CommandRejected(command, self.system_id, component, result, 1)

    def read_params(self, names: Sequence[str], timeout: float = 0.5, attempts: int = 3
                    ) -> dict[str, float]:
        """The autopilot's REAL32 parameters ``names`` via MAVSDK's Param plugin (MAVSDK owns
        the retransmission and timeout; ``timeout`` and ``attempts`` are not used). Stops at the
        first name the vehicle does not answer (a real autopilot has none of the world-hash
        parameters), so a missing set costs one MAVSDK parameter timeout."""
        from mavsdk.plugins.param import Param, ParamError

        if self._param is None:
            self._param = Param(self._system)
        out: dict[str, float] = {}
        for name in names:
            try:
                out[str(name)] = float(self._param.get_param_float(str(name)))
            except ParamError:
                break
        return out

    def set_radar(self, on: bool, deadline: float | None = None) -> None:
        self.command(self.radar_component, MAV_CMD_DO_SET_RELAY,
                     (RADAR_RELAY, 1.0 if on else 0.0))

    def take_photo(self) -> None:
        """Camera.take_photo on component 100, errors mapped to payload errors."""
        from mavsdk.plugins.camera import CameraError

        start = self.clock()
        self.stats.commands += 1
        self.stats.attempts += 1
        try:
            self._camera.take_photo(CAMERA_COMPONENT)
        except CameraError as exc:
            name = exc.result.name
            if name in _CAMERA_REJECTIONS:
                raise CommandRejected(MAV_CMD_IMAGE_START_CAPTURE, self.system_id,
                                      CAMERA_COMPONENT, _CAMERA_REJECTIONS[name], 1) from exc
            raise CommandTimeout(MAV_CMD_IMAGE_START_CAPTURE, self.system_id, CAMERA_COMPONENT,
                                 1, self.clock() - start) from exc
        self.stats.round_trips.append(self.clock() - start)

    def measure(self, action: int, step: int, deadline: float) -> Detection:
        if self._direct is None:
            raise PayloadError("MavsdkPayload.connect() has not been called")
        comp = CAMERA_COMPONENT if action == CAMERA else self.radar_component

        def send() -> None:
            if action == CAMERA:
                self.take_photo()
            else:
                self.command(self.radar_component, MAV_CMD_RADAR_MEASURE, (float(step + 1),))

        return self._detect(
            step, action, deadline, send=send,
            resend=lambda: self.command(
                comp, MAV_CMD_REQUEST_MESSAGE, (MSG_ID_DEBUG_VECT, float(step))),
        )

    # ---- receiving (MAVSDK callback thread) --------------------------------------------------
    def _on_debug_vect(self, msg: Any, _user_data: Any = None) -> None:
        if msg.system_id != self.system_id:
            return
        try:
            f = json.loads(msg.fields_json)
        except ValueError:
            return
        name = str(f.get("name", "")).rstrip("\x00")
        if name != DETECTION_NAME:
            return
        x, y = float(f.get("x", math.nan)), float(f.get("y", math.nan))
        if not (math.isfinite(x) and math.isfinite(y)):
            return
        det = Detection(self.system_id, int(msg.component_id), int(f.get("time_usec", -1)),
                        int(x), int(y))
        with self._cond:
            self._detections[det.step] = det
            self._cond.notify_all()

"""The mock vehicle's camera (component 100): a still camera without video, served with the
MAVLink camera protocol (https://mavlink.io/en/services/camera.html).

CAMERA_INFORMATION flags = CAMERA_CAP_FLAGS_CAPTURE_IMAGE only (no video, no separate modes,
no video stream), so a ground station offers photos and nothing else. Messages on
REQUEST_MESSAGE (or the legacy REQUEST_CAMERA_* commands): CAMERA_INFORMATION,
CAMERA_SETTINGS (mode image), STORAGE_INFORMATION, CAMERA_CAPTURE_STATUS, CAMERA_IMAGE_CAPTURED
(param2 = image index), HEARTBEAT, and DEBUG_VECT (param2 = step: the detection again).
Commands: SET_CAMERA_MODE (image ACCEPTED, video DENIED), IMAGE_START_CAPTURE (one image per
command, booked for the world's current step — :meth:`MockVehicle._capture`),
IMAGE_STOP_CAPTURE (ACCEPTED: a single capture is over when acknowledged); others UNSUPPORTED.
"""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from rhodec_mav.runtime.protocol import CAMERA, CAMERA_COMPONENT  # noqa: E402

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED


def _pad(text: str, n: int) -> list[int]:
    raw = text.encode()[:n]
    return list(raw) + [0] * (n - len(raw))


class CameraMixin:
    """The camera of :class:`sitl_mock.vehicle.MockVehicle` (mixed into it: uses its
    ``_send``, ``_ack``, ``_boot_ms``, ``_position``, ``_capture``, ``_request_detection``,
    ``_send_heartbeats`` and its image table)."""

    def _send_camera_information(self) -> None:
        self._send(
            CAMERA_COMPONENT,
            mavlink.MAVLink_camera_information_message(
                self._boot_ms(), _pad("rhodec", 32), _pad("sitl-camera", 32), 1, 4.0, 6.2, 4.6,
                640, 480, 0, mavlink.CAMERA_CAP_FLAGS_CAPTURE_IMAGE, 0, b"",
            ),
        )

    def _send_camera_settings(self) -> None:
        self._send(
            CAMERA_COMPONENT,
            mavlink.MAVLink_camera_settings_message(self._boot_ms(), self._camera_mode, 1.0, 0.0),
        )

    def _send_storage_information(self) -> None:
        self._send(
            CAMERA_COMPONENT,
            mavlink.MAVLink_storage_information_message(
                self._boot_ms(), 1, 1, mavlink.STORAGE_STATUS_READY, 1024.0, 0.0, 1024.0, 10.0,
                10.0,
            ),
        )

    def _send_capture_status(self) -> None:
        self._send(
            CAMERA_COMPONENT,
            mavlink.MAVLink_camera_capture_status_message(
                self._boot_ms(), 0, 0, 0.0, 0, 1024.0, self._image_count
            ),
        )

    def _send_image_captured(self, index: int) -> None:
        step, obs = self._images[index]
        lat, lon, alt, rel = self._position()
        self._send(
            CAMERA_COMPONENT,
            mavlink.MAVLink_camera_image_captured_message(
                self._boot_ms(), int(time.time() * 1e6), 0, lat, lon, alt, rel,
                [1.0, 0.0, 0.0, 0.0], index, 1, f"rhodec://sys{self.system_id}/step{step}/z{obs}".encode(),
            ),
        )

    def _camera_command(self, command: int, p: tuple[float, ...], src: tuple[int, int]) -> int:
        C = CAMERA_COMPONENT
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0])
            if mid == mavlink.MAVLINK_MSG_ID_DEBUG_VECT:
                return self._request_detection(C, int(p[1]), src)
            if mid == mavlink.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED:
                index = int(p[1])
                if index not in self._images:
                    self._ack(C, command, DENIED, src)
                    return DENIED
                self._ack(C, command, ACCEPTED, src)
                self._send_image_captured(index)
                return ACCEPTED
            senders = {
                mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION: self._send_camera_information,
                mavlink.MAVLINK_MSG_ID_CAMERA_SETTINGS: self._send_camera_settings,
                mavlink.MAVLINK_MSG_ID_STORAGE_INFORMATION: self._send_storage_information,
                mavlink.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS: self._send_capture_status,
                mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._send_heartbeats,
            }
            send = senders.get(mid)
            if send is None:
                self._ack(C, command, UNSUPPORTED, src)
                return UNSUPPORTED
            self._ack(C, command, ACCEPTED, src)
            send()
            return ACCEPTED
        legacy = {
            mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION: self._send_camera_information,
            mavlink.MAV_CMD_REQUEST_CAMERA_SETTINGS: self._send_camera_settings,
            mavlink.MAV_CMD_REQUEST_STORAGE_INFORMATION: self._send_storage_information,
            mavlink.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS: self._send_capture_status,
        }
        if command in legacy:
            self._ack(C, command, ACCEPTED, src)
            legacy[command]()
            return ACCEPTED
        if command == mavlink.MAV_CMD_IMAGE_STOP_CAPTURE:
            self._ack(C, command, ACCEPTED, src)  # single captures end when acknowledged
            return ACCEPTED
        if command == mavlink.MAV_CMD_SET_CAMERA_MODE:
            mode = int(p[1]) if math.isfinite(p[1]) else -1
            if mode != mavlink.CAMERA_MODE_IMAGE:  # a still camera: no video mode
                self._ack(C, command, DENIED, src)
                return DENIED
            self._camera_mode = mode
            self._ack(C, command, ACCEPTED, src)
            self._send_camera_settings()
            return ACCEPTED
        if command == mavlink.MAV_CMD_IMAGE_START_CAPTURE:
            total = p[2]
            if not (math.isnan(total) or int(total) == 1):
                self._ack(C, command, DENIED, src)  # only single captures (one per step)
                return DENIED
            return self._capture(C, CAMERA, p[3], src, command)
        self._ack(C, command, UNSUPPORTED, src)
        return UNSUPPORTED


#: Commands a component-0 (broadcast) command counts as the camera's.
CAMERA_COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_IMAGE_START_CAPTURE,
        mavlink.MAV_CMD_IMAGE_STOP_CAPTURE,
        mavlink.MAV_CMD_SET_CAMERA_MODE,
        mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION,
        mavlink.MAV_CMD_REQUEST_CAMERA_SETTINGS,
        mavlink.MAV_CMD_REQUEST_STORAGE_INFORMATION,
        mavlink.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS,
    }
)

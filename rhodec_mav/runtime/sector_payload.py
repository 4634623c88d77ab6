"""Payload control of a sector-tracking observer over pymavlink (docs/mavlink.md, "Sector-tracking
mission"; the gimbal ↔ sector mapping is in :mod:`rhodec_mav.runtime.sector_planning`).

One step ``trigger(action)`` of observer i (MAVLink system i):

1. Pointing (only when the yaw differs from the last acknowledged one):
   ``MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW`` (1000) to the gimbal manager (the autopilot,
   component 1): param1 = pitch 0°, param2 = yaw ψ_a (deg, clockwise from North) of sector a in
   the policy in force (PolicyPacket ``gimbal``), param3/4 = NaN (rates unset), param5 =
   ``GIMBAL_MANAGER_FLAGS_YAW_LOCK`` (absolute yaw), param7 = 0 (all gimbal devices). The
   vehicle ACKs it (command protocol as every other command) and its gimbal device (component
   154) reports the new attitude in ``GIMBAL_DEVICE_ATTITUDE_STATUS``.
2. Measurement: ``MAV_CMD_IMAGE_START_CAPTURE`` to the camera (component 100) on the gimbal,
   param3 = 1 image, param4 = step + 1 — as a camera step of the MAV mission.
3. Detection: ``DEBUG_VECT`` named ``RDEC_SEC`` from the camera: ``time_usec`` = step it was
   booked for, ``z`` = 1 detected / 0 not detected / −1 no observation (the world resolved the
   step without this MAV), ``x``, ``y`` = detection position in metres in the mission frame
   (East, North; 0, 0 when nothing was detected). Re-requested with ``MAV_CMD_REQUEST_MESSAGE``
   (param1 = 250, param2 = step) when it does not arrive.

The observation is z ∈ {0, 1}; :meth:`SectorPayload.sensor_report` gives the yaw the sensor was
pointed at (the float32 value the vehicle received) and the detection point for the history
packet.
"""

from __future__ import annotations

import math

import numpy as np

from rhodec_mav.runtime.mavlink_backend import MavlinkPayload
from rhodec_mav.runtime.messages import SensorReport
from rhodec_mav.runtime.payload import Detection, PayloadError, StepMissed
from rhodec_mav.runtime.protocol import (
    AUTOPILOT_COMPONENT,
    CAMERA_COMPONENT,
    GIMBAL_COMPONENT,
    GIMBAL_MANAGER_FLAGS_YAW_LOCK,
    MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    MAV_CMD_IMAGE_START_CAPTURE,
    MAV_CMD_REQUEST_MESSAGE,
    MSG_ID_DEBUG_VECT,
    NO_OBSERVATION,
    SECTOR_DETECTION_NAME,
)

#: Sensor reports kept (steps back); the agent copies them into its own history.
REPORT_WINDOW = 256


def as_float32(x: float) -> float:
    """The value a MAVLink float field carries for ``x``."""
    return float(np.float32(x))


def gimbal_yaw_from_quaternion(q: tuple[float, float, float, float]) -> float:
    """Yaw (deg) of a pitch/roll-free attitude quaternion (w, x, y, z): 2·atan2(z, w)."""
    w, _, _, z = q
    return float((math.degrees(2.0 * math.atan2(z, w)) + 180.0) % 360.0 - 180.0)


class SectorPayload(MavlinkPayload):
    """:class:`MavlinkPayload` for a gimbal-pointed detection sensor (module docstring)."""

    def __init__(self, connection: str, system_id: int = 1, **kwargs: object) -> None:
        super().__init__(connection, system_id, **kwargs)  # type: ignore[arg-type]
        self.yaws: tuple[float, ...] | None = None
        self.pointed: float | None = None  # last yaw the vehicle ACKed (float32 value)
        self.gimbal_commands = 0
        self.reported_yaw: float | None = None  # from GIMBAL_DEVICE_ATTITUDE_STATUS
        self._points: dict[int, tuple[float, float]] = {}
        self._reports: dict[int, SensorReport] = {}

    def set_action_parameters(self, gimbal_yaw_deg: tuple[float, ...] | None) -> None:
        self.yaws = None if gimbal_yaw_deg is None else tuple(float(y) for y in gimbal_yaw_deg)

    def sensor_report(self, step: int) -> SensorReport | None:
        return self._reports.get(step)

    def point(self, yaw_deg: float, deadline: float | None = None) -> float:
        """Point the gimbal at yaw ψ (deg) and wait for the ACK; returns the float32 yaw."""
        yaw = as_float32(yaw_deg)
        self.gimbal_commands += 1
        self.command(AUTOPILOT_COMPONENT, MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                     (0.0, yaw, math.nan, math.nan, float(GIMBAL_MANAGER_FLAGS_YAW_LOCK), 0.0,
                      0.0), deadline)
        self.pointed = yaw
        return yaw

    def set_radar(self, on: bool, deadline: float | None = None) -> None:
        raise PayloadError("the sector-tracking sensor has no radar")

    def trigger(self, action: int, *, step: int | None = None, timeout: float | None = None
                ) -> int:
        """Point at sector ``action`` of the policy in force, measure, return z ∈ {0, 1}
        (:class:`StepMissed` as in :meth:`PayloadController.trigger`)."""
        if self.yaws is None:
            raise PayloadError("no gimbal yaws: the policy in force has no 'gimbal' field")
        if not 0 <= action < len(self.yaws):
            raise ValueError(f"action must be a sector 0..{len(self.yaws) - 1}, got {action!r}")
        k = self.next_step if step is None else int(step)
        self.next_step = k + 1
        deadline = self.clock() + (self.trigger_timeout if timeout is None else timeout)
        yaw = as_float32(self.yaws[action])
        if self.pointed != yaw:
            self.point(yaw, deadline)
        det = self.measure(action, k, deadline)
        obs = None if det.observation == NO_OBSERVATION else det.observation
        with self._cond:
            xy = self._points.pop(det.step, None)
        if obs is not None:
            self._reports[det.step] = SensorReport(yaw, xy if obs == 1 else None)
        for old in [s for s in self._reports if s < k - REPORT_WINDOW]:
            del self._reports[old]
        if det.step != k:
            self.next_step = det.step + 1
            raise StepMissed(self.system_id, k, det.step, obs, action)
        if obs is None:
            raise StepMissed(self.system_id, k)
        return obs

    def measure(self, action: int, step: int, deadline: float) -> Detection:
        """Capture with the gimbal camera and wait for the ``RDEC_SEC`` detection."""
        if self.retry_to_deadline:
            return self.measure_until(CAMERA_COMPONENT, MAV_CMD_IMAGE_START_CAPTURE,
                                      (0.0, 0.0, 1.0, float(step + 1)), step, action, deadline)
        return self._detect(
            step, action, deadline,
            send=lambda: self.command(CAMERA_COMPONENT, MAV_CMD_IMAGE_START_CAPTURE,
                                      (0.0, 0.0, 1.0, float(step + 1)), deadline),
            resend=lambda: self.command(CAMERA_COMPONENT, MAV_CMD_REQUEST_MESSAGE,
                                        (MSG_ID_DEBUG_VECT, float(step)), deadline),
        )

    def _dispatch(self, msg: object) -> None:
        mtype = msg.get_type()  # type: ignore[attr-defined]
        if mtype in ("DEBUG_VECT", "GIMBAL_DEVICE_ATTITUDE_STATUS") \
                and msg.get_srcSystem() == self.system_id:  # type: ignore[attr-defined]
            if mtype == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                if msg.get_srcComponent() == GIMBAL_COMPONENT:  # type: ignore[attr-defined]
                    self.reported_yaw = gimbal_yaw_from_quaternion(tuple(msg.q))  # type: ignore[attr-defined]
                return
            name = msg.name  # type: ignore[attr-defined]
            if isinstance(name, bytes):
                name = name.decode(errors="replace")
            if name.rstrip("\x00") == SECTOR_DETECTION_NAME:
                x, y, z = float(msg.x), float(msg.y), float(msg.z)  # type: ignore[attr-defined]
                if not all(math.isfinite(v) for v in (x, y, z)) or z not in (-1.0, 0.0, 1.0):
                    return
                step = int(msg.time_usec)  # type: ignore[attr-defined]
                det = Detection(self.system_id, int(msg.get_srcComponent()), step, int(z), -1)  # type: ignore[attr-defined]
                with self._cond:
                    if z == 1.0:
                        self._points[step] = (x, y)
                    self._detections[step] = det
                    self._cond.notify_all()
                    for old in [s for s in self._points if s < step - REPORT_WINDOW]:
                        del self._points[old]
                return
        super()._dispatch(msg)

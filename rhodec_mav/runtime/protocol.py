"""The MAVLink protocol both sides of a vehicle link use (docs/mavlink.md): component ids,
command and message ids, the relay that powers the radar, the DEBUG_VECT names of the detection
reports and the observation value of "no observation".

The agents' payload controllers (:mod:`.payload`, :mod:`.mavlink_backend`,
:mod:`.mavsdk_backend`, :mod:`.sector_payload`) and the SITL mock (``sitl_mock``) import them
from here, so the two ends of the link cannot disagree; this module imports nothing.
"""

from __future__ import annotations

#: MAVLink component ids of the payloads.
AUTOPILOT_COMPONENT = 1
CAMERA_COMPONENT = 100
#: Relay instance that powers the radar.
RADAR_RELAY = 0
#: Radar measurement command (MAV_CMD_USER_1): param1 = capture sequence number (step + 1).
MAV_CMD_RADAR_MEASURE = 31010
#: MAVLink command and message ids the backends use (common.xml).
MAV_CMD_DO_SET_RELAY = 181
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_IMAGE_START_CAPTURE = 2000
MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW = 1000
MSG_ID_DEBUG_VECT = 250.0
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
#: DEBUG_VECT name of a detection report.
DETECTION_NAME = "RDEC_DET"
#: DEBUG_VECT name of a sector-mission detection report (x, y = position, z = detected flag;
#: docs/mavlink.md, "Sector-tracking mission").
SECTOR_DETECTION_NAME = "RDEC_SEC"
#: MAVLink component of the gimbal device (MAV_COMP_ID_GIMBAL); the autopilot is the manager.
GIMBAL_COMPONENT = 154
#: GIMBAL_MANAGER_FLAGS_YAW_LOCK: the yaw is absolute (earth frame, clockwise from North).
GIMBAL_MANAGER_FLAGS_YAW_LOCK = 16
#: Observation value meaning "no observation" (the world counted the MAV absent).
NO_OBSERVATION = -1

CAMERA, RADAR = 0, 1

MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "COMMAND_UNSUPPORTED_MAV_FRAME",
}

COMMAND_NAMES = {
    181: "MAV_CMD_DO_SET_RELAY",
    511: "MAV_CMD_SET_MESSAGE_INTERVAL",
    512: "MAV_CMD_REQUEST_MESSAGE",
    530: "MAV_CMD_SET_CAMERA_MODE",
    1000: "MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW",
    2000: "MAV_CMD_IMAGE_START_CAPTURE",
    MAV_CMD_RADAR_MEASURE: "MAV_CMD_RADAR_MEASURE(MAV_CMD_USER_1)",
}


def command_name(command: int) -> str:
    return COMMAND_NAMES.get(command, f"MAV_CMD {command}")

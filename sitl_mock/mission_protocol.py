"""The server side of the MAVLink mission and file-transfer protocols, as the mock serves them.

**Mission protocol** (https://mavlink.io/en/services/mission.html). The vehicle has no mission
items of any type — it holds station while the ρDec-POMDP mission is flown by the agent
through payload commands — so:

* ``MISSION_REQUEST_LIST`` (any ``mission_type``: mission, fence, rally) → ``MISSION_COUNT``
  with ``count`` = 0, the same ``mission_type`` (the client then ends the download; a
  MISSION_ACK it sends is not answered).
* Upload: ``MISSION_COUNT`` with ``count`` > 0 → ``MISSION_ACK`` ``MAV_MISSION_DENIED`` (and a
  STATUSTEXT saying why): a waypoint mission would not be flown, and storing it would let a
  ground station believe it will be. ``count`` = 0 (upload of an empty list) and
  ``MISSION_CLEAR_ALL`` → ``MISSION_ACK`` ``MAV_MISSION_ACCEPTED`` (the list is empty).
* ``MISSION_REQUEST_INT`` / ``MISSION_REQUEST`` (an item that does not exist) →
  ``MISSION_ACK`` ``MAV_MISSION_INVALID_SEQUENCE``; unsolicited ``MISSION_ITEM_INT`` /
  ``MISSION_ITEM`` → ``MISSION_ACK`` ``MAV_MISSION_DENIED``.

**File-transfer protocol** (MAVLink FTP, https://mavlink.io/en/services/ftp.html). The vehicle
has no file system. AUTOPILOT_VERSION does not advertise MAV_PROTOCOL_CAPABILITY_FTP, but some
ground stations (MAVProxy downloads parameters with ``@PARAM/param.pck`` first) try anyway; a
request that is never answered costs them a timeout, so every request is answered at once:
TerminateSession / ResetSessions / None → ACK; opening, listing, removing, renaming or
checksumming a path → NAK ``FileNotFound``; creating → NAK ``FileProtected``; reading or
writing (no session can be open) → NAK ``InvalidSession``; any other opcode → NAK
``UnknownCommand``. The client then falls back to the parameter protocol.
"""

from __future__ import annotations

import os
import struct

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

M = mavlink

#: Text of the STATUSTEXT sent when a mission upload is refused.
UPLOAD_REFUSED = "mission upload refused: station keeping only"


def mission_reply(msg: mavlink.MAVLink_message) -> tuple[mavlink.MAVLink_message | None, bool]:
    """The autopilot's answer to a mission-protocol message from ``msg``'s sender.

    Returns (reply or None, refused) where ``refused`` marks an upload the vehicle denies (the
    caller adds the STATUSTEXT).
    """
    mtype = msg.get_type()
    src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
    mission_type = int(getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION))

    def ack(result: int) -> mavlink.MAVLink_message:
        return M.MAVLink_mission_ack_message(src_sys, src_comp, result, mission_type)

    if mtype == "MISSION_REQUEST_LIST":
        return M.MAVLink_mission_count_message(src_sys, src_comp, 0, mission_type), False
    if mtype == "MISSION_COUNT":
        if int(msg.count) == 0:
            return ack(M.MAV_MISSION_ACCEPTED), False
        return ack(M.MAV_MISSION_DENIED), True
    if mtype == "MISSION_CLEAR_ALL":
        return ack(M.MAV_MISSION_ACCEPTED), False
    if mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
        return ack(M.MAV_MISSION_INVALID_SEQUENCE), False
    if mtype in ("MISSION_ITEM_INT", "MISSION_ITEM"):
        return ack(M.MAV_MISSION_DENIED), False
    return None, False


#: Header of an FTP payload: seq (uint16), session, opcode, size, req_opcode, burst_complete,
#: padding (uint8 each), offset (uint32); the data follows (at most 239 bytes).
_FTP_HEADER = struct.Struct("<HBBBBBBI")
FTP_PAYLOAD_LEN = 251

_FTP_ACK_OPS = {M.MAV_FTP_OPCODE_NONE, M.MAV_FTP_OPCODE_TERMINATESESSION,
                M.MAV_FTP_OPCODE_RESETSESSION}
_FTP_PATH_OPS = {M.MAV_FTP_OPCODE_LISTDIRECTORY, M.MAV_FTP_OPCODE_OPENFILERO,
                 M.MAV_FTP_OPCODE_OPENFILEWO, M.MAV_FTP_OPCODE_REMOVEFILE,
                 M.MAV_FTP_OPCODE_REMOVEDIRECTORY, M.MAV_FTP_OPCODE_RENAME,
                 M.MAV_FTP_OPCODE_CALCFILECRC, M.MAV_FTP_OPCODE_TRUNCATEFILE}
_FTP_CREATE_OPS = {M.MAV_FTP_OPCODE_CREATEFILE, M.MAV_FTP_OPCODE_CREATEDIRECTORY}
_FTP_SESSION_OPS = {M.MAV_FTP_OPCODE_READFILE, M.MAV_FTP_OPCODE_BURSTREADFILE,
                    M.MAV_FTP_OPCODE_WRITEFILE}

#: ListDirectory (3) opcode with time stamps: some clients probe it; unknown to the spec list.
_LIST_WITH_TIME = 16


def ftp_reply_payload(payload: bytes | list[int]) -> list[int] | None:
    """The FTP reply payload (251 bytes) to request ``payload``; None for a reply (ACK/NAK)
    or a payload too short to hold a header."""
    raw = bytes(payload)
    if len(raw) < _FTP_HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, _offset = _FTP_HEADER.unpack_from(raw)
    if opcode in (M.MAV_FTP_OPCODE_ACK, M.MAV_FTP_OPCODE_NAK):
        return None
    if opcode in _FTP_ACK_OPS:
        reply_op, data = M.MAV_FTP_OPCODE_ACK, b""
    else:
        if opcode in _FTP_PATH_OPS or opcode == _LIST_WITH_TIME:
            err = M.MAV_FTP_ERR_FILENOTFOUND
        elif opcode in _FTP_CREATE_OPS:
            err = M.MAV_FTP_ERR_FILEPROTECTED
        elif opcode in _FTP_SESSION_OPS:
            err = M.MAV_FTP_ERR_INVALIDSESSION
        else:
            err = M.MAV_FTP_ERR_UNKNOWNCOMMAND
        reply_op, data = M.MAV_FTP_OPCODE_NAK, bytes([err])
    head = _FTP_HEADER.pack((seq + 1) & 0xFFFF, session, reply_op, len(data), opcode, 0, 0, 0)
    out = head + data
    return list(out + bytes(FTP_PAYLOAD_LEN - len(out)))


def ftp_reply(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message | None:
    """FILE_TRANSFER_PROTOCOL answer to ``msg`` (module docstring), addressed to its sender."""
    payload = ftp_reply_payload(msg.payload)
    if payload is None:
        return None
    return M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                    msg.get_srcComponent(), payload)

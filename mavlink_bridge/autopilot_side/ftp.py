"""MAVFTP on the vehicle side: a vehicle without files, answering at once.

A ground station (MAVProxy, QGroundControl) first asks for the parameters over MAVFTP
(FILE_TRANSFER_PROTOCOL, OpenFileRO "@PARAM/param.pck") and falls back to the parameter
protocol (PARAM_REQUEST_LIST) when that fails. A vehicle that ignores MAVFTP makes it wait for
its FTP timeout (MAVProxy: 10 retries, about 12 s); answering with a NAK, as PX4 and
ArduPilot do for a file they do not have, makes it fall back at once.

The answers (PX4 / ArduPilot MAVFTP: the 12-byte header seq u16, session u8, opcode u8,
size u8, req_opcode u8, burst_complete u8, padding u8, offset u32, then data):
- TerminateSession, ResetSessions: ACK (there is nothing to close);
- opening, listing, creating, removing, renaming, checksumming a path: NAK FileNotFound;
- reading, writing, truncating in a session: NAK InvalidSession (none was ever opened);
- any other opcode: NAK UnknownCommand.
The reply goes to the requester, sequence number the request's + 1, same session.
"""

from __future__ import annotations

import struct
from typing import Any

from ..dialect import mavlink

MESSAGE_TYPE = "FILE_TRANSFER_PROTOCOL"
PAYLOAD_LEN = 251
_HEADER = struct.Struct("<HBBBBBBI")

# opcodes
TERMINATE_SESSION = 1
RESET_SESSIONS = 2
LIST_DIRECTORY = 3
OPEN_FILE_RO = 4
READ_FILE = 5
CREATE_FILE = 6
WRITE_FILE = 7
REMOVE_FILE = 8
CREATE_DIRECTORY = 9
REMOVE_DIRECTORY = 10
OPEN_FILE_WO = 11
TRUNCATE_FILE = 12
RENAME = 13
CALC_FILE_CRC32 = 14
BURST_READ_FILE = 15
LIST_DIRECTORY_WITH_TIME = 16
ACK = 128
NAK = 129

# NAK error codes
ERR_INVALID_SESSION = 4
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_NOT_FOUND = 10

_PATH_OPS = {
    LIST_DIRECTORY,
    OPEN_FILE_RO,
    CREATE_FILE,
    REMOVE_FILE,
    CREATE_DIRECTORY,
    REMOVE_DIRECTORY,
    OPEN_FILE_WO,
    RENAME,
    CALC_FILE_CRC32,
    LIST_DIRECTORY_WITH_TIME,
}
_SESSION_OPS = {READ_FILE, WRITE_FILE, TRUNCATE_FILE, BURST_READ_FILE}


def is_ftp(msg: Any) -> bool:
    return bool(msg.get_type() == MESSAGE_TYPE)


def _reply_to(opcode: int) -> tuple[int, bytes]:
    if opcode in (TERMINATE_SESSION, RESET_SESSIONS):
        return ACK, b""
    if opcode in _PATH_OPS:
        return NAK, bytes([ERR_FILE_NOT_FOUND])
    if opcode in _SESSION_OPS:
        return NAK, bytes([ERR_INVALID_SESSION])
    return NAK, bytes([ERR_UNKNOWN_COMMAND])


def answer_ftp(msg: Any, system_id: int, component_id: int) -> Any | None:
    """The reply to a FILE_TRANSFER_PROTOCOL request for this vehicle (target system ours or
    0, target component ours or 0), or None (not MAVFTP, not for us, or too short)."""
    if not is_ftp(msg):
        return None
    if msg.target_system not in (0, system_id) or msg.target_component not in (0, component_id):
        return None
    request = bytes(msg.payload)
    if len(request) < _HEADER.size:
        return None
    seq, session, opcode, _, _, _, _, _ = _HEADER.unpack_from(request)
    reply_opcode, data = _reply_to(opcode)
    header = _HEADER.pack((seq + 1) & 0xFFFF, session, reply_opcode, len(data), opcode, 0, 0, 0)
    payload = (header + data).ljust(PAYLOAD_LEN, b"\0")
    return mavlink.MAVLink_file_transfer_protocol_message(
        0, msg.get_srcSystem(), msg.get_srcComponent(), list(payload)
    )


def parse_reply(msg: Any) -> tuple[int, int, int, int, bytes]:
    """(seq, session, opcode, req_opcode, data) of a MAVFTP message (for tests and tools)."""
    payload = bytes(msg.payload)
    seq, session, opcode, size, req_opcode, _, _, _ = _HEADER.unpack_from(payload)
    return seq, session, opcode, req_opcode, payload[_HEADER.size : _HEADER.size + size]

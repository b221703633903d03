"""The one place that selects MAVLink 2 and the dialect.

pymavlink reads the MAVLINK20 environment variable when `mavutil` is first imported, so it is
set here, before that import, and every module of the bridge takes `mavlink` and `mavutil`
from this module instead of importing pymavlink itself.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # must precede the first import of mavutil

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

__all__ = ["mavlink", "mavutil"]


# -- PX4's events protocol (MAVLink common.xml, messages 410-411) ---------------------------
# pymavlink 2.4.50's generated dialects predate these messages; without them PX4's failsafe
# and arming-check reasons arrive as undecodable frames. They are defined here exactly as the
# generator would (field order, wire order, CRC extra from the XML definition) and registered
# with the dialect, so every link and the flight log decode them.
import struct as _struct
from typing import Any as _Any

MAVLINK_MSG_ID_EVENT = 410
MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE = 411
EVENT_ARGUMENTS_LEN = 40


class MAVLink_event_message(mavlink.MAVLink_message):
    """Event message (PX4 events protocol): id, sequence, log levels, packed arguments."""

    id = MAVLINK_MSG_ID_EVENT
    msgname = "EVENT"
    fieldnames = [
        "destination_component",
        "destination_system",
        "id",
        "event_time_boot_ms",
        "sequence",
        "log_levels",
        "arguments",
    ]
    ordered_fieldnames = [
        "id",
        "event_time_boot_ms",
        "sequence",
        "destination_component",
        "destination_system",
        "log_levels",
        "arguments",
    ]
    fieldtypes = ["uint8_t", "uint8_t", "uint32_t", "uint32_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {"event_time_boot_ms": "ms"}
    native_format = bytearray(b"<IIHBBBB")
    orders = [3, 4, 0, 1, 2, 5, 6]
    lengths = [1, 1, 1, 1, 1, 1, EVENT_ARGUMENTS_LEN]
    array_lengths = [0, 0, 0, 0, 0, 0, EVENT_ARGUMENTS_LEN]
    crc_extra = 160
    unpacker = _struct.Struct(f"<IIHBBB{EVENT_ARGUMENTS_LEN}B")
    instance_field = None
    instance_offset = -1

    def __init__(
        self,
        destination_component: int,
        destination_system: int,
        id: int,
        event_time_boot_ms: int,
        sequence: int,
        log_levels: int,
        arguments: _Any,
    ) -> None:
        mavlink.MAVLink_message.__init__(self, MAVLINK_MSG_ID_EVENT, "EVENT")
        self._fieldnames = MAVLink_event_message.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.destination_component = destination_component
        self.destination_system = destination_system
        self.id = id
        self.event_time_boot_ms = event_time_boot_ms
        self.sequence = sequence
        self.log_levels = log_levels
        args = list(arguments)[:EVENT_ARGUMENTS_LEN]
        self.arguments = args + [0] * (EVENT_ARGUMENTS_LEN - len(args))

    def pack(self, mav: _Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(
            self.id,
            self.event_time_boot_ms,
            self.sequence,
            self.destination_component,
            self.destination_system,
            self.log_levels,
            *self.arguments,
        )
        return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))


class MAVLink_current_event_sequence_message(mavlink.MAVLink_message):
    """The newest event sequence number (PX4 sends it every 3 s)."""

    id = MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE
    msgname = "CURRENT_EVENT_SEQUENCE"
    fieldnames = ["sequence", "flags"]
    ordered_fieldnames = ["sequence", "flags"]
    fieldtypes = ["uint16_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {"flags": "MAV_EVENT_CURRENT_SEQUENCE_FLAGS"}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HB")
    orders = [0, 1]
    lengths = [1, 1]
    array_lengths = [0, 0]
    crc_extra = 106
    unpacker = _struct.Struct("<HB")
    instance_field = None
    instance_offset = -1

    def __init__(self, sequence: int, flags: int) -> None:
        mavlink.MAVLink_message.__init__(self, MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE, self.msgname)
        self._fieldnames = MAVLink_current_event_sequence_message.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.sequence = sequence
        self.flags = flags

    def pack(self, mav: _Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.sequence, self.flags)
        return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))


for _cls in (MAVLink_event_message, MAVLink_current_event_sequence_message):
    mavlink.mavlink_map.setdefault(_cls.id, _cls)
mavlink.MAVLINK_MSG_ID_EVENT = MAVLINK_MSG_ID_EVENT
mavlink.MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE = MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE
mavlink.MAVLink_event_message = MAVLink_event_message
mavlink.MAVLink_current_event_sequence_message = MAVLink_current_event_sequence_message

"""Wire details both sides of the link share, written once.

- text fields (STATUSTEXT text, PARAM_VALUE / PARAM_SET param_id, DEBUG_VECT name): fixed-size
  char arrays, NUL-padded; decoded as UTF-8 up to the first NUL (invalid bytes replaced);
- parameter values: PX4 sends integer parameters bit-cast into the float field ("bytewise",
  which shows up as a subnormal float), ArduPilot converts them (C cast);
- the name of the load-angle vector this project's plant sends in DEBUG_VECT, and of the 3-D
  load array (DEBUG_FLOAT_ARRAY) its 3-D plant sends beside it, with that array's layout.
"""

from __future__ import annotations

import struct
from typing import Any

LOAD_VECTOR_NAME = "LOAD"
# The 3-D load (docs/flight-log.md): DEBUG_FLOAT_ARRAY "LOAD3", data[0:3] the cable direction
# (unit vector from the vehicle to the load) in NED, data[3:6] its rate [1/s] in NED,
# data[6] the cable tension [N]; the rest zero (MAVLink 2 truncates trailing zeros).
LOAD3_ARRAY_NAME = "LOAD3"
LOAD3_ARRAY_ID = 3
LOAD3_VALUES = 7
DEBUG_FLOAT_ARRAY_LEN = 58
STATUSTEXT_MAX_CHARS = 50
PARAM_ID_MAX_CHARS = 16
# ArduCopter GUID_OPTIONS bit 3 (value 8): SET_ATTITUDE_TARGET thrust is thrust, not a climb rate.
GUID_OPTIONS_THRUST_IS_THRUST = 8


def decode_text(value: Any) -> str:
    """A MAVLink char[] field as text: up to the first NUL, invalid UTF-8 replaced."""
    if isinstance(value, bytes | bytearray):
        value = bytes(value).split(b"\x00", 1)[0].decode("utf-8", errors="replace")
    return str(value).split("\x00", 1)[0]


def _is_subnormal(value: float) -> bool:
    return value != 0.0 and abs(value) < 1e-30


def param_from_wire(value: float, integer: bool) -> float:
    """A parameter's number from the wire's float: integers may come bit-cast (PX4's bytewise
    encoding, a subnormal on the wire) or converted (C cast); both read back as the integer."""
    if integer and _is_subnormal(value):
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return float(value)


def param_bytewise(value: float, integer: bool) -> float:
    """The float PX4 puts on the wire for a parameter: integers bit-cast into the float."""
    if not integer:
        return float(value)
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])

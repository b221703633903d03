"""The slung payload as its own MAVLink system, as ArduPilot's SITL payload simulation sends
it (`libraries/SITL/SIM_SlungPayload.cpp`): system id configurable (ArduPilot's
SIM_SLUP_SYSID, default 2), component 35 (MAV_COMP_ID_USER11).

- HEARTBEAT at 1 Hz: type airship, autopilot invalid, base mode 0, state 0;
- GLOBAL_POSITION_INT at 10 Hz: the payload's true position (lat / lon, altitude AMSL and
  above home in mm), its velocity in cm/s NED, heading 0;
- ATTITUDE at 10 Hz, always zero (the payload has no attitude).

The vehicle routes these frames to every link as they are (its own sequence numbers, never
signed with the vehicle's key), so they are packed here once, with the payload's ids and
sequence, and the same bytes go to every link.
"""

from __future__ import annotations

from typing import Any

from ..dialect import mavlink
from ..vehicle_state import Home
from .encode import global_position_int

PAYLOAD_COMPONENT_ID = mavlink.MAV_COMP_ID_USER11  # 35
DEFAULT_PAYLOAD_SYSTEM_ID = 2  # ArduPilot's SIM_SLUP_SYSID default


class PayloadEncoder:
    """Messages of the payload system `system_id`, packed to bytes with its own sequence."""

    def __init__(self, system_id: int, home: Home) -> None:
        self.system_id = system_id
        self.home = home
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=PAYLOAD_COMPONENT_ID)

    def pack(self, msg: Any) -> bytes:
        """The frame of `msg` from the payload system; the sequence number advances."""
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def heartbeat(self) -> Any:
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_AIRSHIP, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 0
        )

    def position(
        self,
        p_ned_m: tuple[float, float, float],
        v_ned_m_s: tuple[float, float, float],
        boot_ms: int,
    ) -> Any:
        return global_position_int(self.mav, self.home, p_ned_m, v_ned_m_s, boot_ms)

    def attitude(self, boot_ms: int) -> Any:
        return self.mav.attitude_encode(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

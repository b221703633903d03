"""The offboard side's wire for what ArduPilot asks of a client (and PX4 accepts too).

- Streams on request: ArduCopter streams almost nothing until asked. `message_interval_params`
  builds MAV_CMD_SET_MESSAGE_INTERVAL (per message, microseconds), `encode_request_data_stream`
  the older REQUEST_DATA_STREAM (per group of messages, Hz) for a vehicle that refuses the
  first. `MESSAGE_GROUPS` says which group carries which message.
- Terrain: the vehicle asks for terrain tiles with TERRAIN_REQUEST (ArduCopter's slung payload
  needs them to leave its "landed" state); `terrain_answers` builds the TERRAIN_DATA grids a
  ground station would send, for flat terrain at one height.
- What the vehicle applies: ATTITUDE_TARGET (ArduPilot reports the throttle it applies in
  `thrust`) and VFR_HUD (`throttle`, percent), for the hover-throttle calibration.
- Position targets: SET_POSITION_TARGET_LOCAL_NED (position + velocity, yaw), the autopilot's
  own position controller flying a reference (the load-blind baseline).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .dialect import mavlink

# REQUEST_DATA_STREAM groups (ArduPilot's SRn_* parameters) of the messages the offboard reads
# (EXTENDED_SYS_STATE is in none of ArduCopter's groups: SET_MESSAGE_INTERVAL only).
MESSAGE_GROUPS: dict[str, int] = {
    "ATTITUDE": mavlink.MAV_DATA_STREAM_EXTRA1,
    "ATTITUDE_QUATERNION": mavlink.MAV_DATA_STREAM_EXTRA1,
    "LOCAL_POSITION_NED": mavlink.MAV_DATA_STREAM_POSITION,
    "GLOBAL_POSITION_INT": mavlink.MAV_DATA_STREAM_POSITION,
    "SYS_STATUS": mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
    "ATTITUDE_TARGET": mavlink.MAV_DATA_STREAM_EXTRA1,
    "VFR_HUD": mavlink.MAV_DATA_STREAM_EXTRA2,
    "HOME_POSITION": mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
    "TERRAIN_REQUEST": mavlink.MAV_DATA_STREAM_EXTRA3,  # with TERRAIN_REPORT
}
CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
TERRAIN_GRID_POINTS = 16  # one TERRAIN_DATA carries a 4 x 4 block
TERRAIN_MASK_BITS = 56  # TERRAIN_REQUEST asks for up to 56 blocks (7 x 8)
ATTITUDE_TARGET_IGNORE_RATES = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
# SET_POSITION_TARGET_LOCAL_NED: use position, velocity and yaw; ignore accelerations and
# the yaw rate.
POSITION_TARGET_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


def message_id(name: str) -> int:
    """The numeric id of a message by name (KeyError for an unknown name)."""
    return int(getattr(mavlink, f"MAVLINK_MSG_ID_{name}"))


def message_interval_params(name: str, rate_hz: float) -> tuple[float, ...]:
    """MAV_CMD_SET_MESSAGE_INTERVAL: param1 the message id, param2 the interval in us."""
    return (float(message_id(name)), 1e6 / rate_hz)


def encode_request_data_stream(
    group: int, rate_hz: float, *, target_system: int = 1, target_component: int = 1
) -> Any:
    """REQUEST_DATA_STREAM: start one group of messages at a rate (whole Hz, at least 1)."""
    return mavlink.MAVLink_request_data_stream_message(
        target_system, target_component, group, max(1, round(rate_hz)), 1
    )


@dataclass(frozen=True)
class TerrainRequest:
    """The vehicle asks for terrain around (lat, lon): one 4 x 4 block per bit of `mask`."""

    lat_e7: int
    lon_e7: int
    grid_spacing_m: int
    mask: int

    @property
    def blocks(self) -> list[int]:
        return [bit for bit in range(TERRAIN_MASK_BITS) if self.mask >> bit & 1]


@dataclass(frozen=True)
class AppliedThrottle:
    """The throttle the vehicle says it applies (0..1): ATTITUDE_TARGET or VFR_HUD."""

    t_boot_s: float | None  # None: VFR_HUD carries no time
    throttle: float
    source: str  # the message it came from


def decode(kind: str, msg: Any) -> TerrainRequest | AppliedThrottle | None:
    """TERRAIN_REQUEST, ATTITUDE_TARGET and VFR_HUD from the vehicle; None otherwise."""
    if kind == "TERRAIN_REQUEST":
        return TerrainRequest(int(msg.lat), int(msg.lon), int(msg.grid_spacing), int(msg.mask))
    if kind == "ATTITUDE_TARGET" and math.isfinite(float(msg.thrust)):
        return AppliedThrottle(msg.time_boot_ms / 1e3, float(msg.thrust), kind)
    if kind == "VFR_HUD":
        return AppliedThrottle(None, float(msg.throttle) / 100.0, kind)
    return None


def terrain_answers(request: TerrainRequest, height_amsl_m: float) -> list[Any]:
    """TERRAIN_DATA for every block asked for: flat terrain at `height_amsl_m` (metres)."""
    height = max(-32768, min(32767, round(height_amsl_m)))
    return [
        mavlink.MAVLink_terrain_data_message(
            request.lat_e7,
            request.lon_e7,
            request.grid_spacing_m,
            bit,
            [height] * TERRAIN_GRID_POINTS,
        )
        for bit in request.blocks
    ]


def encode_position_target(
    p_ned_m: tuple[float, float, float],
    v_ned_m_s: tuple[float, float, float],
    yaw_ned_rad: float,
    stamp_ms: int,
    *,
    target_system: int = 1,
    target_component: int = 1,
) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED: a position and velocity target in the local NED frame."""
    return mavlink.MAVLink_set_position_target_local_ned_message(
        max(0, min(2**32 - 1, stamp_ms)),
        target_system,
        target_component,
        mavlink.MAV_FRAME_LOCAL_NED,
        POSITION_TARGET_MASK,
        *p_ned_m,
        *v_ned_m_s,
        0.0,
        0.0,
        0.0,
        yaw_ned_rad,
        0.0,
    )

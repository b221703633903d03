"""Incoming MAVLink -> the vehicle side's typed events (`mavlink_bridge.vehicle_events`).

Commands (COMMAND_LONG) addressed to another system or component are dropped; unused params
may be NaN (MAVSDK sends them so). SET_ATTITUDE_TARGET keeps its target ids so the autopilot
can reject a wrong target visibly. Anything not understood comes back as `Ignored`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from ..dialect import mavlink
from ..modes import Flavour, describe_request, mode_from_command, mode_from_custom_mode
from ..vehicle_events import (
    ArmRequest,
    AttitudeSetpoint,
    DataStreamRequest,
    EchoRequest,
    Event,
    Ignored,
    LandRequest,
    ModeRequest,
    ParamListRequest,
    ParamReadRequest,
    ParamSetRequest,
    Peer,
    PeerBeacon,
    PositionTarget,
    Stream,
    StreamGroup,
    StreamIntervalRequest,
    StreamRequest,
    TakeoffRequest,
    TerrainData,
    UnsupportedCommand,
)
from ..wire import decode_text, param_from_wire

# The vehicle's telemetry streams by message id (SET_MESSAGE_INTERVAL / REQUEST_MESSAGE).
STREAM_MESSAGE_IDS: dict[Stream, int] = {
    Stream.EULER_ANGLES: mavlink.MAVLINK_MSG_ID_ATTITUDE,
    Stream.QUATERNION: mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    Stream.LOCAL_NED: mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    Stream.LOAD_ANGLE: mavlink.MAVLINK_MSG_ID_DEBUG_VECT,
    Stream.LOAD_DIRECTION: mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
    Stream.IMU: mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
    Stream.LIVENESS: mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    Stream.GLOBAL_FIX: mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    Stream.HOME: mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    Stream.HEALTH: mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    Stream.EXTENDED_STATE: mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    Stream.EVENT_SEQUENCE: mavlink.MAVLINK_MSG_ID_CURRENT_EVENT_SEQUENCE,
    Stream.VERSION: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    Stream.ATTITUDE_DEMAND: mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,
    Stream.HUD: mavlink.MAVLINK_MSG_ID_VFR_HUD,
    Stream.TERRAIN: mavlink.MAVLINK_MSG_ID_TERRAIN_REQUEST,
}
# ArduPilot's stream groups by REQUEST_DATA_STREAM id (MAV_DATA_STREAM_*; 0 = all).
STREAM_GROUP_IDS: dict[StreamGroup, int] = {
    StreamGroup.RAW_SENSORS: mavlink.MAV_DATA_STREAM_RAW_SENSORS,
    StreamGroup.EXTENDED_STATUS: mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
    StreamGroup.RADIO: mavlink.MAV_DATA_STREAM_RC_CHANNELS,
    StreamGroup.RAW_CONTROLLER: mavlink.MAV_DATA_STREAM_RAW_CONTROLLER,
    StreamGroup.POSITION: mavlink.MAV_DATA_STREAM_POSITION,
    StreamGroup.EXTRA1: mavlink.MAV_DATA_STREAM_EXTRA1,
    StreamGroup.EXTRA2: mavlink.MAV_DATA_STREAM_EXTRA2,
    StreamGroup.EXTRA3: mavlink.MAV_DATA_STREAM_EXTRA3,
}
_GROUP_BY_ID = {v: k for k, v in STREAM_GROUP_IDS.items()}
# SET_POSITION_TARGET_LOCAL_NED type_mask bits: position, velocity, acceleration ignored.
_POS_IGNORE = 0b111
_VEL_IGNORE = 0b111 << 3
_ACC_IGNORE = 0b111 << 6
_STREAM_BY_ID = {v: k for k, v in STREAM_MESSAGE_IDS.items()}

TYPE_MASK_IGNORE_THRUST = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
TYPE_MASK_IGNORE_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
FORCE_ARM_MAGIC = 21196.0
SET_MODE_ACK_COMMAND = mavlink.MAVLINK_MSG_ID_SET_MODE  # ArduPilot acknowledges SET_MODE so


class VehicleDecoder:
    """Turns received messages into events for vehicle `system_id`/`component_id`.

    `param_is_integer(name)` tells how to read a PARAM_SET value (None: unknown name).
    """

    def __init__(
        self,
        flavour: Flavour,
        *,
        system_id: int = 1,
        component_id: int = 1,
        param_is_integer: Callable[[str], bool | None] = lambda name: None,
    ) -> None:
        self.flavour = flavour
        self.system_id = system_id
        self.component_id = component_id
        self.param_is_integer = param_is_integer

    def _for_us(self, target_system: int, target_component: int) -> bool:
        return target_system in (0, self.system_id) and target_component in (
            0,
            self.component_id,
        )

    def decode(self, msg: Any) -> Event | None:
        """The event a message means, or None if it is not for this vehicle."""
        kind = msg.get_type()
        peer = Peer(int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        handler = _HANDLERS.get(kind)
        if handler is None:
            return Ignored(kind)
        return handler(self, msg, peer)

    # -- handlers ----------------------------------------------------------------------------
    def _command_long(self, msg: Any, peer: Peer) -> Event | None:
        if not self._for_us(msg.target_system, msg.target_component):
            return None
        cmd = int(msg.command)
        p = [float(v) for v in (msg.param1, msg.param2, msg.param3, msg.param4)]
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
                return UnsupportedCommand(peer, cmd, denied=True)
            return ArmRequest(
                arm=p[0] == 1.0, force=p[1] == FORCE_ARM_MAGIC, peer=peer, command=cmd
            )
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            base = p[0]
            custom = math.isfinite(base) and int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            mode = mode_from_command(self.flavour, p[1], p[2]) if custom else None
            requested = describe_request(self.flavour, p[1], p[2])
            return ModeRequest(mode=mode, requested=requested, peer=peer, command=cmd)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            stream = _STREAM_BY_ID.get(int(p[0])) if math.isfinite(p[0]) else None
            interval_us = p[1]
            interval_s: float | None
            if not math.isfinite(interval_us) or interval_us == 0:
                interval_s = None
            elif interval_us < 0:
                interval_s = math.inf
            else:
                interval_s = interval_us * 1e-6
            return StreamIntervalRequest(stream, interval_s, peer, cmd)
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            stream = _STREAM_BY_ID.get(int(p[0])) if math.isfinite(p[0]) else None
            return StreamRequest(stream, peer, cmd)
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            p7 = float(msg.param7)
            return TakeoffRequest(p7 if math.isfinite(p7) else None, peer, cmd)
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return LandRequest(peer, cmd)
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return StreamRequest(Stream.VERSION, peer, cmd)
        return UnsupportedCommand(peer, cmd)

    def _set_mode(self, msg: Any, peer: Peer) -> Event | None:
        if msg.target_system not in (0, self.system_id):
            return None
        custom = int(msg.base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        mode = mode_from_custom_mode(self.flavour, int(msg.custom_mode)) if custom else None
        return ModeRequest(mode, f"custom mode {msg.custom_mode}", peer, SET_MODE_ACK_COMMAND)

    def _attitude_target(self, msg: Any, peer: Peer) -> Event:
        mask = int(msg.type_mask)
        q = None if mask & TYPE_MASK_IGNORE_ATTITUDE else tuple(float(c) for c in msg.q)
        thrust = None if mask & TYPE_MASK_IGNORE_THRUST else float(msg.thrust)
        return AttitudeSetpoint(
            stamp_ms=int(msg.time_boot_ms),
            q_wxyz=q,
            thrust=thrust,
            to_system=int(msg.target_system),
            to_component=int(msg.target_component),
            peer=peer,
        )

    def _param_request_list(self, msg: Any, peer: Peer) -> Event | None:
        if not self._for_us(msg.target_system, msg.target_component):
            return None
        return ParamListRequest(peer)

    def _param_request_read(self, msg: Any, peer: Peer) -> Event | None:
        if not self._for_us(msg.target_system, msg.target_component):
            return None
        index = int(msg.param_index)
        name = decode_text(msg.param_id) if index < 0 else None
        return ParamReadRequest(name=name, index=index, peer=peer)

    def _param_set(self, msg: Any, peer: Peer) -> Event | None:
        if not self._for_us(msg.target_system, msg.target_component):
            return None
        name = decode_text(msg.param_id)
        integer = self.param_is_integer(name)
        value = param_from_wire(float(msg.param_value), bool(integer))
        return ParamSetRequest(name=name, value=value, peer=peer)

    def _ping(self, msg: Any, peer: Peer) -> Event | None:
        if msg.target_system != 0 or msg.target_component != 0:
            return None  # an answer to someone's ping, not a request
        return EchoRequest(peer, (int(msg.seq), int(msg.time_usec)), "ping")

    def _timesync(self, msg: Any, peer: Peer) -> Event | None:
        if int(msg.tc1) != 0:
            return None  # an answer
        return EchoRequest(peer, (int(msg.ts1),), "timesync")

    def _heartbeat(self, msg: Any, peer: Peer) -> Event:
        return PeerBeacon(peer)

    # -- ArduPilot only (PX4 ignores these, as before) ---------------------------------------
    def _request_data_stream(self, msg: Any, peer: Peer) -> Event | None:
        if self.flavour is not Flavour.ARDUPILOT:
            return Ignored(msg.get_type())
        if not self._for_us(msg.target_system, msg.target_component):
            return None
        stream_id = int(msg.req_stream_id)
        group = _GROUP_BY_ID.get(stream_id)
        if group is None and stream_id != mavlink.MAV_DATA_STREAM_ALL:
            return Ignored(f"REQUEST_DATA_STREAM {stream_id}")
        start = int(msg.start_stop)
        if start not in (0, 1):
            return Ignored("REQUEST_DATA_STREAM start_stop")
        rate = float(msg.req_message_rate) if start == 1 else 0.0
        return DataStreamRequest(group, rate, peer)

    def _position_target(self, msg: Any, peer: Peer) -> Event:
        # both flavours: ArduCopter GUIDED and PX4 OFFBOARD fly position targets
        mask = int(msg.type_mask)
        pos = None if mask & _POS_IGNORE else (float(msg.x), float(msg.y), float(msg.z))
        vel = None if mask & _VEL_IGNORE else (float(msg.vx), float(msg.vy), float(msg.vz))
        frame_ok = int(msg.coordinate_frame) == mavlink.MAV_FRAME_LOCAL_NED
        values = [c for v in (pos, vel) if v is not None for c in v]
        valid = frame_ok and pos is not None and all(math.isfinite(c) for c in values)
        return PositionTarget(
            p_ned_m=pos,
            v_ned_m_s=vel,
            valid=valid,
            to_system=int(msg.target_system),
            to_component=int(msg.target_component),
            peer=peer,
        )

    def _terrain_data(self, msg: Any, peer: Peer) -> Event:
        if self.flavour is not Flavour.ARDUPILOT:
            return Ignored(msg.get_type())
        return TerrainData(
            lat_e7=int(msg.lat),
            lon_e7=int(msg.lon),
            grid_spacing_m=int(msg.grid_spacing),
            gridbit=int(msg.gridbit),
            heights_m=tuple(int(h) for h in msg.data),
            peer=peer,
        )


_HANDLERS: dict[str, Callable[[VehicleDecoder, Any, Peer], Event | None]] = {
    "COMMAND_LONG": VehicleDecoder._command_long,
    "SET_MODE": VehicleDecoder._set_mode,
    "SET_ATTITUDE_TARGET": VehicleDecoder._attitude_target,
    "PARAM_REQUEST_LIST": VehicleDecoder._param_request_list,
    "PARAM_REQUEST_READ": VehicleDecoder._param_request_read,
    "PARAM_SET": VehicleDecoder._param_set,
    "PING": VehicleDecoder._ping,
    "TIMESYNC": VehicleDecoder._timesync,
    "HEARTBEAT": VehicleDecoder._heartbeat,
    "REQUEST_DATA_STREAM": VehicleDecoder._request_data_stream,
    "SET_POSITION_TARGET_LOCAL_NED": VehicleDecoder._position_target,
    "TERRAIN_DATA": VehicleDecoder._terrain_data,
}

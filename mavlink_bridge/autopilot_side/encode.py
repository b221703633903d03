"""The vehicle's outgoing MAVLink: telemetry streams, acknowledgements, parameters, texts.

Every stamped message carries the plant's boot clock (`boot_ms`), the same value for all
messages of one state bundle (DEBUG_VECT's time_usec = boot_ms * 1000 exactly).
Frames: model -> NED / FRD through `slung_load_model.frames` only. The vehicle's state comes
as any `VehicleKinematics` (the plant's `Truth` and `Truth3dView` are). Telemetry is 3-D:
ATTITUDE and ATTITUDE_QUATERNION carry roll, pitch and yaw with the body rates,
LOCAL_POSITION_NED and GLOBAL_POSITION_INT the East axis; a planar vehicle reports zeros
there. The load goes out twice: DEBUG_VECT "LOAD" (the planar angle, its rate, the tension:
the x-z-plane projection) and, from a 3-D vehicle, DEBUG_FLOAT_ARRAY "LOAD3" (the cable
direction and its rate in NED, the tension; `mavlink_bridge.wire`).
"""

from __future__ import annotations

import math
from typing import Any

from slung_load_model import frames

from .. import px4_events
from ..dialect import mavlink
from ..modes import Flavour, FlightMode, wire_mode
from ..vehicle_events import Result, Severity, Stream
from ..vehicle_state import Home, LandedState, VehicleKinematics, VehicleStatus
from ..wire import (
    DEBUG_FLOAT_ARRAY_LEN,
    LOAD3_ARRAY_ID,
    LOAD3_ARRAY_NAME,
    LOAD_VECTOR_NAME,
    STATUSTEXT_MAX_CHARS,
    param_bytewise,
)

# Where the local origin sits on Earth: PX4 SITL's default home, with home 10 m below the
# origin (the vehicle starts airborne at the scenario's z).
EARTH_RADIUS_M = 6_378_137.0

_RESULTS = {
    Result.ACCEPTED: mavlink.MAV_RESULT_ACCEPTED,
    Result.TEMPORARILY_REJECTED: mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
    Result.DENIED: mavlink.MAV_RESULT_DENIED,
    Result.UNSUPPORTED: mavlink.MAV_RESULT_UNSUPPORTED,
    Result.FAILED: mavlink.MAV_RESULT_FAILED,
}

_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_GEOFENCE
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)

_PX4_AUTO_FLAGS = (
    mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
)
_MANUAL_FLAGS = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_MODE_FLAGS: dict[FlightMode, int] = {
    FlightMode.MANUAL: _MANUAL_FLAGS,
    FlightMode.STABILIZED: _MANUAL_FLAGS,
    FlightMode.ACRO: mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    FlightMode.ALTITUDE_HOLD: _MANUAL_FLAGS,
    FlightMode.POSITION: _MANUAL_FLAGS | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED,
    FlightMode.LOITER: _PX4_AUTO_FLAGS,
    FlightMode.RETURN: _PX4_AUTO_FLAGS,
    FlightMode.LAND: _PX4_AUTO_FLAGS,
    FlightMode.GUIDED: _PX4_AUTO_FLAGS,
    FlightMode.OFFBOARD: _PX4_AUTO_FLAGS,
}

# ArduCopter modes that run its horizontal position controller (base mode GUIDED_ENABLED).
_ARDUPILOT_POSITION_MODES = (
    FlightMode.GUIDED,
    FlightMode.LOITER,
    FlightMode.POSITION,
    FlightMode.RETURN,
    FlightMode.LAND,
)

# Firmware versions announced: major << 24 | minor << 16 | patch << 8 | type (official)
_FW_VERSION = {Flavour.PX4: (1, 16, 0), Flavour.ARDUPILOT: (4, 7, 0)}
_LANDED_STATES = {
    LandedState.ON_GROUND: mavlink.MAV_LANDED_STATE_ON_GROUND,
    LandedState.IN_AIR: mavlink.MAV_LANDED_STATE_IN_AIR,
    LandedState.TAKEOFF: mavlink.MAV_LANDED_STATE_TAKEOFF,
    LandedState.LANDING: mavlink.MAV_LANDED_STATE_LANDING,
}


class VehicleEncoder:
    """Builds the vehicle's messages with `mav` (a link's pymavlink MAVLink object)."""

    def __init__(self, mav: Any, flavour: Flavour, home: Home | None = None) -> None:
        self.mav = mav
        self.flavour = flavour
        self.home = home or Home()
        self.event_sequence = 0  # the newest event sent (CURRENT_EVENT_SEQUENCE)

    # -- telemetry ---------------------------------------------------------------------------
    def stream(
        self, stream: Stream, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int
    ) -> Any:
        """One message of a stream, for the vehicle's state now."""
        return _ENCODERS[stream](self, vehicle, status, boot_ms)

    def _liveness(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        if self.flavour is Flavour.ARDUPILOT:
            return self._ardupilot_heartbeat(status)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _MODE_FLAGS.get(status.mode, 0)
        if status.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if status.motors_stopped:
            state = mavlink.MAV_STATE_EMERGENCY
        elif status.armed:
            state = mavlink.MAV_STATE_ACTIVE
        else:
            state = mavlink.MAV_STATE_STANDBY
        autopilot = (
            mavlink.MAV_AUTOPILOT_PX4
            if self.flavour is Flavour.PX4
            else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        )
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR,
            autopilot,
            base,
            wire_mode(self.flavour, status.mode).custom_mode,
            state,
        )

    def _ardupilot_heartbeat(self, status: VehicleStatus) -> Any:
        """ArduCopter's heartbeat (GCS_MAVLINK_Copter): base mode STABILIZE | MANUAL_INPUT |
        CUSTOM_MODE, GUIDED while its horizontal position controller runs, SAFETY_ARMED when
        armed; state CRITICAL in a failsafe, STANDBY on the ground, else ACTIVE."""
        base = (
            mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        )
        if status.mode in _ARDUPILOT_POSITION_MODES:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if status.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if status.motors_stopped:
            state = mavlink.MAV_STATE_EMERGENCY
        elif status.failsafe:
            state = mavlink.MAV_STATE_CRITICAL
        elif status.landed_state is LandedState.ON_GROUND:
            state = mavlink.MAV_STATE_STANDBY
        else:
            state = mavlink.MAV_STATE_ACTIVE
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            wire_mode(self.flavour, status.mode).custom_mode,
            state,
        )

    def _euler(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        pitch = frames.theta_to_pitch_frd(vehicle.theta_rad)
        yaw = frames.yaw_model_to_ned(vehicle.yaw_rad)
        p, q, r = vehicle.body_rates_frd_rad_s
        return self.mav.attitude_encode(boot_ms, vehicle.roll_rad, pitch, yaw, p, q, r)

    def _quaternion(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        w, x, y, z = vehicle.attitude_q_wxyz
        p, q, r = vehicle.body_rates_frd_rad_s
        return self.mav.attitude_quaternion_encode(
            boot_ms, w, x, y, z, p, q, r, [0.0, 0.0, 0.0, 0.0]
        )

    def _local_ned(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        pos = frames.model3_to_ned(vehicle.x_m, vehicle.y_m, vehicle.z_m)
        vel = frames.model3_to_ned(vehicle.vx_m_s, vehicle.vy_m_s, vehicle.vz_m_s)
        return self.mav.local_position_ned_encode(
            boot_ms, pos.north_m, pos.east_m, pos.down_m, vel.north_m, vel.east_m, vel.down_m
        )

    def _load(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        return self.mav.debug_vect_encode(
            LOAD_VECTOR_NAME.encode(),
            boot_ms * 1000,
            vehicle.phi_rad,
            vehicle.omega_rad_s,
            vehicle.tension_n,
        )

    def _load3(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        q = frames.model3_to_ned(*vehicle.load_direction)
        qd = frames.model3_to_ned(*vehicle.load_direction_rate_1_s)
        values = [q.north_m, q.east_m, q.down_m, qd.north_m, qd.east_m, qd.down_m]
        values.append(vehicle.tension_n)
        data = values + [0.0] * (DEBUG_FLOAT_ARRAY_LEN - len(values))
        return self.mav.debug_float_array_encode(
            boot_ms * 1000, LOAD3_ARRAY_NAME.encode(), LOAD3_ARRAY_ID, data
        )

    def _imu(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        """HIGHRES_IMU: the accelerometer's specific force [m/s^2] and the body rates [rad/s]
        in FRD. A vehicle without an accelerometer reading (no `specific_force_frd_m_s2`)
        sends the gyro alone, its accelerations NaN and marked not updated."""
        f = getattr(vehicle, "specific_force_frd_m_s2", None)
        p, q, r = vehicle.body_rates_frd_rad_s
        nan = math.nan
        ax, ay, az = (nan, nan, nan) if f is None else (float(f[0]), float(f[1]), float(f[2]))
        updated = _IMU_GYRO_BITS | (0 if f is None else _IMU_ACCEL_BITS)
        return self.mav.highres_imu_encode(
            boot_ms * 1000, ax, ay, az, p, q, r, nan, nan, nan, nan, nan, nan, nan, updated
        )

    def _global(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        pos = frames.model3_to_ned(vehicle.x_m, vehicle.y_m, vehicle.z_m)
        vel = frames.model3_to_ned(vehicle.vx_m_s, vehicle.vy_m_s, vehicle.vz_m_s)
        heading_cdeg = round(math.degrees(frames.yaw_model_to_ned(vehicle.yaw_rad)) * 100) % 36000
        return global_position_int(
            self.mav,
            self.home,
            (pos.north_m, pos.east_m, pos.down_m),
            (vel.north_m, vel.east_m, vel.down_m),
            boot_ms,
            heading_cdeg,
        )

    def _home(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        return self.mav.home_position_encode(
            round(self.home.latitude_deg * 1e7),
            round(self.home.longitude_deg * 1e7),
            round(self.home.altitude_amsl_m * 1000),
            0.0,
            0.0,
            self.home.below_origin_m,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            boot_ms * 1000,
        )

    def _health(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        health = _SENSORS
        if status.motors_stopped:
            health &= ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        return self.mav.sys_status_encode(
            _SENSORS, _SENSORS, health, 100, 16_200, 1_200, 90, 0, 0, 0, 0, 0, 0
        )

    def _extended(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        return self.mav.extended_sys_state_encode(
            mavlink.MAV_VTOL_STATE_UNDEFINED, _LANDED_STATES[status.landed_state]
        )

    def _event_sequence(
        self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int
    ) -> Any:
        return mavlink.MAVLink_current_event_sequence_message(self.event_sequence, 0)

    def _version(self, vehicle: VehicleKinematics, status: VehicleStatus, boot_ms: int) -> Any:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | (
                mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                if self.flavour is Flavour.PX4
                else mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            )
        )
        major, minor, patch = _FW_VERSION[self.flavour]
        version = (
            (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
        )
        zeros = [0] * 8
        return self.mav.autopilot_version_encode(
            caps, version, 0, 0, 0, zeros, zeros, zeros, 0, 0, 1, [0] * 18
        )

    # -- ArduCopter only ---------------------------------------------------------------------
    def attitude_target(self, q_wxyz: tuple[float, ...], throttle: float, boot_ms: int) -> Any:
        """ATTITUDE_TARGET as ArduCopter sends it: the attitude target and the throttle it
        applies (0..1, before its angle boost), nothing ignored."""
        return self.mav.attitude_target_encode(boot_ms, 0, list(q_wxyz), 0.0, 0.0, 0.0, throttle)

    def hud(self, vehicle: VehicleKinematics, motor_throttle: float) -> Any:
        """VFR_HUD as ArduCopter sends it: ground speed as airspeed (no wind), heading in
        degrees, the motors' throttle in %, altitude AMSL, climb rate (up +)."""
        pos = frames.model3_to_ned(vehicle.x_m, vehicle.y_m, vehicle.z_m)
        vel = frames.model3_to_ned(vehicle.vx_m_s, vehicle.vy_m_s, vehicle.vz_m_s)
        speed = math.hypot(vel.north_m, vel.east_m)
        heading = round(math.degrees(frames.yaw_model_to_ned(vehicle.yaw_rad))) % 360
        alt = self.home.altitude_amsl_m + self.home.below_origin_m - pos.down_m
        throttle = max(0, min(100, round(motor_throttle * 100)))
        return self.mav.vfr_hud_encode(speed, speed, heading, throttle, alt, -vel.down_m)

    def terrain_request(self, lat_e7: int, lon_e7: int, spacing_m: int, mask: int) -> Any:
        """A request for the 4 x 4 blocks of one terrain grid that are still missing."""
        return self.mav.terrain_request_encode(lat_e7, lon_e7, spacing_m, mask)

    def terrain_report(
        self, lat_e7: int, lon_e7: int, spacing_m: int, terrain_height_m: float,
        current_height_m: float, pending: int, loaded: int,
    ) -> Any:  # fmt: skip
        """TERRAIN_REPORT: spacing 0 while the terrain under the vehicle is unknown."""
        return self.mav.terrain_report_encode(
            lat_e7, lon_e7, spacing_m, terrain_height_m, current_height_m, pending, loaded
        )

    # -- answers -----------------------------------------------------------------------------
    def ack(self, command: int, result: Result, to_system: int, to_component: int) -> Any:
        return self.mav.command_ack_encode(command, _RESULTS[result], 0, 0, to_system, to_component)

    def parameter(self, name: str, value: float, integer: bool, index: int, count: int) -> Any:
        px4 = self.flavour is Flavour.PX4
        wire_value = param_bytewise(value, integer) if px4 else float(value)
        kind = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
        return self.mav.param_value_encode(name.encode("ascii"), wire_value, kind, count, index)

    def event(self, event: px4_events.Event, boot_ms: int) -> Any:
        """A PX4 event (EVENT, broadcast), as PX4's SendProtocol sends it."""
        self.event_sequence = event.sequence
        return mavlink.MAVLink_event_message(
            0, 0, event.id, boot_ms, event.sequence, event.log_levels, list(event.arguments)
        )

    def text(self, severity: Severity, text: str) -> Any:
        raw = text.encode("ascii", errors="replace")[:STATUSTEXT_MAX_CHARS]
        return self.mav.statustext_encode(int(severity), raw, 0, 0)

    def echo(self, kind: str, payload: tuple[int, ...], to_system: int, to_component: int,
             boot_us: int) -> Any | None:  # fmt: skip
        """The answer to a ping (same seq and time) or a timesync request (our time in ns)."""
        if kind == "ping":
            seq, time_usec = payload
            return self.mav.ping_encode(time_usec, seq, to_system, to_component)
        if kind == "timesync":
            (ts1,) = payload
            return self.mav.timesync_encode(boot_us * 1000, ts1)
        return None


def global_position_int(
    mav: Any,
    home: Home,
    p_ned_m: tuple[float, float, float],
    v_ned_m_s: tuple[float, float, float],
    boot_ms: int,
    heading_cdeg: int = 0,
) -> Any:
    """GLOBAL_POSITION_INT of a point `p_ned_m` from the local origin (home `home`); heading
    in centidegrees (0 for a payload, as ArduPilot's)."""
    north, east, down = p_ned_m
    lat, lon = latlon_of(home, north, east)
    relative_m = home.below_origin_m - down
    return mav.global_position_int_encode(
        boot_ms,
        round(lat * 1e7),
        round(lon * 1e7),
        round((home.altitude_amsl_m + relative_m) * 1000),
        round(relative_m * 1000),
        _cm_s(v_ned_m_s[0]),
        _cm_s(v_ned_m_s[1]),
        _cm_s(v_ned_m_s[2]),
        heading_cdeg,
    )


def latlon_of(home: Home, north_m: float, east_m: float) -> tuple[float, float]:
    """Latitude and longitude [deg] of a point north / east of the local origin (flat Earth)."""
    lat = home.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.longitude_deg + math.degrees(
        east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg)))
    )
    return lat, lon


_IMU_ACCEL_BITS = 0b000111  # HIGHRES_IMU fields_updated: xacc, yacc, zacc
_IMU_GYRO_BITS = 0b111000  # xgyro, ygyro, zgyro


def _cm_s(v_m_s: float) -> int:
    return max(-32768, min(32767, round(v_m_s * 100)))


_ENCODERS = {
    Stream.LIVENESS: VehicleEncoder._liveness,
    Stream.EULER_ANGLES: VehicleEncoder._euler,
    Stream.QUATERNION: VehicleEncoder._quaternion,
    Stream.LOCAL_NED: VehicleEncoder._local_ned,
    Stream.LOAD_ANGLE: VehicleEncoder._load,
    Stream.LOAD_DIRECTION: VehicleEncoder._load3,
    Stream.IMU: VehicleEncoder._imu,
    Stream.GLOBAL_FIX: VehicleEncoder._global,
    Stream.HOME: VehicleEncoder._home,
    Stream.HEALTH: VehicleEncoder._health,
    Stream.EXTENDED_STATE: VehicleEncoder._extended,
    Stream.EVENT_SEQUENCE: VehicleEncoder._event_sequence,
    Stream.VERSION: VehicleEncoder._version,
}

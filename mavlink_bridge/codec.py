"""The offboard side's MAVLink codec: telemetry -> model-frame state, command -> setpoint.

The only module on the offboard side that spells MAVLink message and field names. It turns

- ATTITUDE (or ATTITUDE_QUATERNION), LOCAL_POSITION_NED and DEBUG_VECT ``LOAD`` into a
  `StateEstimate` in the model frame (x North, z UP, theta > 0 = nose down; see `frames`),
  closing a "bundle" when the LOAD vector arrives (the plant sends it last, same stamp). A
  vehicle without the load sensor (a stock PX4) never sends it: once the newest load vector
  is LOAD_MISSING_AFTER_S older than the position (or none came in that long), each
  LOCAL_POSITION_NED closes the bundle instead, with the load flagged as lost, so the
  offboard keeps its clock and its (hold) setpoints going;
- HEARTBEAT, PARAM_VALUE, COMMAND_ACK, STATUSTEXT (trailing whitespace stripped: PX4's
  copies of its events end in a tab), EXTENDED_SYS_STATE (landed state), HOME_POSITION and
  GLOBAL_POSITION_INT (altitudes) and TIMESYNC answers (the round trip) into small typed
  records, and PX4's EVENT (410) into a `px4_events.Event`;
- in 3-D (beside the planar fields, which stay the x-z-plane projection): roll and yaw from
  the attitude, East from LOCAL_POSITION_NED and the cable direction and its rate from
  DEBUG_FLOAT_ARRAY ``LOAD3`` (a 3-D vehicle sends it just before LOAD, same stamp) give
  `StateEstimate.x3`, the exact 3-D state (`layout3d.S3`, model frame x North, y West, z up);
  a vehicle without LOAD3 (the planar plant) gets its cable from LOAD, in the x-z plane;
- HIGHRES_IMU (or, where the autopilot streams only that, SCALED_IMU in milli-g) into the
  accelerometer's specific force in body FRD [m/s^2] (`StateEstimate.specific_force_frd_m_s2`,
  None before any or when the message marks the accelerations not updated): what a load
  estimator needs beside attitude, position and velocity;
- a command (theta [rad], T [N]) into SET_ATTITUDE_TARGET: the quaternion from the pitch
  (3-D: `encode_attitude_target3` from roll, pitch and the NED yaw), the thrust normalised
  so that the vehicle's hover thrust maps to the autopilot's hover
  throttle (MPC_THR_HOVER / MOT_THST_HOVER), linear through zero, clamped to [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from slung_load_model import frames
from slung_load_model.layout3d import NX3

from . import ardupilot_wire
from .ardupilot_wire import AppliedThrottle, TerrainRequest
from .dialect import mavlink
from .errors import CodecError
from .flight_log import FlightLog, decoded_topic
from .px4_events import Event
from .vehicle_state import LandedState
from .wire import (
    LOAD3_ARRAY_NAME,
    LOAD3_VALUES,
    LOAD_VECTOR_NAME,
    PARAM_ID_MAX_CHARS,
    decode_text,
    param_from_wire,
)

# type_mask: ignore the three body rates; use the attitude and the thrust.
ATTITUDE_TARGET_IGNORE_RATES = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
UINT32_MAX = 2**32 - 1
LOAD_MISSING_AFTER_S = 0.5  # autopilot time without a load vector: the position closes bundles
STANDARD_GRAVITY_M_S2 = 9.80665  # SCALED_IMU's accelerations are in milli-g
HIGHRES_IMU_ACCEL_BITS = 0b111  # HIGHRES_IMU fields_updated: xacc, yacc, zacc


# --------------------------------------------------------------------------------------------
# Thrust normalisation
# --------------------------------------------------------------------------------------------
@dataclass
class ThrustScale:
    """T [N] <-> normalised collective thrust, linear through zero.

    ``normalised = T_N * hover_normalised / hover_thrust_n``, so the vehicle's hover thrust
    maps to the autopilot's hover throttle. Values outside [0, 1] are clamped and counted.
    """

    hover_thrust_n: float
    hover_normalised: float
    clamped_count: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hover_thrust_n) and self.hover_thrust_n > 0):
            raise CodecError(
                f"hover thrust must be a positive force in N, got {self.hover_thrust_n}"
            )
        if not (math.isfinite(self.hover_normalised) and 0.0 < self.hover_normalised < 1.0):
            raise CodecError(
                f"hover throttle must be in (0, 1), got {self.hover_normalised}: check the "
                "autopilot's hover-thrust parameter or pass --hover-thrust"
            )

    def to_normalised(self, thrust_n: float) -> tuple[float, bool]:
        """(normalised thrust in [0, 1], whether it had to be clamped)."""
        if not math.isfinite(thrust_n):
            raise CodecError(f"thrust is not finite ({thrust_n}); refusing to send it")
        value = thrust_n * self.hover_normalised / self.hover_thrust_n
        clamped = min(1.0, max(0.0, value))
        if clamped != value:
            self.clamped_count += 1
            return clamped, True
        return value, False

    def to_newton(self, normalised: float) -> float:
        return normalised * self.hover_thrust_n / self.hover_normalised


# --------------------------------------------------------------------------------------------
# Decoded records
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StateEstimate:
    """The newest model-frame state assembled from telemetry.

    `t_boot_s` is the autopilot's boot clock of the bundle (from the stamp of the message that
    closed it: the load vector, or the position when the load vector is missing; else the
    newest part's); `stamp_ms` is the millisecond stamp the answering setpoint carries.
    Ages are autopilot time between each part's stamp and `t_boot_s` (0 in a complete bundle).
    """

    t_boot_s: float
    t_boot_us: int  # the same, exact (integer microseconds), for clock arithmetic
    stamp_ms: int
    x: NDArray[np.float64]  # [x_m, z_m, vx_m_s, vz_m_s, phi_rad, omega_rad_s]
    theta_rad: float
    cable_tension_n: float
    attitude_age_s: float
    position_age_s: float
    load_age_s: float
    load_valid: bool
    bundle_complete: bool
    # 3-D (model frame x North, y West, z up): the exact state S3 (position, velocity, cable
    # direction q and its rate), roll (+ = right side down) and yaw (North toward West).
    x3: NDArray[np.float64] = field(default_factory=lambda: np.full(NX3, math.nan))
    roll_rad: float = 0.0
    yaw_rad: float = 0.0
    load3_from_vehicle: bool = False  # the cable came from LOAD3 (else from LOAD, in-plane)
    # The newest accelerometer reading (HIGHRES_IMU, else SCALED_IMU): specific force in body
    # FRD [m/s^2], its age against t_boot_s, and which message gave it ("" before any).
    specific_force_frd_m_s2: tuple[float, float, float] | None = None
    imu_age_s: float = math.inf
    imu_source: str = ""


@dataclass(frozen=True)
class Heartbeat:
    system_id: int
    component_id: int
    vehicle_type: int
    autopilot: int
    base_flags: int
    custom_mode_value: int
    state: int

    @property
    def armed(self) -> bool:
        return bool(self.base_flags & ARMED_FLAG)

    @property
    def is_ardupilot(self) -> bool:
        return self.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    @property
    def is_gcs_or_companion(self) -> bool:
        return self.vehicle_type in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)


@dataclass(frozen=True)
class ParamValue:
    name: str
    value: float
    index: int
    count: int
    integer: bool = False


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED

    @property
    def in_progress(self) -> bool:
        return self.result == mavlink.MAV_RESULT_IN_PROGRESS

    @property
    def temporarily_rejected(self) -> bool:
        return self.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED

    @property
    def result_name(self) -> str:
        return result_name(self.result)


@dataclass(frozen=True)
class StatusText:
    severity: int
    text: str

    @property
    def severity_name(self) -> str:
        entry = mavlink.enums["MAV_SEVERITY"].get(self.severity)
        return entry.name.removeprefix("MAV_SEVERITY_") if entry else str(self.severity)


@dataclass(frozen=True)
class ExtendedState:
    landed_state: LandedState | None  # None: the autopilot does not know (UNDEFINED)


@dataclass(frozen=True)
class HomePosition:
    altitude_amsl_m: float
    down_m: float  # home's local NED z (PX4 SITL: the take-off point)


@dataclass(frozen=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT: the vehicle's (or, from another system, a payload's) position."""

    t_boot_s: float  # the sender's boot clock
    altitude_amsl_m: float
    relative_altitude_m: float  # above home
    latitude_deg: float = math.nan
    longitude_deg: float = math.nan
    v_ned_m_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    system_id: int = 1
    component_id: int = 1

    @property
    def home_altitude_amsl_m(self) -> float:
        return self.altitude_amsl_m - self.relative_altitude_m


@dataclass(frozen=True)
class TimesyncReply:
    """The vehicle's answer to our TIMESYNC: its time and our request's time, echoed."""

    vehicle_ns: int  # tc1: the autopilot's clock when it answered
    request_ns: int  # ts1: what we sent (our clock), so now - request = the round trip


Decoded = (
    StateEstimate
    | TimesyncReply
    | Heartbeat
    | ParamValue
    | CommandAck
    | StatusText
    | Event
    | ExtendedState
    | HomePosition
    | GlobalPosition
    | TerrainRequest
    | AppliedThrottle
)

_LANDED_STATES = {
    mavlink.MAV_LANDED_STATE_ON_GROUND: LandedState.ON_GROUND,
    mavlink.MAV_LANDED_STATE_IN_AIR: LandedState.IN_AIR,
    mavlink.MAV_LANDED_STATE_TAKEOFF: LandedState.TAKEOFF,
    mavlink.MAV_LANDED_STATE_LANDING: LandedState.LANDING,
}


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry else f"UNKNOWN({result})"


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry else str(command)


# --------------------------------------------------------------------------------------------
# Telemetry decoding
# --------------------------------------------------------------------------------------------
@dataclass
class _Part:
    t_s: float = math.nan
    stamp_ms: int = -1
    values: tuple[float, ...] = ()
    t_us: int = -1


@dataclass
class TelemetryDecoder:
    """Stateful decoder of one vehicle's telemetry (messages from other systems are ignored).

    `decode(msg)` returns a record for the messages the offboard side cares about, else None.
    A `StateEstimate` is returned when the load vector closes a bundle; `latest()` builds one
    on demand from the newest parts (for a loop that must act without a fresh bundle).
    """

    target_system: int = 1
    target_component: int = 1
    attitude: _Part = field(default_factory=_Part)
    position: _Part = field(default_factory=_Part)
    load: _Part = field(default_factory=_Part)
    load3: _Part = field(default_factory=_Part)
    imu: _Part = field(default_factory=_Part)
    imu_source: str = ""  # "HIGHRES_IMU" or "SCALED_IMU": the newest accelerometer's message
    bundles: int = 0
    first_position_t_s: float | None = None
    quaternions_seen: bool = False  # the vehicle sends ATTITUDE_QUATERNION
    attitude_from_quaternion: bool = False  # the newest attitude part came from one
    load3_seen: bool = False  # the vehicle sends the 3-D load (DEBUG_FLOAT_ARRAY LOAD3)
    # The load comes from elsewhere (a payload's own position, an estimator): every
    # LOCAL_POSITION_NED closes a bundle at once, without waiting for a load vector.
    position_closes_bundle: bool = False

    def _from_vehicle(self, msg: Any) -> bool:
        return bool(msg.get_srcSystem() == self.target_system)

    def decode(self, msg: Any) -> Decoded | None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            return decode_heartbeat(msg)
        if not self._from_vehicle(msg):
            return None
        if kind == "ATTITUDE":
            euler = (msg.roll, msg.pitch, msg.yaw)
            self.attitude = _Part(msg.time_boot_ms / 1e3, int(msg.time_boot_ms), euler)
            self.attitude_from_quaternion = False
        elif kind == "ATTITUDE_QUATERNION":
            q = (msg.q1, msg.q2, msg.q3, msg.q4)
            nan3 = (math.nan,) * 3
            euler = frames.quaternion_to_euler(q) if frames.quaternion_norm(q) > 0 else nan3
            self.attitude = _Part(msg.time_boot_ms / 1e3, int(msg.time_boot_ms), euler)
            self.quaternions_seen = self.attitude_from_quaternion = True
        elif kind == "LOCAL_POSITION_NED":
            t_ms = int(msg.time_boot_ms)
            values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            self.position = _Part(t_ms / 1e3, t_ms, values, t_ms * 1000)
            if self.first_position_t_s is None:
                self.first_position_t_s = self.position.t_s
            if self.attitude.stamp_ms >= 0 and (
                self.position_closes_bundle or self._load_missing()
            ):
                self.bundles += 1
                return self._estimate(closer=self.position)
        elif kind == "DEBUG_VECT":
            name = decode_text(msg.name)
            if name != LOAD_VECTOR_NAME:
                return None
            t_s = msg.time_usec / 1e6
            self.load = _Part(t_s, int(msg.time_usec // 1000), (msg.x, msg.y, msg.z),
                              int(msg.time_usec))  # fmt: skip
            if self.attitude.stamp_ms < 0 or self.position.stamp_ms < 0:
                return None
            self.bundles += 1
            return self._estimate(closer=self.load)
        elif kind == "DEBUG_FLOAT_ARRAY":
            if decode_text(msg.name) != LOAD3_ARRAY_NAME:
                return None
            data = tuple(float(v) for v in list(msg.data)[:LOAD3_VALUES])
            self.load3 = _Part(msg.time_usec / 1e6, int(msg.time_usec // 1000), data,
                               int(msg.time_usec))  # fmt: skip
            self.load3_seen = True
        elif kind == "HIGHRES_IMU":
            if int(msg.fields_updated) & HIGHRES_IMU_ACCEL_BITS != HIGHRES_IMU_ACCEL_BITS:
                return None  # the gyro alone: no accelerometer reading in it
            acc = (float(msg.xacc), float(msg.yacc), float(msg.zacc))
            if all(math.isfinite(a) for a in acc):
                self._take_imu(int(msg.time_usec), acc, kind)
        elif kind == "SCALED_IMU":
            if self.imu_source == "HIGHRES_IMU":
                return None  # the fallback only: HIGHRES_IMU is the finer one
            mg = STANDARD_GRAVITY_M_S2 / 1000.0
            acc = (msg.xacc * mg, msg.yacc * mg, msg.zacc * mg)
            self._take_imu(int(msg.time_boot_ms) * 1000, acc, kind)
        elif kind == "PARAM_VALUE":
            integer = int(msg.param_type) in _INTEGER_PARAM_TYPES
            return ParamValue(
                name=decode_text(msg.param_id),
                value=param_from_wire(float(msg.param_value), integer),
                index=int(msg.param_index),
                count=int(msg.param_count),
                integer=integer,
            )
        elif kind == "COMMAND_ACK":
            return CommandAck(command=int(msg.command), result=int(msg.result))
        elif kind == "TIMESYNC" and int(msg.tc1) != 0:
            return TimesyncReply(vehicle_ns=int(msg.tc1), request_ns=int(msg.ts1))
        return _decode_status(kind, msg)

    def _take_imu(self, t_us: int, accel_frd_m_s2: tuple[float, float, float], kind: str) -> None:
        self.imu = _Part(t_us / 1e6, t_us // 1000, accel_frd_m_s2, t_us)
        self.imu_source = kind

    @property
    def newest_stamp_ms(self) -> int:
        """The newest autopilot stamp of any telemetry part (-1 before any)."""
        return max(self.attitude.stamp_ms, self.position.stamp_ms, self.load.stamp_ms)

    @property
    def yaw_ned_rad(self) -> float:
        """The newest heading (NED yaw, from North toward East) [rad]; NaN before any."""
        values = self.attitude.values
        return float(values[2]) if len(values) > 2 else math.nan

    def latest(self) -> StateEstimate | None:
        """The newest estimate from whatever parts have arrived (None before any position)."""
        if self.attitude.stamp_ms < 0 or self.position.stamp_ms < 0:
            return None
        return self._estimate(closer=None)

    def _load_missing(self) -> bool:
        """No load vector for LOAD_MISSING_AFTER_S of autopilot time before the position."""
        since = self.load.t_s if self.load.stamp_ms >= 0 else self.first_position_t_s
        return since is not None and self.position.t_s - since > LOAD_MISSING_AFTER_S

    def _estimate(self, *, closer: _Part | None) -> StateEstimate:
        """The estimate of the bundle `closer` closed (None: of the newest parts)."""
        att, pos, load = self.attitude, self.position, self.load
        have_load = load.stamp_ms >= 0
        # The bundle's time: its closer's (microseconds), otherwise the newest part's.
        if closer is not None:
            t_s, stamp_ms = closer.t_s, max(att.stamp_ms, pos.stamp_ms)
        else:
            t_s = max(att.t_s, pos.t_s, load.t_s if have_load else -math.inf)
            stamp_ms = max(att.stamp_ms, pos.stamp_ms, load.stamp_ms)
        north_m, east_m, down_m, vn_m_s, ve_m_s, vd_m_s = pos.values
        x_m, z_m = frames.ned_to_model(north_m, down_m)
        vx_m_s, vz_m_s = frames.velocity_ned_to_model(vn_m_s, vd_m_s)
        phi_rad, omega_rad_s, tension_n = load.values if have_load else (math.nan,) * 3
        load_valid = have_load and math.isfinite(phi_rad) and math.isfinite(omega_rad_s)
        x = np.array([x_m, z_m, vx_m_s, vz_m_s, phi_rad, omega_rad_s], dtype=float)
        t_us = closer.t_us if closer is not None else round(t_s * 1e6)
        # 3-D: the LOAD3 of this bundle (same stamp as the load vector), else the plane's
        load3 = self.load3
        load3_here = load3.stamp_ms >= 0 and (not have_load or load3.t_us == load.t_us)
        if load3_here:
            q = frames.ned_to_model3(*load3.values[0:3])
            qd = frames.ned_to_model3(*load3.values[3:6])
        else:
            q = (math.sin(phi_rad), 0.0, -math.cos(phi_rad))
            qd = (omega_rad_s * math.cos(phi_rad), 0.0, omega_rad_s * math.sin(phi_rad))
        p3 = frames.ned_to_model3(north_m, east_m, down_m)
        v3 = frames.ned_to_model3(vn_m_s, ve_m_s, vd_m_s)
        x3 = np.array([*p3, *v3, *q, *qd], dtype=float)
        roll_rad, pitch_rad, yaw_ned_rad = att.values
        imu = self.imu
        have_imu = imu.stamp_ms >= 0
        force = (imu.values[0], imu.values[1], imu.values[2]) if have_imu else None
        return StateEstimate(
            t_boot_s=t_s,
            t_boot_us=t_us,
            stamp_ms=stamp_ms,
            x=x,
            theta_rad=frames.pitch_frd_to_theta(pitch_rad),
            cable_tension_n=float(tension_n),
            attitude_age_s=max(0.0, t_s - att.t_s),
            position_age_s=max(0.0, t_s - pos.t_s),
            load_age_s=max(0.0, t_s - load.t_s) if have_load else math.inf,
            load_valid=load_valid,
            # A vehicle that sends quaternions sent this bundle's attitude as one too: the
            # Euler copy alone rounds differently (lockstep answers complete bundles only).
            bundle_complete=closer is load
            and abs(att.t_s - t_s) < 1e-3 + 1e-9
            and abs(pos.t_s - t_s) < 1e-3 + 1e-9
            and (self.attitude_from_quaternion or not self.quaternions_seen)
            and (load3_here or not self.load3_seen),
            x3=x3,
            roll_rad=float(roll_rad),
            yaw_rad=frames.yaw_ned_to_model(float(yaw_ned_rad)),
            load3_from_vehicle=load3_here,
            specific_force_frd_m_s2=force,
            imu_age_s=max(0.0, t_s - imu.t_s) if have_imu else math.inf,
            imu_source=self.imu_source if have_imu else "",
        )


def _decode_status(kind: str, msg: Any) -> Decoded | None:
    """The vehicle's status messages: texts, events, landed state, home and altitude."""
    if kind == "STATUSTEXT":
        return StatusText(severity=int(msg.severity), text=decode_text(msg.text).strip())
    if kind == "EVENT":
        return Event(
            id=int(msg.id),
            sequence=int(msg.sequence),
            log_levels=int(msg.log_levels),
            arguments=bytes(msg.arguments),
        )
    if kind == "EXTENDED_SYS_STATE":
        return ExtendedState(_LANDED_STATES.get(int(msg.landed_state)))
    if kind == "HOME_POSITION":
        return HomePosition(altitude_amsl_m=msg.altitude / 1e3, down_m=float(msg.z))
    if kind == "GLOBAL_POSITION_INT":
        return decode_global_position(msg)
    return ardupilot_wire.decode(kind, msg)


def decode_global_position(msg: Any) -> GlobalPosition:
    """GLOBAL_POSITION_INT (lat/lon 1e-7 deg, altitudes mm, velocities cm/s NED) of any sender."""
    return GlobalPosition(
        t_boot_s=msg.time_boot_ms / 1e3,
        altitude_amsl_m=msg.alt / 1e3,
        relative_altitude_m=msg.relative_alt / 1e3,
        latitude_deg=msg.lat / 1e7,
        longitude_deg=msg.lon / 1e7,
        v_ned_m_s=(msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
        system_id=int(msg.get_srcSystem()),
        component_id=int(msg.get_srcComponent()),
    )


def decode_other_system(msg: Any) -> Heartbeat | GlobalPosition | None:
    """What the offboard reads from a second system on the link (a payload reporting its own
    position): its heartbeat and its GLOBAL_POSITION_INT; None for anything else."""
    kind = msg.get_type()
    if kind == "GLOBAL_POSITION_INT":
        return decode_global_position(msg)
    if kind == "HEARTBEAT":
        return decode_heartbeat(msg)
    return None


def decode_heartbeat(msg: Any) -> Heartbeat:
    """A HEARTBEAT, with the ids of the system and component that sent it."""
    return Heartbeat(
        system_id=msg.get_srcSystem(),
        component_id=msg.get_srcComponent(),
        vehicle_type=msg.type,
        autopilot=msg.autopilot,
        base_flags=msg.base_mode,
        custom_mode_value=msg.custom_mode,
        state=msg.system_status,
    )


_INTEGER_PARAM_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8,
    mavlink.MAV_PARAM_TYPE_INT8,
    mavlink.MAV_PARAM_TYPE_UINT16,
    mavlink.MAV_PARAM_TYPE_INT16,
    mavlink.MAV_PARAM_TYPE_UINT32,
    mavlink.MAV_PARAM_TYPE_INT32,
}


# --------------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------------
def encode_attitude_target(
    theta_rad: float,
    thrust_n: float,
    scale: ThrustScale,
    stamp_ms: int,
    *,
    target_system: int = 1,
    target_component: int = 1,
    yaw_ned_rad: float = 0.0,
) -> tuple[Any, bool]:
    """(SET_ATTITUDE_TARGET message, whether the thrust was clamped) for a model command.

    `yaw_ned_rad` is the heading to hold: the full quaternion keeps the thrust tilted toward
    North by theta whatever the heading (`frames.planar_tilt_to_quaternion`)."""
    if not math.isfinite(theta_rad):
        raise CodecError(f"pitch command is not finite ({theta_rad}); refusing to send it")
    normalised, clamped = scale.to_normalised(thrust_n)
    if yaw_ned_rad == 0.0:
        q = [float(c) for c in frames.theta_to_quaternion(theta_rad)]
    else:
        q = [float(c) for c in frames.planar_tilt_to_quaternion(theta_rad, yaw_ned_rad)]
    msg = _attitude_target(q, normalised, stamp_ms, target_system, target_component)
    return msg, clamped


def encode_attitude_target3(
    roll_rad: float,
    theta_rad: float,
    yaw_ned_rad: float,
    thrust_n: float,
    scale: ThrustScale,
    stamp_ms: int,
    *,
    target_system: int = 1,
    target_component: int = 1,
) -> tuple[Any, bool]:
    """(SET_ATTITUDE_TARGET, clamped) for a 3-D command: roll (+ = right side down), the model
    pitch theta (+ = nose down) and the NED yaw (from North toward East), as the quaternion
    [w, x, y, z] NED -> FRD (`frames.attitude3_to_quaternion`). Roll 0 and yaw 0 give exactly
    the planar `encode_attitude_target`'s message."""
    for name, value in (("roll", roll_rad), ("pitch", theta_rad), ("yaw", yaw_ned_rad)):
        if not math.isfinite(value):
            raise CodecError(f"{name} command is not finite ({value}); refusing to send it")
    normalised, clamped = scale.to_normalised(thrust_n)
    q = [float(c) for c in frames.attitude3_to_quaternion(roll_rad, theta_rad, yaw_ned_rad)]
    msg = _attitude_target(q, normalised, stamp_ms, target_system, target_component)
    return msg, clamped


def _attitude_target(
    q: list[float], normalised: float, stamp_ms: int, target_system: int, target_component: int
) -> Any:
    """SET_ATTITUDE_TARGET with an attitude quaternion and a normalised thrust, rates ignored."""
    return mavlink.MAVLink_set_attitude_target_message(
        time_boot_ms=int(min(max(stamp_ms, 0), UINT32_MAX)),
        target_system=target_system,
        target_component=target_component,
        type_mask=ATTITUDE_TARGET_IGNORE_RATES,
        q=q,
        body_roll_rate=0.0,
        body_pitch_rate=0.0,
        body_yaw_rate=0.0,
        thrust=float(normalised),
    )


def decode_attitude_target3(msg: Any, scale: ThrustScale) -> tuple[float, float, float, float, int]:
    """(roll_rad, theta_rad, yaw_ned_rad, thrust_n, stamp_ms) of a SET_ATTITUDE_TARGET."""
    if msg.get_type() != "SET_ATTITUDE_TARGET":
        raise CodecError(f"expected SET_ATTITUDE_TARGET, got {msg.get_type()}")
    roll, theta, yaw_ned = frames.quaternion_to_attitude3(list(msg.q))
    return roll, theta, yaw_ned, scale.to_newton(float(msg.thrust)), int(msg.time_boot_ms)


def decode_attitude_target(msg: Any, scale: ThrustScale) -> tuple[float, float, int]:
    """(theta_rad, thrust_n, stamp_ms) of a SET_ATTITUDE_TARGET (for tests and replay)."""
    if msg.get_type() != "SET_ATTITUDE_TARGET":
        raise CodecError(f"expected SET_ATTITUDE_TARGET, got {msg.get_type()}")
    return (
        frames.quaternion_to_theta(list(msg.q)),
        scale.to_newton(float(msg.thrust)),
        int(msg.time_boot_ms),
    )


SETPOINT_MESSAGE = "SET_ATTITUDE_TARGET"  # what the offboard side sends, by name (log topics)


def logged_parameter(log: FlightLog, names: tuple[str, ...]) -> float | None:
    """The first value a flight log received for one of the parameters `names`, or None."""
    for message in log.messages([decoded_topic("rx", "PARAM_VALUE")]):
        record = message.json()
        if record.get("param_id") in names and record.get("param_value") is not None:
            return float(record["param_value"])
    return None


def set_attitude_target_from_record(record: dict[str, Any]) -> Any:
    """A SET_ATTITUDE_TARGET rebuilt from its flight-log JSON record (for replay)."""
    fields = {k: v for k, v in record.items() if k != "header"}
    try:
        return mavlink.MAVLink_set_attitude_target_message(**fields)
    except TypeError as exc:
        raise CodecError(f"not a SET_ATTITUDE_TARGET record: {exc}") from None


class FrameParser:
    """Parses logged raw frames (one packet each) as a live link would; None if unparsable."""

    def __init__(self) -> None:
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True

    def parse(self, data: bytes) -> Any | None:
        try:
            msg = self._mav.decode(bytearray(data))
        except Exception:  # pymavlink raises its own and struct errors; the live link skips them
            return None
        return None if msg is None or msg.get_type() == "BAD_DATA" else msg


def encode_heartbeat() -> Any:
    """The offboard computer's own heartbeat (MAV_TYPE_ONBOARD_CONTROLLER, active)."""
    return mavlink.MAVLink_heartbeat_message(
        type=mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot=mavlink.MAV_AUTOPILOT_INVALID,
        base_mode=0,
        custom_mode=0,
        system_status=mavlink.MAV_STATE_ACTIVE,
        mavlink_version=3,
    )


def encode_timesync_request(now_ns: int) -> Any:
    """A TIMESYNC request (tc1 = 0) carrying our clock; the vehicle echoes it in ts1."""
    return mavlink.MAVLink_timesync_message(tc1=0, ts1=now_ns)


def encode_command_long(
    command: int,
    params: tuple[float, ...],
    *,
    confirmation: int = 0,
    target_system: int = 1,
    target_component: int = 1,
) -> Any:
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    if len(p) != 7:
        raise CodecError(f"a command takes at most 7 parameters, got {len(params)}")
    return mavlink.MAVLink_command_long_message(
        target_system, target_component, command, confirmation, *p
    )


def encode_param_request_read(
    name: str, *, target_system: int = 1, target_component: int = 1
) -> Any:
    return mavlink.MAVLink_param_request_read_message(
        target_system, target_component, _param_id(name), -1
    )


def encode_param_set(
    name: str,
    value: float,
    *,
    integer: bool = False,
    target_system: int = 1,
    target_component: int = 1,
) -> Any:
    kind = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
    return mavlink.MAVLink_param_set_message(
        target_system, target_component, _param_id(name), float(value), kind
    )


def _param_id(name: str) -> bytes:
    raw = name.encode("ascii")
    if not 0 < len(raw) <= PARAM_ID_MAX_CHARS:
        raise CodecError(f"parameter name {name!r} must be 1-16 ASCII characters")
    return raw


# Commands the vehicle client sends (numbers kept here so only the bridge spells them).
CMD_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND
CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL


def takeoff_params(altitude_m: float) -> tuple[float, ...]:
    """NAV_TAKEOFF to `altitude_m` (PX4: above mean sea level; ArduCopter: above home).

    param1 (minimum pitch) 0; yaw, latitude and longitude NaN = "where it stands, as it
    points" (PX4 reads NaN as unset); params 2-3 are unused.
    """
    nan = math.nan
    return (0.0, nan, nan, nan, nan, nan, float(altitude_m))


def land_params() -> tuple[float, ...]:
    """NAV_LAND where the vehicle is (yaw, latitude, longitude, altitude NaN = current)."""
    nan = math.nan
    return (0.0, 0.0, 0.0, nan, nan, nan, nan)


def request_home_params() -> tuple[float, ...]:
    """REQUEST_MESSAGE for HOME_POSITION (PX4 sends it only now and then)."""
    return (float(mavlink.MAVLINK_MSG_ID_HOME_POSITION),)

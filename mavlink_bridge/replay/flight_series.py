"""Time series of the flight (model frame) extracted from a log's decoded MAVLink channels.

State: LOCAL_POSITION_NED (x = north, z = -down), ATTITUDE (theta = -pitch), DEBUG_VECT named
"LOAD" (x = phi [rad], y = phi rate, z = cable tension [N]), ATTITUDE_TARGET thrust. In 3-D
also y = -east (the model's y is West) and roll, and from DEBUG_FLOAT_ARRAY "LOAD3" the swing
magnitude (the cable's angle from hanging) and its azimuth (compass-style: the horizontal
direction of the load from the vehicle, from North toward East); a planar log has none of
them (`FlightSeries.is_3d` False) and plots as before.
Setpoints: SET_ATTITUDE_TARGET (q NED->FRD -> theta, thrust 0..1) and, if present,
SET_POSITION_TARGET_LOCAL_NED / POSITION_TARGET_LOCAL_NED positions.
Each type is read from the direction that has more of it (rx in the offboard log, tx in the
simulator's log). Time is the autopilot's clock (time_boot_ms / time_usec of the messages), so
a lockstep or sped-up flight plots in flight time; messages without a stamp use log time.
t = 0 is the engagement: an offboard log's first `/offboard/diagnostics` record (its
stamp_ms), a plant log's "engaged" `/sim/events` record (its boot_ms); a log with neither
starts at its first message.

Thrust in newtons: the normalised thrust times hover_thrust_n / hover throttle (the
thrust normalisation of docs/conventions.md), with the log's attached params.toml and its
hover throttle (the offboard's config metadata `hover_thrust`, else a logged PARAM_VALUE of
MPC_THR_HOVER / MOT_THST_HOVER). The reference: the mission's reference (offboard logs: in
their mission frame, moved onto the local frame where the vehicle was at engagement; plant
logs: the attached scenario's, as the 3-D scene draws it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from slung_load_model.frames import (
    ned_to_model,
    pitch_frd_to_theta,
    quaternion_to_attitude3,
    quaternion_to_theta,
)

from ..errors import FlightLogError
from ..flight_log import FlightLog, decoded_topic
from ..wire import LOAD3_ARRAY_NAME

LOAD_DEBUG_NAME = "LOAD"
DIAGNOSTICS_TOPIC = "/offboard/diagnostics"
SIM_EVENTS_TOPIC = "/sim/events"
HOVER_PARAMS = ("MPC_THR_HOVER", "MOT_THST_HOVER")


@dataclass(frozen=True)
class Series:
    label: str
    t_s: tuple[float, ...]
    values: tuple[float, ...]

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class FlightSeries:
    x_m: Series
    z_m: Series
    x_setpoint_m: Series
    z_setpoint_m: Series
    phi_deg: Series
    theta_deg: Series
    theta_setpoint_deg: Series
    thrust: Series  # reported by the autopilot (ATTITUDE_TARGET), 0..1
    thrust_setpoint: Series  # commanded (SET_ATTITUDE_TARGET), 0..1
    x_reference_m: Series = Series("x reference [m]", (), ())
    z_reference_m: Series = Series("z reference [m]", (), ())
    thrust_n: Series = Series("thrust applied [N]", (), ())  # empty without a hover throttle
    thrust_setpoint_n: Series = Series("thrust setpoint [N]", (), ())
    engaged: bool = False  # t = 0 is the engagement (else the first message)
    hover_throttle: float | None = None
    # 3-D (empty in a planar log)
    y_m: Series = Series("y (west) [m]", (), ())
    roll_deg: Series = Series("roll [deg]", (), ())
    roll_setpoint_deg: Series = Series("roll setpoint [deg]", (), ())
    swing_deg: Series = Series("swing magnitude [deg]", (), ())
    swing_azimuth_deg: Series = Series("swing azimuth (compass) [deg]", (), ())

    def all(self) -> tuple[Series, ...]:
        return tuple(v for v in self.__dict__.values() if isinstance(v, Series))

    @property
    def is_3d(self) -> bool:
        """The log carries the 3-D load (LOAD3), or the vehicle left the x-z plane."""
        off_plane = any(abs(v) > 1e-6 for v in self.y_m.values + self.roll_deg.values)
        return bool(len(self.swing_deg)) or off_plane


def engagement_s(log: FlightLog) -> float | None:
    """The engagement on the autopilot clock [s]: an offboard log's first diagnostics record
    (its stamp_ms), a plant log's "engaged" event (its boot_ms); None if the log has neither."""
    for m in log.messages([DIAGNOSTICS_TOPIC]):
        stamp = m.json().get("stamp_ms")
        if isinstance(stamp, int | float):
            return stamp / 1e3
    for m in log.messages([SIM_EVENTS_TOPIC]):
        r = m.json()
        boot = r.get("boot_ms")
        if r.get("kind") == "engaged" and isinstance(boot, int | float):
            return boot / 1e3
    return None


def hover_throttle(log: FlightLog) -> float | None:
    """The hover throttle the flight flew with: the offboard's configured `hover_thrust`, else
    the first PARAM_VALUE of MPC_THR_HOVER / MOT_THST_HOVER either way on the wire."""
    configured = log.metadata.get("config", {}).get("hover_thrust", "")
    try:
        if configured and 0.0 < float(configured) < 1.0:
            return float(configured)
    except ValueError:
        pass
    topics = [decoded_topic(d, "PARAM_VALUE") for d in ("rx", "tx")]
    for message in log.messages([t for t in topics if log.counts.get(t)]):
        r = message.json()
        value = _finite(r.get("param_value"))
        if r.get("param_id") in HOVER_PARAMS and value is not None and 0.0 < value < 1.0:
            return value
    return None


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def _busiest_topic(log: FlightLog, message_type: str) -> str:
    rx, tx = decoded_topic("rx", message_type), decoded_topic("tx", message_type)
    return rx if log.counts.get(rx, 0) >= log.counts.get(tx, 0) else tx


Extractor = Callable[[dict[str, Any]], tuple[float | None, ...]]


def _position(record: dict[str, Any]) -> tuple[float | None, ...]:
    north, down = _finite(record.get("x")), _finite(record.get("z"))
    if north is None or down is None:
        return (None, None)
    return ned_to_model(north, down)


def _attitude(record: dict[str, Any]) -> tuple[float | None, ...]:
    pitch = _finite(record.get("pitch"))
    return (None if pitch is None else math.degrees(pitch_frd_to_theta(pitch)),)


def _load(record: dict[str, Any]) -> tuple[float | None, ...]:
    if record.get("name") != LOAD_DEBUG_NAME:
        return (None,)
    phi = _finite(record.get("x"))
    return (None if phi is None else math.degrees(phi),)


def _position_y(record: dict[str, Any]) -> tuple[float | None, ...]:
    east = _finite(record.get("y"))
    return (None if east is None else 0.0 - east,)


def _roll(record: dict[str, Any]) -> tuple[float | None, ...]:
    roll = _finite(record.get("roll"))
    return (None if roll is None else math.degrees(roll),)


def _load3(record: dict[str, Any]) -> tuple[float | None, ...]:
    data = record.get("data") or []
    if record.get("name") != LOAD3_ARRAY_NAME or len(data) < 3:
        return (None, None)
    north, east, down = (_finite(v) for v in data[:3])
    if north is None or east is None or down is None:
        return (None, None)
    norm = math.sqrt(north * north + east * east + down * down)
    if norm == 0.0:
        return (None, None)
    swing = math.degrees(math.acos(max(-1.0, min(1.0, down / norm))))
    azimuth = math.degrees(math.atan2(east, north)) % 360.0 if swing > 0.5 else None
    return (swing, azimuth)


def _roll_setpoint(record: dict[str, Any]) -> tuple[float | None, ...]:
    q = record.get("q") or []
    if len(q) == 4 and all(_finite(c) is not None for c in q) and any(q):
        return (math.degrees(quaternion_to_attitude3([float(c) for c in q])[0]),)
    return (None,)


def _attitude_setpoint(record: dict[str, Any]) -> tuple[float | None, ...]:
    q = record.get("q") or []
    theta = None
    if len(q) == 4 and all(_finite(c) is not None for c in q) and any(q):
        theta = math.degrees(quaternion_to_theta([float(c) for c in q]))
    return (theta, _finite(record.get("thrust")))


def _thrust(record: dict[str, Any]) -> tuple[float | None, ...]:
    return (_finite(record.get("thrust")),)


def _stamp_s(record: dict[str, Any]) -> float | None:
    """The autopilot-clock stamp of a record [s], if it has one."""
    if record.get("time_usec"):
        return float(record["time_usec"]) / 1e6
    if record.get("time_boot_ms"):
        return float(record["time_boot_ms"]) / 1e3
    return None


def _collect(
    log: FlightLog, message_types: tuple[str, ...], extract: Extractor, width: int
) -> tuple[list[float], list[list[float | None]]]:
    topics = [_busiest_topic(log, t) for t in message_types]
    topics = [t for t in topics if log.counts.get(t, 0)]
    times: list[float] = []
    columns: list[list[float | None]] = [[] for _ in range(width)]
    if not topics:
        return times, columns
    for message in log.messages(topics):
        record = message.json()
        values = extract(record)
        if all(v is None for v in values):
            continue
        stamp = _stamp_s(record)
        times.append(message.log_time_ns / 1e9 if stamp is None else stamp)
        for column, value in zip(columns, values, strict=True):
            column.append(value)
    return times, columns


def _series(label: str, times: list[float], values: list[float | None], origin_s: float) -> Series:
    kept = [(t - origin_s, v) for t, v in zip(times, values, strict=True) if v is not None]
    return Series(label, tuple(t for t, _ in kept), tuple(v for _, v in kept))


def extract_flight(log: FlightLog) -> FlightSeries:
    t_pos, (x, z) = _collect(log, ("LOCAL_POSITION_NED",), _position, 2)
    t_sp, (xs, zs) = _collect(
        log, ("SET_POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_LOCAL_NED"), _position, 2
    )
    t_att, (theta,) = _collect(log, ("ATTITUDE",), _attitude, 1)
    t_load, (phi,) = _collect(log, ("DEBUG_VECT",), _load, 1)
    t_cmd, (theta_sp, thrust_sp) = _collect(log, ("SET_ATTITUDE_TARGET",), _attitude_setpoint, 2)
    t_thr, (thrust,) = _collect(log, ("ATTITUDE_TARGET",), _thrust, 1)
    firsts = [ts[0] for ts in (t_pos, t_sp, t_att, t_load, t_cmd, t_thr) if ts]
    engaged = engagement_s(log)
    o = engaged if engaged is not None else (min(firsts) if firsts else 0.0)
    hover = hover_throttle(log)
    hover_n = None if hover is None else _hover_thrust_n(log)
    newtons = None if hover is None or hover_n is None else hover_n / hover
    x_ref, z_ref = _reference(log, o, _series("", t_pos, x, o), _series("", t_pos, z, o))

    def scaled(label: str, series: Series) -> Series:
        if newtons is None:
            return Series(label, (), ())
        return Series(label, series.t_s, tuple(v * newtons for v in series.values))

    t_y, (y,) = _collect(log, ("LOCAL_POSITION_NED",), _position_y, 1)
    t_roll, (roll,) = _collect(log, ("ATTITUDE",), _roll, 1)
    t_roll_sp, (roll_sp,) = _collect(log, ("SET_ATTITUDE_TARGET",), _roll_setpoint, 1)
    t_swing, (swing, azimuth) = _collect(log, ("DEBUG_FLOAT_ARRAY",), _load3, 2)
    thrust_series = _series("thrust (autopilot) [0..1]", t_thr, thrust, o)
    thrust_sp_series = _series("thrust setpoint [0..1]", t_cmd, thrust_sp, o)
    return FlightSeries(
        x_m=_series("x (north) [m]", t_pos, x, o),
        z_m=_series("z (up) [m]", t_pos, z, o),
        x_setpoint_m=_series("x setpoint [m]", t_sp, xs, o),
        z_setpoint_m=_series("z setpoint [m]", t_sp, zs, o),
        phi_deg=_series("load angle phi [deg]", t_load, phi, o),
        theta_deg=_series("theta (-pitch) [deg]", t_att, theta, o),
        theta_setpoint_deg=_series("theta setpoint [deg]", t_cmd, theta_sp, o),
        thrust=thrust_series,
        thrust_setpoint=thrust_sp_series,
        x_reference_m=x_ref,
        z_reference_m=z_ref,
        thrust_n=scaled("thrust applied (autopilot) [N]", thrust_series),
        thrust_setpoint_n=scaled("thrust setpoint [N]", thrust_sp_series),
        engaged=engaged is not None,
        hover_throttle=hover,
        y_m=_series("y (west) [m]", t_y, y, o),
        roll_deg=_series("roll [deg]", t_roll, roll, o),
        roll_setpoint_deg=_series("roll setpoint [deg]", t_roll_sp, roll_sp, o),
        swing_deg=_series("swing magnitude [deg]", t_swing, swing, o),
        swing_azimuth_deg=_series("swing azimuth (compass) [deg]", t_swing, azimuth, o),
    )


def _hover_thrust_n(log: FlightLog) -> float | None:
    from ..foxglove.sources import log_params

    try:
        return log_params(log, []).physics.hover_thrust_n
    except FlightLogError:  # an unusable params.toml: no newtons
        return None


def _reference(log: FlightLog, origin_s: float, x: Series, z: Series) -> tuple[Series, Series]:
    """The mission reference against the plot's time, in the frame of the plotted position."""
    from ..foxglove.sources import scene_inputs

    empty = (Series("x reference [m]", (), ()), Series("z reference [m]", (), ()))
    if not (log.counts.get(DIAGNOSTICS_TOPIC) or log.counts.get("/sim/truth")):
        return empty
    try:
        inputs = scene_inputs(log)
    except FlightLogError:
        return empty
    refs = [r for r in inputs.references if r.stamp.boot_s is not None]
    if not refs:
        return empty
    dx = dz = 0.0
    if not log.counts.get("/sim/truth") and inputs.vehicle and len(x) and len(z):
        # offboard: the mission frame -> the local frame of LOCAL_POSITION_NED at engagement
        first = inputs.vehicle[0]
        i = min(range(len(x)), key=lambda k: abs(x.t_s[k]))
        dx, dz = x.values[i] - first.x_m, z.values[min(i, len(z) - 1)] - first.z_m
    t = tuple(r.stamp.boot_s - origin_s for r in refs if r.stamp.boot_s is not None)
    return (
        Series("x reference [m]", t, tuple(r.x_m + dx for r in refs)),
        Series("z reference [m]", t, tuple(r.z_m + dz for r in refs)),
    )

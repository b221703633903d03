"""Time series of the flight (model frame) extracted from a log's decoded MAVLink channels.

State: LOCAL_POSITION_NED (x = north, z = -down), ATTITUDE (theta = -pitch), DEBUG_VECT named
"LOAD" (x = phi [rad], y = phi rate, z = cable tension [N]), ATTITUDE_TARGET thrust.
Setpoints: SET_ATTITUDE_TARGET (q NED->FRD -> theta, thrust 0..1) and, if present,
SET_POSITION_TARGET_LOCAL_NED / POSITION_TARGET_LOCAL_NED positions.
Each type is read from the direction that has more of it (rx in the offboard log, tx in the
simulator's log). Time is the autopilot's clock (time_boot_ms / time_usec of the messages), so
a lockstep or sped-up flight plots in flight time; messages without a stamp use log time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from slung_load_model.frames import ned_to_model, pitch_frd_to_theta, quaternion_to_theta

from ..flight_log import FlightLog, decoded_topic

LOAD_DEBUG_NAME = "LOAD"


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

    def all(self) -> tuple[Series, ...]:
        return tuple(self.__dict__.values())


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
    o = min(firsts) if firsts else 0.0
    return FlightSeries(
        x_m=_series("x (north) [m]", t_pos, x, o),
        z_m=_series("z (up) [m]", t_pos, z, o),
        x_setpoint_m=_series("x setpoint [m]", t_sp, xs, o),
        z_setpoint_m=_series("z setpoint [m]", t_sp, zs, o),
        phi_deg=_series("load angle phi [deg]", t_load, phi, o),
        theta_deg=_series("theta (-pitch) [deg]", t_att, theta, o),
        theta_setpoint_deg=_series("theta setpoint [deg]", t_cmd, theta_sp, o),
        thrust=_series("thrust (autopilot) [0..1]", t_thr, thrust, o),
        thrust_setpoint=_series("thrust setpoint [0..1]", t_cmd, thrust_sp, o),
    )

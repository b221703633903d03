"""Realistic MAVLink traffic of one offboard run, for tests, benchmarks and examples.

What the offboard process sees: telemetry from the vehicle (system 1, component 1) received
(`rx`, decoded by pymavlink as a link would) and setpoints from the companion computer
(system 1, component 191) sent (`tx`, the message object as `MavLink.send` passes it). The
vehicle swings a slung load and steps 2 m north, so a plot of it looks like a flight.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from slung_load_model.frames import theta_to_quaternion

from ..dialect import mavlink
from .topics import Direction

VEHICLE_IDS = (1, 1)
COMPANION_IDS = (1, 191)
TELEMETRY_HZ = 50
HEARTBEAT_HZ = 1
HOVER_THRUST = 0.5


@dataclass(frozen=True)
class Packet:
    direction: Direction
    data: bytes
    t_ns: int
    msg: Any  # decoded (rx) or as sent (tx)

    @property
    def message_type(self) -> str:
        return str(self.msg.get_type())


@dataclass(frozen=True)
class FlightPoint:
    """The model-frame state a traffic step encodes (for checking plots and frames)."""

    t_s: float
    x_m: float
    z_m: float
    theta_rad: float
    phi_rad: float
    theta_setpoint_rad: float
    thrust_setpoint: float


def flight_point(t_s: float) -> FlightPoint:
    x = 2.0 * (1.0 - math.exp(-max(0.0, t_s - 1.0)))
    phi = 0.3 * math.sin(2.86 * t_s) * math.exp(-0.05 * t_s)
    theta = 0.2 * math.sin(1.3 * t_s)
    return FlightPoint(
        t_s=t_s,
        x_m=x,
        z_m=5.0 + 0.1 * math.sin(0.7 * t_s),
        theta_rad=theta,
        phi_rad=phi,
        theta_setpoint_rad=0.9 * theta,
        thrust_setpoint=HOVER_THRUST + 0.05 * math.sin(0.5 * t_s),
    )


class _Encoder:
    def __init__(self, ids: tuple[int, int]) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
        self.parser = mavlink.MAVLink(None)

    def tx(self, msg: Any) -> tuple[bytes, Any]:
        return bytes(msg.pack(self.mav)), msg

    def rx(self, msg: Any) -> tuple[bytes, Any]:
        data = bytes(msg.pack(self.mav))
        return data, self.parser.decode(bytearray(data))


def _telemetry(p: FlightPoint, boot_ms: int) -> list[Any]:
    pitch = -p.theta_rad
    return [
        mavlink.MAVLink_attitude_message(boot_ms, 0.0, pitch, 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_local_position_ned_message(boot_ms, p.x_m, 0.0, -p.z_m, 0.0, 0.0, 0.0),
        mavlink.MAVLink_debug_vect_message(b"LOAD", boot_ms * 1000, p.phi_rad, 0.0, 12.3),
        mavlink.MAVLink_attitude_target_message(
            boot_ms, 0, list(theta_to_quaternion(p.theta_rad)), 0.0, 0.0, 0.0, p.thrust_setpoint
        ),
    ]


def _setpoint(p: FlightPoint, boot_ms: int) -> Any:
    return mavlink.MAVLink_set_attitude_target_message(
        boot_ms, 1, 1, 0b00000111, list(theta_to_quaternion(p.theta_setpoint_rad)),
        0.0, 0.0, 0.0, p.thrust_setpoint,
    )  # fmt: skip


def _heartbeat(autopilot: bool) -> Any:
    if autopilot:
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 157, 6 << 16, 4, 3
        )
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
    )


def offboard_traffic(
    duration_s: float, start_ns: int = 1_700_000_000_000_000_000
) -> Iterator[Packet]:
    """Packets of `duration_s` of flight in time order: 50 Hz ATTITUDE, LOCAL_POSITION_NED,
    DEBUG_VECT "LOAD", ATTITUDE_TARGET (rx) and SET_ATTITUDE_TARGET (tx); 1 Hz HEARTBEAT and
    SYS_STATUS (rx), HEARTBEAT (tx). About 300 packets per second."""
    vehicle, companion = _Encoder(VEHICLE_IDS), _Encoder(COMPANION_IDS)
    steps = round(duration_s * TELEMETRY_HZ)
    for k in range(steps):
        t_s = k / TELEMETRY_HZ
        t_ns = start_ns + round(t_s * 1e9)
        boot_ms = round(t_s * 1e3)
        point = flight_point(t_s)
        if k % (TELEMETRY_HZ // HEARTBEAT_HZ) == 0:
            data, msg = vehicle.rx(_heartbeat(autopilot=True))
            yield Packet("rx", data, t_ns, msg)
            status = mavlink.MAVLink_sys_status_message(
                0, 0, 0, 500, 15800, -1, 80, 0, 0, 0, 0, 0, 0
            )
            data, msg = vehicle.rx(status)
            yield Packet("rx", data, t_ns + 1000, msg)
            data, msg = companion.tx(_heartbeat(autopilot=False))
            yield Packet("tx", data, t_ns + 2000, msg)
        for i, telemetry in enumerate(_telemetry(point, boot_ms)):
            data, msg = vehicle.rx(telemetry)
            yield Packet("rx", data, t_ns + 100_000 * (i + 1), msg)
        data, msg = companion.tx(_setpoint(point, boot_ms))
        yield Packet("tx", data, t_ns + 1_000_000, msg)

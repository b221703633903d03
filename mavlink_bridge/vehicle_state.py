"""What the vehicle-side encoder needs to know about the vehicle: its status and kinematics.

`VehicleKinematics` is a protocol, so the encoder is not typed on any one simulator's state
record (the plant's `Truth` satisfies it); `VehicleStatus` is the autopilot's state machine
as the wire shows it (mode, armed, failsafe).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from .modes import Flavour, FlightMode


class VehicleKinematics(Protocol):
    """The model-frame state the telemetry streams report (SI units).

    The planar fields (x, z, vx, vz, phi, omega, theta) are the x-z plane of the 3-D state
    (a planar vehicle reports y = vy = roll = yaw = 0 and its cable in the plane). The 3-D
    fields are in the 3-D model frame (x North, y West, z up; yaw from North toward West):
    the encoder turns them into NED / FRD through `slung_load_model.frames`."""

    @property
    def x_m(self) -> float: ...
    @property
    def z_m(self) -> float: ...
    @property
    def vx_m_s(self) -> float: ...
    @property
    def vz_m_s(self) -> float: ...
    @property
    def phi_rad(self) -> float: ...
    @property
    def omega_rad_s(self) -> float: ...
    @property
    def theta_rad(self) -> float: ...
    @property
    def theta_rate_rad_s(self) -> float: ...
    @property
    def attitude_q_wxyz(self) -> tuple[float, float, float, float]: ...
    @property
    def tension_n(self) -> float: ...
    @property
    def y_m(self) -> float: ...
    @property
    def vy_m_s(self) -> float: ...
    @property
    def roll_rad(self) -> float: ...
    @property
    def yaw_rad(self) -> float: ...
    @property
    def body_rates_frd_rad_s(self) -> tuple[float, float, float]: ...
    @property
    def load_direction(self) -> tuple[float, float, float]: ...
    @property
    def load_direction_rate_1_s(self) -> tuple[float, float, float]: ...


@dataclass(frozen=True)
class Home:
    """Where the vehicle's local origin sits on Earth (PX4 SITL's default home), and how far
    home (the take-off point) lies below the local origin."""

    latitude_deg: float = 47.397742
    longitude_deg: float = 8.545594
    altitude_amsl_m: float = 488.0
    below_origin_m: float = 0.0


class LandedState(StrEnum):
    """What EXTENDED_SYS_STATE's landed_state says."""

    ON_GROUND = "on_ground"
    IN_AIR = "in_air"
    TAKEOFF = "takeoff"
    LANDING = "landing"


@dataclass(frozen=True)
class VehicleStatus:
    flavour: Flavour
    mode: FlightMode
    armed: bool
    engaged: bool
    failsafe: bool  # the last mode change was a failsafe and no request has overridden it
    motors_stopped: bool
    landed_state: LandedState = LandedState.IN_AIR

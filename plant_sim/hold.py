"""The autopilot's own controllers for when no offboard setpoint is in charge.

- `hold_command`: level, hover thrust and a simple PD position hold toward a fixed point
  (PX4's hold modes after the offboard failsafe; every non-offboard mode here).
- `climb_rate_thrust`: the vertical speed loop ArduCopter closes when SET_ATTITUDE_TARGET
  thrust is a climb rate (GUID_OPTIONS bit 3 clear), and after GUID_TIMEOUT (zero climb rate).

Pure functions of the true state (the simulated autopilot's estimator is perfect).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from slung_load_model import Params

from .contact import Contact
from .physics import Truth

# Gentle gains: the heavy load swinging at ~2.9 rad/s must not be excited.
HOLD_KP_RAD_PER_M = 0.08
HOLD_KD_RAD_PER_M_S = 0.25
HOLD_TILT_MAX_RAD = math.radians(20.0)
HOLD_KP_Z_PER_S2 = 1.0
HOLD_KD_Z_PER_S = 1.6
CLIMB_KV_PER_S = 2.0


@dataclass(frozen=True)
class HoldPoint:
    x_m: float
    z_m: float


def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


def _vertical_thrust(params: Params, truth: Truth, accel_up_m_s2: float) -> float:
    # The autopilot's hover-thrust estimate is perfect: it carries the load only when the
    # line is taut (plant_sim.contact).
    physics = params.physics
    mass = physics.total_mass_kg if truth.contact is Contact.TAUT else physics.vehicle_mass_kg
    tilt = max(math.cos(truth.theta_rad), 0.5)
    thrust = (mass * physics.gravity_m_s2 + mass * accel_up_m_s2) / tilt
    return _clip(thrust, params.thrust_min_n, params.thrust_max_n)


def hold_x_theta(truth: Truth, point: HoldPoint) -> float:
    """The pitch that brings the vehicle back over `point` (gentle PD, tilt-limited)."""
    theta = HOLD_KP_RAD_PER_M * (point.x_m - truth.x_m) - HOLD_KD_RAD_PER_M_S * truth.vx_m_s
    return _clip(theta, -HOLD_TILT_MAX_RAD, HOLD_TILT_MAX_RAD)


def hold_y_roll(truth: Truth, y_m: float) -> float:
    """3-D: the roll that brings the vehicle back to the East-West position `y_m` (model y,
    + = West; roll + = right side down tilts the thrust toward -y), the gains of the x hold."""
    roll = -(HOLD_KP_RAD_PER_M * (y_m - truth.y_m) - HOLD_KD_RAD_PER_M_S * truth.vy_m_s)
    return _clip(roll, -HOLD_TILT_MAX_RAD, HOLD_TILT_MAX_RAD)


def hold_command(params: Params, truth: Truth, point: HoldPoint) -> tuple[float, float]:
    """(theta_cmd_rad, thrust_cmd_n) holding `point` with the body level at rest."""
    theta = hold_x_theta(truth, point)
    accel = HOLD_KP_Z_PER_S2 * (point.z_m - truth.z_m) - HOLD_KD_Z_PER_S * truth.vz_m_s
    return theta, _vertical_thrust(params, truth, accel)


def climb_rate_thrust(params: Params, truth: Truth, climb_rate_m_s: float) -> float:
    """Thrust [N] that drives the vertical speed toward `climb_rate_m_s` (up positive)."""
    return _vertical_thrust(params, truth, CLIMB_KV_PER_S * (climb_rate_m_s - truth.vz_m_s))

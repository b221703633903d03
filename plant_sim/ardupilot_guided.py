"""ArduCopter's own position controller in GUIDED (after a take-off, and flying
SET_POSITION_TARGET_LOCAL_NED targets): load-blind, as ArduCopter's is.

The horizontal loop is ArduCopter's cascade with its default gains: a P on position
(PSC_POSXY_P 1.0 /s) gives a velocity demand, limited to WPNAV_SPEED; a P on velocity
(PSC_VELXY_P 2.0 /s) gives an acceleration demand, limited to WPNAV_ACCEL; the lean that
makes it is atan(a / g). The vertical loop is the plant's hold (`hold.hold_command`). The
autopilot's estimate is the truth (the plant's estimator is perfect); the swinging load is
a disturbance it does not know about.
"""

from __future__ import annotations

import math

from slung_load_model import Params

from .hold import HoldPoint, hold_command
from .params import ParamSpec
from .physics import Truth

POS_P_PER_S = 1.0  # PSC_POSXY_P
VEL_P_PER_S = 2.0  # PSC_VELXY_P

SPECS = (
    ParamSpec("WPNAV_SPEED", 500.0, 20.0, 2000.0, description="horizontal speed limit [cm/s]"),
    ParamSpec("WPNAV_ACCEL", 250.0, 50.0, 500.0,
              description="horizontal acceleration limit [cm/s^2]"),
)  # fmt: skip


def guided_command(
    params: Params, truth: Truth, target: HoldPoint, speed_cm_s: float, accel_cm_s2: float
) -> tuple[float, float]:
    """(theta_cmd_rad, thrust_cmd_n) flying to `target` (see the module docstring)."""
    v_max, a_max = speed_cm_s / 100.0, accel_cm_s2 / 100.0
    v_cmd = min(v_max, max(-v_max, POS_P_PER_S * (target.x_m - truth.x_m)))
    accel = min(a_max, max(-a_max, VEL_P_PER_S * (v_cmd - truth.vx_m_s)))
    theta = math.atan2(accel, params.physics.gravity_m_s2)
    _, thrust = hold_command(params, truth, target)
    return theta, thrust

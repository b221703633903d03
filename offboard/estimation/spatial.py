"""The 3-D EKF: the controllers' 3-D state (`P3`: position, velocity, two swing angles and
their rates) on the exact 3-D dynamics, plus the horizontal wind (Fx, Fy), the hover thrust
and the accelerometer's bias (3).

State (16): `P3` (10), Fx, Fy [N], T_h [N, command units], (b_x, b_y, b_z) [m/s^2]. The model
is `dynamics3d`'s EXACT (the plant's) written in the swing angles: from the angles and
their rates the cable direction q and q_dot, from the exact equations q_ddot, and back to the
angles through J' (q_ddot - J_dot omega) = J' J omega_dot (J = dq/d(phi_x, phi_y), CasADi).
The thrust is T_cmd (M + m) g / T_h along the measured attitude at the measured heading
(model frame: x North, y West, z up). Measurements: position, velocity, acceleration (3
each) and the swing angles from a load sensor or the payload's position when there is one.
The angles are singular where the cable lies along y (|phi_y| = 90 deg; docs/model.md §5.4).
The model's fifth input says whether the line is taut (1: the exact model) or slack (0: the
vehicle alone, the swing coasting; `offboard.estimation.slack` decides).
"""

from __future__ import annotations

import math
from enum import IntEnum

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params
from slung_load_model.dynamics3d import build_model3d, cable_direction_sx, thrust_direction_sx
from slung_load_model.layout3d import ND3, NP3, NX3, cable_from_swing

from .contract import Estimate, Measurement, finite_list, finite_vector
from .disturbance_gate import SQUARE_OVERFLOWS, gated_scalar, significance_weight
from .ekf_core import EkfFunctions, build_ekf
from .filter_base import EkfEstimator
from .planar import swing_from_pull
from .slack import SlackTuning, Vec3
from .tuning import EkfTuning, spatial_tuning


class E3(IntEnum):
    """Index of each 3-D EKF state (the first ten are `layout3d.P3`)."""

    X = 0
    Y = 1
    Z = 2
    VX = 3
    VY = 4
    VZ = 5
    PHI_X = 6
    PHI_Y = 7
    OMEGA_X = 8
    OMEGA_Y = 9
    FX = 10
    FY = 11
    HOVER = 12
    BX = 13
    BY = 14
    BZ = 15


class Z3(IntEnum):
    X = 0
    Y = 1
    Z = 2
    VX = 3
    VY = 4
    VZ = 5
    AX = 6
    AY = 7
    AZ = 8
    PHI_X = 9
    PHI_Y = 10


NE3 = len(E3)
NZ3 = len(Z3)
_ONES3 = (1.0, 1.0, 1.0)


def _rot_z(yaw: ca.SX) -> ca.SX:
    c, s = ca.cos(yaw), ca.sin(yaw)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def build_spatial_functions(params: Params) -> EkfFunctions:
    physics = params.physics
    exact = build_model3d(ModelKind.EXACT, physics)
    assert exact.f_force is not None
    hover0 = physics.hover_thrust_n
    xe = ca.SX.sym("xe", NE3)
    u = ca.SX.sym("u", 5)  # [roll, theta, yaw (model), thrust commanded, line taut (1)]
    phis, om = xe[6:8], xe[8:10]
    q = cable_direction_sx(phis[0], phis[1])
    jac = ca.jacobian(q, phis)
    qd = jac @ om
    hover = ca.fmax(xe[E3.HOVER], 0.2 * hover0)
    thrust = u[3] * hover0 / hover
    f_thrust = thrust * (_rot_z(u[2]) @ thrust_direction_sx(u[0], u[1]))
    d = ca.vertcat(xe[E3.FX], xe[E3.FY], ca.DM.zeros(ND3 - 2))
    xs3 = ca.vertcat(xe[0:6], q, qd)
    xdot3 = exact.f_force(xs3, f_thrust, d)
    acc, qdd = xdot3[3:6], xdot3[9:12]
    jdot_om = ca.jtimes(qd, phis, om)
    rhs = jac.T @ (qdd - jdot_om)
    om_dot = ca.vertcat(rhs[0] / ca.cos(phis[1]) ** 2, rhs[1])
    # the line slack: the vehicle alone (thrust, wind, gravity), the swing coasting
    alone = (f_thrust + d[0:3]) / physics.vehicle_mass_kg - ca.vertcat(0, 0, physics.gravity_m_s2)
    taut = u[4] > 0.5
    acc = ca.if_else(taut, acc, alone)
    om_dot = ca.if_else(taut, om_dot, ca.DM.zeros(2))
    xdot = ca.vertcat(xe[3:6], acc, om, om_dot, ca.DM.zeros(NE3 - NP3))
    f = ca.Function("spatial_est_f", [xe, u], [xdot])
    z = ca.vertcat(xe[0:6], acc + xe[E3.BX : E3.BZ + 1], phis)
    h = ca.Function("spatial_est_h", [xe, u], [z])
    assert NX3 == 12
    return build_ekf(f, h, "spatial")


def angles_of(q: FloatArray) -> tuple[float, float]:
    """(phi_x, phi_y) of a cable direction (`layout3d.exact_to_angles`' map)."""
    qn = q / float(np.linalg.norm(q))
    return math.atan2(float(qn[0]), float(-qn[2])), math.asin(float(np.clip(qn[1], -1.0, 1.0)))


class SpatialEkf(EkfEstimator):
    """The 3-D estimator (`Estimator`); see the module docstring. `Estimate.x` is `P3` in the
    model frame (the caller turns it into a controller's heading frame)."""

    name = "ekf3d"
    velocity_states = (E3.VX, E3.VY, E3.VZ)
    accel_measurements = (Z3.AX, Z3.AY, Z3.AZ)
    angle_states = (E3.PHI_X, E3.PHI_Y)
    swing_rate_states = (E3.OMEGA_X, E3.OMEGA_Y)
    hover_state = E3.HOVER
    measurement_names = tuple(n.name.lower() for n in Z3)

    def __init__(
        self, params: Params, tuning: EkfTuning | None = None, slack: SlackTuning | None = None
    ) -> None:
        super().__init__(params, spatial_tuning() if tuning is None else tuning, slack)

    def _functions(self) -> EkfFunctions:
        return build_spatial_functions(self.params)

    def _base_noise(self) -> tuple[FloatArray, FloatArray]:
        t = self.tuning
        q = np.zeros(NE3)
        q[[E3.VX, E3.VY, E3.VZ]] = t.accel_process_m_s2**2
        q[[E3.OMEGA_X, E3.OMEGA_Y]] = t.swing_process_rad_s2**2
        q[[E3.FX, E3.FY]] = t.force_process_n**2
        q[E3.HOVER] = t.hover_process_n**2
        q[[E3.BX, E3.BY, E3.BZ]] = t.bias_process_m_s2**2
        r = np.zeros(NZ3)
        r[[Z3.X, Z3.Y, Z3.Z]] = t.position_sigma_m**2
        r[[Z3.VX, Z3.VY, Z3.VZ]] = t.velocity_sigma_m_s**2
        r[[Z3.AX, Z3.AY, Z3.AZ]] = t.accel_sigma_m_s2**2
        r[[Z3.PHI_X, Z3.PHI_Y]] = t.load_angle_sigma_rad**2
        return q, r

    def _inputs(
        self, attitude: tuple[float, float, float], thrust_n: float, taut: bool = True
    ) -> FloatArray:
        return np.array([attitude[0], attitude[1], attitude[2], thrust_n, 1.0 if taut else 0.0])

    def _thrust_direction3(self, attitude: tuple[float, float, float]) -> Vec3:
        roll, theta, yaw = attitude
        dx, dy = math.cos(roll) * math.sin(theta), -math.sin(roll)
        c, s = math.cos(yaw), math.sin(yaw)
        return (c * dx - s * dy, s * dx + c * dy, math.cos(roll) * math.cos(theta))

    def _line_parts(
        self, x: FloatArray, z: FloatArray, mask: FloatArray
    ) -> tuple[Vec3, Vec3, Vec3, Vec3, float] | None:
        if not (mask[Z3.AX] and mask[Z3.AY] and mask[Z3.AZ]):
            return None
        xs, zs = x.tolist(), z.tolist()
        phi_x, phi_y, omega_x, omega_y = xs[E3.PHI_X], xs[E3.PHI_Y], xs[E3.OMEGA_X], xs[E3.OMEGA_Y]
        # |q_dot|^2: the two columns of dq/d(phi_x, phi_y) are orthogonal, of lengths
        # cos(phi_y) and 1
        cy = math.cos(phi_y)
        qdot_sq = (cy * omega_x) ** 2 + omega_y**2
        return (
            (zs[Z3.AX], zs[Z3.AY], zs[Z3.AZ]),
            (xs[E3.BX], xs[E3.BY], xs[E3.BZ]),
            (xs[E3.FX], xs[E3.FY], 0.0),
            (math.sin(phi_x) * cy, math.sin(phi_y), -math.cos(phi_x) * cy),
            qdot_sq,
        )

    def _reacquire(
        self, x: FloatArray, p: FloatArray, q: FloatArray, angle_sigma_rad: float
    ) -> None:
        x[E3.PHI_X], x[E3.PHI_Y] = angles_of(q)
        x[E3.OMEGA_X] = x[E3.OMEGA_Y] = 0.0
        tu = self.slack_tuning
        for i, sigma in (
            (E3.PHI_X, angle_sigma_rad),
            (E3.PHI_Y, angle_sigma_rad),
            (E3.OMEGA_X, tu.reacquired_rate_sigma_rad_s),
            (E3.OMEGA_Y, tu.reacquired_rate_sigma_rad_s),
        ):
            p[i, :] = 0.0
            p[:, i] = 0.0
            p[i, i] = sigma**2

    def _thrust_direction(self, attitude: tuple[float, float, float]) -> FloatArray:
        roll, theta, yaw = attitude
        cr = math.cos(roll)
        d0, d1, d2 = cr * math.sin(theta), -math.sin(roll), cr * math.cos(theta)
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([c * d0 - s * d1, s * d0 + c * d1, d2])

    def _measurement_vector(self, meas: Measurement) -> tuple[FloatArray, FloatArray]:
        # assembled as lists, one array each at the end (fewer numpy calls every cycle)
        z = [0.0] * NZ3
        mask = [0.0] * NZ3
        for part, first in ((meas.p_m, Z3.X), (meas.v_m_s, Z3.VX), (meas.accel_m_s2, Z3.AX)):
            v = finite_list(part, 3)
            if v is not None:
                z[first : first + 3] = v
                mask[first : first + 3] = _ONES3
        if meas.load_q is not None or meas.load_p_m is not None:
            q = finite_vector(meas.load_q, 3)
            load_p = finite_vector(meas.load_p_m, 3)
            if q is None and load_p is not None and mask[Z3.X]:
                q = load_p - np.array(z[Z3.X : Z3.Z + 1])
            if q is not None and float(np.linalg.norm(q)) > 1e-6:
                z[Z3.PHI_X], z[Z3.PHI_Y] = angles_of(q)
                mask[Z3.PHI_X] = mask[Z3.PHI_Y] = 1.0
        return np.array(z), np.array(mask)

    def _unwrap_measurement(self, z: FloatArray, mask: FloatArray, x: FloatArray) -> None:
        if mask[Z3.PHI_X]:
            turn = round((x[E3.PHI_X] - z[Z3.PHI_X]) / (2.0 * math.pi))
            z[Z3.PHI_X] += 2.0 * math.pi * turn

    def _initial(
        self, z: FloatArray, mask: FloatArray, attitude: tuple[float, float, float], thrust: float
    ) -> tuple[FloatArray, FloatArray] | None:
        if not (np.all(mask[Z3.X : Z3.Z + 1]) and np.all(mask[Z3.VX : Z3.VZ + 1])):
            return None
        tu = self.tuning
        x = np.zeros(NE3)
        x[0:6] = z[0:6]
        x[E3.HOVER] = self.hover0_n
        swing_sigma = math.pi / 2.0
        if mask[Z3.PHI_X]:
            x[E3.PHI_X], x[E3.PHI_Y] = z[Z3.PHI_X], z[Z3.PHI_Y]
            swing_sigma = tu.load_angle_sigma_rad
        elif mask[Z3.AX]:
            direction = self._thrust_direction(attitude)
            accel = z[Z3.AX : Z3.AZ + 1].copy()
            accel[:2] -= thrust * direction[:2] / self.params.physics.vehicle_mass_kg
            tilt = math.acos(float(np.clip(direction[2], -1.0, 1.0)))
            noise = self.params.physics.vehicle_mass_kg * tu.accel_sigma_m_s2
            pull = swing_from_pull(self.params, accel, tilt, thrust, noise)
            if pull is not None:
                beta, horizontal = pull
                azimuth = math.atan2(float(horizontal[1]), float(horizontal[0]))
                x[E3.PHI_X], x[E3.PHI_Y] = angles_of(cable_from_swing(beta, azimuth))
                swing_sigma = tu.initial_swing_rad
                if beta == 0.0:  # hanging: a horizontal pull is a force on the vehicle
                    x[E3.FX], x[E3.FY] = horizontal[0], horizontal[1]
        sigma = np.concatenate(
            [
                np.full(3, tu.initial_position_m),
                np.full(3, tu.initial_velocity_m_s),
                np.full(2, swing_sigma),
                np.full(2, tu.initial_swing_rate_rad_s),
                np.full(2, tu.initial_force_n),
                [tu.initial_hover_fraction * self.hover0_n],
                np.full(3, tu.initial_bias_m_s2),
            ]
        )
        return x, sigma

    def _record(
        self,
        t: float,
        x: FloatArray,
        sigma: FloatArray,
        updates: int,
        innovations: dict[str, float],
    ) -> Estimate:
        # one copy of the state, the record's fields views of it (and of `sigma`, made for
        # this record); the disturbance gate (`gated_vector`'s numbers exactly) in floats
        own = x.copy()
        xs, ss = own.tolist(), sigma.tolist()
        hover, hover_sigma = xs[E3.HOVER], ss[E3.HOVER]
        force = own[E3.FX : E3.FY + 1]
        sx, sy = ss[E3.FX], ss[E3.FY]
        k = self.tuning.disturbance_gate_sigmas
        if abs(xs[E3.FX]) > SQUARE_OVERFLOWS or abs(xs[E3.FY]) > SQUARE_OVERFLOWS:
            weight = 1.0  # a length past the float range (a diverged estimate): as it is
        else:
            weight = significance_weight(float(force @ force), (sx * sx + sy * sy) / 2.0, k)
        disturbance = np.zeros(ND3)
        disturbance[0:3] = (
            xs[E3.FX] * weight,
            xs[E3.FY] * weight,
            gated_scalar(self.hover0_n - hover, hover_sigma, k),
        )
        return Estimate(
            t_s=t,
            x=own[:NP3],
            x_sigma=sigma[:NP3],
            hover_thrust_n=hover,
            hover_thrust_sigma_n=hover_sigma,
            force_n=force,
            force_sigma_n=sigma[E3.FX : E3.FY + 1],
            accel_bias_m_s2=own[E3.BX : E3.BZ + 1],
            disturbance=disturbance,
            valid=True,
            updates=updates,
            innovations=innovations,
        )

    def _invalid_record(self, t: float) -> Estimate:
        nan = np.full(NP3, math.nan)
        return Estimate(
            t_s=t,
            x=nan,
            x_sigma=nan.copy(),
            hover_thrust_n=self.hover0_n,
            hover_thrust_sigma_n=math.nan,
            force_n=np.zeros(2),
            force_sigma_n=np.full(2, math.nan),
            accel_bias_m_s2=np.zeros(3),
            disturbance=np.zeros(ND3),
            valid=False,
        )

"""The planar EKF: the exact slung-load model plus wind, hover thrust and accelerometer bias.

State (10): [x, z, vx, vz, phi, omega] (`slung_load_model.layout.S`), the horizontal wind
force on the vehicle Fx [N], the hover thrust T_h [N, command units] and the accelerometer's
bias (b_x, b_z) [m/s^2]. The model is `ModelKind.EXACT` (the plant's), driven by the measured
pitch and the commanded thrust, the thrust the vehicle really makes taken as
T_cmd (M + m) g / T_h: a hover thrust above nominal means a heavier vehicle or a weaker
throttle, the same thing to a controller. Measurements: position, velocity, the vehicle's
acceleration (the cable's pull shows the swing in it: docs/estimation.md), and the load angle
when a sensor or the payload's position gives it. The model's third input says whether the
line is taut (1: the exact model) or slack (0: the vehicle alone, the swing coasting;
`offboard.estimation.slack` decides).
"""

from __future__ import annotations

import math
from enum import IntEnum

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, build_model

from .contract import Estimate, Measurement, finite_vector
from .disturbance_gate import gated_scalar
from .ekf_core import EkfFunctions, build_ekf
from .filter_base import EkfEstimator
from .slack import Vec3


class E(IntEnum):
    """Index of each planar EKF state."""

    X = 0
    Z = 1
    VX = 2
    VZ = 3
    PHI = 4
    OMEGA = 5
    FX = 6
    HOVER = 7
    BX = 8
    BZ = 9


class Z(IntEnum):
    """Index of each planar measurement."""

    X = 0
    Z = 1
    VX = 2
    VZ = 3
    AX = 4
    AZ = 5
    PHI = 6


NE = len(E)
NZ = len(Z)


def build_planar_functions(params: Params) -> EkfFunctions:
    physics = params.physics
    model = build_model(ModelKind.EXACT, physics)
    hover0 = physics.hover_thrust_n
    xe = ca.SX.sym("xe", NE)
    u = ca.SX.sym("u", 3)  # [theta (measured), thrust commanded, line taut (1) or slack (0)]
    hover = ca.fmax(xe[E.HOVER], 0.2 * hover0)
    thrust = u[1] * hover0 / hover
    taut6 = model.f(xe[:6], ca.vertcat(u[0], thrust), ca.vertcat(xe[E.FX], 0.0, 0.0))
    m_v, g = physics.vehicle_mass_kg, physics.gravity_m_s2
    alone6 = ca.vertcat(  # the line slack: the vehicle alone, the swing coasting
        xe[E.VX],
        xe[E.VZ],
        (thrust * ca.sin(u[0]) + xe[E.FX]) / m_v,
        thrust * ca.cos(u[0]) / m_v - g,
        xe[E.OMEGA],
        0.0,
    )
    xdot6 = ca.if_else(u[2] > 0.5, taut6, alone6)
    f = ca.Function("planar_est_f", [xe, u], [ca.vertcat(xdot6, ca.DM.zeros(4))])
    z = ca.vertcat(
        xe[E.X],
        xe[E.Z],
        xe[E.VX],
        xe[E.VZ],
        xdot6[2] + xe[E.BX],
        xdot6[3] + xe[E.BZ],
        xe[E.PHI],
    )
    h = ca.Function("planar_est_h", [xe, u], [z])
    return build_ekf(f, h, "planar")


def swing_from_pull(
    params: Params,
    accel_m_s2: FloatArray,
    tilt_rad: float,
    thrust_n: float,
    noise_n: float = 0.0,
) -> tuple[float, FloatArray] | None:
    """The swing at the first sample from the cable's pull on the vehicle,
    F = M a - thrust + M g e_z = S q (+ the wind): (swing from hanging [rad], the horizontal
    part of F, pointing toward the load).

    Only the vertical part sets the swing's size: a horizontal wind adds to the horizontal
    part, not to the vertical one. For a load at rest at its turning point the tension is
    S = m T cos(beta) / (M + m) (level), so -F_z = S cos(beta) gives cos^2 beta. `accel` and
    the thrust direction are 3-vectors (model frame); `tilt_rad` is the thrust's tilt. Near
    hanging cos^2 is flat, so the accelerometer's noise swamps the angle: a vertical pull
    within 3 `noise_n` of the hanging load's is read as hanging. None when the pull is too
    weak to tell (a slack line, a free fall)."""
    p = params.physics
    m_v, m_l = p.vehicle_mass_kg, p.load_mass_kg
    f = m_v * np.asarray(accel_m_s2, dtype=float)
    f[2] += m_v * p.gravity_m_s2 - thrust_n * math.cos(tilt_rad)
    if m_l <= 0.0 or thrust_n <= 0.0 or float(np.linalg.norm(f)) < 0.05 * m_l * p.gravity_m_s2:
        return None
    hanging_n = m_l * thrust_n / (m_v + m_l)
    if -f[2] > hanging_n - 3.0 * noise_n:
        return 0.0, f[:2]
    cos2 = min(1.0, max(0.0, -f[2] / hanging_n))
    return math.acos(math.sqrt(cos2)), f[:2]


class PlanarEkf(EkfEstimator):
    """The planar estimator (`Estimator`); see the module docstring."""

    name = "ekf"
    velocity_states = (E.VX, E.VZ)
    accel_measurements = (Z.AX, Z.AZ)
    angle_states = (E.PHI,)
    swing_rate_states = (E.OMEGA,)
    hover_state = E.HOVER
    measurement_names = tuple(n.name.lower() for n in Z)

    def _functions(self) -> EkfFunctions:
        return build_planar_functions(self.params)

    def _base_noise(self) -> tuple[FloatArray, FloatArray]:
        t = self.tuning
        q = np.zeros(NE)
        q[[E.VX, E.VZ]] = t.accel_process_m_s2**2
        q[E.OMEGA] = t.swing_process_rad_s2**2
        q[E.FX] = t.force_process_n**2
        q[E.HOVER] = t.hover_process_n**2
        q[[E.BX, E.BZ]] = t.bias_process_m_s2**2
        r = np.zeros(NZ)
        r[[Z.X, Z.Z]] = t.position_sigma_m**2
        r[[Z.VX, Z.VZ]] = t.velocity_sigma_m_s**2
        r[[Z.AX, Z.AZ]] = t.accel_sigma_m_s2**2
        r[Z.PHI] = t.load_angle_sigma_rad**2
        return q, r

    def _inputs(
        self, attitude: tuple[float, float, float], thrust_n: float, taut: bool = True
    ) -> FloatArray:
        return np.array([attitude[1], thrust_n, 1.0 if taut else 0.0])

    def _thrust_direction(self, attitude: tuple[float, float, float]) -> FloatArray:
        return np.array([math.sin(attitude[1]), math.cos(attitude[1])])

    def _thrust_direction3(self, attitude: tuple[float, float, float]) -> Vec3:
        return (math.sin(attitude[1]), 0.0, math.cos(attitude[1]))

    def _line_parts(
        self, x: FloatArray, z: FloatArray, mask: FloatArray
    ) -> tuple[Vec3, Vec3, Vec3, Vec3, float] | None:
        if not (mask[Z.AX] and mask[Z.AZ]):
            return None
        xs, zs = x.tolist(), z.tolist()
        phi, omega = xs[E.PHI], xs[E.OMEGA]
        return (
            (zs[Z.AX], 0.0, zs[Z.AZ]),
            (xs[E.BX], 0.0, xs[E.BZ]),
            (xs[E.FX], 0.0, 0.0),
            (math.sin(phi), 0.0, -math.cos(phi)),
            omega * omega,
        )

    def _reacquire(
        self, x: FloatArray, p: FloatArray, q: FloatArray, angle_sigma_rad: float
    ) -> None:
        x[E.PHI] = math.atan2(float(q[0]), float(-q[2]))
        x[E.OMEGA] = 0.0
        tu = self.slack_tuning
        for i, sigma in (
            (E.PHI, angle_sigma_rad),
            (E.OMEGA, tu.reacquired_rate_sigma_rad_s),
        ):
            p[i, :] = 0.0
            p[:, i] = 0.0
            p[i, i] = sigma**2

    def _measurement_vector(self, meas: Measurement) -> tuple[FloatArray, FloatArray]:
        z = np.zeros(NZ)
        mask = np.zeros(NZ)
        p = finite_vector(meas.p_m, 3)
        v = finite_vector(meas.v_m_s, 3)
        a = finite_vector(meas.accel_m_s2, 3)
        # plain int indices: a list of IntEnum members is the slow way to index numpy
        if p is not None:
            z[0], z[1] = p[0], p[2]  # Z.X, Z.Z
            mask[0:2] = 1.0
        if v is not None:
            z[2], z[3] = v[0], v[2]  # Z.VX, Z.VZ
            mask[2:4] = 1.0
        if a is not None:
            z[4], z[5] = a[0], a[2]  # Z.AX, Z.AZ
            mask[4:6] = 1.0
        q = finite_vector(meas.load_q, 3)
        load_p = finite_vector(meas.load_p_m, 3)
        if q is None and load_p is not None and p is not None:
            q = load_p - p
        if q is not None and math.hypot(q[0], q[2]) > 1e-6:
            z[Z.PHI] = math.atan2(q[0], -q[2])
            mask[Z.PHI] = 1.0
        return z, mask

    def _unwrap_measurement(self, z: FloatArray, mask: FloatArray, x: FloatArray) -> None:
        if mask[Z.PHI]:
            z[Z.PHI] += 2.0 * math.pi * round((x[E.PHI] - z[Z.PHI]) / (2.0 * math.pi))

    def _initial(
        self, z: FloatArray, mask: FloatArray, attitude: tuple[float, float, float], thrust: float
    ) -> tuple[FloatArray, FloatArray] | None:
        if not (mask[Z.X] and mask[Z.Z] and mask[Z.VX] and mask[Z.VZ]):
            return None
        tu = self.tuning
        x = np.zeros(NE)
        x[[E.X, E.Z, E.VX, E.VZ]] = z[[Z.X, Z.Z, Z.VX, Z.VZ]]
        x[E.HOVER] = self.hover0_n
        swing_sigma = math.pi / 2.0
        if mask[Z.PHI]:
            x[E.PHI], swing_sigma = z[Z.PHI], tu.load_angle_sigma_rad
        elif mask[Z.AX]:
            theta = attitude[1]
            accel = np.array([z[Z.AX], 0.0, z[Z.AZ]])
            accel[0] -= thrust * math.sin(theta) / self.params.physics.vehicle_mass_kg
            noise = self.params.physics.vehicle_mass_kg * self.tuning.accel_sigma_m_s2
            pull = swing_from_pull(self.params, accel, theta, thrust, noise)
            if pull is not None:
                x[E.PHI] = math.copysign(pull[0], pull[1][0])
                swing_sigma = tu.initial_swing_rad
                if pull[0] == 0.0:  # hanging: a horizontal pull is a force on the vehicle
                    x[E.FX] = pull[1][0]
        sigma = np.array(
            [
                tu.initial_position_m,
                tu.initial_position_m,
                tu.initial_velocity_m_s,
                tu.initial_velocity_m_s,
                swing_sigma,
                tu.initial_swing_rate_rad_s,
                tu.initial_force_n,
                tu.initial_hover_fraction * self.hover0_n,
                tu.initial_bias_m_s2,
                tu.initial_bias_m_s2,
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
        hover = float(x[E.HOVER])
        k = self.tuning.disturbance_gate_sigmas
        fx = gated_scalar(float(x[E.FX]), float(sigma[E.FX]), k)
        fz = gated_scalar(self.hover0_n - hover, float(sigma[E.HOVER]), k)
        return Estimate(
            t_s=t,
            x=x[:6].copy(),
            x_sigma=sigma[:6].copy(),
            hover_thrust_n=hover,
            hover_thrust_sigma_n=float(sigma[E.HOVER]),
            force_n=x[E.FX : E.FX + 1].copy(),
            force_sigma_n=sigma[E.FX : E.FX + 1].copy(),
            accel_bias_m_s2=np.array([x[E.BX], 0.0, x[E.BZ]]),
            disturbance=np.array([fx, fz, 0.0]),
            valid=True,
            updates=updates,
            innovations=innovations,
        )

    def _invalid_record(self, t: float) -> Estimate:
        nan6 = np.full(6, math.nan)
        return Estimate(
            t_s=t,
            x=nan6,
            x_sigma=nan6.copy(),
            hover_thrust_n=self.hover0_n,
            hover_thrust_sigma_n=math.nan,
            force_n=np.zeros(1),
            force_sigma_n=np.full(1, math.nan),
            accel_bias_m_s2=np.zeros(3),
            disturbance=np.zeros(3),
            valid=False,
        )

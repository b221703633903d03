"""The planar EKF: the exact slung-load model plus wind, hover thrust and accelerometer bias.

State (10): [x, z, vx, vz, phi, omega] (`slung_load_model.layout.S`), the horizontal wind
force on the vehicle Fx [N], the hover thrust T_h [N, command units] and the accelerometer's
bias (b_x, b_z) [m/s^2]. The model is `ModelKind.EXACT` (the plant's), driven by the measured
pitch and the commanded thrust, the thrust the vehicle really makes taken as
T_cmd (M + m) g / T_h: a hover thrust above nominal means a heavier vehicle or a weaker
throttle, the same thing to a controller. Measurements: position, velocity, the vehicle's
acceleration (the cable's pull shows the swing in it: docs/estimation.md), and the load angle
when a sensor or the payload's position gives it.
"""

from __future__ import annotations

import math
from enum import IntEnum

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, build_model

from .contract import CommandInput, Estimate, Measurement, finite_float, finite_vector
from .ekf_core import BufferedStep, EkfFunctions, build_ekf
from .tuning import EkfTuning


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
    u = ca.SX.sym("u", 2)  # [theta (measured), thrust commanded]
    hover = ca.fmax(xe[E.HOVER], 0.2 * hover0)
    thrust = u[1] * hover0 / hover
    xdot6 = model.f(xe[:6], ca.vertcat(u[0], thrust), ca.vertcat(xe[E.FX], 0.0, 0.0))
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


def cable_angle_from_accel(
    params: Params, accel_m_s2: FloatArray, theta_rad: float, thrust_n: float
) -> float | None:
    """The swing at the first sample, from the cable's pull on the vehicle,
    F = M a - thrust + M g e_z = S (sin phi, -cos phi) (+ the wind).

    Its vertical part alone is used for the angle: a horizontal wind adds to the horizontal
    part, not to the vertical one. For a load at rest at the turning point (omega = 0) the
    tension is S = m T cos(phi + theta) / (M + m), so -F_z = S cos phi gives cos^2 phi (about
    theta = 0); the horizontal part gives the side. None when the pull is too weak to tell
    (a slack line, a free fall)."""
    p = params.physics
    m_v, m_l = p.vehicle_mass_kg, p.load_mass_kg
    fx = m_v * accel_m_s2[0] - thrust_n * math.sin(theta_rad)
    fz = m_v * accel_m_s2[1] - thrust_n * math.cos(theta_rad) + m_v * p.gravity_m_s2
    if m_l <= 0.0 or thrust_n <= 0.0 or math.hypot(fx, fz) < 0.05 * m_l * p.gravity_m_s2:
        return None
    cos2 = min(1.0, max(0.0, -fz * (m_v + m_l) / (m_l * thrust_n)))
    return math.copysign(math.acos(math.sqrt(cos2)), fx) - theta_rad * (1.0 - cos2)


class PlanarEkf:
    """The planar estimator (`Estimator`); see the module docstring."""

    name = "ekf"

    def __init__(self, params: Params, tuning: EkfTuning | None = None) -> None:
        self.params = params
        self.tuning = tuning or EkfTuning()
        self.fn = build_planar_functions(params)
        self._step = BufferedStep(self.fn.step)
        self.hover0_n = params.physics.hover_thrust_n
        t = self.tuning
        self._q = np.array(
            [
                0.0,
                0.0,
                t.accel_process_m_s2**2,
                t.accel_process_m_s2**2,
                0.0,
                t.swing_process_rad_s2**2,
                t.force_process_n**2,
                t.hover_process_n**2,
                t.bias_process_m_s2**2,
                t.bias_process_m_s2**2,
            ]
        )
        self._r = np.array(
            [
                t.position_sigma_m**2,
                t.position_sigma_m**2,
                t.velocity_sigma_m_s**2,
                t.velocity_sigma_m_s**2,
                t.accel_sigma_m_s2**2,
                t.accel_sigma_m_s2**2,
                t.load_angle_sigma_rad**2,
            ]
        )
        self.reset()

    def reset(self) -> None:
        self._x: FloatArray | None = None
        self._p: FloatArray | None = None
        self._t_s: float | None = None
        self._theta_rad = 0.0
        self._updates = 0
        self._last: Estimate | None = None

    # --- one update ---------------------------------------------------------------------
    def update(
        self, t_s: float, measurement: Measurement, command: CommandInput | None
    ) -> Estimate:
        try:
            return self._update(t_s, measurement, command)
        except Exception as exc:  # an estimator never raises: restart on the next sample
            self.reset()
            return self._invalid(t_s, f"{type(exc).__name__}: {exc}")

    def _update(self, t_s: float, meas: Measurement, command: CommandInput | None) -> Estimate:
        t = finite_float(t_s)
        if t is None:
            return self._invalid(math.nan, "non-finite time: update skipped")
        theta_now = finite_float(meas.theta_rad)
        thrust_cmd = self.hover0_n
        if command is not None and finite_float(command.thrust_n) is not None:
            thrust_cmd = float(command.thrust_n)
        if theta_now is None:  # no attitude: the last one measured (else the command)
            theta_now = self._theta_rad
            if command is not None and finite_float(command.theta_rad) is not None:
                theta_now = float(command.theta_rad)
        z, mask = self._measurement_vector(meas)
        if self._x is None or self._p is None or self._t_s is None:
            return self._initialise(t, meas, z, mask, theta_now, thrust_cmd)
        dt = t - self._t_s
        if dt < 0.0 or dt > self.tuning.restart_after_s:
            self.reset()
            return self._initialise(t, meas, z, mask, theta_now, thrust_cmd)
        if mask[Z.PHI]:  # the measured angle unwrapped to the estimate's turn
            z[Z.PHI] += 2.0 * math.pi * round((self._x[E.PHI] - z[Z.PHI]) / (2.0 * math.pi))
        theta_flown = 0.5 * (self._theta_rad + theta_now)
        q, r = self._noise(theta_now, command, dt)
        out = self._step(
            self._x,
            self._p,
            dt,
            [theta_flown, thrust_cmd],
            [theta_now, thrust_cmd],
            z,
            mask,
            q,
            r,
        )
        x_new = np.asarray(out[0], dtype=float).reshape(NE)
        p_new = np.asarray(out[1], dtype=float)
        if not (np.all(np.isfinite(x_new)) and np.all(np.isfinite(p_new))):
            self.reset()
            return self._invalid(t, "the filter diverged: restarting on the next sample")
        x_new[E.PHI] = math.remainder(x_new[E.PHI], 2.0 * math.pi)
        self._x, self._p, self._t_s, self._theta_rad = x_new, p_new, t, theta_now
        self._updates += 1
        innov = np.asarray(out[2], dtype=float).reshape(NZ)
        return self._estimate(t, innov, mask)

    def _noise(
        self, theta_now: float, command: CommandInput | None, dt: float
    ) -> tuple[FloatArray, FloatArray]:
        """Process and measurement noise of this cycle: the thrust's uncertainty (larger while
        the attitude loop chases a far setpoint) added to the velocities and accelerations."""
        tu = self.tuning
        error = 0.0
        if command is not None and finite_float(command.theta_rad) is not None:
            error = abs(float(command.theta_rad) - theta_now)
        sigma_a = (tu.thrust_sigma_n + tu.thrust_sigma_per_rad_n * error) / (
            self.params.physics.vehicle_mass_kg
        )
        s, c = math.sin(theta_now) ** 2, math.cos(theta_now) ** 2
        q, r = self._q.copy(), self._r.copy()
        q[E.VX] += sigma_a**2 * s * dt
        q[E.VZ] += sigma_a**2 * c * dt
        r[Z.AX] += sigma_a**2 * s
        r[Z.AZ] += sigma_a**2 * c
        return q, r

    def _measurement_vector(self, meas: Measurement) -> tuple[FloatArray, FloatArray]:
        z = np.zeros(NZ)
        mask = np.zeros(NZ)
        p = finite_vector(meas.p_m, 3)
        v = finite_vector(meas.v_m_s, 3)
        a = finite_vector(meas.accel_m_s2, 3)
        if p is not None:
            z[Z.X], z[Z.Z] = p[0], p[2]
            mask[[Z.X, Z.Z]] = 1.0
        if v is not None:
            z[Z.VX], z[Z.VZ] = v[0], v[2]
            mask[[Z.VX, Z.VZ]] = 1.0
        if a is not None:
            z[Z.AX], z[Z.AZ] = a[0], a[2]
            mask[[Z.AX, Z.AZ]] = 1.0
        q = finite_vector(meas.load_q, 3)
        load_p = finite_vector(meas.load_p_m, 3)
        if q is None and load_p is not None and p is not None:
            q = load_p - p
        if q is not None and math.hypot(q[0], q[2]) > 1e-6:
            z[Z.PHI] = math.atan2(q[0], -q[2])
            mask[Z.PHI] = 1.0
        return z, mask

    def _initialise(
        self,
        t: float,
        meas: Measurement,
        z: FloatArray,
        mask: FloatArray,
        theta_now: float,
        thrust_cmd: float,
    ) -> Estimate:
        if not (mask[Z.X] and mask[Z.Z] and mask[Z.VX] and mask[Z.VZ]):
            return self._invalid(t, "waiting for position and velocity")
        tu = self.tuning
        x = np.zeros(NE)
        x[[E.X, E.Z, E.VX, E.VZ]] = z[[Z.X, Z.Z, Z.VX, Z.VZ]]
        x[E.HOVER] = self.hover0_n
        swing_sigma = math.pi / 2.0
        if mask[Z.PHI]:
            x[E.PHI], swing_sigma = z[Z.PHI], tu.load_angle_sigma_rad
        elif mask[Z.AX]:
            phi = cable_angle_from_accel(
                self.params, np.array([z[Z.AX], z[Z.AZ]]), theta_now, thrust_cmd
            )
            if phi is not None:
                x[E.PHI], swing_sigma = phi, tu.initial_swing_rad
        sig = np.array(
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
        self._x, self._p = x, np.diag(sig**2)
        self._t_s, self._theta_rad = t, theta_now
        self._updates = 1
        return self._estimate(t, np.full(NZ, math.nan), mask)

    # --- the records ----------------------------------------------------------------------
    def _estimate(self, t: float, innov: FloatArray, mask: FloatArray) -> Estimate:
        assert self._x is not None and self._p is not None
        x, sig = self._x, np.sqrt(np.maximum(np.diag(self._p), 0.0))
        hover = float(x[E.HOVER])
        est = Estimate(
            t_s=t,
            x=x[:6].copy(),
            x_sigma=sig[:6].copy(),
            hover_thrust_n=hover,
            hover_thrust_sigma_n=float(sig[E.HOVER]),
            force_n=x[[E.FX]].copy(),
            force_sigma_n=sig[[E.FX]].copy(),
            accel_bias_m_s2=np.array([x[E.BX], 0.0, x[E.BZ]]),
            disturbance=np.array([x[E.FX], self.hover0_n - hover, 0.0]),
            valid=True,
            updates=self._updates,
            innovations={n.name.lower(): float(innov[n]) for n in Z if mask[n]},
        )
        self._last = est
        return est

    def _invalid(self, t: float, message: str) -> Estimate:
        last = self._last
        if last is not None:
            return Estimate(
                t_s=t,
                x=last.x,
                x_sigma=last.x_sigma,
                hover_thrust_n=last.hover_thrust_n,
                hover_thrust_sigma_n=last.hover_thrust_sigma_n,
                force_n=last.force_n,
                force_sigma_n=last.force_sigma_n,
                accel_bias_m_s2=last.accel_bias_m_s2,
                disturbance=last.disturbance,
                valid=False,
                updates=self._updates,
                message=message,
            )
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
            updates=self._updates,
            message=message,
        )

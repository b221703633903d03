"""The 3-D plant: the exact 3-D slung-load model plus a rigid body with rotors (docs/plant-sim.md).

Acados-style, as the planar plant (`plant_sim.physics`): the translational and cable dynamics
are the shared model's exact `f_force(x, F_thrust, d)` (`slung_load_model.dynamics3d`, the
state `S3`: position, velocity, cable direction q and its rate, model frame NWU), and the
plant-only physics is kept apart here:

- a rigid body, attitude as the unit quaternion [w, x, y, z] of the body (FLU) in the model
  frame (NWU), renormalised after every step, body rates [p, q, r] (FLU), Euler's equations
  J w_dot = tau - w x J w with J = diag(Jxx, Jyy, Jzz) (`[airframe]`). The cable is attached
  at the centre of gravity, so the attitude is decoupled from the load;
- four rotors in the "+" layout of the planar plant (front +x_b, rear -x_b, left +y_b,
  right -y_b, arm d), thrust T_i = b w_i^2 along +z_b, speeds clamped to [w_min, w_max], no
  rotor lag, no blade flapping, no rotor gyroscopic torque. Front and rear spin
  counter-clockwise seen from above, left and right clockwise; the reaction torque of a rotor
  is k w_i^2 against its spin, so the yaw torque (about +z_b, model yaw + = North toward
  West) is k (w_left^2 + w_right^2 - w_front^2 - w_rear^2);
- torques: roll tau_x = d b (w_left^2 - w_right^2), pitch (about +y_b, model theta + = nose
  down) tau_y = d b (w_rear^2 - w_front^2), as in the planar plant;
- the mixer, the planar one extended (pitch exactly as in the plane):

      w_front = w_T + u_theta - u_yaw        w_left  = w_T - u_roll + u_yaw
      w_rear  = w_T - u_theta - u_yaw        w_right = w_T + u_roll + u_yaw

  with the thrust feed-forward w_T = sqrt(T_cmd / 4b). Roll and pitch deflections of the
  same sign raise the torque about their axis in the same sense (the negative gains of eq. (8)
  close both loops);
- inner loops: eq. (8)'s continuous PID on roll and on pitch, same gains and the same
  derivative-on-measurement option (`[inner_loop]`); a yaw loop, a P on the wrapped yaw error
  giving a rate command (clamped) and a P rate loop on the body rate r giving u_yaw
  (clamped), gains from Jzz and the yaw torque authority (`YawLoop`, docs/plant-sim.md).

The world-frame thrust force fed to the model is T R e_z with T = sum b w_i^2 and R the body
attitude. Commands: roll [rad] (+ = right side down, thrust toward -y = East), theta [rad]
(model pitch, + = nose down, thrust toward +x = North), yaw [rad] (model frame, from North
toward West; NED yaw = -yaw) and the collective thrust T [N]; the attitude angles are the
ZYX Euler angles of the body in the model frame (`slung_load_model.frames`). Disturbance: the
six forces of `D3` on the vehicle and on the load, model frame.

The 23 states [S3 (12), attitude quaternion (4), body rates (3), roll PID integral and
filter, pitch PID integral and filter] are integrated together with classic RK4 at
`[inner_loop] physics_rate_hz`, commands and disturbance held over each step (the disturbance
taken at the step's start time). One CasADi Function does one step; `mapaccum` runs a chunk.
The stepping rule is the planar plant's: `advance(duration_s, ...)` runs
`round(t_end * rate) - steps_done` steps.

Restricted to roll = yaw = 0 commands, an x-z-plane state and no rotor torque (k = 0, which
the planar plant does not model), this is the planar plant (tests/plant/test_plant_physics3d.py).

Not in this module yet: ground contact and a slack line (free flight only, the line always
taut), and the wiring into the plant process and the wire encoders.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, rk4_step
from slung_load_model.dynamics3d import build_model3d
from slung_load_model.frames import attitude3_to_quaternion
from slung_load_model.layout3d import ND3, NX3, S3

from .errors import PhysicsError

I_QUAT = NX3  # attitude quaternion [w, x, y, z], body FLU in the model frame NWU
I_RATES = NX3 + 4  # body rates [p, q, r] FLU
I_ROLL_INT, I_ROLL_FILT, I_PITCH_INT, I_PITCH_FILT = NX3 + 7, NX3 + 8, NX3 + 9, NX3 + 10
NXP3 = NX3 + 11
NU_CMD3 = 4  # roll, theta, yaw, thrust
NY3 = 9  # thrust, tension, 4 rotor speeds, 3 body torques
_MAX_CHUNK_STEPS = 250

# Yaw loop design figures (docs/plant-sim.md "3-D plant"): the rate loop's bandwidth, the
# outer P at a quarter of it (critically damped cascade), and the clamps that keep the yaw
# loop inside the rotor headroom the roll and pitch loops need.
YAW_RATE_BANDWIDTH_RAD_S = 4.0
YAW_RATE_LIMIT_RAD_S = 0.3
YAW_DEFLECTION_LIMIT_RAD_S = 60.0


@dataclass(frozen=True)
class YawLoop:
    """The yaw loop: r_cmd = clamp(k_yaw (yaw_cmd - yaw)), u_yaw = clamp(k_rate (r_cmd - r)).

    Linearised at loaded hover the yaw plant is Jzz r_dot = 8 k w_h u_yaw, so with
    G = 8 k w_h / Jzz the rate loop's pole is at -G k_rate = -bandwidth, and the cascade
    s^2 + bandwidth s + bandwidth k_yaw has a double pole at -bandwidth / 2 for
    k_yaw = bandwidth / 4."""

    k_yaw_per_s: float  # rate command per yaw error [rad/s per rad]
    k_rate_s: float  # rotor-speed deflection per rate error [rad/s per rad/s]
    rate_limit_rad_s: float
    deflection_limit_rad_s: float
    authority_rad_s2_per_rad_s: float  # G, yaw acceleration per rad/s of u_yaw at hover

    @staticmethod
    def from_params(params: Params) -> YawLoop:
        af = params.airframe
        w_h = math.sqrt(params.physics.hover_thrust_n / (4.0 * af.rotor_thrust_coeff_n_s2))
        g = 8.0 * af.rotor_torque_coeff_n_m_s2 * w_h / af.inertia_zz_kg_m2
        k_rate = YAW_RATE_BANDWIDTH_RAD_S / g if g > 0.0 else 0.0  # k = 0: no yaw authority
        return YawLoop(
            k_yaw_per_s=YAW_RATE_BANDWIDTH_RAD_S / 4.0,
            k_rate_s=k_rate,
            rate_limit_rad_s=YAW_RATE_LIMIT_RAD_S,
            deflection_limit_rad_s=YAW_DEFLECTION_LIMIT_RAD_S,
            authority_rad_s2_per_rad_s=g,
        )


@dataclass(frozen=True)
class Truth3d:
    """The 3-D plant's true state at one instant (model frame NWU unless named, SI units)."""

    t_s: float
    state: FloatArray  # S3: position, velocity, cable direction q (unit), q rate
    attitude_q_wxyz: tuple[float, float, float, float]  # NED -> FRD (slung_load_model.frames)
    roll_rad: float  # + = right side down
    theta_rad: float  # model pitch, + = nose down
    yaw_rad: float  # model yaw, from North toward West (NED yaw = -yaw_rad)
    body_rates_frd_rad_s: tuple[float, float, float]  # roll, pitch, yaw rates, body FRD
    rotor_speeds_rad_s: tuple[float, float, float, float]  # front, rear, left, right
    thrust_n: float  # collective thrust produced, sum b w_i^2
    tension_n: float
    torque_flu_n_m: tuple[float, float, float]  # rotor torques on the body, FLU
    disturbance: FloatArray  # D3 forces acting at t_s
    command: tuple[float, float, float, float]  # roll, theta, yaw [rad], thrust [N] held

    @property
    def p_m(self) -> FloatArray:
        return np.asarray(self.state[S3.X : S3.Z + 1], dtype=float)

    @property
    def v_m_s(self) -> FloatArray:
        return np.asarray(self.state[S3.VX : S3.VZ + 1], dtype=float)

    @property
    def q_cable(self) -> FloatArray:
        return np.asarray(self.state[S3.QX : S3.QZ + 1], dtype=float)

    @property
    def qdot_cable_1_s(self) -> FloatArray:
        return np.asarray(self.state[S3.QDX : S3.QDZ + 1], dtype=float)


def _rotation(qn: ca.SX) -> ca.SX:
    """Rotation matrix (body -> model frame) of a unit quaternion [w, x, y, z]."""
    w, x, y, z = qn[0], qn[1], qn[2], qn[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def _euler(r: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(roll, theta, yaw) of R = R_z(yaw) R_y(theta) R_x(roll)."""
    roll = ca.atan2(r[2, 1], r[2, 2])
    theta = ca.atan2(-r[2, 0], ca.sqrt(r[0, 0] ** 2 + r[1, 0] ** 2))
    yaw = ca.atan2(r[1, 0], r[0, 0])
    return roll, theta, yaw


def build_plant3d_functions(params: Params) -> tuple[ca.Function, ca.Function]:
    """CasADi functions of the 3-D plant: one RK4 step (X, ucmd, d) -> X_next and the outputs
    (X, ucmd, d) -> [T, S, w_front, w_rear, w_left, w_right, tau_x, tau_y, tau_z]."""
    model = build_model3d(ModelKind.EXACT, params.physics)
    f_force, tension_force = model.f_force, model.tension_force
    if f_force is None or tension_force is None:  # EXACT always has them
        raise PhysicsError("the exact 3-D model has no force-input functions")
    af, il = params.airframe, params.inner_loop
    b, k, arm = af.rotor_thrust_coeff_n_s2, af.rotor_torque_coeff_n_m_s2, af.arm_length_m
    j = ca.DM([af.inertia_xx_kg_m2, af.inertia_yy_kg_m2, af.inertia_zz_kg_m2])
    w_min, w_max = af.rotor_speed_min_rad_s, af.rotor_speed_max_rad_s
    n_f = il.filter_n_per_s
    yaw_loop = YawLoop.from_params(params)

    xp = ca.SX.sym("xp", NXP3)
    ucmd = ca.SX.sym("ucmd", NU_CMD3)
    d = ca.SX.sym("d", ND3)

    def clamp(v: ca.SX, lo: float, hi: float) -> ca.SX:
        return ca.fmin(ca.fmax(v, lo), hi)

    def pid(err: ca.SX, meas: ca.SX, integral: ca.SX, filt: ca.SX) -> tuple[ca.SX, ca.SX]:
        """eq. (8): (deflection, derivative input); the filter state follows N (d_in - filt)."""
        d_in = -meas if il.derivative_on_measurement else err
        return il.kp * err + il.ki * integral + il.kd * n_f * (d_in - filt), d_in

    def plant(xs: ca.SX, uc: ca.SX) -> dict[str, ca.SX]:
        quat = xs[I_QUAT : I_QUAT + 4]
        qn = quat / ca.norm_2(quat)
        rot = _rotation(qn)
        roll, theta, yaw = _euler(rot)
        rates = xs[I_RATES : I_RATES + 3]
        e_roll, e_theta = uc[0] - roll, uc[1] - theta
        u_roll, din_roll = pid(e_roll, roll, xs[I_ROLL_INT], xs[I_ROLL_FILT])
        u_theta, din_theta = pid(e_theta, theta, xs[I_PITCH_INT], xs[I_PITCH_FILT])
        e_yaw = ca.atan2(ca.sin(uc[2] - yaw), ca.cos(uc[2] - yaw))
        lim_r, lim_u = yaw_loop.rate_limit_rad_s, yaw_loop.deflection_limit_rad_s
        rate_cmd = clamp(yaw_loop.k_yaw_per_s * e_yaw, -lim_r, lim_r)
        u_yaw = clamp(yaw_loop.k_rate_s * (rate_cmd - rates[2]), -lim_u, lim_u)
        w_t = ca.sqrt(ca.fmax(uc[3], 0.0) / (4.0 * b))
        front = clamp(w_t + u_theta - u_yaw, w_min, w_max)
        rear = clamp(w_t - u_theta - u_yaw, w_min, w_max)
        left = clamp(w_t - u_roll + u_yaw, w_min, w_max)
        right = clamp(w_t + u_roll + u_yaw, w_min, w_max)
        thrust = b * (front**2 + rear**2 + left**2 + right**2)
        torque = ca.vertcat(
            arm * b * (left**2 - right**2),
            arm * b * (rear**2 - front**2),
            k * (left**2 + right**2 - front**2 - rear**2),
        )
        return {
            "qn": qn,
            "rot": rot,
            "rates": rates,
            "speeds": ca.vertcat(front, rear, left, right),
            "thrust": thrust,
            "torque": torque,
            "f_thrust": thrust * rot[:, 2],
            "pid": ca.vertcat(e_roll, din_roll, e_theta, din_theta),
        }

    def ode(xs: ca.SX, uc: ca.SX, dd: ca.SX) -> ca.SX:
        pl = plant(xs, uc)
        qn, rates = pl["qn"], pl["rates"]
        w, x, y, z = qn[0], qn[1], qn[2], qn[3]
        p, q, r = rates[0], rates[1], rates[2]
        quat_dot = 0.5 * ca.vertcat(
            -x * p - y * q - z * r,
            w * p + y * r - z * q,
            w * q + z * p - x * r,
            w * r + x * q - y * p,
        )
        rates_dot = (pl["torque"] - ca.cross(rates, j * rates)) / j
        e_roll, din_roll, e_theta, din_theta = (pl["pid"][i] for i in range(4))
        return ca.vertcat(
            f_force(xs[:NX3], pl["f_thrust"], dd),
            quat_dot,
            rates_dot,
            e_roll,
            n_f * (din_roll - xs[I_ROLL_FILT]),
            e_theta,
            n_f * (din_theta - xs[I_PITCH_FILT]),
        )

    ode_fn = ca.Function("plant3d_ode", [xp, ucmd, d], [ode(xp, ucmd, d)])
    x_next = rk4_step(ode_fn, 1.0 / il.physics_rate_hz)(xp, ucmd, d)  # the model's RK4
    quat_next = x_next[I_QUAT : I_QUAT + 4]
    x_next = ca.vertcat(
        x_next[:I_QUAT], quat_next / ca.norm_2(quat_next), x_next[I_QUAT + 4 :]
    )  # renormalised every step
    step = ca.Function("plant3d_step", [xp, ucmd, d], [x_next], ["xp", "ucmd", "d"], ["xp_next"])

    pl = plant(xp, ucmd)
    tension = tension_force(xp[:NX3], pl["f_thrust"], d)
    outputs = ca.Function(
        "plant3d_outputs",
        [xp, ucmd, d],
        [ca.vertcat(pl["thrust"], tension, pl["speeds"], pl["torque"])],
        ["xp", "ucmd", "d"],
        ["y"],
    )
    return step, outputs


@dataclass
class _Functions3d:
    step: ca.Function
    outputs: ca.Function
    chunks: dict[int, ca.Function] = field(default_factory=dict)

    def chunk(self, n: int) -> ca.Function:
        """(X0, U 4xn, D_in 6xn, D_out 6xn) -> (states NXP3xn, outputs NY3xn) for n steps."""
        fn = self.chunks.get(n)
        if fn is None:
            x0 = ca.MX.sym("x0", NXP3)
            u = ca.MX.sym("u", NU_CMD3, n)
            d_in = ca.MX.sym("d_in", ND3, n)
            d_out = ca.MX.sym("d_out", ND3, n)
            traj = self.step.mapaccum(f"plant3d_{n}", n)(x0, u, d_in)
            ys = self.outputs.map(n)(traj, u, d_out) if n > 1 else self.outputs(traj, u, d_out)
            fn = ca.Function(f"plant3d_chunk_{n}", [x0, u, d_in, d_out], [traj, ys]).expand()
            if len(self.chunks) > 64:
                self.chunks.clear()
            self.chunks[n] = fn
        return fn


DisturbanceFn = Callable[[float, FloatArray], FloatArray]
"""(t_s, x_s3) -> the D3 forces at time t for the exact state x (`S3`), e.g.
`Scenario.disturbance3_fn(cable_m)`: the planar torque T_phi becomes a load force across the
cable, so the forces may depend on the state."""


class PlantPhysics3d:
    """The simulated 3-D vehicle + load in free flight, advanced in whole physics steps.

    `initial_state`: an `S3` state (e.g. `layout3d.state3` or `planar_to_exact`); the body
    starts level at `initial_yaw_rad` (model yaw) at rest, the PIDs at zero. `disturbance`:
    the `D3` forces as a function of time [s] and the exact state (None: no disturbance),
    taken at each physics step's start and held over the step. A disturbance that depends on
    the state is evaluated step by step; `disturbance_uses_state=False` promises it does not
    (the times of a whole chunk are then evaluated at once, with the chunk's first state).
    `truth_rate_hz` > 0 collects decimated samples during `advance`, handed out by
    `drain_samples()`.
    """

    def __init__(
        self,
        params: Params,
        initial_state: FloatArray,
        *,
        initial_yaw_rad: float = 0.0,
        disturbance: DisturbanceFn | None = None,
        disturbance_uses_state: bool = True,
        truth_rate_hz: float = 0.0,
    ) -> None:
        x0 = np.asarray(initial_state, dtype=float).reshape(-1)
        if x0.shape != (NX3,) or not np.all(np.isfinite(x0)):
            raise PhysicsError(f"initial_state must be {NX3} finite numbers (S3)")
        self.params = params
        self.rate_hz = params.inner_loop.physics_rate_hz
        self.dt_s = 1.0 / self.rate_hz
        self.yaw_loop = YawLoop.from_params(params)
        step, outputs = build_plant3d_functions(params)
        self._fn = _Functions3d(step=step, outputs=outputs)
        self._disturbance = disturbance
        self._stepwise = disturbance is not None and disturbance_uses_state
        self._decimation = max(1, round(self.rate_hz / truth_rate_hz)) if truth_rate_hz > 0 else 0
        self._xp = np.zeros(NXP3)
        self._xp[:NX3] = x0
        half = 0.5 * initial_yaw_rad
        self._xp[I_QUAT : I_QUAT + 4] = [math.cos(half), 0.0, 0.0, math.sin(half)]
        self._steps = 0
        self._t_end_s = 0.0
        self._cmd = np.array([0.0, 0.0, initial_yaw_rad, params.physics.hover_thrust_n])
        self._samples: list[Truth3d] = []
        self._truth_cache: Truth3d | None = None

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def t_s(self) -> float:
        return self._steps * self.dt_s

    @property
    def plant_state(self) -> FloatArray:
        """The full integrated state (a copy): S3, quaternion, body rates, PID states."""
        return self._xp.copy()

    def advance(
        self, duration_s: float, roll_rad: float, theta_rad: float, yaw_rad: float, thrust_n: float
    ) -> None:
        """Advance by `duration_s` (rounded to physics steps) holding the commands."""
        if duration_s < 0 or not math.isfinite(duration_s):
            raise PhysicsError(f"duration_s must be finite and >= 0, got {duration_s}")
        cmd = np.array([roll_rad, theta_rad, yaw_rad, thrust_n], dtype=float)
        if not np.all(np.isfinite(cmd)):
            raise PhysicsError(f"non-finite command {cmd.tolist()}")
        self._t_end_s += duration_s
        n_total = round(self._t_end_s * self.rate_hz) - self._steps
        if n_total > 0 or not np.array_equal(cmd, self._cmd):
            self._truth_cache = None
        self._cmd = cmd
        remaining = max(0, n_total)
        while remaining > 0:
            n = min(remaining, _MAX_CHUNK_STEPS)
            self._run_chunk(n)
            remaining -= n

    def disturbance_series(self, t_s: FloatArray, x_s3: FloatArray | None = None) -> FloatArray:
        """The D3 forces at each time (rows), for the exact state `x_s3` (default: the
        current one)."""
        if self._disturbance is None:
            return np.zeros((len(t_s), ND3))
        x = self._xp[:NX3].copy() if x_s3 is None else np.asarray(x_s3, dtype=float)
        return np.array([np.asarray(self._disturbance(float(t), x), dtype=float) for t in t_s])

    def _run_chunk(self, n: int) -> None:
        if self._stepwise:
            self._run_steps(n)
            return
        k0 = self._steps
        t = (k0 + np.arange(n + 1, dtype=np.float64)) * self.dt_s
        d = self.disturbance_series(t).T
        u = np.repeat(self._cmd.reshape(NU_CMD3, 1), n, axis=1)
        traj_dm, ys_dm = self._fn.chunk(n)(self._xp, u, d[:, :n], d[:, 1:])
        traj, ys = traj_dm.full(), ys_dm.full()
        if not np.all(np.isfinite(traj[:, -1])):
            raise PhysicsError(f"plant state diverged near t = {t[-1]:.3f} s")
        self._xp = traj[:, -1].copy()
        self._steps = k0 + n
        if self._decimation:
            ks = k0 + 1 + np.arange(n)
            for col in np.nonzero(ks % self._decimation == 0)[0]:
                self._samples.append(
                    self._make_truth(int(ks[col]), traj[:, col], ys[:, col], d[:, col + 1])
                )

    def _run_steps(self, n: int) -> None:
        """n steps one at a time: a state-dependent disturbance at each step's start state."""
        d = self.disturbance_series(np.array([self.t_s]))[0]
        for _ in range(n):
            xp = self._fn.step(self._xp, self._cmd, d).full().reshape(-1)
            if not np.all(np.isfinite(xp)):
                raise PhysicsError(f"plant state diverged near t = {self.t_s + self.dt_s:.3f} s")
            self._xp = xp
            self._steps += 1
            d = self.disturbance_series(np.array([self.t_s]))[0]
            if self._decimation and self._steps % self._decimation == 0:
                y = self._fn.outputs(self._xp, self._cmd, d).full().reshape(-1)
                self._samples.append(self._make_truth(self._steps, self._xp, y, d))

    def truth(self) -> Truth3d:
        """The state at the current step boundary."""
        if self._truth_cache is None:
            d = self.disturbance_series(np.array([self.t_s]))[0]
            y = self._fn.outputs(self._xp, self._cmd, d).full().reshape(-1)
            self._truth_cache = self._make_truth(self._steps, self._xp, y, d)
        return self._truth_cache

    def drain_samples(self) -> list[Truth3d]:
        out, self._samples = self._samples, []
        return out

    def _make_truth(self, step_index: int, xp: FloatArray, y: FloatArray, d: FloatArray) -> Truth3d:
        roll, theta, yaw = attitude_euler(xp[I_QUAT : I_QUAT + 4])
        q_ned_frd = attitude3_to_quaternion(roll, theta, -yaw)
        p, q, r = (float(v) for v in xp[I_RATES : I_RATES + 3])
        c = self._cmd
        return Truth3d(
            t_s=step_index * self.dt_s,
            state=np.array(xp[:NX3], dtype=float),
            attitude_q_wxyz=(
                float(q_ned_frd[0]),
                float(q_ned_frd[1]),
                float(q_ned_frd[2]),
                float(q_ned_frd[3]),
            ),
            roll_rad=roll,
            theta_rad=theta,
            yaw_rad=yaw,
            body_rates_frd_rad_s=(p, -q, -r),  # FLU -> FRD: y and z change sign
            rotor_speeds_rad_s=(float(y[2]), float(y[3]), float(y[4]), float(y[5])),
            thrust_n=float(y[0]),
            tension_n=float(y[1]),
            torque_flu_n_m=(float(y[6]), float(y[7]), float(y[8])),
            disturbance=np.array(d, dtype=float),
            command=(float(c[0]), float(c[1]), float(c[2]), float(c[3])),
        )


def attitude_euler(quat_wxyz: FloatArray) -> tuple[float, float, float]:
    """(roll, theta, yaw) [rad] of a body (FLU) quaternion in the model frame (NWU), the ZYX
    Euler angles of R = R_z(yaw) R_y(theta) R_x(roll)."""
    w, x, y, z = (float(v) for v in np.asarray(quat_wxyz, dtype=float) / np.linalg.norm(quat_wxyz))
    r20 = 2 * (x * z - w * y)
    r21, r22 = 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    r00, r10 = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z)
    return (
        math.atan2(r21, r22),
        math.atan2(-r20, math.hypot(r00, r10)),
        math.atan2(r10, r00),
    )

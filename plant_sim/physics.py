"""The plant: the exact slung-load model plus what only the plant has (docs/model.md §1-2).

See paper §IV for the setting.

Plant-only physics, on top of `slung_load_model`'s EXACT `f(x, u, d)` (the same function the
controllers predict with, acados-style):

- pitch is a rigid-body state: J_yy theta_ddot = tau (model theta: + = nose down), decoupled
  from the load (the cable is attached at the centre of gravity);
- four rotors in a "+" layout (front, rear, left, right) at arm d, thrust T_i = b w_i^2, rotor
  speeds clamped to [w_min, w_max] (no rotor lag: the X-4 Flyer model has none). The collective
  thrust fed to the model is T = sum T_i; the pitch torque is d b (w_rear^2 - w_front^2) in the
  model's nose-down-positive sense;
- the mixer: w_front = w_T + u_theta, w_rear = w_T - u_theta, w_left = w_right = w_T;
- the thrust feed-forward by exact inversion, w_T = sqrt(T_cmd / 4b);
- the inner pitch PID of the paper's eq. (8), u_theta = (Kp + Ki/s + Kd N s/(s + N)) e with
  e = theta_cmd - theta; by default the derivative acts on the measurement (-theta) instead of
  the error (`[inner_loop] derivative_on_measurement`), which removes the 38 % overshoot of the
  paper's version (docs/model.md §2). The PID is continuous (integrator and filter are states).

The 10 states [x, z, vx, vz, phi, omega, theta, theta_rate, pid_integral, pid_filter] are
integrated together with classic RK4 at `[inner_loop] physics_rate_hz` (1 kHz by default); the
commands and the disturbance are held over each 1 ms step, the disturbance taken from the
scenario at the step's start time. One CasADi Function does one step; `mapaccum` runs a whole
control period in one call, through numpy buffers (`buffered_call`: no conversion to CasADi
matrices and back, which cost four fifths of the call).

The stepping rule (what the plant process does in lockstep, and what an in-process simulation
must do to reproduce it exactly)::

    plant = PlantPhysics(params, scenario)        # t = 0, the scenario's initial state, level
    truth = plant.truth()                          # sample at the step boundary
    for k in range(n):
        plant.advance(1 / step_hz, theta_cmd_rad, thrust_cmd_n)   # commands held over the step
        truth = plant.truth()

`advance(duration_s, ...)` runs `round((t_end) * rate) - steps_done` physics steps, where
t_end accumulates the requested durations, so periods that are not a whole number of physics
steps keep the right average rate and the result depends only on the sequence of calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, Scenario, build_model, rk4_step
from slung_load_model.frames import theta_to_quaternion
from slung_load_model.layout import ND, NX

from .buffered_call import BufferedCall
from .contact import (
    GROUND_Z_M,
    LIFTOFF_MARGIN_N,
    Contact,
    becomes_taut,
    free_vehicle_model,
    load_position,
    on_ground,
    rest_on_ground,
    taut_jerk,
    touchdown,
)
from .errors import PhysicsError

NXP = NX + 4  # model state + theta, theta rate, PID integral, PID derivative filter
I_THETA, I_THETA_RATE, I_INTEGRAL, I_FILTER = NX, NX + 1, NX + 2, NX + 3
_MAX_CHUNK_STEPS = 250  # longest single mapaccum call; longer advances are split
_CONTACT_CHUNK_STEPS = 10  # near the ground: contact changes are checked every 10 steps
_NEAR_GROUND_M = 0.5


@dataclass(frozen=True)
class Truth:
    """The plant's true state at one instant (model frame, SI units)."""

    t_s: float  # sim time since engagement (scenario time)
    state: FloatArray  # [x_m, z_m, vx_m_s, vz_m_s, phi_rad, omega_rad_s]
    theta_rad: float  # model pitch (+ = nose down, tilts thrust toward +x)
    theta_rate_rad_s: float
    attitude_q_wxyz: tuple[float, float, float, float]  # NED -> FRD, yaw North, wings level
    rotor_speeds_rad_s: tuple[float, float, float, float]  # front, rear, left, right
    thrust_n: float  # collective thrust actually produced, sum b w_i^2
    tension_n: float  # cable tension S
    disturbance: FloatArray  # [fx_n, fz_n, tphi_n_m] acting at t_s
    theta_cmd_rad: float
    thrust_cmd_n: float
    contact: Contact = Contact.TAUT  # landed / slack line / taut line (plant_sim.contact)

    @property
    def landed(self) -> bool:
        return self.contact is Contact.LANDED

    @property
    def x_m(self) -> float:
        return float(self.state[0])

    @property
    def z_m(self) -> float:
        return float(self.state[1])

    @property
    def vx_m_s(self) -> float:
        return float(self.state[2])

    @property
    def vz_m_s(self) -> float:
        return float(self.state[3])

    @property
    def phi_rad(self) -> float:
        return float(self.state[4])

    @property
    def omega_rad_s(self) -> float:
        return float(self.state[5])

    # -- the 3-D fields of `VehicleKinematics`: a planar vehicle lives in the plane y = 0 ----
    @property
    def y_m(self) -> float:
        return 0.0

    @property
    def vy_m_s(self) -> float:
        return 0.0

    @property
    def roll_rad(self) -> float:
        return 0.0

    @property
    def yaw_rad(self) -> float:
        return 0.0

    @property
    def body_rates_frd_rad_s(self) -> tuple[float, float, float]:
        return 0.0, -self.theta_rate_rad_s, 0.0  # model theta + = nose down = -FRD pitch

    @property
    def load_direction(self) -> tuple[float, float, float]:
        phi = self.phi_rad
        return math.sin(phi), 0.0, -math.cos(phi)

    @property
    def load_direction_rate_1_s(self) -> tuple[float, float, float]:
        phi, om = self.phi_rad, self.omega_rad_s
        return om * math.cos(phi), 0.0, om * math.sin(phi)


@dataclass
class _Functions:
    step: ca.Function  # (X, ucmd, d) -> X_next, one physics step
    outputs: ca.Function  # (X, ucmd, d) -> [T, S, w_front, w_rear, w_left, w_right]
    chunks: dict[int, BufferedCall] = field(default_factory=dict)

    def chunk(self, n: int) -> BufferedCall:
        """(X0, U 2xn, D_in 3xn, D_out 3xn) -> (states NXPxn, outputs 6xn) for n steps.

        Column k holds the state at the end of step k and the outputs there (D_out: the
        disturbance at that instant). Called through numpy buffers (`BufferedCall`: the same
        evaluation as calling the Function, without converting to CasADi matrices)."""
        fn = self.chunks.get(n)
        if fn is None:
            x0 = ca.MX.sym("x0", NXP)
            u = ca.MX.sym("u", 2, n)
            d_in = ca.MX.sym("d_in", ND, n)
            d_out = ca.MX.sym("d_out", ND, n)
            traj = self.step.mapaccum(f"plant_{n}", n)(x0, u, d_in)
            ys = self.outputs.map(n)(traj, u, d_out) if n > 1 else self.outputs(traj, u, d_out)
            fn = BufferedCall(
                ca.Function(f"plant_chunk_{n}", [x0, u, d_in, d_out], [traj, ys]).expand()
            )
            if len(self.chunks) > 64:
                self.chunks.clear()
            self.chunks[n] = fn
        return fn


def build_plant_functions(
    params: Params, *, slack: bool = False
) -> tuple[ca.Function, ca.Function]:
    """CasADi functions of the plant: one RK4 physics step and the algebraic outputs.

    `slack`: the vehicle alone, the line slack and the load resting (`contact`)."""
    model = build_model(ModelKind.EXACT, params.physics)
    translational = free_vehicle_model(params.physics) if slack else model.f
    af, il = params.airframe, params.inner_loop
    b, arm, j_yy = af.rotor_thrust_coeff_n_s2, af.arm_length_m, af.inertia_yy_kg_m2
    w_min, w_max = af.rotor_speed_min_rad_s, af.rotor_speed_max_rad_s
    n_f = il.filter_n_per_s

    xp = ca.SX.sym("xp", NXP)
    ucmd = ca.SX.sym("ucmd", 2)
    d = ca.SX.sym("d", ND)

    def rotors(xs: ca.SX, uc: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
        theta = xs[I_THETA]
        err = uc[0] - theta
        d_in = -theta if il.derivative_on_measurement else err
        deriv = il.kd * n_f * (d_in - xs[I_FILTER])
        u_theta = il.kp * err + il.ki * xs[I_INTEGRAL] + deriv
        w_t = ca.sqrt(ca.fmax(uc[1], 0.0) / (4.0 * b))
        front = ca.fmin(ca.fmax(w_t + u_theta, w_min), w_max)
        rear = ca.fmin(ca.fmax(w_t - u_theta, w_min), w_max)
        side = ca.fmin(ca.fmax(w_t, w_min), w_max)
        return front, rear, side, err, d_in

    def ode(xs: ca.SX, uc: ca.SX, dd: ca.SX) -> ca.SX:
        front, rear, side, err, d_in = rotors(xs, uc)
        thrust = b * (front**2 + rear**2 + 2.0 * side**2)
        # Front rotor ahead of the CoG: more front thrust pitches the nose UP (model theta down).
        theta_acc = arm * b * (rear**2 - front**2) / j_yy
        u_model = ca.vertcat(xs[I_THETA], thrust)
        xdot_model = translational(xs[:NX], u_model, dd)
        return ca.vertcat(
            xdot_model,
            xs[I_THETA_RATE],
            theta_acc,
            err,
            n_f * (d_in - xs[I_FILTER]),
        )

    ode_fn = ca.Function("plant_ode", [xp, ucmd, d], [ode(xp, ucmd, d)])
    x_next = rk4_step(ode_fn, 1.0 / il.physics_rate_hz)(xp, ucmd, d)  # the model's RK4
    step = ca.Function("plant_step", [xp, ucmd, d], [x_next], ["xp", "ucmd", "d"], ["xp_next"])

    front, rear, side, _, _ = rotors(xp, ucmd)
    thrust = b * (front**2 + rear**2 + 2.0 * side**2)
    tension = 0.0 if slack else model.tension(xp[:NX], ca.vertcat(xp[I_THETA], thrust), d)
    outputs = ca.Function(
        "plant_outputs",
        [xp, ucmd, d],
        [ca.vertcat(thrust, tension, front, rear, side, side)],
        ["xp", "ucmd", "d"],
        ["y"],
    )
    return step, outputs


class PlantPhysics:
    """The simulated vehicle + load, advanced in whole physics steps (see module docstring).

    `advance(duration_s, theta_cmd_rad, thrust_cmd_n)` holds the commands over the interval;
    `truth()` returns the state at the current step boundary. Truth samples at a decimated rate
    (`truth_rate_hz`, 0 = off) are collected during `advance` and handed out by
    `drain_samples()`, for ground-truth logging.
    """

    def __init__(
        self,
        params: Params,
        scenario: Scenario,
        *,
        truth_rate_hz: float = 0.0,
        ground_start: bool = False,
    ) -> None:
        self.params = params
        self.scenario = scenario
        self.rate_hz = params.inner_loop.physics_rate_hz
        self.dt_s = 1.0 / self.rate_hz
        step, outputs = build_plant_functions(params)
        self._fn = _Functions(step=step, outputs=outputs)
        self._free: _Functions | None = None  # built on first use (the line goes slack)
        self._decimation = max(1, round(self.rate_hz / truth_rate_hz)) if truth_rate_hz > 0 else 0
        hover_n = params.physics.hover_thrust_n
        self._xp = np.zeros(NXP)
        # With a ground, the vehicle starts landed at the origin, the load resting beside it,
        # and the scenario (its swing, its disturbance clock) begins at `begin_scenario()`.
        self.has_ground = ground_start
        self.contact = Contact.LANDED if ground_start else Contact.TAUT
        self.load_rest_xz_m: tuple[float, float] = (0.0, GROUND_Z_M)
        self.scenario_t0_s: float | None = None if ground_start else 0.0
        self.jerks = 0  # times the line snapped taut
        if not ground_start:
            self._xp[:NX] = scenario.initial_state
        self._steps = 0
        self._t_end_s = 0.0
        self._cmd = np.array([0.0, hover_n])
        self._samples: list[Truth] = []
        self._truth_cache: Truth | None = None
        self._last: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._changes = list(scenario.plant_changes)  # pending, in time order
        self._gust_windows = [
            (g.start_s, g.start_s + g.duration_s) for g in scenario.disturbance.gusts
        ]
        self._base_disturbance = np.array(
            [
                scenario.disturbance.fx_n,
                scenario.disturbance.fz_n,
                scenario.disturbance.tphi_n_m,
            ]
        )

    # -- stepping ----------------------------------------------------------------------------
    @property
    def steps(self) -> int:
        """Physics steps taken since t = 0."""
        return self._steps

    @property
    def t_s(self) -> float:
        return self._steps * self.dt_s

    def advance(self, duration_s: float, theta_cmd_rad: float, thrust_cmd_n: float) -> None:
        """Advance by `duration_s` (rounded to physics steps) holding the commands.

        Non-finite commands are a caller bug and raise PhysicsError. Read the result with
        `truth()`.
        """
        if duration_s < 0 or not math.isfinite(duration_s):
            raise PhysicsError(f"duration_s must be finite and >= 0, got {duration_s}")
        self._t_end_s += duration_s
        target = round(self._t_end_s * self.rate_hz)
        self.advance_steps(target - self._steps, theta_cmd_rad, thrust_cmd_n)

    def advance_steps(self, n_steps: int, theta_cmd_rad: float, thrust_cmd_n: float) -> None:
        """Advance exactly `n_steps` physics steps holding the commands."""
        if not (math.isfinite(theta_cmd_rad) and math.isfinite(thrust_cmd_n)):
            raise PhysicsError(f"non-finite command theta={theta_cmd_rad}, T={thrust_cmd_n}")
        cmd = np.array([theta_cmd_rad, thrust_cmd_n])
        if n_steps > 0 or not np.array_equal(cmd, self._cmd):
            self._truth_cache = None
            self._last = None
        self._cmd = cmd
        remaining = max(0, int(n_steps))
        while remaining > 0:
            n = min(remaining, self._chunk_limit())
            change_at = self._next_change_step()
            if change_at is not None and change_at - self._steps < n:
                n = change_at - self._steps
                if n <= 0:
                    self._apply_change()
                    continue
            if self.contact is Contact.LANDED:
                self._run_landed(n)
            else:
                self._run_chunk(n)
            self._update_contact()
            remaining -= n
        # keep the accumulated end time consistent with direct step calls
        if self._t_end_s < self._steps * self.dt_s - 0.5 * self.dt_s:
            self._t_end_s = self._steps * self.dt_s

    # -- the scenario's plant changes (a payload picked up in flight) ------------------------
    def _next_change_step(self) -> int | None:
        """The physics step of the next pending `PlantChange` (None: none pending, or the
        scenario has not begun)."""
        if not self._changes or self.scenario_t0_s is None:
            return None
        return round((self.scenario_t0_s + self._changes[0].t_s) * self.rate_hz)

    def _apply_change(self) -> None:
        """The plant's physics change now: its functions are rebuilt on the new parameters,
        the state carries on."""
        change = self._changes.pop(0)
        self.params = self.params.replace(physics={"load_mass_kg": change.load_mass_kg})
        step, outputs = build_plant_functions(self.params)
        self._fn = _Functions(step=step, outputs=outputs)
        self._free = None
        self._truth_cache = None
        self._last = None

    def _chunk_limit(self) -> int:
        """Steps per chunk: contact changes are checked between chunks, so near the ground
        (or with the line slack) chunks are short (10 ms)."""
        if not self.has_ground:
            return _MAX_CHUNK_STEPS
        if self.contact is not Contact.TAUT:
            return _CONTACT_CHUNK_STEPS
        cable = self.params.physics.cable_length_m
        if load_position(self._xp[:NX], cable)[1] < GROUND_Z_M + _NEAR_GROUND_M:
            return _CONTACT_CHUNK_STEPS
        return _MAX_CHUNK_STEPS

    def _functions(self) -> _Functions:
        if self.contact is Contact.TAUT:
            return self._fn
        if self._free is None:
            step, outputs = build_plant_functions(self.params, slack=True)
            self._free = _Functions(step=step, outputs=outputs)
        return self._free

    def _update_contact(self) -> None:
        """Ground and line transitions at a chunk boundary (see `plant_sim.contact`)."""
        if not self.has_ground:
            return
        xs = self._xp[:NX]
        physics = self.params.physics
        before = self.contact
        if self.contact is Contact.LANDED:
            if float(self._cmd[1]) > physics.vehicle_mass_kg * physics.gravity_m_s2 + (
                LIFTOFF_MARGIN_N
            ):
                self.contact = Contact.SLACK
        elif self.contact is Contact.SLACK:
            if on_ground(xs):
                self._xp[:NX] = rest_on_ground(xs, self.load_rest_xz_m)
                self._xp[NX:] = 0.0  # level on its legs; the autopilot resets its integrators
                self.contact = Contact.LANDED
            elif becomes_taut(xs, self.load_rest_xz_m, physics.cable_length_m):
                self._xp[:NX] = taut_jerk(xs, self.load_rest_xz_m, physics)
                self.contact = Contact.TAUT
                self.jerks += 1
        elif touchdown(xs, physics.cable_length_m):
            x_load, _ = load_position(xs, physics.cable_length_m)
            self.load_rest_xz_m = (x_load, GROUND_Z_M)
            self._xp[5] = 0.0
            self.contact = Contact.SLACK
        if self.contact is not before:
            self._truth_cache = None
            self._last = None

    def _run_landed(self, n: int) -> None:
        """Time passes on the ground: nothing moves."""
        k0 = self._steps
        self._steps = k0 + n
        self._last = None
        self._truth_cache = None
        if self._decimation:
            for k in range(k0 + 1, k0 + n + 1):
                if k % self._decimation == 0:
                    d = self.disturbance_series(np.array([k * self.dt_s]))[0]
                    y = self._fn.outputs(self._xp, self._cmd, d).full().reshape(-1)
                    self._samples.append(self._make_truth(k, self._xp, y, d))

    def begin_scenario(self) -> None:
        """The scenario starts now (the first engagement): its disturbance clock starts, and a
        vehicle that took off from the ground gets the scenario's initial swing (a simulated
        push on the load; position and velocity stay where the take-off left them)."""
        if self.scenario_t0_s is not None:
            return
        self.scenario_t0_s = self.t_s
        if self.contact is Contact.TAUT:
            self._xp[4] = self.scenario.initial_state[4]
            self._xp[5] = self.scenario.initial_state[5]
            self._truth_cache = None
            self._last = None

    def _run_chunk(self, n: int) -> None:
        k0 = self._steps
        t = (k0 + np.arange(n + 1, dtype=np.float64)) * self.dt_s
        d = self.disturbance_series(t).T  # 3 x (n + 1)
        u = np.repeat(self._cmd.reshape(2, 1), n, axis=1)
        traj, ys = self._functions().chunk(n)(self._xp, u, d[:, :n], d[:, 1:])
        if not np.all(np.isfinite(traj[:, -1])):
            raise PhysicsError(f"plant state diverged near t = {t[-1]:.3f} s")
        self._xp = traj[:, -1].copy()
        self._steps = k0 + n
        self._last = (traj[:, -1].copy(), ys[:, -1].copy(), d[:, -1].copy())
        if self._decimation:
            ks = k0 + 1 + np.arange(n)  # step index at the end of each column
            for col in np.nonzero(ks % self._decimation == 0)[0]:
                self._samples.append(
                    self._make_truth(int(ks[col]), traj[:, col], ys[:, col], d[:, col + 1])
                )

    def disturbance_series(self, t_s: FloatArray) -> FloatArray:
        """[Fx, Fz, T_phi] of the scenario at each physics time (rows), as `Disturbance.at`
        gives at scenario time t - t0; none before the scenario starts."""
        if self.scenario_t0_s is None:
            return np.zeros((len(t_s), ND))
        t_s = np.asarray(t_s, dtype=float) - self.scenario_t0_s
        out = np.empty((len(t_s), ND))
        out[:] = self._base_disturbance  # each row the base disturbance (np.tile, cheaper)
        if self._gust_windows:
            active = np.zeros(len(t_s), dtype=bool)
            for start, end in self._gust_windows:
                active |= (t_s >= start) & (t_s <= end)
            for i in np.nonzero(active)[0]:
                out[i] = self.scenario.disturbance.at(float(t_s[i]))
        return out

    # -- reading -----------------------------------------------------------------------------
    def truth(self) -> Truth:
        """The state at the current step boundary (t_s = steps / physics_rate_hz)."""
        if self._truth_cache is None:
            if self._last is None:
                d = self.disturbance_series(np.array([self.t_s]))[0]
                y = self._functions().outputs(self._xp, self._cmd, d).full().reshape(-1)
                self._last = (self._xp.copy(), y, np.asarray(d, dtype=float))
            xp, y, d = self._last
            self._truth_cache = self._make_truth(self._steps, xp, y, d)
        return self._truth_cache

    def drain_samples(self) -> list[Truth]:
        """Truth samples at the decimated rate collected since the last call."""
        out, self._samples = self._samples, []
        return out

    def _make_truth(self, step_index: int, xp: FloatArray, y: FloatArray, d: FloatArray) -> Truth:
        theta = float(xp[I_THETA])
        q = theta_to_quaternion(theta)
        return Truth(
            t_s=step_index * self.dt_s,
            state=np.array(xp[:NX], dtype=float),
            theta_rad=theta,
            theta_rate_rad_s=float(xp[I_THETA_RATE]),
            attitude_q_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            rotor_speeds_rad_s=(float(y[2]), float(y[3]), float(y[4]), float(y[5])),
            thrust_n=float(y[0]),
            tension_n=float(y[1]) if self.contact is Contact.TAUT else 0.0,
            disturbance=np.array(d, dtype=float),
            theta_cmd_rad=float(self._cmd[0]),
            thrust_cmd_n=float(self._cmd[1]),
            contact=self.contact,
        )

    def pid_state(self) -> tuple[float, float]:
        """(integral of the pitch error [rad s], derivative filter state [rad])."""
        return float(self._xp[I_INTEGRAL]), float(self._xp[I_FILTER])

    @property
    def command(self) -> tuple[float, float]:
        """The (theta_cmd_rad, thrust_cmd_n) currently held."""
        return float(self._cmd[0]), float(self._cmd[1])

"""The plant process's 3-D physics: `PlantPhysics3d` with the ground and a slack line.

`Plant3d` gives the plant process the surface of the planar `PlantPhysics` (advance,
advance_steps, truth, drain_samples, begin_scenario, scenario_t0_s), with 3-D commands
(roll, theta, yaw [rad, model frame], thrust [N]), on top of `plant_sim.physics3d` (the
rigid body, rotors and inner loops over the exact 3-D model) and `plant_sim.contact3d` (landed,
slack, taut). Its truth is a `Truth3dView`: the planar `Truth` of the x-z-plane projection
(what the autopilot's hold modes, the land detector and the planar load vector read) with the
3-D state beside it (what the 3-D telemetry and the truth log read).

Without a ground (an air start) the line is always taut and `advance` is exactly
`PlantPhysics3d.advance` (the in-process 3-D loop's stepping), so a lockstep flight and the
in-process simulation integrate the same numbers. With a ground (`ground_start`), contact
changes are checked between chunks of at most 10 physics steps near the ground (250
elsewhere), as in the planar plant. While the line is slack the vehicle flies alone: a second
`PlantPhysics3d` on the same airframe with a massless load (the exact model then is the
vehicle alone; its yaw loop's gains are computed for the vehicle's own hover thrust).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slung_load_model import FloatArray, Params, Scenario
from slung_load_model.layout3d import ND3, NX3, S3, exact_to_angles, state3

from .contact import LIFTOFF_MARGIN_N, Contact
from .contact3d import (
    becomes_taut3,
    level_heading_quaternion,
    load_position3,
    on_ground3,
    rest_on_ground3,
    slack_state3,
    taut_jerk3,
    touchdown3,
)
from .errors import PhysicsError
from .physics import Truth
from .physics3d import I_QUAT, I_RATES, PlantPhysics3d, Truth3d

_MAX_CHUNK_STEPS = 250
_CONTACT_CHUNK_STEPS = 10
_NEAR_GROUND_M = 0.5
Command3 = tuple[float, float, float, float]  # roll, theta, yaw [rad], thrust [N]


@dataclass(frozen=True)
class Truth3dView(Truth):
    """A 3-D truth: the planar fields are the x-z-plane projection (`state` is
    [x, z, vx, vz, phi_x, omega_x] with phi_x, omega_x of `layout3d.exact_to_angles`), the 3-D
    fields carry the rest (model frame x North, y West, z up)."""

    exact_state: FloatArray = field(default_factory=lambda: np.zeros(NX3))  # S3
    roll_angle_rad: float = 0.0
    yaw_angle_rad: float = 0.0  # model yaw, from North toward West
    body_rates_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    command3: Command3 = (0.0, 0.0, 0.0, 0.0)
    disturbance3: FloatArray = field(default_factory=lambda: np.zeros(ND3))
    load_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # on the line, or where it rests

    @property
    def y_m(self) -> float:
        return float(self.exact_state[S3.Y])

    @property
    def vy_m_s(self) -> float:
        return float(self.exact_state[S3.VY])

    @property
    def roll_rad(self) -> float:
        return self.roll_angle_rad

    @property
    def yaw_rad(self) -> float:
        return self.yaw_angle_rad

    @property
    def body_rates_frd_rad_s(self) -> tuple[float, float, float]:
        return self.body_rates_frd

    @property
    def load_direction(self) -> tuple[float, float, float]:
        q = self.exact_state[S3.QX : S3.QZ + 1]
        return float(q[0]), float(q[1]), float(q[2])

    @property
    def load_direction_rate_1_s(self) -> tuple[float, float, float]:
        qd = self.exact_state[S3.QDX : S3.QDZ + 1]
        return float(qd[0]), float(qd[1]), float(qd[2])


def view_of(t: Truth3d, contact: Contact, load_m: FloatArray, cable_m: float) -> Truth3dView:
    """The plant process's truth of a `Truth3d` (see `Truth3dView`)."""
    x3 = np.asarray(t.state, dtype=float)
    p3 = exact_to_angles(x3)
    planar = np.array([x3[S3.X], x3[S3.Z], x3[S3.VX], x3[S3.VZ], p3[6], p3[8]])
    d3 = np.asarray(t.disturbance, dtype=float)
    taut = contact is Contact.TAUT
    load = load_position3(x3, cable_m) if taut else np.asarray(load_m, dtype=float)
    roll_cmd, theta_cmd, yaw_cmd, thrust_cmd = t.command
    return Truth3dView(
        t_s=t.t_s,
        state=planar,
        theta_rad=t.theta_rad,
        theta_rate_rad_s=-t.body_rates_frd_rad_s[1],
        attitude_q_wxyz=t.attitude_q_wxyz,
        rotor_speeds_rad_s=t.rotor_speeds_rad_s,
        thrust_n=t.thrust_n,
        tension_n=t.tension_n if taut else 0.0,
        disturbance=np.array([d3[0], d3[2], 0.0]),
        theta_cmd_rad=theta_cmd,
        thrust_cmd_n=thrust_cmd,
        contact=contact,
        exact_state=x3,
        roll_angle_rad=t.roll_rad,
        yaw_angle_rad=t.yaw_rad,
        body_rates_frd=t.body_rates_frd_rad_s,
        command3=(roll_cmd, theta_cmd, yaw_cmd, thrust_cmd),
        disturbance3=d3,
        load_m=(float(load[0]), float(load[1]), float(load[2])),
    )


def _adopt(phys: PlantPhysics3d, xp: FloatArray, steps: int, cmd: Command3) -> None:
    """Put a full plant state (and the step count, the held command) into `phys`.

    `PlantPhysics3d` has no public setter for its integrated state (it is the free-flight
    plant); the contact logic moves the state between the taut and the slack plant here."""
    phys._xp = np.array(xp, dtype=float)
    phys._steps = int(steps)
    phys._t_end_s = steps * phys.dt_s
    phys._cmd = np.array(cmd, dtype=float)
    phys._truth_cache = None


class Plant3d:
    """The 3-D vehicle + load with the ground (see the module docstring)."""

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
        self.cable_m = params.physics.cable_length_m
        self.has_ground = ground_start
        self.contact = Contact.LANDED if ground_start else Contact.TAUT
        self.scenario_t0_s: float | None = None if ground_start else 0.0
        self.load_rest_m = np.zeros(3)
        self.jerks = 0
        yaw = float(scenario.yaw_rad)
        x0 = state3() if ground_start else np.asarray(scenario.initial_state3, dtype=float)
        self._scenario_disturbance = scenario.disturbance3_fn(self.cable_m)
        self._uses_state = scenario.disturbance3_uses_state
        self._taut = PlantPhysics3d(
            params,
            x0,
            initial_yaw_rad=yaw,
            disturbance=self._disturbance,
            disturbance_uses_state=self._uses_state,
            truth_rate_hz=truth_rate_hz,
        )
        self._truth_rate_hz = truth_rate_hz
        self._slack: PlantPhysics3d | None = None  # built when the line first goes slack
        self._active = self._taut
        self._t_end_s = 0.0
        self._samples: list[Truth3dView] = []

    # -- the disturbance: the scenario's, from its start on ------------------------------------
    def _disturbance(self, t_s: float, x_s3: FloatArray) -> FloatArray:
        t0 = self.scenario_t0_s
        if t0 is None:
            return np.zeros(ND3)
        return np.asarray(self._scenario_disturbance(t_s - t0, x_s3), dtype=float)

    def _vehicle_disturbance(self, t_s: float, x_s3: FloatArray) -> FloatArray:
        """With the line slack the load rests: only the forces on the vehicle act."""
        d = np.array(self._disturbance(t_s, x_s3), dtype=float)
        d[3:] = 0.0
        return d

    def _slack_plant(self) -> PlantPhysics3d:
        if self._slack is None:
            alone = self.params.replace(physics={"load_mass_kg": 0.0})
            self._slack = PlantPhysics3d(
                alone,
                self._taut.plant_state[:NX3],
                disturbance=self._vehicle_disturbance,
                disturbance_uses_state=self._uses_state,
                truth_rate_hz=self._truth_rate_hz,
            )
        return self._slack

    # -- stepping ----------------------------------------------------------------------------
    @property
    def steps(self) -> int:
        return self._active.steps

    @property
    def t_s(self) -> float:
        return self.steps * self.dt_s

    def advance(self, duration_s: float, cmd: Command3) -> None:
        """Advance by `duration_s` (rounded to physics steps) holding the command."""
        if duration_s < 0 or not math.isfinite(duration_s):
            raise PhysicsError(f"duration_s must be finite and >= 0, got {duration_s}")
        if not self.has_ground:
            self._taut.advance(duration_s, *cmd)
            self._collect()
            return
        self._t_end_s += duration_s
        self.advance_steps(round(self._t_end_s * self.rate_hz) - self.steps, cmd)

    def advance_steps(self, n_steps: int, cmd: Command3) -> None:
        """Advance exactly `n_steps` physics steps holding the command."""
        if not all(math.isfinite(c) for c in cmd):
            raise PhysicsError(f"non-finite command {list(cmd)}")
        if not self.has_ground:
            self._taut.advance(max(0, n_steps) * self.dt_s, *cmd)
            self._collect()
            return
        remaining = max(0, int(n_steps))
        if remaining == 0:
            _adopt(self._active, self._active.plant_state, self.steps, cmd)
        while remaining > 0:
            n = min(remaining, self._chunk_limit())
            if self.contact is Contact.LANDED:
                self._run_landed(n, cmd)
            else:
                self._active.advance(n * self.dt_s, *cmd)
                self._collect()
            self._update_contact(cmd)
            remaining -= n
        self._t_end_s = max(self._t_end_s, self.steps * self.dt_s - 0.5 * self.dt_s)

    def _chunk_limit(self) -> int:
        if self.contact is not Contact.TAUT:
            return _CONTACT_CHUNK_STEPS
        x = self._active.plant_state
        if load_position3(x[:NX3], self.cable_m)[2] < _NEAR_GROUND_M:
            return _CONTACT_CHUNK_STEPS
        return _MAX_CHUNK_STEPS

    def _run_landed(self, n: int, cmd: Command3) -> None:
        """Time passes on the ground: nothing moves (decimated samples still logged)."""
        xp, k0 = self._active.plant_state, self.steps
        decimation = max(1, round(self.rate_hz / self._truth_rate_hz)) if self._truth_rate_hz else 0
        if decimation:
            for k in range(k0 + 1, k0 + n + 1):
                if k % decimation == 0:
                    _adopt(self._active, xp, k, cmd)
                    self._samples.append(self._view(self._active.truth()))
        _adopt(self._active, xp, k0 + n, cmd)

    def _switch(self, to: PlantPhysics3d, xp: FloatArray, cmd: Command3) -> None:
        steps = self.steps
        self._active = to
        _adopt(to, xp, steps, cmd)

    def _update_contact(self, cmd: Command3) -> None:
        """Ground and line transitions at a chunk boundary (`plant_sim.contact3d`)."""
        physics = self.params.physics
        xp = self._active.plant_state
        x = xp[:NX3]
        if self.contact is Contact.LANDED:
            if cmd[3] > physics.vehicle_mass_kg * physics.gravity_m_s2 + LIFTOFF_MARGIN_N:
                self.contact = Contact.SLACK
                self._switch(self._slack_plant(), xp, cmd)
        elif self.contact is Contact.SLACK:
            if on_ground3(x):
                xp[:NX3] = rest_on_ground3(x, self.load_rest_m)
                yaw = self._active.truth().yaw_rad
                xp[I_QUAT : I_QUAT + 4] = level_heading_quaternion(yaw)
                xp[I_RATES:] = 0.0  # level on its legs; the PIDs start again from zero
                self.contact = Contact.LANDED
                _adopt(self._active, xp, self.steps, cmd)
            elif becomes_taut3(x, self.load_rest_m, self.cable_m):
                xp[:NX3] = taut_jerk3(x, self.load_rest_m, physics)
                self.contact = Contact.TAUT
                self.jerks += 1
                self._switch(self._taut, xp, cmd)
            else:
                xp[:NX3] = slack_state3(x, self.load_rest_m)
                _adopt(self._active, xp, self.steps, cmd)
        elif touchdown3(x, self.cable_m):
            load = load_position3(x, self.cable_m)
            self.load_rest_m = np.array([load[0], load[1], 0.0])
            xp[:NX3] = slack_state3(x, self.load_rest_m)
            self.contact = Contact.SLACK
            self._switch(self._slack_plant(), xp, cmd)

    def begin_scenario(self) -> None:
        """The scenario starts now (the first engagement): its disturbance clock starts, and a
        vehicle that took off from the ground gets the scenario's initial swing (position and
        velocity stay where the take-off left them)."""
        if self.scenario_t0_s is not None:
            return
        self.scenario_t0_s = self.t_s
        if self.contact is Contact.TAUT:
            xp = self._active.plant_state
            x0 = np.asarray(self.scenario.initial_state3, dtype=float)
            xp[S3.QX : S3.QDZ + 1] = x0[S3.QX : S3.QDZ + 1]
            _adopt(self._active, xp, self.steps, self._active.truth().command)

    # -- reading -----------------------------------------------------------------------------
    def _view(self, t: Truth3d) -> Truth3dView:
        return view_of(t, self.contact, self.load_rest_m, self.cable_m)

    def _collect(self) -> None:
        self._samples.extend(self._view(s) for s in self._active.drain_samples())

    def truth(self) -> Truth3dView:
        return self._view(self._active.truth())

    def drain_samples(self) -> list[Truth3dView]:
        out, self._samples = self._samples, []
        return out

    @property
    def load_rest_xz_m(self) -> tuple[float, float]:
        return float(self.load_rest_m[0]), float(self.load_rest_m[2])

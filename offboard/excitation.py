"""A scripted excitation before the controller takes over (the `swing` mission).

`PitchDoublets`: per pendulum period, pitch +A for a quarter, -A for a half, +A for the last
quarter, `cycles` times, at the thrust that holds the height at that tilt: in resonance with
the load's swing it leaves the payload swinging (>= 30 deg for the defaults on the Table I
vehicle), and the vehicle ends where it started and at rest (the pattern's net velocity and
displacement are zero), so the controller takes over a swing, not a position error. Then
`ExcitedController` hands over to the controller: from `takeover_s` on (mission time) every
step is the controller's own.

The doublets' thrust holds the height only if the hover thrust is exactly right, and nothing
about the excitation is: on the plant's ArduCopter flavour a hover throttle 0.7 % low (the
take-off's settling in the calibration window) and the attitude loop's thrust loss sank the
open-loop doublets by 1.3 m in 4.4 s, so low that the swinging load touched the ground at the
takeover. The excited controllers therefore add a height hold to the doublets' thrust
(`height_hold_n`: a PD on the height at the excitation's start and the vertical speed of the
state they are given, natural frequency 1.5 rad/s, critically damped, at most 10 % of the
hover thrust); the pattern itself (`command_at`) stays the open-loop one.

In 3-D, `TiltDoublets3d` tilts the thrust by the same pattern toward a compass bearing (the
default 45 deg, North-East: a roll and a pitch doublet together, theta = A cos b,
roll = A sin b), so the payload swings diagonally, out of any one axis, and
`ExcitedController3d` hands over to a 3-D controller (the swing then measured as its
magnitude, the angle of the cable from hanging).

Pure: a schedule of commands by mission time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from slung_load_model import FloatArray, Params
from slung_load_model.layout3d import P3, cable_direction, swing_magnitude_rad

from .controller_api import (
    Command,
    Command3d,
    Controller,
    Controller3d,
    ControlOutput,
    ControlOutput3d,
    Reference,
    Reference3d,
    SolveStatus,
    direct_diagnostics,
)
from .mission_figures import SwingAtTakeover

DEFAULT_AMPLITUDE_DEG = 6.0
DEFAULT_CYCLES = 2
DEFAULT_BEARING_DEG = 45.0  # the 3-D excitation's tilt: toward North-East
EXCITATIONS = ("pitch-doublets", "tilt-doublets")  # `--excite`: planar, 3-D
HEIGHT_HOLD_OMEGA_RAD_S = 1.5  # the excitation's height hold: natural frequency, damping 1
HEIGHT_HOLD_LIMIT = 0.1  # its correction at most this fraction of the hover thrust


def height_hold_n(params: Params, hover_thrust_n: float, z_error_m: float, vz_m_s: float) -> float:
    """The vertical thrust correction [N] that holds the height during the excitation:
    (M + m)(w^2 (z_hold - z) - 2 w vz), limited to +-10 % of the hover thrust (see the module
    docstring); 0 for a non-finite state."""
    if not (math.isfinite(z_error_m) and math.isfinite(vz_m_s)):
        return 0.0
    p = params.physics
    w = HEIGHT_HOLD_OMEGA_RAD_S
    accel = w * w * z_error_m - 2.0 * w * vz_m_s
    limit = HEIGHT_HOLD_LIMIT * hover_thrust_n
    return min(limit, max(-limit, (p.vehicle_mass_kg + p.load_mass_kg) * accel))


class HeightHold:
    """The excitation's thrust: hover plus `height_hold_n` toward the height of its first
    finite sample (held until `reset`)."""

    def __init__(self, params: Params) -> None:
        self.params = params
        self.hover_thrust_n = params.physics.hover_thrust_n
        self.hold_z_m: float | None = None

    def thrust_n(self, z_m: float, vz_m_s: float) -> float:
        if self.hold_z_m is None and math.isfinite(z_m):
            self.hold_z_m = z_m
        z_error_m = (self.hold_z_m or 0.0) - z_m
        return self.hover_thrust_n + height_hold_n(
            self.params, self.hover_thrust_n, z_error_m, vz_m_s
        )

    def reset(self) -> None:
        self.hold_z_m = None


@dataclass(frozen=True)
class PitchDoublets:
    amplitude_rad: float
    period_s: float  # the load's pendulum period
    cycles: int

    @staticmethod
    def for_params(
        params: Params,
        amplitude_deg: float = DEFAULT_AMPLITUDE_DEG,
        cycles: int = DEFAULT_CYCLES,
    ) -> PitchDoublets:
        """Doublets at the swing period of the vehicle and load flying free (attitude held,
        not position): 2 pi sqrt(l M / ((M + m) g)), shorter than the fixed pivot's (ArduCopter
        SITL measured 2.275 s free against 2.457 s fixed for its 1.5 m line)."""
        p = params.physics
        ratio = p.vehicle_mass_kg / (p.vehicle_mass_kg + p.load_mass_kg)
        period = 2.0 * math.pi * math.sqrt(p.cable_length_m * ratio / p.gravity_m_s2)
        return PitchDoublets(math.radians(amplitude_deg), period, cycles)

    @property
    def duration_s(self) -> float:
        return self.period_s * self.cycles

    def theta_at(self, t_s: float) -> float:
        if not 0.0 <= t_s < self.duration_s:
            return 0.0
        phase = (t_s % self.period_s) / self.period_s
        return -self.amplitude_rad if 0.25 <= phase < 0.75 else self.amplitude_rad

    def command_at(self, t_s: float, hover_thrust_n: float) -> Command:
        theta = self.theta_at(t_s)
        return Command(theta_rad=theta, thrust_n=hover_thrust_n / math.cos(theta))


class ExcitedController:
    """The excitation until `takeover_s`, then `inner` (see module docstring)."""

    def __init__(
        self, inner: Controller, excitation: PitchDoublets, params: Params, takeover_s: float
    ) -> None:
        self.inner = inner
        self.excitation = excitation
        self.params = params
        self.takeover_s = takeover_s
        self.name = inner.name
        self.swing = SwingAtTakeover(takeover_s, excitation.period_s)
        self.height = HeightHold(params)

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference,
        theta_rad: float | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput:
        self.swing.observe(t_s, float(x[4]))
        if t_s < self.takeover_s:
            cmd = self.excitation.command_at(t_s, self.height.thrust_n(float(x[1]), float(x[3])))
            return ControlOutput(cmd, direct_diagnostics(SolveStatus.OK, 0, "excitation"))
        return self.inner.step(t_s, x, ref, theta_rad, disturbance)

    def reset(self) -> None:
        self.inner.reset()
        self.height.reset()


@dataclass(frozen=True)
class TiltDoublets3d:
    """`PitchDoublets`' pattern as a tilt of the thrust toward `bearing_deg` (compass, from
    the held heading toward its right; see the module docstring)."""

    pattern: PitchDoublets
    bearing_deg: float = DEFAULT_BEARING_DEG

    @staticmethod
    def for_params(params: Params, bearing_deg: float = DEFAULT_BEARING_DEG) -> TiltDoublets3d:
        return TiltDoublets3d(PitchDoublets.for_params(params), bearing_deg)

    @property
    def period_s(self) -> float:
        return self.pattern.period_s

    @property
    def duration_s(self) -> float:
        return self.pattern.duration_s

    def command3_at(self, t_s: float, hover_thrust_n: float, yaw_rad: float = 0.0) -> Command3d:
        """Roll + pitch at mission time `t_s` (heading frame), the thrust that holds the
        height at that tilt, the held heading `yaw_rad` (model yaw)."""
        tilt = self.pattern.theta_at(t_s)
        b = math.radians(self.bearing_deg)
        theta, roll = tilt * math.cos(b), tilt * math.sin(b)  # roll + tilts toward the right
        thrust = hover_thrust_n / (math.cos(roll) * math.cos(theta))
        return Command3d(roll_rad=roll, theta_rad=theta, thrust_n=thrust, yaw_rad=yaw_rad)


def swing_of_prediction_state_rad(x: FloatArray) -> float:
    """The swing magnitude (cable from hanging) of a 3-D prediction state (`layout3d.P3`)."""
    return swing_magnitude_rad(cable_direction(float(x[P3.PHI_X]), float(x[P3.PHI_Y])))


class ExcitedController3d:
    """`ExcitedController` for a 3-D controller: `TiltDoublets3d` until `takeover_s`."""

    def __init__(
        self,
        inner: Controller3d,
        excitation: TiltDoublets3d,
        params: Params,
        takeover_s: float,
        yaw_rad: float = 0.0,
    ) -> None:
        self.inner = inner
        self.excitation = excitation
        self.params = params
        self.takeover_s = takeover_s
        self.yaw_rad = yaw_rad
        self.name = inner.name
        self.swing = SwingAtTakeover(takeover_s, excitation.period_s)
        self.height = HeightHold(params)

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference3d,
        attitude: tuple[float, float] | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput3d:
        self.swing.observe(t_s, swing_of_prediction_state_rad(x))
        if t_s < self.takeover_s:
            thrust_n = self.height.thrust_n(float(x[P3.Z]), float(x[P3.VZ]))
            cmd = self.excitation.command3_at(t_s, thrust_n, self.yaw_rad)
            return ControlOutput3d(cmd, direct_diagnostics(SolveStatus.OK, 0, "excitation"))
        return self.inner.step(t_s, x, ref, attitude, disturbance)

    def reset(self) -> None:
        self.inner.reset()
        self.height.reset()

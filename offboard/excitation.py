"""A scripted excitation before the controller takes over (the `swing` mission).

`PitchDoublets`: per pendulum period, pitch +A for a quarter, -A for a half, +A for the last
quarter, `cycles` times, at the thrust that holds the height at that tilt: in resonance with
the load's swing it leaves the payload swinging (>= 30 deg for the defaults on the Table I
vehicle), and the vehicle ends where it started and at rest (the pattern's net velocity and
displacement are zero), so the controller takes over a swing, not a position error. Then
`ExcitedController` hands over to the controller: from `takeover_s` on (mission time) every
step is the controller's own.

Pure: a schedule of commands by mission time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from slung_load_model import FloatArray, Params

from .controller_api import (
    Command,
    Controller,
    ControlOutput,
    Reference,
    SolveStatus,
    direct_diagnostics,
)
from .mission_figures import SwingAtTakeover

DEFAULT_AMPLITUDE_DEG = 6.0
DEFAULT_CYCLES = 2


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
        self.hover_thrust_n = params.physics.hover_thrust_n
        self.takeover_s = takeover_s
        self.name = inner.name
        self.swing = SwingAtTakeover(takeover_s, excitation.period_s)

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
            cmd = self.excitation.command_at(t_s, self.hover_thrust_n)
            return ControlOutput(cmd, direct_diagnostics(SolveStatus.OK, 0, "excitation"))
        return self.inner.step(t_s, x, ref, theta_rad, disturbance)

    def reset(self) -> None:
        self.inner.reset()

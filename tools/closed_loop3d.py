"""In-process 3-D closed loop: the 3-D plant's physics (rigid body, rotors, inner loops) and a
`Controller3d`, no sockets (issue 11).

The stepping rule is the planar loop's (`tools/closed_loop.py`) exactly: sample the truth at a
step boundary, run the controller on it (with paper timing: only every 1/3 s, holding the
last command in between), advance the plant one control period. The offboard process in
lockstep does the same over MAVLink.

What the controller sees and what the plant is told pass through a `Wire3d`: the truth ->
what the offboard would decode, and a `Command3d` -> what the plant would decode. `wire=None`
is `IdentityWire3d` (float64 throughout, the thrust scaled by the hover calibration as the
planar loop's `wire=False`); a MAVLink round trip (float32 telemetry and setpoints through the
very encoders of the two processes) implements the same protocol.

The reference: a scenario's trajectory over the horizon, or the waypoint in force held (as
the planar loop gives it); the heading: the scenario's yaw is held; states and references
reach the controller turned into the heading frame (`offboard.heading_frame`), its roll and
pitch are tilts in that frame and the plant's attitude loop holds the yaw. Planar scenarios
fly in the x-z plane.

Model mismatch and hover calibration as in the planar loop: `plant_params` (default the
controller's `params`) is what the plant flies; with `hover_calibrated` the plant's autopilot
scales the thrust to its own hover thrust.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from offboard.controller_api import Command3d, Controller3d, ControlOutput3d, SolveStatus
from offboard.controllers import make_controller3d
from offboard.heading_frame import prediction_state, scenario_reference
from offboard.summary import LoopStats, RunSummary, build_summary3
from plant_sim.physics3d import PlantPhysics3d, Truth3d
from slung_load_model import FloatArray, Params, Scenario
from slung_load_model.dynamics3d import hover_input3
from slung_load_model.layout3d import NX3

PAPER_RESOLVE_PERIOD_S = 1.0 / 3.0
BOOT_AT_ENGAGEMENT_MS = 10_000  # any whole ms: only differences of stamps matter


@dataclass(frozen=True)
class Observed3d:
    """What the offboard side knows at a step: the exact 3-D state (`S3`, model frame NWU)
    and the attitude (roll, model pitch theta, model yaw) [rad]."""

    x_s3: FloatArray
    roll_rad: float
    theta_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class Setpoint3d:
    """What the plant's autopilot reads: roll, model pitch, model yaw [rad], thrust [N]."""

    roll_rad: float
    theta_rad: float
    yaw_rad: float
    thrust_n: float


class Wire3d(Protocol):
    """The link between the two sides of the 3-D loop, without a socket."""

    def telemetry(self, truth: Truth3d, boot_ms: int) -> Observed3d:
        """The state the offboard process decodes from the plant's state bundle at `truth`."""
        ...

    def command(self, command: Command3d, stamp_ms: int) -> Setpoint3d:
        """The setpoint the plant reads from the command the offboard process sends."""
        ...


@dataclass(frozen=True)
class IdentityWire3d:
    """No wire: the truth as it is, the command as it is, the thrust scaled by
    `thrust_scale` (the plant's hover thrust over the controller's when calibrated)."""

    thrust_scale: float = 1.0

    def telemetry(self, truth: Truth3d, boot_ms: int) -> Observed3d:
        return Observed3d(truth.state.copy(), truth.roll_rad, truth.theta_rad, truth.yaw_rad)

    def command(self, command: Command3d, stamp_ms: int) -> Setpoint3d:
        return Setpoint3d(
            command.roll_rad, command.theta_rad, command.yaw_rad,
            command.thrust_n * self.thrust_scale,
        )  # fmt: skip


@dataclass
class ClosedLoop3dResult:
    """Samples at every control period boundary (n + 1 of them, t = 0 included)."""

    scenario: Scenario
    controller: str
    rate_hz: float
    paper_timing: bool
    t_s: FloatArray
    states3: FloatArray  # (n + 1, 12) exact state as observed, model frame
    attitude_rad: FloatArray  # (n + 1, 3) observed roll, theta, yaw
    command: FloatArray  # (n + 1, 4) roll, theta (heading frame), yaw, thrust in force
    p_ref_m: FloatArray  # (n + 1, 3) reference position, model frame
    v_ref_m_s: FloatArray  # (n + 1, 3)
    solve_times_s: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    failures: int = 0
    wall_s: float = 0.0
    plant_params: Params | None = None

    def summary(self) -> RunSummary:
        return build_summary3(
            self.scenario.name,
            self.controller,
            float(self.t_s[-1]),
            self.t_s,
            self.states3,
            self.command[:, 1],
            self.p_ref_m,
            self.solve_times_s,
            self.failures,
            LoopStats(latency_p99_ms=None, overruns=0),
            self.scenario.metric_window,
        )


def run_closed_loop3d(
    params: Params,
    scenario: Scenario,
    controller_name: str,
    *,
    duration_s: float | None = None,
    rate_hz: float = 50.0,
    paper_timing: bool = False,
    controller_options: dict[str, Any] | None = None,
    progress: Callable[[float, float], None] | None = None,
    wire: Wire3d | None = None,
    plant_params: Params | None = None,
    hover_calibrated: bool = True,
    controller: Controller3d | None = None,
) -> ClosedLoop3dResult:
    """Fly `scenario` (planar or 3-D) with the 3-D controller `controller_name` built on
    `params` (or `controller`, reset first), the 3-D plant on `plant_params`."""
    duration = scenario.duration_s if duration_s is None else duration_s
    plant_p = params if plant_params is None else plant_params
    plant_hover_n = (plant_p if hover_calibrated else params).physics.hover_thrust_n
    link: Wire3d = (
        IdentityWire3d(plant_hover_n / params.physics.hover_thrust_n) if wire is None else wire
    )
    period = 1.0 / rate_hz
    n = round(duration * rate_hz)
    period_ms = round(1000.0 * period)
    if controller is None:
        controller = make_controller3d(controller_name, params, **(controller_options or {}))
    else:
        controller.reset()
    yaw = scenario.yaw_rad
    plant = PlantPhysics3d(
        plant_p,
        scenario.initial_state3,
        initial_yaw_rad=yaw,
        disturbance=scenario.disturbance3_fn(plant_p.physics.cable_length_m),
        disturbance_uses_state=scenario.disturbance3_uses_state,
    )
    hover = hover_input3(params.physics)
    resolve_every = max(1, round(PAPER_RESOLVE_PERIOD_S * rate_hz)) if paper_timing else 1

    t = (
        np.arange(n + 1, dtype=np.float64) * period_ms / 1000.0
        if wire is not None
        else np.arange(n + 1, dtype=np.float64) * period
    )
    p_ref, v_ref = scenario.reference3(t)
    result = ClosedLoop3dResult(
        scenario,
        controller_name,
        rate_hz,
        paper_timing,
        t,
        np.zeros((n + 1, NX3)),
        np.zeros((n + 1, 3)),
        np.zeros((n + 1, 4)),
        np.asarray(p_ref, dtype=float),
        np.asarray(v_ref, dtype=float),
        plant_params=plant_params,
    )
    cmd = Command3d(0.0, 0.0, params.physics.hover_thrust_n, yaw)
    wall0 = time.perf_counter()
    for k in range(n + 1):
        tk = float(t[k])
        seen = link.telemetry(plant.truth(), BOOT_AT_ENGAGEMENT_MS + k * period_ms)
        if k % resolve_every == 0:
            out: ControlOutput3d = controller.step(
                tk,
                prediction_state(seen.x_s3, yaw),
                scenario_reference(scenario, tk, hover, yaw),
                attitude=(seen.roll_rad, seen.theta_rad),
            )
            cmd = out.command
            diag = out.diagnostics
            result.solve_times_s.append(diag.solve_time_s)
            result.statuses.append(diag.status.value)
            if diag.status is not SolveStatus.OK:
                result.failures += 1
        result.states3[k] = seen.x_s3
        result.attitude_rad[k] = (seen.roll_rad, seen.theta_rad, seen.yaw_rad)
        result.command[k] = (cmd.roll_rad, cmd.theta_rad, cmd.yaw_rad, cmd.thrust_n)
        if k < n:
            if not all(math.isfinite(v) for v in result.command[k]):
                raise FloatingPointError(f"{controller_name} returned a non-finite command")
            sp = link.command(cmd, BOOT_AT_ENGAGEMENT_MS + k * period_ms)
            plant.advance(period, sp.roll_rad, sp.theta_rad, sp.yaw_rad, sp.thrust_n)
        if progress is not None and k % round(rate_hz) == 0:
            progress(tk, duration)
    result.wall_s = time.perf_counter() - wall0
    return result

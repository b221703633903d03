"""In-process closed loop: the plant's physics (inner PID included) and a controller, no sockets.

It follows the plant's lockstep stepping rule exactly (see `plant_sim.physics`): sample the
truth at a step boundary, run the controller on it (or, with paper timing, hold the last
command until the next 1/3 s re-solve), advance the plant one control period. The offboard
process in lockstep does the same over MAVLink. By default the values also go through the
wire's encoders and decoders (`wire_roundtrip`), so both paths compute the same trajectory;
`wire=False` keeps everything in float64 (the metrics then use the plant's truth).

Model mismatch: `plant_params` (default: the controller's `params`) is what the plant flies.
Thrust reaches the plant as PX4 reads it, normalised by the hover throttle; with
`hover_calibrated` (default) that throttle is right for the plant, so the plant's autopilot
scales the normalised thrust to the plant's own hover thrust: the controller's nominal hover
command holds the real vehicle up, and a heavier vehicle looks nominal in the vertical. With
`hover_calibrated=False` the thrust arrives in newtons, as the controller meant it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.controller_api import Command, Controller, ControlOutput, Reference, SolveStatus
from offboard.controllers import make_controller
from offboard.summary import LoopStats, RunSummary, build_summary
from plant_sim.physics import PlantPhysics
from slung_load_model import FloatArray, Params, Scenario

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .wire_roundtrip import WireRoundTrip
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from wire_roundtrip import WireRoundTrip

PAPER_RESOLVE_PERIOD_S = 1.0 / 3.0
BOOT_AT_ENGAGEMENT_MS = 10_000  # any whole ms: only differences of stamps matter


@dataclass
class ClosedLoopResult:
    """Samples at every control period boundary (n + 1 of them, t = 0 included)."""

    scenario: Scenario
    controller: str
    rate_hz: float
    paper_timing: bool
    t_s: FloatArray
    states: FloatArray  # (n + 1, 6) model frame
    theta_rad: FloatArray  # true pitch
    theta_cmd_rad: FloatArray  # command in force from each sample on
    thrust_cmd_n: FloatArray
    x_ref_m: FloatArray
    solve_times_s: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    failures: int = 0
    wall_s: float = 0.0
    plant_params: Params | None = None  # None: the plant flew the controller's parameters

    def summary(self) -> RunSummary:
        return build_summary(
            self.scenario.name,
            self.controller,
            float(self.t_s[-1]),
            self.t_s,
            self.states,
            self.theta_cmd_rad,
            self.x_ref_m,
            self.solve_times_s,
            self.failures,
            LoopStats(latency_p99_ms=None, overruns=0),
            self.scenario.metric_window,
        )


def run_closed_loop(
    params: Params,
    scenario: Scenario,
    controller_name: str,
    *,
    duration_s: float | None = None,
    rate_hz: float = 50.0,
    paper_timing: bool = False,
    controller_options: dict[str, Any] | None = None,
    progress: Callable[[float, float], None] | None = None,
    wire: bool = True,
    plant_params: Params | None = None,
    hover_calibrated: bool = True,
    controller: Controller | None = None,
) -> ClosedLoopResult:
    """Fly `scenario`: `controller_name` built on `params` (or `controller`, reset first, e.g.
    one built once and reused across flights), the plant on `plant_params` (default
    `params`)."""
    duration = scenario.duration_s if duration_s is None else duration_s
    plant_p = params if plant_params is None else plant_params
    # the thrust the autopilot reads the hover throttle as: the plant's if calibrated
    plant_hover_n = (plant_p if hover_calibrated else params).physics.hover_thrust_n
    thrust_scale = plant_hover_n / params.physics.hover_thrust_n
    period = 1.0 / rate_hz
    n = round(duration * rate_hz)
    # the autopilot stamps whole milliseconds; the offboard clock counts from the first bundle
    period_ms = round(1000.0 * period)
    link = WireRoundTrip(params, plant_hover_thrust_n=plant_hover_n) if wire else None
    if controller is None:
        controller = make_controller(controller_name, params, **(controller_options or {}))
    else:
        controller.reset()
    plant = PlantPhysics(plant_p, scenario)
    resolve_every = max(1, round(PAPER_RESOLVE_PERIOD_S * rate_hz)) if paper_timing else 1

    t = (
        np.arange(n + 1, dtype=np.float64) * period_ms / 1000.0
        if wire
        else np.arange(n + 1, dtype=np.float64) * period
    )
    states = np.zeros((n + 1, 6))
    theta = np.zeros(n + 1)
    theta_cmd = np.zeros(n + 1)
    thrust_cmd = np.zeros(n + 1)
    x_ref = np.zeros(n + 1)
    result = ClosedLoopResult(
        scenario,
        controller_name,
        rate_hz,
        paper_timing,
        t,
        states,
        theta,
        theta_cmd,
        thrust_cmd,
        x_ref,
        plant_params=plant_params,
    )
    cmd = Command(0.0, params.physics.hover_thrust_n)
    wall0 = time.perf_counter()
    for k in range(n + 1):
        truth = plant.truth()
        tk = float(t[k])
        x_r, z_r = scenario.reference_at(tk)
        x, theta_meas = truth.state, truth.theta_rad
        if link is not None:
            est = link.telemetry(truth, BOOT_AT_ENGAGEMENT_MS + k * period_ms)
            x, theta_meas = est.x, est.theta_rad
        if k % resolve_every == 0:
            out: ControlOutput = controller.step(
                tk, x, Reference.hover_at(params, x_r, z_r), theta_rad=theta_meas
            )
            cmd = out.command
            diag = out.diagnostics
            result.solve_times_s.append(diag.solve_time_s)
            result.statuses.append(diag.status.value)
            if diag.status is not SolveStatus.OK:
                result.failures += 1
        states[k] = x
        theta[k] = theta_meas
        theta_cmd[k] = cmd.theta_rad
        thrust_cmd[k] = cmd.thrust_n
        x_ref[k] = x_r
        if k < n:
            if not (math.isfinite(cmd.theta_rad) and math.isfinite(cmd.thrust_n)):
                raise FloatingPointError(f"{controller_name} returned a non-finite command")
            if link is not None:  # the plant side of the link applies the hover throttle
                stamp_ms = BOOT_AT_ENGAGEMENT_MS + k * period_ms
                theta_sp, thrust_sp = link.command(cmd.theta_rad, cmd.thrust_n, stamp_ms)
            else:
                theta_sp, thrust_sp = cmd.theta_rad, cmd.thrust_n * thrust_scale
            plant.advance(period, theta_sp, thrust_sp)
        if progress is not None and k % round(rate_hz) == 0:
            progress(tk, duration)
    result.wall_s = time.perf_counter() - wall0
    return result

"""In-process 3-D closed loop: the 3-D plant's physics (rigid body, rotors, inner loops) and a
`Controller3d`, no sockets (issue 11).

The stepping rule is the planar loop's (`tools/closed_loop.py`) exactly: sample the truth at a
step boundary, run the controller on it (with paper timing: only every 1/3 s, holding the
last command in between), advance the plant one control period. The offboard process in
lockstep does the same over MAVLink.

What the controller sees and what the plant is told pass through a `Wire3d`: the truth ->
what the offboard would decode, and a `Command3d` -> what the plant would decode. By default
(`wire=True`) that is the MAVLink round trip `wire_roundtrip.WireRoundTrip3d` (float32
telemetry and setpoints through the very encoders and decoders of the two processes), so this
loop and a lockstep flight of the two processes give equal metrics; `wire=False` is
`IdentityWire3d` (float64 throughout, the thrust scaled by the hover calibration as the planar
loop's `wire=False`); any other `Wire3d` object is used as it is.

The reference: a scenario's trajectory over the horizon, or the waypoint in force held (as
the planar loop gives it); the heading: the scenario's yaw is held; states and references
reach the controller turned into the heading frame (`offboard.heading_frame`), its roll and
pitch are tilts in that frame and the plant's attitude loop holds the yaw. Planar scenarios
fly in the x-z plane.

Load source as in the planar loop: `load_source="estimate"` feeds the controller the 3-D
estimator's state (`offboard.estimation.SpatialEkf` by default) from the plant's sensor
model (`plant_sim.sensors`: no load sensor unless `load_sensor`, `sensor_noise`), with its
wind and hover-thrust estimates as the controller's disturbance (turned into the heading
frame); the recorded `states3` are then the plant's truth and `est_states` (P3, model frame)
what the estimator said. With the real wire and no load sensor this is the offboard
process's path step for step (`wire_roundtrip.SensedWire`, `EstimateLoadSource`, the mission
frame anchored at the first fix; `closed_loop.py` says more), the truth in the mission's frame.

Model mismatch and hover calibration as in the planar loop: `plant_params` (default the
controller's `params`) is what the plant flies; with `hover_calibrated` the plant's autopilot
scales the thrust to its own hover thrust.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from offboard.controller_api import Command3d, Controller3d, ControlOutput3d, SolveStatus
from offboard.controllers import make_controller3d
from offboard.estimation import CommandInput, Estimator, SpatialEkf
from offboard.heading_frame import prediction_state, scenario_reference
from offboard.load_sources import estimate as estimate_source
from offboard.load_sources.estimate import EstimateLoadSource
from offboard.summary import LoopStats, RunSummary, build_summary3
from plant_sim.physics3d import PlantPhysics3d, Truth3d
from plant_sim.sensors import SensorModel
from slung_load_model import FloatArray, Params, Scenario
from slung_load_model.dynamics3d import hover_input3
from slung_load_model.layout3d import NP3, NX3, angles_to_exact

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .closed_loop import LOAD_SOURCES, measurement_of
    from .wire_roundtrip import SensedWire
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from closed_loop import LOAD_SOURCES, measurement_of
    from wire_roundtrip import SensedWire

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .wire_roundtrip import Observed3d, Setpoint3d, WireRoundTrip3d
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from wire_roundtrip import Observed3d, Setpoint3d, WireRoundTrip3d

PAPER_RESOLVE_PERIOD_S = 1.0 / 3.0
BOOT_AT_ENGAGEMENT_MS = 10_000  # any whole ms: only differences of stamps matter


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
    load_source: str = "truth"
    est_states: FloatArray | None = None  # (n + 1, 10) P3, model frame (load_source estimate)
    est_hover_thrust_n: FloatArray | None = None
    est_force_n: FloatArray | None = None  # (n + 1, 2) horizontal wind, model frame
    est_update_s: list[float] = field(default_factory=list)
    est_update_cpu_s: list[float] = field(default_factory=list)  # the same calls' CPU time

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
    wire: Wire3d | bool = True,
    plant_params: Params | None = None,
    hover_calibrated: bool = True,
    controller: Controller3d | None = None,
    load_source: str = "truth",
    sensor_noise: str = "realistic",
    load_sensor: bool = False,
    seed: int = 0,
    estimator: Estimator | None = None,
) -> ClosedLoop3dResult:
    """Fly `scenario` (planar or 3-D) with the 3-D controller `controller_name` built on
    `params` (or `controller`, reset first), the 3-D plant on `plant_params`; `load_source`
    and the sensor options: see the module docstring."""
    if load_source not in LOAD_SOURCES:
        raise ValueError(f"load_source must be one of {', '.join(LOAD_SOURCES)}: {load_source!r}")
    duration = scenario.duration_s if duration_s is None else duration_s
    plant_p = params if plant_params is None else plant_params
    plant_hover_n = (plant_p if hover_calibrated else params).physics.hover_thrust_n
    link: Wire3d
    if wire is True:
        link = WireRoundTrip3d(params, plant_hover_thrust_n=plant_hover_n)
    elif wire is False:
        link = IdentityWire3d(plant_hover_n / params.physics.hover_thrust_n)
    else:
        link = wire
    identity = isinstance(link, IdentityWire3d)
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
        if not identity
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
    sensors: SensorModel | None = None
    sensed: SensedWire | None = None
    source: EstimateLoadSource | None = None
    offset3: FloatArray | None = None  # the mission frame's anchor (the real wire only)
    if load_source == "estimate":
        estimator = SpatialEkf(params) if estimator is None else estimator
        estimator.reset()
        if wire is True and not load_sensor:  # the offboard process's path (closed_loop.py)
            sensed = SensedWire(params, plant_p, sensor_noise, seed=seed,
                                plant_hover_thrust_n=plant_hover_n, three_d=True)  # fmt: skip
            source = EstimateLoadSource(params, three_d=True, estimator=estimator)
        else:
            sensors = SensorModel(plant_p, sensor_noise, seed=seed, load_sensor=load_sensor)
        result.load_source = load_source
        result.est_states = np.zeros((n + 1, NP3))
        result.est_hover_thrust_n = np.zeros(n + 1)
        result.est_force_n = np.zeros((n + 1, 2))
    flown: CommandInput | None = None
    wall0 = time.perf_counter()
    for k in range(n + 1):
        tk = float(t[k])
        truth = plant.truth()
        seen = link.telemetry(truth, BOOT_AT_ENGAGEMENT_MS + k * period_ms)
        x_ctrl = prediction_state(seen.x_s3, yaw)
        attitude = (seen.roll_rad, seen.theta_rad)
        disturbance: FloatArray | None = None
        if sensed is not None and source is not None:
            sample = sensed.telemetry(
                truth, plant.params.physics, BOOT_AT_ENGAGEMENT_MS + k * period_ms
            )
            if offset3 is None:
                offset3 = np.asarray(scenario.initial_state3[0:3], dtype=float) - sample.x3[0:3]
            x3m = np.array(sample.x3, dtype=float)
            x3m[0:3] += offset3
            t_est0, cpu_est0 = time.perf_counter(), time.thread_time()
            est = source.update(tk, sample, x3m[0:3], x3m[3:6])
            result.est_update_s.append(time.perf_counter() - t_est0)
            result.est_update_cpu_s.append(time.thread_time() - cpu_est0)
            attitude = (sample.roll_rad, sample.theta_rad)
            if est.valid:
                x_ctrl = prediction_state(angles_to_exact(est.x), yaw)
                disturbance = heading_disturbance(est.disturbance, yaw)
            else:
                x3m[6:9], x3m[9:12] = (0.0, 0.0, -1.0), 0.0
                x_ctrl = prediction_state(x3m, yaw)
            assert result.est_states is not None
            assert result.est_hover_thrust_n is not None and result.est_force_n is not None
            result.est_states[k] = est.x
            result.est_hover_thrust_n[k] = est.hover_thrust_n
            result.est_force_n[k] = est.force_n[:2]
            true3 = np.array(truth.state, dtype=float)
            true3[0:3] += offset3
            seen = Observed3d(true3, seen.roll_rad, seen.theta_rad, seen.yaw_rad)
        elif sensors is not None and estimator is not None:
            reading = sensors.read_3d(truth, plant.params.physics)
            t_est0, cpu_est0 = time.perf_counter(), time.thread_time()
            est = estimator.update(tk, measurement_of(reading, params), flown)
            result.est_update_s.append(time.perf_counter() - t_est0)
            result.est_update_cpu_s.append(time.thread_time() - cpu_est0)
            attitude = (reading.roll_rad, reading.theta_rad)
            if est.valid:
                x_ctrl = prediction_state(angles_to_exact(est.x), yaw)
                disturbance = heading_disturbance(est.disturbance, yaw)
            assert result.est_states is not None
            assert result.est_hover_thrust_n is not None and result.est_force_n is not None
            result.est_states[k] = est.x
            result.est_hover_thrust_n[k] = est.hover_thrust_n
            result.est_force_n[k] = est.force_n[:2]
            seen = Observed3d(truth.state, seen.roll_rad, seen.theta_rad, seen.yaw_rad)
        if k % resolve_every == 0:
            out: ControlOutput3d = controller.step(
                tk,
                x_ctrl,
                scenario_reference(scenario, tk, hover, yaw),
                attitude=attitude,
                disturbance=disturbance,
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
            flown = CommandInput(cmd.roll_rad, cmd.theta_rad, cmd.thrust_n)
            if source is not None:
                source.flown(cmd.roll_rad, cmd.theta_rad, cmd.thrust_n)
        if progress is not None and k % round(rate_hz) == 0:
            progress(tk, duration)
    result.wall_s = time.perf_counter() - wall0
    return result


heading_disturbance = estimate_source.heading_disturbance  # one definition, the offboard's

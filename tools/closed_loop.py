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

Load source: with `load_source="truth"` (default) the controller flies on the plant's state
as the wire carries it (load angle included: this project's plant has a load sensor). With
`load_source="estimate"` the truth goes through the plant's sensor model
(`plant_sim.sensors`, `sensor_noise` level, `load_sensor` on or off) into an estimator
(`offboard.estimation`, the planar EKF by default), and the controller flies on the estimate,
with the estimated wind and hover thrust as its prediction's disturbance (offset-free). With
`wire` (the default) this is the offboard process's estimate path step for step: the plant
process's sensor model and lockstep bundle without a load sensor (`wire_roundtrip.SensedWire`:
ATTITUDE, ATTITUDE_QUATERNION, HIGHRES_IMU, LOCAL_NED as float32 bytes), the offboard's
`offboard.load_sources.estimate.EstimateLoadSource`, and the mission's frame anchored where
the first fix puts the vehicle (as `offboard.loop` anchors it), so a lockstep flight with
`--no-load-sensor --sensor-noise LEVEL --sensor-seed SEED` and `--load-source estimate`
flies the same numbers. Without `wire` the sensor readings reach the estimator in float64.
The recorded `states` are then the plant's truth, in the mission's frame (the metrics judge
the flight, not the estimate); `est_states`, `est_hover_thrust_n`, `est_force_n` and
`est_update_s` hold what the estimator said and how long it took.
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
from offboard.estimation import CommandInput, Estimate, Estimator, Measurement, PlanarEkf
from offboard.load_sources.estimate import EstimateLoadSource
from offboard.summary import LoopStats, RunSummary, build_summary
from plant_sim.physics import PlantPhysics
from plant_sim.sensors import SensorModel, SensorReading
from slung_load_model import FloatArray, Params, Scenario
from slung_load_model.frames import specific_force_frd_to_accel

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .wire_roundtrip import SensedWire, WireRoundTrip
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from wire_roundtrip import SensedWire, WireRoundTrip

PAPER_RESOLVE_PERIOD_S = 1.0 / 3.0
LOAD_SOURCES = ("truth", "estimate")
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
    load_source: str = "truth"
    # load_source = "estimate": what the estimator said at each sample, and its time per update
    est_states: FloatArray | None = None  # (n + 1, 6)
    est_hover_thrust_n: FloatArray | None = None  # (n + 1,)
    est_force_n: FloatArray | None = None  # (n + 1,) horizontal wind Fx
    est_update_s: list[float] = field(default_factory=list)
    est_update_cpu_s: list[float] = field(default_factory=list)  # the same calls' CPU time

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
    load_source: str = "truth",
    sensor_noise: str = "realistic",
    load_sensor: bool = False,
    seed: int = 0,
    estimator: Estimator | None = None,
) -> ClosedLoopResult:
    """Fly `scenario`: `controller_name` built on `params` (or `controller`, reset first, e.g.
    one built once and reused across flights), the plant on `plant_params` (default
    `params`). `load_source`, `sensor_noise`, `load_sensor`, `seed` and `estimator` (default:
    a `PlanarEkf` on `params`): see the module docstring; they matter only for
    `load_source="estimate"`."""
    if load_source not in LOAD_SOURCES:
        raise ValueError(f"load_source must be one of {', '.join(LOAD_SOURCES)}: {load_source!r}")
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
    estimating = load_source == "estimate"
    sensors: SensorModel | None = None
    sensed: SensedWire | None = None
    source: EstimateLoadSource | None = None
    offset_xz_m: tuple[float, float] | None = None  # the mission frame's anchor (wire only)
    if estimating:
        estimator = PlanarEkf(params) if estimator is None else estimator
        estimator.reset()
        if wire and not load_sensor:
            sensed = SensedWire(params, plant_p, sensor_noise, seed=seed,
                                plant_hover_thrust_n=plant_hover_n)  # fmt: skip
            source = EstimateLoadSource(params, three_d=False, estimator=estimator)
        else:
            sensors = SensorModel(plant_p, sensor_noise, seed=seed, load_sensor=load_sensor)
        result.load_source = load_source
        result.est_states = np.zeros((n + 1, 6))
        result.est_hover_thrust_n = np.zeros(n + 1)
        result.est_force_n = np.zeros(n + 1)
    flown: CommandInput | None = None
    wall0 = time.perf_counter()
    for k in range(n + 1):
        truth = plant.truth()
        tk = float(t[k])
        x_r, z_r = scenario.reference_at(tk)
        x, theta_meas = truth.state, truth.theta_rad
        x_true = truth.state
        disturbance: FloatArray | None = None
        if link is not None:
            est = link.telemetry(truth, BOOT_AT_ENGAGEMENT_MS + k * period_ms)
            x, theta_meas = est.x, est.theta_rad
        if sensed is not None and source is not None:
            seen = sensed.telemetry(
                truth, plant.params.physics, BOOT_AT_ENGAGEMENT_MS + k * period_ms
            )
            if offset_xz_m is None:
                x0 = scenario.initial_state
                offset_xz_m = (float(x0[0]) - float(seen.x[0]), float(x0[1]) - float(seen.x[1]))
            xs = np.array(seen.x, dtype=float)
            xs[0] += offset_xz_m[0]
            xs[1] += offset_xz_m[1]
            x_true = np.array(x_true, dtype=float)
            x_true[0] += offset_xz_m[0]
            x_true[1] += offset_xz_m[1]
            t_est0, cpu_est0 = time.perf_counter(), time.thread_time()
            estimate = source.update(
                tk, seen, np.array([xs[0], 0.0, xs[1]]), np.array([xs[2], 0.0, xs[3]])
            )
            result.est_update_s.append(time.perf_counter() - t_est0)
            result.est_update_cpu_s.append(time.thread_time() - cpu_est0)
            theta_meas = seen.theta_rad
            if estimate.valid:
                x, disturbance = estimate.x, estimate.disturbance
            else:
                x = np.array([xs[0], xs[1], xs[2], xs[3], 0.0, 0.0])
            _record_estimate(result, k, estimate)
        elif sensors is not None and estimator is not None:
            reading = sensors.read_planar(truth, plant.params.physics)
            t_est0, cpu_est0 = time.perf_counter(), time.thread_time()
            estimate = estimator.update(tk, measurement_of(reading, params), flown)
            result.est_update_s.append(time.perf_counter() - t_est0)
            result.est_update_cpu_s.append(time.thread_time() - cpu_est0)
            x, theta_meas, disturbance = _control_inputs(estimate, reading)
            _record_estimate(result, k, estimate)
        if k % resolve_every == 0:
            out: ControlOutput = controller.step(
                tk,
                x,
                Reference.hover_at(params, x_r, z_r),
                theta_rad=theta_meas,
                disturbance=disturbance,
            )
            cmd = out.command
            diag = out.diagnostics
            result.solve_times_s.append(diag.solve_time_s)
            result.statuses.append(diag.status.value)
            if diag.status is not SolveStatus.OK:
                result.failures += 1
        states[k] = x_true if estimating else x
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
            flown = CommandInput(0.0, cmd.theta_rad, cmd.thrust_n)
            if source is not None:
                source.flown(0.0, cmd.theta_rad, cmd.thrust_n)
        if progress is not None and k % round(rate_hz) == 0:
            progress(tk, duration)
    result.wall_s = time.perf_counter() - wall0
    return result


def measurement_of(reading: SensorReading, params: Params) -> Measurement:
    """What the offboard side makes of one sensor reading: the IMU's specific force turned
    into the model frame with the (noisy) attitude, gravity removed."""
    accel = specific_force_frd_to_accel(
        reading.specific_force_frd_m_s2.tolist(),
        reading.roll_rad,
        reading.theta_rad,
        reading.yaw_rad,
        params.physics.gravity_m_s2,
    )
    return Measurement(
        roll_rad=reading.roll_rad,
        theta_rad=reading.theta_rad,
        yaw_rad=reading.yaw_rad,
        p_m=reading.p_m,
        v_m_s=reading.v_m_s,
        accel_m_s2=np.array(accel),
        load_q=reading.load_q,
    )


def _control_inputs(
    estimate: Estimate, reading: SensorReading
) -> tuple[FloatArray, float, FloatArray | None]:
    """(state, pitch, disturbance) for the controller: the estimate's, or, while the
    estimator has nothing yet, the measured position and velocity with the load hanging."""
    if estimate.valid:
        return estimate.x, reading.theta_rad, estimate.disturbance
    p, v = reading.p_m, reading.v_m_s
    return np.array([p[0], p[2], v[0], v[2], 0.0, 0.0]), reading.theta_rad, None


def _record_estimate(result: ClosedLoopResult, k: int, estimate: Estimate) -> None:
    assert result.est_states is not None
    assert result.est_hover_thrust_n is not None and result.est_force_n is not None
    result.est_states[k] = estimate.x
    result.est_hover_thrust_n[k] = estimate.hover_thrust_n
    result.est_force_n[k] = float(estimate.force_n[0]) if estimate.force_n.size else math.nan

"""The offboard process: connect, prepare, take off, engage, fly the loop, hand back, summarise.

A vehicle that reports itself on the ground first takes off with the autopilot's own take-off
(`ground.GroundPhases`); with `--land` the flight ends with the autopilot's landing instead of
a hand-back to a hold mode.

Exit codes (`mavlink_bridge.exit_codes.ExitCode`): OK the mission ran to its end (or was
interrupted by the user) and the vehicle was handed back; CONFIG bad parameters, mission or
controller; FILE the log or summary cannot be written (checked before the flight; a log
write that fails in flight does not stop it: the run exits FILE at the end, saying where the
incomplete log ends, unless a graver code applies); LINK the link cannot be opened or no
vehicle answers; ENGAGE the autopilot refused or did not answer a step of engagement or
hand-back; LOST control was lost during the flight (the vehicle left offboard control, e.g.
a failsafe, or telemetry stopped).
"""

from __future__ import annotations

import dataclasses
import math
import re
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from mavlink_bridge.errors import BridgeError, FlightLogError, LinkError
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.internal_error import internal_error
from mavlink_bridge.link import MavLink
from mavlink_bridge.link_url import check_link_url
from mavlink_bridge.modes import Flavour
from mavlink_bridge.output_paths import OutputPathError, check_output_file
from mavlink_bridge.signing import open_session
from mavlink_bridge.vehicle_client import (
    OFFBOARD_COMPONENT_ID,
    OFFBOARD_SYSTEM_ID,
    EngagementError,
    VehicleClient,
    VehicleSetup,
)
from mavlink_bridge.vehicle_readiness import offboard_streams, request_streams
from slung_load_model import ConfigError, Params, load_params, state
from slung_load_model.layout3d import cable_from_swing, exact_to_angles, state3
from slung_load_model.params import DEFAULT_PARAMS_FILE

from .controller_api import Controller, Controller3d, Reference, Reference3d
from .controllers import CONTROLLER3D_NAMES  # importing compiles nothing (see the package)
from .delay_compensation import CompensationMode
from .diagnostics import DiagnosticsLog
from .errors import ConfigurationError, OffboardError
from .events_log import EventsLog
from .excitation import (
    DEFAULT_BEARING_DEG,
    ExcitedController,
    ExcitedController3d,
    PitchDoublets,
    TiltDoublets3d,
)
from .ground import PREARM_TIMEOUT_S, GroundPhases
from .hover_calibration import HoverCalibration
from .link_guard import GuardConfig
from .load_sources import LoadSourceKind, check_load_source
from .load_sources.estimate import EstimateLoadSource
from .load_sources.payload import PayloadLoadSource
from .loop import ControlLoop, LoopConfig, LoopResult, StopReason
from .loop3d import ControlLoop3d, Record3d
from .mission import Mission
from .mission_figures import (
    SwingAtTakeover,
    step_overshoot3_m,
    step_overshoot_m,
    swing_before_takeover_deg,
)
from .position_baseline import PositionBaselineLoop
from .summary import RunSummary, build_summary, build_summary3, format_summary


@dataclass(frozen=True)
class Options:
    connect: str = "udpin:127.0.0.1:14540"
    controller: str = "nmpc"
    autopilot: Flavour = Flavour.PX4
    rate_hz: float = 50.0
    paper_timing: bool = False
    scenario: str | None = "damping"
    reference_xz_m: tuple[float, float] | None = None
    duration_s: float | None = None
    log_path: Path | None = None
    summary_path: Path | None = None
    hover_thrust: float | None = None
    connect_timeout_s: float = 15.0
    params_path: Path | None = None  # system parameters (default: the packaged Table I file)
    takeoff_height_m: float = 3.0  # above the take-off point, when the vehicle starts landed
    land: bool = False  # end with the autopilot's landing instead of a hand-back to a hold
    signing_key: Path | None = None  # MAVLink 2 signing key file (docs/security.md)
    guard: GuardConfig = field(default_factory=GuardConfig)  # the delay guard's limits
    compensation: CompensationMode = field(default_factory=CompensationMode)
    # issue 16: ArduPilot as it is, a payload that reports itself, missions
    load_source: LoadSourceKind = LoadSourceKind.MESSAGE
    payload_sysid: int | None = None
    fuse_payload: bool = True  # --load-source estimate: fuse the payload's position if any
    answer_terrain: bool = False
    set_guid_options: bool = False
    prearm_timeout_s: float = PREARM_TIMEOUT_S
    excite: str | None = None  # EXCITATIONS: the scripted excitation before control
    # built from `excite` and the parameters: planar, or 3-D for a 3-D flight
    excitation: PitchDoublets | TiltDoublets3d | None = None
    takeover_s: float = 0.0  # mission time at which the controller takes over


TAKEOFF_CLEARANCE_M = 0.5  # the load must clear the ground: height >= cable + this
# What the vehicle says when it fails safe (PX4 "Failsafe activated", ArduCopter "... timeout").
FAILSAFE_WORDS = re.compile(r"failsafe|timeout", re.IGNORECASE)
# The delay guard's load-rate prediction limit with the payload source (see _Flight._guard).
PAYLOAD_PREDICTION_ERROR_RAD_S = 0.5


class Terminated(BaseException):
    """SIGTERM arrived (handled like Ctrl-C: hand back, close the log, exit).

    A BaseException, like KeyboardInterrupt, so no `except Exception` (a controller's guard
    around its solver, say) can swallow it."""


@contextmanager
def _sigterm_raises() -> Iterator[None]:
    def handle(signum: int, frame: FrameType | None) -> None:
        raise Terminated

    try:
        previous = signal.signal(signal.SIGTERM, handle)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


BASELINE_CONTROLLER = "autopilot"  # the autopilot's own position controller (load-blind)


def build_mission(opts: Options, params: Params) -> Mission:
    if opts.reference_xz_m is not None:
        return Mission.fixed(*opts.reference_xz_m, params)
    return Mission.from_scenario(opts.scenario or "hover", params)


def is_3d_controller(name: str) -> bool:
    return name in CONTROLLER3D_NAMES


def check_controller_fits(name: str, mission: Mission) -> None:
    """A planar controller cannot fly a 3-D scenario: ConfigurationError naming the 3-D ones."""
    if mission.is_3d and not is_3d_controller(name) and name != BASELINE_CONTROLLER:
        raise ConfigurationError(
            f"scenario {mission.name!r} is 3-D: controller {name!r} flies the x-z plane only; "
            f"choose a 3-D controller ({', '.join(CONTROLLER3D_NAMES)})"
        )


def build_excitation(
    opts: Options, mission: Mission, params: Params
) -> PitchDoublets | TiltDoublets3d:
    """`--excite`'s schedule: 3-D (tilt doublets; pitch doublets as a tilt toward North)
    for a 3-D controller or the baseline on a 3-D mission, else planar (pitch doublets only:
    a planar flight cannot roll)."""
    three_d = is_3d_controller(opts.controller) or (
        opts.controller == BASELINE_CONTROLLER and mission.is_3d
    )
    if three_d:
        bearing = 0.0 if opts.excite == "pitch-doublets" else DEFAULT_BEARING_DEG
        return TiltDoublets3d.for_params(params, bearing)
    if opts.excite != "pitch-doublets":
        raise ConfigurationError(
            f"--excite {opts.excite} tilts in 3-D: fly it with a 3-D controller "
            f"({', '.join(CONTROLLER3D_NAMES)}), or use --excite pitch-doublets"
        )
    return PitchDoublets.for_params(params)


def make_named_controller(name: str, params: Params) -> Controller | Controller3d:
    if is_3d_controller(name):
        return make_named_controller3d(name, params)
    from .controllers import make_controller  # may compile C code on first use (cached)

    controller = make_controller(name, params)
    # Warm up (first call allocations, solver caches), then forget the warm start.
    controller.step(0.0, state(phi_rad=0.1), Reference.hover_at(params))
    controller.reset()
    return controller


def make_named_controller3d(name: str, params: Params) -> Controller3d:
    from .controllers import make_controller3d  # may compile C code on first use (cached)

    controller = make_controller3d(name, params)
    # Warm up with a small swing (first call allocations, solver caches), then reset.
    x = exact_to_angles(state3(q=cable_from_swing(0.1, 0.5)))
    controller.step(0.0, x, Reference3d.hover_at(params))
    controller.reset()
    return controller


def _open_log(opts: Options, mission: Mission) -> Any:
    if opts.log_path is None:
        return None
    from mavlink_bridge.flight_log import FlightLogWriter

    opts.log_path.parent.mkdir(parents=True, exist_ok=True)
    attachments = {"params.toml": (opts.params_path or DEFAULT_PARAMS_FILE).read_bytes()}
    if mission.scenario is not None and Path(mission.scenario.source).exists():
        attachments[Path(mission.scenario.source).name] = Path(mission.scenario.source).read_bytes()
    metadata = {
        "controller": opts.controller,
        "autopilot": opts.autopilot.value,
        "rate_hz": str(opts.rate_hz),
        "paper_timing": str(opts.paper_timing),
        "mission": mission.name,  # for people; tools read the "mission" record
        "connect": opts.connect,
        "hover_thrust": "" if opts.hover_thrust is None else str(opts.hover_thrust),
        "load_source": opts.load_source.value,
        "payload_sysid": "" if opts.payload_sysid is None else str(opts.payload_sysid),
    }
    return FlightLogWriter(
        opts.log_path,
        process="offboard",
        link_name=opts.connect,
        metadata=metadata,
        records={"mission": mission.to_metadata()},
        attachments=attachments,
    )


def check_output_paths(opts: Options) -> None:
    """Before anything flies: the log and the summary can be created where they are asked."""
    if opts.log_path is not None:
        check_output_file(opts.log_path, "--log")
    if opts.summary_path is not None:
        check_output_file(opts.summary_path, "--summary")


def check_takeoff_height(opts: Options, params: Params) -> None:
    """The load must clear the ground when the vehicle hovers after its take-off."""
    least = params.physics.cable_length_m + TAKEOFF_CLEARANCE_M
    if not opts.takeoff_height_m >= least:
        raise ConfigurationError(
            f"--takeoff-height {opts.takeoff_height_m:g} m is too low: the load hangs "
            f"{params.physics.cable_length_m:g} m below the vehicle, so take off to at least "
            f"{least:g} m (cable length + {TAKEOFF_CLEARANCE_M:g} m)"
        )


def run(opts: Options, say: Callable[[str], None] = print) -> int:
    """Fly one mission; returns the exit code (see module docstring)."""
    try:
        params = load_params(opts.params_path)
        mission = build_mission(opts, params)
        check_controller_fits(opts.controller, mission)
        check_takeoff_height(opts, params)
        check_load_source(opts.load_source, opts.payload_sysid, opts.fuse_payload)
        if opts.excite is not None:
            excitation = build_excitation(opts, mission, params)
            opts = dataclasses.replace(
                opts, excitation=excitation, takeover_s=excitation.duration_s
            )
    except (ConfigError, OffboardError) as exc:
        say(f"error: {exc}")
        return ExitCode.CONFIG
    try:
        check_link_url(opts.connect)
    except LinkError as exc:
        say(f"error: {exc}")
        return ExitCode.LINK
    try:
        check_output_paths(opts)
    except OutputPathError as exc:
        say(f"error: {exc}")
        return ExitCode.FILE
    t_start = time.monotonic()
    controller: Controller | Controller3d | None = None
    if opts.controller != BASELINE_CONTROLLER:
        say(f"controller {opts.controller}: building ...")
        try:
            controller = make_named_controller(opts.controller, params)
        except OffboardError as exc:
            say(f"error: {exc}")
            return ExitCode.CONFIG
        say(f"controller ready in {time.monotonic() - t_start:.1f} s")
        if isinstance(opts.excitation, TiltDoublets3d):
            assert is_3d_controller(opts.controller)
            controller = ExcitedController3d(
                controller,  # type: ignore[arg-type]
                opts.excitation,
                params,
                opts.takeover_s,
                mission.yaw_rad,
            )
        elif opts.excitation is not None:
            controller = ExcitedController(
                controller,  # type: ignore[arg-type]
                opts.excitation,
                params,
                opts.takeover_s,
            )
    try:
        log = _open_log(opts, mission)
    except (FlightLogError, OSError) as exc:
        say(f"error: {exc}")
        return ExitCode.FILE
    with _sigterm_raises():
        return _Flight(opts, params, mission, controller, log, say).run()


class _Flight:
    """One flight on one link: connect, prepare, take off, engage, fly, hand back or land."""

    def __init__(
        self,
        opts: Options,
        params: Params,
        mission: Mission,
        controller: Controller | Controller3d | None,
        log: Any,
        say: Callable[[str], None],
    ) -> None:
        self.opts = opts
        self.params = params
        self.mission = mission
        self.controller = controller
        self.log = log
        self.say = say
        self.events = EventsLog(log) if log is not None else None
        self.link: MavLink | None = None
        self.client: VehicleClient | None = None
        self.ground: GroundPhases | None = None
        self.result: LoopResult | None = None
        self.loop3d: ControlLoop3d | None = None
        self.record3: Record3d | None = None  # a 3-D flight's rows (the loop's or baseline's)
        self.engaged = False
        self.payload: PayloadLoadSource | None = None
        self.estimator: EstimateLoadSource | None = None  # --load-source estimate
        self.swing: SwingAtTakeover | None = (
            controller.swing
            if isinstance(controller, ExcitedController | ExcitedController3d)
            else None
        )
        self.vehicle_facts: dict[str, Any] = {"autopilot": opts.autopilot.value}

    def run(self) -> int:
        code: int = ExitCode.OK
        try:
            code = self._fly()
        except (KeyboardInterrupt, Terminated):
            self.say("interrupted before the flight began")
        except EngagementError as exc:
            code = self._error(exc, ExitCode.ENGAGE)
        except LinkError as exc:  # also: no vehicle answers on the link
            code = self._error(exc, ExitCode.LINK)
        except BridgeError as exc:
            code = self._error(exc, ExitCode.CONFIG)
        finally:
            code = self._finish(code)
            code = self._report(code)
        return code

    def _error(self, exc: BaseException, code: int) -> int:
        self.say(f"error: {exc}")
        if self.events is not None:
            self.events.offboard(str(exc))
        return code

    def _connect(self) -> VehicleClient:
        opts = self.opts
        self.link = MavLink(
            opts.connect,
            source_system=OFFBOARD_SYSTEM_ID,
            source_component=OFFBOARD_COMPONENT_ID,
            log=self.log,
            signing=open_session(opts.signing_key, "offboard"),
        )
        on_notice = self.events.vehicle if self.events is not None else None
        client = VehicleClient(self.link, autopilot=opts.autopilot, say=self.say,
                               on_notice=on_notice, payload_system=opts.payload_sysid,
                               answer_terrain=opts.answer_terrain)  # fmt: skip
        self.client = client
        self.say(f"waiting for the autopilot on {opts.connect} ...")
        hb = client.wait_for_vehicle(opts.connect_timeout_s)
        self.say(f"vehicle found: system {hb.system_id}, mode {client.mode}")
        return client

    def _fly(self) -> int:
        opts, params = self.opts, self.params
        client = self._connect()
        self._request_streams(client)
        self._attach_load_source(client)
        baseline = self.controller is None
        setup = client.prepare(
            hover_thrust_n=params.physics.hover_thrust_n,
            hover_normalised_override=opts.hover_thrust,
            loop_rate_hz=opts.rate_hz,
            set_guid_options=opts.set_guid_options,
            thrust_is_thrust_needed=not baseline or opts.excitation is not None,
        )
        self._describe_setup(setup)
        hold_n = params.physics.hover_thrust_n
        self.ground = GroundPhases(client, hold_thrust_n=hold_n, say=self.say,
                                   prearm_timeout_s=opts.prearm_timeout_s)  # fmt: skip
        self.vehicle_facts["took_off"] = self.ground.take_off_if_landed(opts.takeoff_height_m)
        if not setup.lockstep and (opts.autopilot is Flavour.ARDUPILOT or client.applied_throttle):
            self._calibrate_hover(setup)
        if baseline:
            return self._fly_baseline()
        assert self.controller is not None
        config = self._loop_config(setup)
        loop_class = ControlLoop3d if is_3d_controller(opts.controller) else ControlLoop
        loop = loop_class(
            client,
            self.controller,
            params,
            self.mission,
            config,
            diagnostics=DiagnosticsLog(self.log) if self.log is not None else None,
            say=self.say,
            load_estimator=self.estimator,
        )
        if isinstance(loop, ControlLoop3d):
            self.loop3d = loop
            self.record3 = loop.record3
        client.engage(hold_thrust_n=hold_n, lockstep=setup.lockstep)
        self.engaged = True
        self._announce(config)
        try:
            self.result = loop.run()
        except (KeyboardInterrupt, Terminated):
            self.say("interrupted: handing the vehicle back")
            self.result = LoopResult(StopReason.INTERRUPTED, loop.record, loop.timer, loop.t_s)
        result = self.result
        if result.message and self.events is not None:
            self.events.offboard(result.message)
        self.say(result.timer.describe(config.lockstep))
        if result.record.thrust_clamped:
            self.say(f"warning: thrust clamped to 0..1 in {result.record.thrust_clamped} cycles")
        if result.reason in (StopReason.VEHICLE_LEFT, StopReason.TELEMETRY_LOST):
            return ExitCode.LOST
        if result.reason is StopReason.LINK_DEGRADED:
            return ExitCode.DEGRADED
        return ExitCode.OK

    def _request_streams(self, client: VehicleClient) -> None:
        """ArduPilot streams only on request; a payload source needs the vehicle's global
        position at the loop rate (`vehicle_readiness.offboard_streams`)."""
        opts = self.opts
        wanted = offboard_streams(
            opts.rate_hz,
            ardupilot=opts.autopilot is Flavour.ARDUPILOT,
            payload=opts.load_source is LoadSourceKind.PAYLOAD or self._fusing_payload(),
            load_3d=is_3d_controller(opts.controller),
            terrain=opts.answer_terrain,
            estimate=opts.load_source is LoadSourceKind.ESTIMATE,
        )
        if wanted:
            rates = request_streams(client, wanted, payload_system=opts.payload_sysid)
            self.vehicle_facts["streams"] = [r.to_dict() for r in rates]

    def _fusing_payload(self) -> bool:
        """--load-source estimate with a payload to fuse (--payload-sysid, --fuse-payload)."""
        opts = self.opts
        return (
            opts.load_source is LoadSourceKind.ESTIMATE
            and opts.payload_sysid is not None
            and opts.fuse_payload
        )

    def _payload_source(self, client: VehicleClient) -> PayloadLoadSource:
        assert self.opts.payload_sysid is not None
        physics = self.params.physics
        payload = PayloadLoadSource(
            self.opts.payload_sysid,
            cable_length_m=physics.cable_length_m,
            gravity_m_s2=physics.gravity_m_s2,
            vehicle_system=client.vehicle_system,
            say=self.say,
        )
        client.position_listeners.append(payload.on_position)
        self.payload = payload
        return payload

    def _attach_load_source(self, client: VehicleClient) -> None:
        opts = self.opts
        self.vehicle_facts["load_source"] = opts.load_source.value
        if opts.load_source is LoadSourceKind.ESTIMATE:
            three_d = is_3d_controller(opts.controller)
            fused = self._payload_source(client) if self._fusing_payload() else None
            self.estimator = EstimateLoadSource(
                self.params, three_d=three_d, say=self.say, payload=fused
            )
            client.decoder.position_closes_bundle = True  # no load message is waited for
            fusion = (
                f"; the position of payload system {opts.payload_sysid} fused when it arrives"
                if fused is not None
                else (
                    f"; payload system {opts.payload_sysid} NOT fused (--fuse-payload no)"
                    if opts.payload_sysid is not None
                    else ""
                )
            )
            self.say(
                f"load source: estimate ({'3-D' if three_d else 'planar'} EKF on attitude, "
                "position, velocity and the IMU; its wind and hover thrust feed the prediction"
                f"{fusion})"
            )
            return
        if opts.load_source is not LoadSourceKind.PAYLOAD:
            return
        client.bundle_filter = self._payload_source(client).fill
        client.decoder.position_closes_bundle = True
        self.say(
            f"load source: payload system {opts.payload_sysid} (its GLOBAL_POSITION_INT "
            "against the vehicle's, time-aligned and predicted)"
        )

    def _calibrate_hover(self, setup: VehicleSetup) -> None:
        assert self.client is not None and self.ground is not None
        name = "MOT_THST_HOVER" if self.opts.autopilot is Flavour.ARDUPILOT else "MPC_THR_HOVER"
        param = setup.hover_normalised if setup.hover_source == name else None
        self.say("hovering under the autopilot's control to measure the hover throttle ...")
        cal: HoverCalibration | None = self.ground.calibrate_hover(
            name, param, override=self.opts.hover_thrust
        )
        if cal is None:
            return
        self.say(cal.describe())
        self.vehicle_facts["hover"] = cal.to_dict()
        if cal.measured:
            self.client.use_hover_throttle(cal.hover_throttle)

    def _fly_baseline(self) -> int:
        assert self.client is not None
        loop = PositionBaselineLoop(
            self.client, self.params, self.mission, rate_hz=self.opts.rate_hz,
            duration_s=self._duration_s(), excitation=self.opts.excitation,
            takeover_s=self.opts.takeover_s, say=self.say,
        )  # fmt: skip
        if self.opts.excitation is not None:
            self.swing = loop.swing
        self.record3 = loop.record3
        loop.engage()
        self.engaged = True
        duration = self._duration_s()
        self.say(
            f"flying {self.mission.name} with the autopilot's position controller for "
            f"{'ever (Ctrl-C to stop)' if duration is None else f'{duration:g} s'}"
        )
        try:
            self.result = loop.run()
        except (KeyboardInterrupt, Terminated):
            self.say("interrupted: handing the vehicle back")
            self.result = LoopResult(StopReason.INTERRUPTED, loop.record, loop.timer, loop.t_s)
        self.say(self.result.timer.describe(False))
        if self.result.reason in (StopReason.VEHICLE_LEFT, StopReason.TELEMETRY_LOST):
            return ExitCode.LOST
        return ExitCode.OK

    def _describe_setup(self, setup: VehicleSetup) -> None:
        timeout = setup.setpoint_timeout_s
        rate = self.opts.rate_hz
        clock = f"lockstep at {setup.step_hz or rate:g} Hz" if setup.lockstep else "real time"
        self.say(
            f"hover throttle {setup.hover_normalised:.3f} ({setup.hover_source}) = "
            f"{self.params.physics.hover_thrust_n:.2f} N; setpoint timeout "
            f"{'unknown' if timeout is None else f'{timeout:g} s'}; {clock}"
        )

    def _guard(self) -> GuardConfig:
        """The payload source's load rate is re-anchored by each 10 Hz sample, the
        estimate's by each innovation: the guard's one-cycle prediction error sees those
        steps, so its default limit is widened."""
        guard = self.opts.guard
        default = GuardConfig().max_prediction_error_rad_s
        source = "estimate" if self.estimator is not None else "payload"
        if (self.payload is None and self.estimator is None) or (
            guard.max_prediction_error_rad_s != default
        ):
            return guard
        self.say(
            f"delay guard: load rate prediction error limit {PAYLOAD_PREDICTION_ERROR_RAD_S:g} "
            f"rad/s with the {source} source (default {default:g}; --max-prediction-error)"
        )
        return dataclasses.replace(guard, max_prediction_error_rad_s=PAYLOAD_PREDICTION_ERROR_RAD_S)

    def _loop_config(self, setup: VehicleSetup) -> LoopConfig:
        opts = self.opts
        return LoopConfig(
            rate_hz=opts.rate_hz,
            lockstep=setup.lockstep,
            paper_timing=opts.paper_timing,
            solve_period_s=self.params.mpc.step_s,
            duration_s=self._duration_s(),
            progress_every_s=5.0 if setup.lockstep else 2.0,
            guard=self._guard(),  # in 3-D with the 3-D prediction (loop3d.py)
            compensation=opts.compensation,
        )

    def _duration_s(self) -> float | None:
        opts = self.opts
        return opts.duration_s if opts.duration_s is not None else self.mission.duration_s

    def _announce(self, config: LoopConfig) -> None:
        opts, duration = self.opts, config.duration_s
        self.say(
            f"flying {self.mission.name} with {opts.controller} at {opts.rate_hz:g} Hz"
            f"{' (paper timing: re-solve every 1/3 s)' if opts.paper_timing else ''}"
            f" for {'ever (Ctrl-C to stop)' if duration is None else f'{duration:g} s'}"
        )

    def _finish(self, code: int) -> int:
        """Hand back (or land) a vehicle that flew because of us, unless it already left."""
        client, ground, result = self.client, self.ground, self.result
        flown = self.engaged or (client is not None and client.offboard_requested)
        flown = flown or (ground is not None and ground.took_off)
        if client is None or not flown:
            return code
        if result is not None and result.reason is StopReason.VEHICLE_LEFT:
            return code
        try:
            if self.opts.land and ground is not None:
                ground.land()
            else:
                client.release()
        except EngagementError as exc:
            return self._error(exc, ExitCode.ENGAGE)
        except (KeyboardInterrupt, Terminated):
            text = "interrupted before the vehicle was handed back: take over with the RC now"
            return self._error(OffboardError(text), ExitCode.ENGAGE)
        return code

    def _report(self, code: int) -> int:
        """Summary (printed, logged, written), then close the log and the link."""
        opts, log = self.opts, self.log
        self._report_link()
        self._report_vehicle()
        summary = _summary(
            opts, self.mission, self.result, self.record3, self.vehicle_facts, self.swing
        )
        if summary is not None:
            if log is not None:
                _log_summary(log, summary)
            self.say(format_summary(summary))
            if self.result is not None and self.result.message:
                self.say(f"stopped: {self.result.message}")
            if opts.summary_path is not None:
                try:
                    self.say(f"summary written to {summary.write(opts.summary_path)}")
                except OSError as exc:
                    self.say(f"error: cannot write the summary to {opts.summary_path}: {exc}")
                    code = code or ExitCode.FILE
        if log is not None:
            log.close()
            if log.failure is not None:
                self.say(f"error: {log.failure.at_exit()}")
                code = code or ExitCode.FILE
            else:
                self.say(f"flight log: {opts.log_path}")
        if self.link is not None:
            self.link.close()
        return code

    def _report_vehicle(self) -> None:
        """The payload source's counts and the terrain answers, said and kept for the summary."""
        client, facts = self.client, self.vehicle_facts
        if client is None:
            return
        facts["heading_deg"] = math.degrees(client.hold_yaw_ned_rad)
        facts["failsafe_notices"] = sum(
            1 for n in client.notices if FAILSAFE_WORDS.search(n.text) is not None
        )
        if client.terrain_requests:
            facts["terrain"] = {"requests": client.terrain_requests,
                                "blocks_sent": client.terrain_blocks_sent}  # fmt: skip
        if self.estimator is not None:
            estimate = self.estimator.stats()
            self.say(estimate.describe())
            if self.events is not None:
                self.events.offboard(estimate.describe())
            facts["estimate"] = estimate.to_dict()
        if self.payload is not None:
            stats = self.payload.stats()
            self.say(stats.describe())
            if self.events is not None:
                self.events.offboard(stats.describe())
            facts["payload"] = dataclasses.asdict(stats)
            facts["payload"]["system_id"] = self.opts.payload_sysid

    def _report_link(self) -> None:
        """Who else talked, what was not trusted, which safety parameters changed."""
        link, client = self.link, self.client
        if link is None or client is None:
            return
        st = link.stats
        lines = []
        if link.signing is not None:
            lines.append(
                f"link signed (key {link.signing.key.fingerprint}): not trusted "
                f"{st.rx_unsigned} unsigned, {st.rx_bad_signature} bad signature, "
                f"{st.rx_replayed} replayed"
            )
        if client.strangers:
            who = ", ".join(f"{n} from {w}" for w, n in client.strangers.most_common(4))
            lines.append(f"ignored {client.strangers_ignored} messages not from the vehicle: {who}")
        lines += [f"safety parameter {c.describe()}" for c in client.param_changes]
        if link.signing is not None and link.signing.last_save_error is not None:
            lines.append(f"warning: {link.signing.last_save_error}")
        for line in lines:
            self.say(line)
            if self.events is not None:
                self.events.offboard(line)


def _summary(
    opts: Options,
    mission: Mission,
    result: LoopResult | None,
    record3: Record3d | None,
    vehicle: dict[str, Any] | None = None,
    swing: SwingAtTakeover | None = None,
) -> RunSummary | None:
    if result is None:
        return None
    r = result.record
    if record3 is not None:
        rows = record3.array()
        p_ref_m, _ = mission.reference3(rows[:, 0])
        summary3 = build_summary3(
            mission.name,
            opts.controller,
            result.duration_s,
            rows[:, 0],
            rows[:, 1:13],
            rows[:, 14],
            p_ref_m,
            r.solve_times,
            r.failures,
            result.timer.stats(),
            window=mission.window,
        )
        stepped = mission.scenario is None or mission.scenario.trajectory is None
        figures3: dict[str, Any] = {  # a path (figure8) has no final waypoint to overshoot
            "overshoot_m": step_overshoot3_m(rows[:, 0], rows[:, 1:4], p_ref_m) if stepped else None
        }
        if opts.excitation is not None:
            figures3["takeover_s"] = opts.takeover_s
            figures3["swing_at_takeover_deg"] = None if swing is None else swing.deg
        return dataclasses.replace(
            summary3, load_source=opts.load_source.value, vehicle=vehicle or {}, mission=figures3
        )
    trajectory = r.trajectory()  # bounded: the samples the metrics need (flight_record.py)
    summary = build_summary(
        mission.name,
        opts.controller,
        result.duration_s,
        trajectory[:, 0],
        trajectory[:, 1:7],
        trajectory[:, 7],
        trajectory[:, 9],
        r.solve_times,
        r.failures,
        result.timer.stats(),
        window=mission.window,
    )
    figures: dict[str, Any] = {
        "overshoot_m": step_overshoot_m(trajectory[:, 0], trajectory[:, 1], trajectory[:, 9])
    }
    if opts.excitation is not None:
        figures["takeover_s"] = opts.takeover_s
        figures["swing_at_takeover_deg"] = (
            swing.deg
            if swing is not None
            else swing_before_takeover_deg(
                trajectory[:, 0], trajectory[:, 5], opts.takeover_s, opts.excitation.period_s
            )
        )
    return dataclasses.replace(
        summary, load_source=opts.load_source.value, vehicle=vehicle or {}, mission=figures
    )


SUMMARY_TOPIC = "/offboard/summary"


def _log_summary(log: Any, summary: RunSummary) -> None:
    log.register_channel(
        SUMMARY_TOPIC,
        "slung_load.RunSummary",
        {"type": "object", "title": "Run summary (see docs/offboard.md)"},
    )
    log.write(SUMMARY_TOPIC, summary.to_dict(), time.time_ns())


def main_run(opts: Options) -> int:
    def say(text: str) -> None:
        print(text, flush=True)

    try:
        return run(opts, say)
    except KeyboardInterrupt:
        return ExitCode.OK
    except Exception as exc:  # a bug (the flight was handed back in `_Flight.run`'s finally)
        return internal_error("slung-offboard", exc)
    finally:
        sys.stdout.flush()

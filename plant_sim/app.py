"""The plant simulator process: link, autopilot, physics, clocks, telemetry and logging.

One loop, one thread. Each turn: take what the link has (bounded), feed it to the autopilot
as events, run its time rules, advance the physics as the clock allows, send what is due.

Phases of the physics:
- PAUSED until the first engagement (armed + OFFBOARD / GUIDED_NOGPS): the wire runs in wall
  time and shows the frozen initial state.
- REALTIME: sim time follows wall time x speed.
- LOCKSTEP (with --lockstep, while engaged): each step emits the state bundle stamped t_k,
  waits for a valid setpoint stamped >= that bundle's stamp, applies it and advances
  1 / SIM_STEP_HZ. A lost datagram (a part of the bundle, or the answer) is repaired by
  re-sending the same bundle every LOCKSTEP_RESEND_S of wall time without an answer (the
  offboard answers a bundle it has already answered with the same setpoint, without a new
  solve); a setpoint stamped before the awaited bundle (a duplicate, a late copy) is counted
  and dropped, so it can neither release a step nor replace the answer. No valid answer
  within the setpoint timeout of *wall* time -> failsafe and REALTIME from there
  (re-engaging resumes lockstep).

Physics: the planar plant (`physics.PlantPhysics`) or the 3-D one (`plant3d.Plant3d`: roll,
pitch, yaw, the ground and the slack line in 3-D). `physics="auto"` (the default) takes the
3-D plant for a 3-D scenario and the planar plant, exactly as before, for a planar one. The
3-D plant adds DEBUG_FLOAT_ARRAY "LOAD3" to the state bundle (`BUNDLE3`).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from pathlib import Path
from typing import Any, TextIO

from mavlink_bridge.autopilot_side import VehicleDecoder, VehicleEncoder
from mavlink_bridge.autopilot_side.ftp import answer_ftp
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import FlightLogWriter
from mavlink_bridge.modes import Flavour, mode_label
from mavlink_bridge.multilink import MultiLink
from mavlink_bridge.rate_limit import RateLimitedSay
from mavlink_bridge.signing import open_session
from mavlink_bridge.vehicle_events import (
    BUNDLE,
    BUNDLE3,
    ArmRequest,
    AttitudeSetpoint,
    DataStreamRequest,
    EchoRequest,
    Event,
    Ignored,
    LandRequest,
    ModeRequest,
    ParamListRequest,
    ParamReadRequest,
    ParamSetRequest,
    Peer,
    PeerBeacon,
    PositionTarget,
    Result,
    Severity,
    Stream,
    StreamIntervalRequest,
    StreamRequest,
    TakeoffRequest,
    UnsupportedCommand,
)
from mavlink_bridge.vehicle_state import Home
from slung_load_model import Params, Scenario

from .ardupilot_sitl import ArduSitlConfig, ArduSitlVehicle, sitl_param_specs
from .autopilot import Autopilot
from .clock import PlantClock
from .errors import PlantConfigError
from .params import ParamStore
from .physics import PlantPhysics, Truth
from .plant3d import Plant3d, Truth3dView
from .sensors import NoisyTelemetry
from .source_rules import Source, SourceRules
from .truth_log import EVENTS_TOPIC, TRUTH_TOPIC, register_channels, truth_record, truth_record3

REALTIME_CHUNK_S = 0.02  # the autopilot's own controllers update at least at 50 Hz
MAX_MESSAGES_PER_TURN = 200
POLL_MAX_S = 0.005
SIGNING_WARNING_EVERY_S = 5.0  # wall time between warnings about refused (unsigned) frames
MAX_IGNORED_KINDS = 32  # distinct ignored message kinds counted by name; the rest as "other"
AIR_START_HOME_BELOW_ORIGIN_M = 10.0  # an air start hovers 10 m above home
# Lockstep: re-send the awaited bundle after this much wall time without an answer. Far above
# a normal answer (a solve, ~1-10 ms) so a clean link sees no re-send, far below the setpoint
# timeout (COM_OF_LOSS_T, 1 s) so a lost datagram costs one re-send, not a failsafe.
LOCKSTEP_RESEND_S = 0.15


# What steers the vehicle: taken only from the engaged controller and allowed systems
# (`source_rules`); everything else (reading parameters, one message, echo) from anyone.
STEERING = (
    AttitudeSetpoint,
    ArmRequest,
    ModeRequest,
    TakeoffRequest,
    LandRequest,
    ParamSetRequest,
    StreamIntervalRequest,
    DataStreamRequest,
    PositionTarget,
)
STEERING_NAMES: dict[type, str] = {
    AttitudeSetpoint: "setpoint",
    ArmRequest: "arm/disarm",
    ModeRequest: "mode change",
    TakeoffRequest: "takeoff",
    LandRequest: "land",
    ParamSetRequest: "param set",
    StreamIntervalRequest: "stream rate",
    DataStreamRequest: "stream rate",
    PositionTarget: "position target",
}


class PhysicsKind(StrEnum):
    """Which plant flies: `auto` = the 3-D plant for a 3-D scenario, else the planar one."""

    AUTO = "auto"
    PLANAR = "planar"
    THREE_D = "3d"


def wants_3d(kind: PhysicsKind, scenario: Scenario) -> bool:
    """True if the 3-D plant flies `scenario`; PlantConfigError if the planar one cannot."""
    if kind is PhysicsKind.THREE_D:
        return True
    if kind is PhysicsKind.PLANAR:
        if scenario.is_3d:
            raise PlantConfigError(
                f"scenario {scenario.name!r} is 3-D: the planar physics cannot fly it "
                "(use --physics 3d or auto)"
            )
        return False
    return bool(scenario.is_3d)


class Phase(Enum):
    PAUSED = "paused"
    REALTIME = "realtime"
    LOCKSTEP = "lockstep"


@dataclass
class SimConfig:
    link_url: str  # the primary link (the offboard's); its traffic is what the log shows
    scenario: Scenario
    params: Params
    flavour: Flavour = Flavour.PX4
    lockstep: bool = False
    speed: float = 1.0
    log_path: Path | None = None
    duration_s: float | None = None
    telemetry_hz: float = 50.0
    truth_log_hz: float = 100.0
    param_overrides: dict[str, float] = field(default_factory=dict)
    scenario_text: bytes = b""
    params_text: bytes = b""  # the parameter file, attached to the log as params.toml
    system_id: int = 1
    component_id: int = 1
    ground_start: bool = False  # start landed and disarmed (PX4 SITL's way), else in the air
    load_sensor: bool = True  # send the load angle (DEBUG_VECT "LOAD"); real autopilots don't
    sensor_noise: str = "none"  # plant_sim.sensors level of the telemetry's noise and bias
    sensor_seed: int = 0
    extra_links: tuple[str, ...] = ()  # further links (a ground station's): telemetry to all
    signing_key: Path | None = None  # MAVLink 2 signing: sign all, act on signed only
    allowed_sysids: tuple[int, ...] = ()  # besides the engaged controller (docs/security.md)
    allow_forced_disarm: bool = False  # a forced disarm in flight stops the motors
    ardu_sitl: ArduSitlConfig | None = None  # ArduCopter as its SITL (plant_sim/ardupilot_sitl)
    physics: PhysicsKind = PhysicsKind.AUTO

    @property
    def link_urls(self) -> tuple[str, ...]:
        return (self.link_url, *self.extra_links)


def default_intervals(
    telemetry_hz: float, flavour: Flavour = Flavour.PX4, three_d: bool = False
) -> dict[Stream, float]:
    bundle = 1.0 / telemetry_hz
    return {
        Stream.LOAD_DIRECTION: bundle if three_d else math.inf,
        # HIGHRES_IMU: PX4 streams it on an onboard link at the state's rate; ArduPilot on
        # request (SET_MESSAGE_INTERVAL)
        Stream.IMU: bundle if flavour is Flavour.PX4 else math.inf,
        Stream.LIVENESS: 1.0,
        Stream.EULER_ANGLES: bundle,
        Stream.QUATERNION: bundle,
        Stream.LOCAL_NED: bundle,
        Stream.LOAD_ANGLE: bundle,
        Stream.GLOBAL_FIX: 0.2,
        Stream.HOME: 2.0,
        Stream.HEALTH: 1.0,
        Stream.EXTENDED_STATE: 1.0,
        Stream.EVENT_SEQUENCE: 3.0 if flavour is Flavour.PX4 else math.inf,
        Stream.VERSION: math.inf,
    }


class PlantApp:
    def __init__(self, cfg: SimConfig, out: TextIO = sys.stderr) -> None:
        self.cfg = cfg
        self.out = out
        self.signing = open_session(cfg.signing_key, "plant")  # before any file is written
        self._say_limited = RateLimitedSay(self.say)
        sitl = cfg.ardu_sitl if cfg.flavour is Flavour.ARDUPILOT else None
        extra = sitl_param_specs(len(cfg.link_urls), sitl, cfg.params, cfg.speed) if sitl else ()
        self.store = ParamStore(cfg.flavour, extra)
        self.store.set("SIM_LOCKSTEP", 1.0 if cfg.lockstep else 0.0, force=True)
        self.store.set("SIM_SPEED", cfg.speed, force=True)
        for name, value in cfg.param_overrides.items():
            self.store.set(name, value, force=True)
        self.three_d = wants_3d(PhysicsKind(cfg.physics), cfg.scenario)
        plant = Plant3d if self.three_d else PlantPhysics
        self.physics: PlantPhysics | Plant3d = plant(
            cfg.params,
            cfg.scenario,
            truth_rate_hz=cfg.truth_log_hz if cfg.log_path else 0.0,
            ground_start=cfg.ground_start,
        )
        self.home = Home(below_origin_m=0.0 if cfg.ground_start else AIR_START_HOME_BELOW_ORIGIN_M)
        self.autopilot = Autopilot(
            cfg.flavour,
            cfg.params,
            self.store,
            system_id=cfg.system_id,
            component_id=cfg.component_id,
            ground_start=cfg.ground_start,
            home=self.home,
            allow_forced_disarm=cfg.allow_forced_disarm,
        )
        self.clock = PlantClock(cfg.speed)
        self.log: FlightLogWriter | None = None
        if cfg.log_path is not None:
            self.log = FlightLogWriter(
                cfg.log_path,
                process="plant_sim",
                link_name=", ".join(cfg.link_urls),
                metadata={
                    "scenario": cfg.scenario.name,
                    "autopilot": cfg.flavour.value,
                    "lockstep": str(cfg.lockstep),
                    "speed": str(cfg.speed),
                    "physics_rate_hz": str(cfg.params.inner_loop.physics_rate_hz),
                    "physics": "3d" if self.three_d else "planar",
                },
                attachments=_attachments(cfg),
                warn=_say_on_stderr,
            )
            register_channels(self.log)
        self.link = MultiLink(
            cfg.link_urls,
            source_system=cfg.system_id,
            source_component=cfg.component_id,
            log=self.log,
            signing=self.signing,
        )
        self.sources = SourceRules(cfg.allowed_sysids)
        self.current_source: Source | None = None  # the sender of the message being handled
        self._refused_warned = 0  # signing refusals already warned about
        self._refused_warned_wall_s = -math.inf
        self.reply_link = 0  # the link the message being handled came from
        self.decoder = VehicleDecoder(
            cfg.flavour,
            system_id=cfg.system_id,
            component_id=cfg.component_id,
            param_is_integer=lambda n: self.store.is_integer(n) if n in self.store else None,
        )
        self.encoder = VehicleEncoder(self.link.mav, cfg.flavour, self.home)
        self.ardu: ArduSitlVehicle | None = None
        if sitl is not None:
            self.ardu = ArduSitlVehicle(
                sitl, cfg.params, self.autopilot, self.encoder, self.home,
                len(cfg.link_urls), self.link.send_to, self.link.route,
            )  # fmt: skip
            self.ardu.sense = self.sensed
        # The state bundle; without the load sensor (as on a stock PX4 or ArduCopter) the
        # load angle's schedule still clocks the bundle, but the load angle is never sent.
        # In lockstep the bundle then carries the IMU (HIGHRES_IMU) before the position,
        # which closes it: a load estimator gets every step's accelerometer reading.
        bundle: tuple[Stream, ...] = BUNDLE3 if self.three_d else BUNDLE
        load_streams = (Stream.LOAD_ANGLE, Stream.LOAD_DIRECTION)
        if cfg.load_sensor:
            self.bundle = bundle
        elif cfg.lockstep:
            rest = tuple(b for b in bundle if b not in load_streams)
            at = rest.index(Stream.LOCAL_NED)
            self.bundle = (*rest[:at], Stream.IMU, *rest[at:])
        else:
            self.bundle = tuple(b for b in bundle if b not in load_streams)
        self.sensors = NoisyTelemetry(cfg.params, cfg.sensor_noise, seed=cfg.sensor_seed)
        self.defaults = default_intervals(cfg.telemetry_hz, cfg.flavour, self.three_d)
        self.intervals = dict(self.defaults)
        self.next_due = {s: 0.0 for s in self.intervals}
        self.phase = Phase.PAUSED
        if cfg.ground_start:  # on the ground, time runs from boot (take-off comes first)
            self.clock.start()
            self.phase = Phase.REALTIME
        self.awaiting_stamp_ms: int | None = None
        self.awaiting_since_wall_s = 0.0
        self._resends_this_step = 0
        self.released = False
        self.ignored: Counter[str] = Counter()
        self.handler_errors = 0
        self.ftp_answers = 0
        self.peers: set[Peer] = set()
        self.lockstep_steps = 0
        self.lockstep_resends = 0  # bundles sent again: no answer within LOCKSTEP_RESEND_S
        self.lockstep_stale_setpoints = 0  # stamped before the awaited bundle: dropped
        self.stop_requested = False
        self.exit_reason = ""

    # -- clocks ------------------------------------------------------------------------------
    def boot_s(self) -> float:
        return self.clock.boot_s(self.physics.t_s)

    def boot_ms(self) -> int:
        # round, not truncate: boot + sim time in float can land a hair under a whole ms
        return round(self.boot_s() * 1000.0)

    def say(self, text: str) -> None:
        print(f"plant_sim: {text}", file=self.out, flush=True)

    def say_limited(self, text: str) -> None:
        """`say` for what can repeat every turn: each kind at most every few seconds."""
        self._say_limited(text)

    def event(self, kind: str, text: str) -> None:
        if self.log is not None:
            record = {
                "t_s": self.physics.t_s,
                "boot_ms": self.boot_ms(),
                "kind": kind,
                "text": text,
            }
            self.log.write(EVENTS_TOPIC, record, time.time_ns())

    # -- main loop ---------------------------------------------------------------------------
    def run(self) -> int:
        mode = mode_label(self.cfg.flavour, self.autopilot.mode)
        where = (
            "landed (physics running; the scenario starts at engagement)"
            if self.cfg.ground_start
            else "in the air, physics paused until armed in offboard"
        )
        self.say(
            f"{self.cfg.flavour.value} vehicle on {', '.join(self.cfg.link_urls)}, scenario "
            f"{self.cfg.scenario.name}, {'3-D' if self.three_d else 'planar'} physics, "
            f"{'lockstep' if self.cfg.lockstep else 'real time'}"
            f"{'' if self.cfg.speed == 1 else f' x{self.cfg.speed:g}'}, mode {mode}, disarmed, "
            f"{where}"
        )
        if self.cfg.ground_start and self.cfg.flavour is Flavour.PX4:
            self.say("Ready for takeoff!")  # PX4 SITL prints this on its console only
        wall0 = time.monotonic()
        try:
            while not self.stop_requested:
                self.turn()
        except KeyboardInterrupt:
            self.exit_reason = self.exit_reason or "interrupted"
        finally:
            self.finish(time.monotonic() - wall0)
        if self.log is not None and self.log.failure is not None:
            return ExitCode.FILE  # the flight ran; its log is incomplete (said at exit)
        return ExitCode.OK

    def request_stop(self, reason: str) -> None:
        self.exit_reason = self.exit_reason or reason
        self.stop_requested = True

    def turn(self) -> None:
        if self.phase is Phase.LOCKSTEP:
            timeout = 0.0005
        elif self.phase is Phase.REALTIME:
            timeout = POLL_MAX_S / max(1.0, self.cfg.speed)  # keep up with sim-time schedules
        else:
            timeout = POLL_MAX_S
        for index, msg in self.link.poll_from(timeout, max_messages=MAX_MESSAGES_PER_TURN):
            self.reply_link = index
            self.current_source = Source(index, *self.link.sender_of(msg))
            try:
                reply = answer_ftp(msg, self.cfg.system_id, self.cfg.component_id)
                if reply is not None:  # no files: NAK at once, so a GCS falls back to params
                    self.link.send_to(index, reply)
                    self.ftp_answers += 1
                    continue
                ev = self.decoder.decode(msg)
                if ev is not None:
                    self.handle(ev)
            except Exception as exc:  # a malformed message must never stop the vehicle
                self.handler_errors += 1
                self.say_limited(f"could not handle {type(msg).__name__}: {exc}")
        self.current_source = None
        self.warn_refused_signing()
        self.autopilot.tick(self.boot_s(), self.physics.truth())
        if self.ardu is not None:
            self.ardu.tick(self.boot_s(), self.physics.truth(), self.physics.load_rest_xz_m)
        self.after_autopilot()
        if self.phase is Phase.REALTIME:
            self.run_realtime()
        elif self.phase is Phase.LOCKSTEP:
            self.run_lockstep()
        self.send_due()
        self.log_truth()
        duration = self.cfg.duration_s
        scenario_t = self.scenario_t_s()
        if duration is not None and scenario_t is not None and scenario_t >= duration - 1e-9:
            self.request_stop(f"duration {duration:g} s reached")

    def scenario_t_s(self) -> float | None:
        """Sim time since the scenario started (the first engagement), None before."""
        t0 = self.physics.scenario_t0_s
        if t0 is None or not self.autopilot.counters.engagements:
            return None
        return self.physics.t_s - t0

    # -- physics -----------------------------------------------------------------------------
    def run_realtime(self) -> None:
        target_steps = round(self.clock.realtime_target_s() * self.physics.rate_hz)
        chunk = max(1, round(REALTIME_CHUNK_S * self.physics.rate_hz))
        while self.physics.steps < target_steps and not self.stop_requested:
            n = min(chunk, target_steps - self.physics.steps)
            self.fly_steps(n)
            duration = self.cfg.duration_s
            scenario_t = self.scenario_t_s()
            if duration is not None and scenario_t is not None and scenario_t >= duration - 1e-9:
                break

    def fly_steps(self, n: int) -> None:
        """`n` physics steps holding what the autopilot commands now."""
        if isinstance(self.physics, Plant3d):
            self.physics.advance_steps(n, self.autopilot.command3(self.physics.truth()))
        else:
            theta, thrust = self.autopilot.command(self.physics.truth())
            self.physics.advance_steps(n, theta, thrust)

    def fly_for(self, duration_s: float) -> None:
        """`duration_s` of physics (the lockstep step) holding what the autopilot commands."""
        if isinstance(self.physics, Plant3d):
            self.physics.advance(duration_s, self.autopilot.command3(self.physics.truth()))
        else:
            theta, thrust = self.autopilot.command(self.physics.truth())
            self.physics.advance(duration_s, theta, thrust)

    def run_lockstep(self) -> None:
        if self.awaiting_stamp_ms is not None and not self.released:
            waited = self.clock.wall_s() - self.awaiting_since_wall_s
            if waited <= self.autopilot.setpoint_timeout_s and waited >= LOCKSTEP_RESEND_S * (
                self._resends_this_step + 1
            ):
                # The bundle or its answer was lost: the same bundle again (same stamp, the
                # physics has not moved), as often as the setpoint timeout allows.
                self._resends_this_step += 1
                self.lockstep_resends += 1
                self.send_bundle()
                return
            if waited > self.autopilot.setpoint_timeout_s:
                self.autopilot.failsafe_now(
                    self.boot_s(), self.physics.truth(), "lockstep: no answer"
                )
                self.say(
                    f"no setpoint answered the bundle of {self.awaiting_stamp_ms} ms within "
                    f"{waited:.2f} s of wall time: failsafe, physics continues in real time"
                )
                self.event("lockstep_timeout", f"bundle {self.awaiting_stamp_ms} ms")
                self.to_realtime()
                self.after_autopilot()
            return
        if self.released:
            self.fly_for(1.0 / self.store.get("SIM_STEP_HZ"))
            self.lockstep_steps += 1
            self.released = False
        self.send_due(bundle=False)
        self.send_bundle()
        self.awaiting_stamp_ms = self.boot_ms()
        self.awaiting_since_wall_s = self.clock.wall_s()
        self._resends_this_step = 0

    def to_realtime(self) -> None:
        self.phase = Phase.REALTIME
        self.awaiting_stamp_ms = None
        self.released = False
        self.clock.anchor(self.physics.t_s)
        bundle_due = self.boot_s() + self.intervals[Stream.LOAD_ANGLE]
        for s in BUNDLE3:
            self.next_due[s] = bundle_due

    def after_autopilot(self) -> None:
        """Act on what the autopilot decided: engagement, disengagement, notices."""
        for notice in self.autopilot.take_notices():
            # PX4 ends the STATUSTEXT copy of an event with a tab (newer ground stations show
            # the event instead), and sends the event itself.
            tab = "\t" if notice.event is not None else ""
            self.link.send(self.encoder.text(notice.severity, notice.text + tab))
            if notice.event is not None:
                self.link.send(self.encoder.event(notice.event, self.boot_ms()))
            self.say_limited(notice.text)  # the console; the wire and the log get every one
            self.event("notice", notice.text)
        if self.autopilot.take_engagement():
            self.on_engaged()
        if self.phase is Phase.LOCKSTEP and not self.autopilot.engaged:
            self.to_realtime()

    def on_engaged(self) -> None:
        if self.sources.engaged_by(self.current_source):
            assert self.sources.controller is not None
            self.say(f"controller: {self.sources.controller.describe()} (the first to engage)")
        first = self.physics.scenario_t0_s is None or not self.clock.started
        if not self.clock.started:
            self.clock.start()
        else:
            self.clock.anchor(self.physics.t_s)
        self.physics.begin_scenario()
        if self.cfg.lockstep:
            # The lockstep handshake: (the ACK, already sent) -> heartbeat with the new mode
            # -> the first bundle. In real time the heartbeat keeps its 1 Hz schedule, as PX4's.
            self.send_stream(Stream.LIVENESS)
            self.next_due[Stream.LIVENESS] = self.boot_s() + self.intervals[Stream.LIVENESS]
        label = mode_label(self.cfg.flavour, self.autopilot.mode)
        self.say(
            f"engaged ({label}, armed) at boot {self.boot_s():.3f} s, sim t = "
            f"{self.physics.t_s:.3f} s{' (scenario start)' if first else ''}"
        )
        self.event("engaged", f"{label} at t = {self.physics.t_s:.3f} s")
        if self.cfg.lockstep:
            self.phase = Phase.LOCKSTEP
            self.released = False
            self.awaiting_stamp_ms = None
            self.run_lockstep()  # sends the first bundle now and waits for its answer
        else:
            self.phase = Phase.REALTIME
            if self.ardu is None:  # ArduCopter sends what was asked for, on its schedule
                self.send_bundle()
            due = self.boot_s() + self.intervals[Stream.LOAD_ANGLE]
            for s in BUNDLE3:
                self.next_due[s] = due

    # -- events ------------------------------------------------------------------------------
    def handle(self, ev: Event) -> None:
        now = self.boot_s()
        truth = self.physics.truth()
        if isinstance(ev, STEERING) and not self.sources.allows(self.current_source):
            self.refuse_stranger(ev)
            return
        if self.ardu is not None and self.ardu.handle(
            ev, self.reply_link, now, truth, self.ack, self.bundle
        ):
            self.after_autopilot()
            return
        if isinstance(ev, AttitudeSetpoint):
            if (
                self.phase is Phase.LOCKSTEP
                and self.awaiting_stamp_ms is not None
                and ev.stamp_ms < self.awaiting_stamp_ms
            ):
                # A duplicate or late copy of an earlier answer: it must not replace the
                # answer to the awaited bundle (nor release a step).
                self.lockstep_stale_setpoints += 1
                return
            ok = self.autopilot.on_setpoint(ev, now)
            if (
                ok
                and self.phase is Phase.LOCKSTEP
                and self.awaiting_stamp_ms is not None
                and ev.stamp_ms >= self.awaiting_stamp_ms
            ):
                self.released = True
        elif isinstance(ev, PositionTarget):  # PX4 OFFBOARD position control
            self.autopilot.on_position_target(ev, now, truth)
        elif isinstance(ev, ArmRequest):
            result = self.autopilot.on_arm(ev, now, truth, not truth.landed)
            self.ack(ev.command, result, ev.peer)
            self.after_autopilot()
        elif isinstance(ev, TakeoffRequest | LandRequest):
            if isinstance(ev, TakeoffRequest):
                result = self.autopilot.on_takeoff(ev, now, truth)
            else:
                result = self.autopilot.on_land(ev, now, truth)
            self.ack(ev.command, result, ev.peer)
            if result is Result.ACCEPTED:
                self.event("mode", mode_label(self.cfg.flavour, self.autopilot.mode))
            self.after_autopilot()
        elif isinstance(ev, ModeRequest):
            result = self.autopilot.on_mode(ev, now, truth)
            self.ack(ev.command, result, ev.peer)
            if result is Result.ACCEPTED:
                label = mode_label(self.cfg.flavour, self.autopilot.mode)
                self.event("mode", label)
            self.after_autopilot()
        elif isinstance(ev, ParamListRequest):
            for name in self.store.names():
                self.send_param(name)
        elif isinstance(ev, ParamReadRequest):
            wanted = ev.name if ev.name is not None else self.store.name_at(ev.index)
            if wanted is not None and wanted in self.store:
                self.send_param(wanted)
            else:
                self.ignored["param_read_unknown"] += 1
        elif isinstance(ev, ParamSetRequest):
            self.autopilot.on_param_set(ev)
            self.after_autopilot()
            if ev.name in self.store:
                self.send_param(ev.name, to_all=True)  # as PX4: every link sees the change
        elif isinstance(ev, StreamIntervalRequest):
            if ev.stream is None or ev.stream not in self.defaults or ev.stream is Stream.VERSION:
                self.ack(ev.command, Result.UNSUPPORTED, ev.peer)
            else:
                interval = self.defaults[ev.stream] if ev.interval_s is None else ev.interval_s
                self.intervals[ev.stream] = interval
                self.next_due[ev.stream] = now
                self.ack(ev.command, Result.ACCEPTED, ev.peer)
        elif isinstance(ev, StreamRequest):
            unsent = ev.stream in (Stream.LOAD_ANGLE, Stream.LOAD_DIRECTION) and (
                ev.stream not in self.bundle
            )
            if ev.stream is None or unsent or ev.stream not in self.defaults:
                self.ack(ev.command, Result.UNSUPPORTED, ev.peer)
            else:
                self.ack(ev.command, Result.ACCEPTED, ev.peer)
                self.send_stream(ev.stream)
        elif isinstance(ev, UnsupportedCommand):
            self.ack(ev.command, Result.DENIED if ev.denied else Result.UNSUPPORTED, ev.peer)
        elif isinstance(ev, EchoRequest):
            reply = self.encoder.echo(
                ev.kind, ev.payload, ev.peer.system, ev.peer.component, int(now * 1e6)
            )
            if reply is not None:
                self.link.send_to(self.reply_link, reply)
        elif isinstance(ev, PeerBeacon):
            if ev.peer not in self.peers and len(self.peers) < 64:
                self.peers.add(ev.peer)
                self.say(f"peer {ev.peer.system}/{ev.peer.component} seen")
        elif isinstance(ev, Ignored):
            known = ev.kind in self.ignored or len(self.ignored) < MAX_IGNORED_KINDS
            self.ignored[ev.kind if known else "other"] += 1

    def refuse_stranger(self, ev: Event) -> None:
        """Not the controller, not allowed: not acted on, not answered (an answer would go
        to the link's peer, the controller, and could be taken for its own), counted and
        announced (STATUSTEXT and stderr, rate-limited)."""
        source = self.current_source
        assert source is not None
        kind = STEERING_NAMES.get(type(ev), type(ev).__name__)
        if self.sources.refuse(source, kind, self.clock.wall_s()):
            controller = self.sources.controller
            assert controller is not None
            text = f"Refused {kind} from system {source.system}/{source.component}"
            self.link.send(self.encoder.text(Severity.WARNING, text[:50]))
            self.say(
                f"refused {kind} from {source.describe()}: not the engaged controller "
                f"({controller.describe()}); --allow-sysid {source.system} would allow it "
                f"({self.sources.refused_total} refused so far)"
            )
            self.event("stranger", f"{kind} from {source.describe()}")

    def warn_refused_signing(self) -> None:
        """Frames refused by the signing check: a warning at most every few seconds."""
        st = self.link.stats
        if st.rx_refused == self._refused_warned:
            return
        wall = self.clock.wall_s()
        if wall - self._refused_warned_wall_s < SIGNING_WARNING_EVERY_S:
            return
        self.say(
            f"warning: {st.rx_refused - self._refused_warned} frames not acted on: not signed "
            f"with the key (so far: {st.rx_unsigned} unsigned, {st.rx_bad_signature} bad "
            f"signature, {st.rx_replayed} replayed)"
        )
        self._refused_warned, self._refused_warned_wall_s = st.rx_refused, wall

    def ack(self, command: int, result: Result, peer: Peer) -> None:
        """To the link the command came from."""
        self.link.send_to(
            self.reply_link, self.encoder.ack(command, result, peer.system, peer.component)
        )

    def send_param(self, name: str, *, to_all: bool = False) -> None:
        """To the link that asked, or (a changed value) to every link."""
        msg = self.encoder.parameter(
            name,
            self.store.get(name),
            self.store.is_integer(name),
            self.store.index_of(name),
            len(self.store),
        )
        if to_all:
            self.link.send(msg)
        else:
            self.link.send_to(self.reply_link, msg)

    # -- telemetry ---------------------------------------------------------------------------
    def sensed(self, stream: Stream, truth: Truth) -> Truth:
        """What the vehicle's sensors make of `truth` for `stream` (both flavours)."""
        if stream is Stream.IMU:  # the accelerometer (noisy with --sensor-noise)
            return self.sensors.with_imu(truth, self.physics.params.physics)
        if self.cfg.sensor_noise != "none":  # what the autopilot's sensors would say
            return self.sensors.telemetry(truth, self.physics.params.physics)
        return truth

    def send_stream(self, stream: Stream, boot_ms: int | None = None) -> None:
        stamp = self.boot_ms() if boot_ms is None else boot_ms
        truth = self.sensed(stream, self.physics.truth())
        msg = self.encoder.stream(stream, truth, self.autopilot.status, stamp)
        self.link.send(msg)

    def send_bundle(self) -> None:
        stamp = self.boot_ms()
        for s in self.bundle:  # LOAD_ANGLE last
            self.send_stream(s, stamp)

    def send_due(self, *, bundle: bool = True) -> None:
        now = self.boot_s()
        if self.ardu is not None:  # per link, what each link asked for
            self.ardu.send_due(
                now, self.boot_ms(), self.physics.truth(), self.physics.load_rest_xz_m, self.bundle
            )
            return
        in_lockstep = self.phase is Phase.LOCKSTEP
        due_bundle = []
        for stream, interval in self.intervals.items():
            if not math.isfinite(interval) or self.next_due[stream] > now:
                continue
            nxt = self.next_due[stream] + interval
            self.next_due[stream] = nxt if nxt > now - interval else now + interval
            if stream in BUNDLE3:
                if bundle and not in_lockstep:
                    due_bundle.append(stream)
            elif in_lockstep and stream in self.bundle:
                pass  # the IMU goes with the lockstep bundle (no load sensor)
            else:
                self.send_stream(stream)
        if due_bundle:
            stamp = self.boot_ms()
            for s in self.bundle:
                if s in due_bundle:
                    self.send_stream(s, stamp)

    def log_truth(self) -> None:
        samples = self.physics.drain_samples()
        if self.log is None or not samples:
            return
        boot0 = self.clock.boot_at_engagement_s or 0.0
        status = self.autopilot.status
        now_ns = time.time_ns()
        load_rest = self.physics.load_rest_xz_m
        cable = self.cfg.params.physics.cable_length_m
        for s in samples:
            if isinstance(s, Truth3dView):
                record = truth_record3(s, boot0, status)
            else:
                record = truth_record(s, boot0, status, cable, load_rest)
            self.log.write(TRUTH_TOPIC, record, now_ns)

    # -- exit --------------------------------------------------------------------------------
    def summary(self, wall_s: float) -> dict[str, Any]:
        c, st = self.autopilot.counters, self.link.stats
        return {
            "reason": self.exit_reason or "stopped",
            "sim_time_s": round(self.physics.t_s, 6),
            "wall_time_s": round(wall_s, 3),
            "physics_steps": self.physics.steps,
            "physics": "3d" if self.three_d else "planar",
            "lockstep_steps": self.lockstep_steps,
            "lockstep_resends": self.lockstep_resends,
            "lockstep_stale_setpoints": self.lockstep_stale_setpoints,
            "mode": mode_label(self.cfg.flavour, self.autopilot.mode),
            "armed": self.autopilot.armed,
            "engagements": c.engagements,
            "failsafes": c.failsafes,
            "setpoints_accepted": c.setpoints_accepted,
            "setpoints_rejected": c.setpoints_rejected,
            "setpoints_ignored": c.setpoints_ignored,
            "rejected_reasons": dict(c.rejected_reasons),
            "rx_packets": st.rx_packets,
            "rx_bad": st.rx_bad,
            "rx_mavlink1": st.rx_mavlink1,
            "tx_packets": st.tx_packets,
            "ignored_messages": dict(self.ignored),
            "ftp_answers": self.ftp_answers,
            "handler_errors": self.handler_errors,
            "signing": self.signing is not None,
            "rx_unsigned": st.rx_unsigned,
            "rx_bad_signature": st.rx_bad_signature,
            "rx_replayed": st.rx_replayed,
            "controller": None if (ctl := self.sources.controller) is None else ctl.describe(),
            "refused_from_strangers": dict(self.sources.refused),
            "strangers": list(self.sources.strangers),
            "forced_disarms_refused": c.forced_disarms_refused,
            **({"ardupilot_sitl": self.ardu.summary()} if self.ardu is not None else {}),
        }

    def finish(self, wall_s: float) -> None:
        summary = self.summary(wall_s)
        self.say("exit: " + json.dumps(summary, separators=(", ", ": ")))
        try:
            if self.log is not None:
                self.log_truth()
                self.event("exit", json.dumps(summary))
                self.log.close()
                if self.log.failure is not None:
                    self.say(f"error: {self.log.failure.at_exit()}")
                else:
                    self.say(f"log: {self.log.path}")
        finally:
            self.link.close()
            if self.signing is not None and self.signing.last_save_error is not None:
                self.say(f"warning: {self.signing.last_save_error}")


def _say_on_stderr(text: str) -> None:
    """A flight-log write failure: said at once on stderr, beside the plant's own lines."""
    print(f"plant_sim: {text}", file=sys.stderr, flush=True)


def _attachments(cfg: SimConfig) -> dict[str, bytes]:
    """What the plant's log carries beside the traffic: the parameters (the cable length a
    viewer needs to draw the load) and the scenario."""
    files = {"params.toml": cfg.params_text, "scenario.toml": cfg.scenario_text}
    return {name: data for name, data in files.items() if data}


def scenario_source_bytes(path: str) -> bytes:
    p = Path(path)
    try:
        return p.read_bytes()
    except OSError:
        return b""


__all__ = ["Phase", "PhysicsKind", "PlantApp", "SimConfig", "Truth", "scenario_source_bytes"]

"""A PX4-like (or ArduCopter-like) autopilot state machine on typed events.

It decides what the physics flies; it knows nothing of sockets, clocks or the wire. Time is
the vehicle's boot clock in seconds, passed in by the caller.

PX4 flavour
- arm / disarm (disarm in flight is denied unless forced; a forced disarm stops the motors,
  and is itself refused unless `allow_forced_disarm`: `--allow-forced-disarm`);
- mode requests; OFFBOARD is accepted only after valid setpoints have streamed faster than
  2 Hz (gaps <= 0.5 s) for >= 1 s, otherwise TEMPORARILY_REJECTED with a message;
- in OFFBOARD, no valid setpoint for COM_OF_LOSS_T -> failsafe to the COM_OBL_RC_ACT mode
  (default Position), announced;
- setpoints: a finite unit quaternion (|q| within 1e-3) and a finite thrust in [0, 1]
  addressed to this vehicle (component 0 = broadcast accepted); otherwise rejected, counted,
  warned about (at most one warning per second) and the previous setpoint kept. Thrust maps
  linearly through zero: T = thrust * hover_thrust_N / MPC_THR_HOVER.

ArduCopter flavour
- the external mode is GUIDED_NOGPS; attitude targets are acted on only in GUIDED modes;
- thrust is thrust (as above with MOT_THST_HOVER) when GUID_OPTIONS bit 3 (8) is set, else a
  climb rate (0.5 = hold, 1 = WPNAV_SPEED_UP, 0 = -WPNAV_SPEED_DN) that a vertical speed
  loop follows; the ignore-thrust flag drops the target;
- no target for GUID_TIMEOUT -> level, zero climb rate, still in GUIDED_NOGPS.
- as ArduCopter SITL (`sitl`, set with an `ArduSitlVehicle`, plant_sim/ardupilot_sitl.py):
  arming is refused while `arming_check` gives a reason (the EKF wait), answered FAILED with
  ArduCopter's words; thrust-is-thrust is a throttle through the true motor map with angle
  boost (`throttle_map`, plant_sim/ardupilot_throttle.py), not through MOT_THST_HOVER;
  NAV_TAKEOFF only from the ground; GUIDED flies ArduCopter's position controller
  (plant_sim/ardupilot_guided.py) to the take-off point or a SET_POSITION_TARGET_LOCAL_NED.

The vehicle is *engaged* (the physics runs) while armed and in OFFBOARD; `take_engagement()`
reports the moment it becomes so.

3-D: a setpoint's quaternion gives roll, pitch and yaw (`command3`: roll, theta, yaw in the
model frame, thrust); a planar setpoint is roll 0, yaw 0. Outside OFFBOARD the hold modes
hold the x-z plane as in the plane (`command`), the East-West position with a roll PD of the
same gains, and the heading the vehicle had when the hold began.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from mavlink_bridge import px4_events
from mavlink_bridge.modes import Flavour, FlightMode
from mavlink_bridge.vehicle_events import (
    ArmRequest,
    AttitudeSetpoint,
    LandRequest,
    ModeRequest,
    ParamSetRequest,
    PositionTarget,
    Result,
    Severity,
    TakeoffRequest,
)
from mavlink_bridge.vehicle_state import Home, LandedState, VehicleStatus
from mavlink_bridge.wire import GUID_OPTIONS_THRUST_IS_THRUST
from slung_load_model import Params
from slung_load_model.frames import quaternion_norm, quaternion_to_attitude3, yaw_ned_to_model

from .ardupilot_guided import guided_command
from .ardupilot_throttle import ThrottleMap
from .hold import HoldPoint, climb_rate_thrust, hold_command, hold_x_theta, hold_y_roll
from .params import ParamError, ParamStore
from .physics import Truth

STREAM_MAX_GAP_S = 0.5  # "faster than 2 Hz"
STREAM_MIN_DURATION_S = 1.0
QUATERNION_NORM_TOLERANCE = 1e-3
WARNING_MIN_INTERVAL_S = 1.0

# The mode each flavour boots in: in the air (physics paused until engagement), or on the
# ground (PX4 SITL boots landed, disarmed, in AUTO.LOITER; ArduCopter in STABILIZE).
INITIAL_MODE = {Flavour.PX4: FlightMode.POSITION, Flavour.ARDUPILOT: FlightMode.ALTITUDE_HOLD}
INITIAL_MODE_ON_GROUND = {Flavour.PX4: FlightMode.LOITER, Flavour.ARDUPILOT: FlightMode.STABILIZED}
TAKEOFF_DONE_M = 0.2  # PX4 AUTO.TAKEOFF hands over to AUTO.LOITER this close to the altitude
TAKEOFF_KP_PER_S = 1.0  # climb rate per metre still to climb (capped at MPC_TKO_SPEED)
# Which failsafe_action_t PX4 reports for each fallback mode (its EVENT argument).
_FAILSAFE_ACTION = {
    FlightMode.POSITION: 2,
    FlightMode.ALTITUDE_HOLD: 3,
    FlightMode.MANUAL: 4,
    FlightMode.LOITER: 5,
    FlightMode.RETURN: 6,
    FlightMode.LAND: 7,
}

# PX4 COM_OBL_RC_ACT: what the vehicle switches to when offboard setpoints stop.
PX4_OFFBOARD_LOSS_ACTIONS = {
    0: FlightMode.POSITION,
    1: FlightMode.ALTITUDE_HOLD,
    2: FlightMode.MANUAL,
    3: FlightMode.RETURN,
    4: FlightMode.LAND,
    5: FlightMode.LOITER,
}


@dataclass(frozen=True)
class Notice:
    """Something the autopilot announces: a STATUSTEXT, and (PX4) the matching event."""

    severity: Severity
    text: str
    event: px4_events.Event | None = None


@dataclass
class Counters:
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    setpoints_ignored: int = 0  # valid but not acted on (ArduCopter outside GUIDED)
    position_targets: int = 0  # ArduCopter GUIDED position targets taken
    arming_refused: int = 0  # ArduCopter: refused by its pre-arm checks (the EKF wait)
    failsafes: int = 0
    engagements: int = 0
    forced_disarms_refused: int = 0  # in flight, without allow_forced_disarm
    rejected_reasons: dict[str, int] = field(default_factory=dict)


class Autopilot:
    """See module docstring. Call `on_*` for events and `tick()` every loop."""

    def __init__(
        self,
        flavour: Flavour,
        params: Params,
        store: ParamStore,
        *,
        system_id: int = 1,
        component_id: int = 1,
        ground_start: bool = False,
        home: Home | None = None,
        allow_forced_disarm: bool = False,
    ) -> None:
        self.flavour = flavour
        self.allow_forced_disarm = allow_forced_disarm  # a forced disarm in flight stops motors
        self.params = params
        self.store = store
        self.system_id = system_id
        self.component_id = component_id
        self.home = home or Home()
        self.mode = (INITIAL_MODE_ON_GROUND if ground_start else INITIAL_MODE)[flavour]
        self.landed = ground_start  # the land detector's verdict (from the physics' contact)
        self._taken_off_since_arming = False
        self._armed_at_s = 0.0
        self._landed_since_s = 0.0
        self._takeoff_z_m: float | None = None
        self._event_sequence = 0
        self._offboard_intended = False  # PX4's user intention, kept through a failsafe
        self.armed = False
        self.failsafe = False
        self.motors_stopped = False
        self.counters = Counters()
        self._notices: list[Notice] = []
        self._last_warning_s = -math.inf
        self._stream_start_s: float | None = None
        self._last_setpoint_s: float | None = None
        self._theta_sp_rad = 0.0
        self._roll_sp_rad = 0.0  # 3-D: the setpoint's roll and (model) yaw
        self._yaw_sp_rad = 0.0
        self._hold_y_m: float | None = None  # 3-D hold: East-West position and heading
        self._hold_yaw_rad: float | None = None
        self._thrust_sp_n = params.physics.hover_thrust_n
        self._climb_rate_sp_m_s: float | None = None  # ArduCopter climb-rate mode
        self._guided_timed_out = False
        self._hold_point: HoldPoint | None = None
        self._px4_position_target = False  # PX4 OFFBOARD flying position targets
        self._was_engaged = False
        self._engagement_pending = False
        # ArduCopter SITL's ways (plant_sim/ardupilot_sitl.py sets these; off: the ideal
        # vehicle of the paper reproduction, MOT_THST_HOVER exact, no EKF wait)
        self.sitl = False
        self.arming_check: Callable[[float], str | None] | None = None
        self.throttle_map: ThrottleMap | None = None
        self._throttle_sp: float | None = None  # thrust-is-thrust: the throttle (0..1)
        self._applied_throttle: float | None = None

    # -- status ------------------------------------------------------------------------------
    @property
    def engaged(self) -> bool:
        return self.armed and self.mode is FlightMode.OFFBOARD and not self.motors_stopped

    @property
    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode is FlightMode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def status(self) -> VehicleStatus:
        return VehicleStatus(
            flavour=self.flavour,
            mode=self.mode,
            armed=self.armed,
            engaged=self.engaged,
            failsafe=self.failsafe,
            motors_stopped=self.motors_stopped,
            landed_state=self.landed_state,
        )

    @property
    def event_sequence(self) -> int:
        """The newest event's sequence number (CURRENT_EVENT_SEQUENCE)."""
        return self._event_sequence

    @property
    def hover_norm(self) -> float:
        name = "MPC_THR_HOVER" if self.flavour is Flavour.PX4 else "MOT_THST_HOVER"
        return self.store.get(name)

    @property
    def setpoint_timeout_s(self) -> float:
        name = "COM_OF_LOSS_T" if self.flavour is Flavour.PX4 else "GUID_TIMEOUT"
        return self.store.get(name)

    def offboard_available(self, now_s: float) -> bool:
        """PX4's entry rule: valid setpoints streaming > 2 Hz for >= 1 s."""
        if self._last_setpoint_s is None or self._stream_start_s is None:
            return False
        return (
            now_s - self._last_setpoint_s <= STREAM_MAX_GAP_S
            and self._last_setpoint_s - self._stream_start_s >= STREAM_MIN_DURATION_S
        )

    def take_notices(self) -> list[Notice]:
        out, self._notices = self._notices, []
        return out

    def take_engagement(self) -> bool:
        """True once each time the vehicle has become engaged since the last call."""
        pending, self._engagement_pending = self._engagement_pending, False
        return pending

    def _say(self, severity: Severity, text: str, event: str = "", *args: int | FlightMode) -> None:
        """Announce `text`; for PX4 also the event `event` (px4_events) with `args`."""
        ev = None
        if event and self.flavour is Flavour.PX4:
            self._event_sequence = (self._event_sequence + 1) & 0xFFFF
            ev = px4_events.make_event(
                event, *args, sequence=self._event_sequence, level=int(severity)
            )
        self._notices.append(Notice(severity, text, ev))

    def announce(self, severity: Severity, text: str) -> None:
        """A STATUSTEXT from outside the state machine (the ArduCopter SITL parts)."""
        self._say(severity, text)

    def _warn_limited(self, now_s: float, text: str) -> None:
        if now_s - self._last_warning_s >= WARNING_MIN_INTERVAL_S:
            self._last_warning_s = now_s
            self._say(Severity.WARNING, text)

    def _update_engagement(self, truth: Truth | None) -> None:
        engaged = self.engaged
        if engaged and not self._was_engaged:
            self.counters.engagements += 1
            self._engagement_pending = True
            self._guided_timed_out = False
        if not engaged and self._was_engaged and truth is not None:
            self._hold_point = HoldPoint(truth.x_m, truth.z_m)
        self._was_engaged = engaged

    # -- requests ----------------------------------------------------------------------------
    def on_arm(self, req: ArmRequest, now_s: float, truth: Truth | None, airborne: bool) -> Result:
        if req.arm:
            if self.motors_stopped:
                self._say(Severity.CRITICAL, "Arming denied: motors stopped in flight")
                return Result.DENIED
            if not self.armed and self.arming_check is not None:
                reason = self.arming_check(now_s)
                if reason is not None:
                    self.counters.arming_refused += 1
                    self._say(Severity.CRITICAL, reason)
                    return Result.FAILED
            if not self.armed:
                self.armed = True
                self._armed_at_s = now_s
                self._taken_off_since_arming = False
                self._say(
                    Severity.INFO,
                    "Arming motors" if self.sitl else "Armed by external command",  # SITL's words
                    "commander_armed_by",
                    px4_events.ARM_REASON_EXTERNAL,
                )
            self._update_engagement(truth)
            return Result.ACCEPTED
        if not self.armed:
            return Result.ACCEPTED
        if airborne and not req.force:
            self._say(
                Severity.CRITICAL,
                "Disarming denied: not landed",
                "commander_disarm_denied_not_landed",
            )
            return Result.DENIED
        if airborne and not self.allow_forced_disarm:
            self.counters.forced_disarms_refused += 1
            self._say(Severity.CRITICAL, "Forced disarm refused in flight")
            return Result.DENIED
        if airborne:
            self.armed = False
            self.motors_stopped = True
            self._say(Severity.CRITICAL, "Forced disarm in flight: motors stopped")
            self._update_engagement(truth)
        else:
            self._disarm(truth, px4_events.ARM_REASON_EXTERNAL)
        return Result.ACCEPTED

    def _disarm(self, truth: Truth | None, reason: int) -> None:
        self.armed = False
        why = px4_events.ARM_REASONS.get(reason, "external command")
        self._say(Severity.INFO, f"Disarmed by {why}", "commander_disarmed_by", reason)
        self._update_engagement(truth)

    def on_takeoff(self, req: TakeoffRequest, now_s: float, truth: Truth) -> Result:
        """Take off: PX4 to an altitude above mean sea level (NaN: MIS_TAKEOFF_ALT above
        home), ArduCopter (armed, GUIDED) to a height above home."""
        if self.flavour is Flavour.ARDUPILOT:
            if not self.armed or self.mode is not FlightMode.GUIDED:
                self._say(Severity.WARNING, "Takeoff needs GUIDED and armed")
                return Result.FAILED
            if self.sitl and not truth.landed:
                return Result.FAILED  # ArduCopter: "can't takeoff again" (already flying)
            height = req.altitude_m if req.altitude_m is not None else 2.5
        elif req.altitude_m is None:
            height = self.store.get("MIS_TAKEOFF_ALT")
        else:
            height = req.altitude_m - self.home.altitude_amsl_m
        self._start_takeoff(height - self.home.below_origin_m, truth)
        return Result.ACCEPTED

    def _start_takeoff(self, z_target_m: float, truth: Truth) -> None:
        if z_target_m < truth.z_m:
            self._say(Severity.INFO, "Already higher than takeoff altitude")
        self._takeoff_z_m = max(z_target_m, truth.z_m)
        self._hold_point = HoldPoint(truth.x_m, self._takeoff_z_m)
        self.mode = FlightMode.GUIDED if self.flavour is Flavour.ARDUPILOT else FlightMode.TAKEOFF
        self.failsafe = False
        self._update_engagement(truth)

    def on_land(self, req: LandRequest, now_s: float, truth: Truth) -> Result:
        self._hold_point = HoldPoint(truth.x_m, truth.z_m)
        self.mode = FlightMode.LAND
        self.failsafe = False
        self._update_engagement(truth)
        return Result.ACCEPTED

    def on_mode(self, req: ModeRequest, now_s: float, truth: Truth | None) -> Result:
        if req.mode is None:
            self._say(Severity.WARNING, f"Unsupported mode {req.requested}")
            return Result.UNSUPPORTED
        if (
            req.mode is FlightMode.OFFBOARD
            and self.flavour is Flavour.PX4
            and not self.offboard_available(now_s)
        ):
            self._say(Severity.CRITICAL, "Switching to Offboard is currently not available")
            return Result.TEMPORARILY_REJECTED
        if req.mode is not self.mode:
            if req.mode is FlightMode.OFFBOARD and self.flavour is Flavour.ARDUPILOT:
                # entering GUIDED_NOGPS: level and hold altitude until the first target
                self._theta_sp_rad = self._roll_sp_rad = 0.0
                self._climb_rate_sp_m_s = 0.0
                self._last_setpoint_s = now_s
                self._guided_timed_out = False
            if truth is not None:
                self._hold_point = HoldPoint(truth.x_m, truth.z_m)
            self._takeoff_z_m = None  # a mode change ends a take-off (ArduCopter: in GUIDED)
            self.mode = req.mode
            self._offboard_intended = req.mode is FlightMode.OFFBOARD
            if req.mode is FlightMode.TAKEOFF and truth is not None:
                z = self.store.get("MIS_TAKEOFF_ALT") - self.home.below_origin_m
                self._start_takeoff(z, truth)
        self.failsafe = False
        self._update_engagement(truth)
        return Result.ACCEPTED

    def on_param_set(self, req: ParamSetRequest) -> None:
        """Set a parameter; a refusal is announced and leaves the value unchanged."""
        try:
            self.store.set(req.name, req.value)
        except ParamError:
            spec = self.store.specs.get(req.name)
            if spec is None:
                text = f"Unknown parameter {req.name}"
            elif spec.read_only:
                text = f"{req.name} is read-only"
            else:
                kind = "integer " if spec.integer else ""
                text = f"{req.name} refused: {kind}[{spec.lo:g}, {spec.hi:g}]"
            self._say(Severity.WARNING, text)

    def on_setpoint(self, sp: AttitudeSetpoint, now_s: float) -> bool:
        """Validate and take a setpoint; False if rejected (counted, warned, previous kept)."""
        problem = self._check(sp)
        if problem is not None:
            kind, detail = problem
            reasons = self.counters.rejected_reasons
            self.counters.setpoints_rejected += 1
            reasons[kind] = reasons.get(kind, 0) + 1
            self._warn_limited(now_s, f"Setpoint rejected: {detail}"[:50])
            return False
        if self.flavour is Flavour.ARDUPILOT:
            return self._take_ardupilot(sp, now_s)
        if sp.q_wxyz is not None:
            self._take_attitude(sp.q_wxyz)
        if sp.thrust is not None:
            self._thrust_sp_n = sp.thrust * self.params.physics.hover_thrust_n / self.hover_norm
        self._px4_position_target = False
        self._note_stream(now_s)
        self.counters.setpoints_accepted += 1
        if self.failsafe and self._offboard_intended and self.armed:
            # PX4 clears the offboard-loss fallback when the signal is back: the user's
            # intention (OFFBOARD) was kept, so the vehicle returns to it by itself.
            self.mode = FlightMode.OFFBOARD
            self.failsafe = False
            self._update_engagement(None)
        return True

    def _take_ardupilot(self, sp: AttitudeSetpoint, now_s: float) -> bool:
        if self.mode not in (FlightMode.OFFBOARD, FlightMode.GUIDED):
            self.counters.setpoints_ignored += 1
            return False
        if sp.thrust is None:  # ArduCopter: ignore-thrust drops the target (hold)
            self.counters.setpoints_ignored += 1
            self._theta_sp_rad = self._roll_sp_rad = 0.0
            self._climb_rate_sp_m_s = 0.0
            return False
        if sp.q_wxyz is not None:
            self._take_attitude(sp.q_wxyz)
        if int(self.store.get("GUID_OPTIONS")) & GUID_OPTIONS_THRUST_IS_THRUST:
            self._thrust_sp_n = sp.thrust * self.params.physics.hover_thrust_n / self.hover_norm
            self._throttle_sp = sp.thrust
            self._climb_rate_sp_m_s = None
        else:
            self._climb_rate_sp_m_s = climb_rate_from_thrust(
                sp.thrust, self.store.get("WPNAV_SPEED_UP"), self.store.get("WPNAV_SPEED_DN")
            )
        if self._guided_timed_out:
            self._say(Severity.INFO, "Guided attitude target received again")
        self._guided_timed_out = False
        self._note_stream(now_s)
        self.counters.setpoints_accepted += 1
        return True

    def on_position_target(self, target: PositionTarget, now_s: float, truth: Truth) -> bool:
        """ArduCopter GUIDED: fly to the target with its own position controller (x North,
        height -down; East by the 3-D physics' hold); an invalid one (frame, NaN, no
        position) holds where the vehicle is, as ArduCopter's `init(true)`. Ignored outside
        GUIDED (False)."""
        if self.flavour is Flavour.PX4 and self.mode is FlightMode.OFFBOARD:
            return self._take_px4_position_target(target, now_s, truth)
        if self.flavour is not Flavour.ARDUPILOT or self.mode is not FlightMode.GUIDED:
            self.counters.setpoints_ignored += 1
            return False
        if target.to_system != self.system_id or target.to_component not in (0, self.component_id):
            self.counters.setpoints_ignored += 1
            return False
        self._takeoff_z_m = None
        if not target.valid or target.p_ned_m is None:
            self._hold_point = HoldPoint(truth.x_m, truth.z_m)
            self._hold_y_m = truth.y_m
            self.counters.setpoints_ignored += 1
            return False
        north, east, down = target.p_ned_m
        self._hold_point = HoldPoint(north, -down)
        self._hold_y_m = -east  # the 3-D physics holds it (model y: West)
        self.counters.position_targets += 1
        return True

    def _take_px4_position_target(self, target: PositionTarget, now_s: float, truth: Truth) -> bool:
        """PX4 OFFBOARD position control: a valid target is flown by the position hold and
        keeps the offboard stream alive, as an attitude setpoint does; an invalid one is
        rejected (the stream is not fed by it)."""
        if target.to_system != self.system_id or target.to_component not in (0, self.component_id):
            self.counters.setpoints_ignored += 1
            return False
        if not target.valid or target.p_ned_m is None:
            self.counters.setpoints_rejected += 1
            return False
        north, east, down = target.p_ned_m
        self._hold_point = HoldPoint(north, -down)
        self._hold_y_m = -east
        self._px4_position_target = True
        self._note_stream(now_s)
        self.counters.position_targets += 1
        return True

    @property
    def applied_throttle(self) -> float | None:
        """ArduCopter SITL: the throttle (0..1, before angle boost) the motors get now."""
        return self._applied_throttle

    def _take_attitude(self, q_wxyz: tuple[float, ...]) -> None:
        """Roll, model pitch and model yaw of a setpoint's quaternion (NED -> FRD)."""
        roll, theta, yaw_ned = quaternion_to_attitude3(q_wxyz)
        self._theta_sp_rad, self._roll_sp_rad = theta, roll
        self._yaw_sp_rad = yaw_ned_to_model(yaw_ned)

    def _check(self, sp: AttitudeSetpoint) -> tuple[str, str] | None:
        """(kind, detail) of what is wrong with a setpoint, or None if it is valid."""
        if sp.to_system != self.system_id or sp.to_component not in (0, self.component_id):
            return "target", f"target {sp.to_system}/{sp.to_component}"
        if sp.q_wxyz is not None:
            if len(sp.q_wxyz) != 4 or not all(math.isfinite(c) for c in sp.q_wxyz):
                return "quaternion", "quaternion not finite"
            norm = quaternion_norm(sp.q_wxyz)
            if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
                return "quaternion", f"|q| = {norm:.4f} not unit"
        if sp.thrust is not None and not (math.isfinite(sp.thrust) and 0.0 <= sp.thrust <= 1.0):
            return "thrust", f"thrust {sp.thrust:.3g} not in [0, 1]"
        return None

    def _note_stream(self, now_s: float) -> None:
        if self._last_setpoint_s is None or now_s - self._last_setpoint_s > STREAM_MAX_GAP_S:
            self._stream_start_s = now_s
        self._last_setpoint_s = now_s

    # -- time --------------------------------------------------------------------------------
    def tick(self, now_s: float, truth: Truth | None) -> None:
        """Time-driven rules: the land detector, auto-disarm and take-off completion; the
        setpoint-loss failsafe (PX4) and the guided timeout (ArduCopter)."""
        if truth is not None:
            self._detect_landing(now_s, truth)
            self._auto_disarm(now_s, truth)
            if (
                self._takeoff_z_m is not None
                and self.mode in (FlightMode.TAKEOFF, FlightMode.GUIDED)
                and abs(truth.z_m - self._takeoff_z_m) < TAKEOFF_DONE_M
            ):
                self._hold_point = HoldPoint(truth.x_m, self._takeoff_z_m)
                self._takeoff_z_m = None
                if self.mode is FlightMode.TAKEOFF:
                    self.mode = FlightMode.LOITER
        if self.mode is not FlightMode.OFFBOARD:
            return
        last = self._last_setpoint_s
        silent = last is None or now_s - last > self.setpoint_timeout_s
        if not silent:
            return
        if self.flavour is Flavour.PX4:
            self.failsafe_now(now_s, truth, "offboard setpoints lost")
        elif not self._guided_timed_out:
            self._guided_timed_out = True
            self._theta_sp_rad = self._roll_sp_rad = 0.0
            self._climb_rate_sp_m_s = 0.0
            self._say(Severity.WARNING, "Guided attitude target timeout: levelling")

    def failsafe_now(self, now_s: float, truth: Truth | None, reason: str) -> None:
        """Act as on setpoint loss (also used by the lockstep watchdog on wall time)."""
        self.counters.failsafes += 1
        if self.flavour is Flavour.ARDUPILOT:
            self._guided_timed_out = True
            self._theta_sp_rad = self._roll_sp_rad = 0.0
            self._climb_rate_sp_m_s = 0.0
            self._say(Severity.WARNING, f"Guided timeout ({reason}): levelling"[:50])
            return
        action = int(self.store.get("COM_OBL_RC_ACT"))
        target = PX4_OFFBOARD_LOSS_ACTIONS.get(action, FlightMode.POSITION)
        if truth is not None:
            self._hold_point = HoldPoint(truth.x_m, truth.z_m)
        self.mode = target
        self.failsafe = True
        # PX4's own words: the STATUSTEXT says only this; the event names the fallback.
        self._say(
            Severity.CRITICAL,
            "Failsafe activated",
            "commander_failsafe_enter_generic",
            FlightMode.OFFBOARD,
            _FAILSAFE_ACTION.get(target, 2),
        )
        self._update_engagement(truth)

    def _detect_landing(self, now_s: float, truth: Truth) -> None:
        if truth.landed == self.landed:
            return
        self.landed = truth.landed
        if self.landed:
            self._landed_since_s = now_s
            self._say(Severity.INFO, "Landing detected", "commander_landing_detected")
        else:
            self._taken_off_since_arming = True
            self._say(Severity.INFO, "Takeoff detected", "commander_takeoff_detected")

    def _auto_disarm(self, now_s: float, truth: Truth) -> None:
        """PX4: disarm COM_DISARM_PRFLT after arming without a take-off, COM_DISARM_LAND
        after landing (<= 0 disables either). ArduCopter SITL: LAND disarms on touching down;
        on the ground otherwise after DISARM_DELAY (0 disables it), unless taking off."""
        if self.flavour is Flavour.ARDUPILOT:
            if self.sitl and self.armed and self.landed and self._takeoff_z_m is None:
                delay = self.store.get("DISARM_DELAY")
                since = max(self._armed_at_s, self._landed_since_s)
                if self.mode is FlightMode.LAND or (delay > 0 and now_s - since >= delay):
                    self.armed = False
                    self._say(Severity.INFO, "Disarming motors")
                    self._update_engagement(truth)
            return
        if not (self.armed and self.landed):
            return
        if self._taken_off_since_arming:
            limit, since, reason = (
                self.store.get("COM_DISARM_LAND"),
                self._landed_since_s,
                px4_events.ARM_REASON_LANDING,
            )
        else:
            limit, since, reason = (
                self.store.get("COM_DISARM_PRFLT"),
                self._armed_at_s,
                px4_events.ARM_REASON_PREFLIGHT,
            )
        if limit > 0 and now_s - since >= limit:
            self._disarm(truth, reason)

    # -- what the physics flies --------------------------------------------------------------
    def command(self, truth: Truth) -> tuple[float, float]:
        """(theta_cmd_rad, thrust_cmd_n) for the physics now."""
        theta, thrust = self._command(truth)
        if self.throttle_map is not None:
            self._applied_throttle = self.throttle_map.throttle_of(thrust) * math.cos(theta)
        return theta, thrust

    def _command(self, truth: Truth) -> tuple[float, float]:
        if self.motors_stopped or not self.armed:
            return 0.0, 0.0
        if self.mode is FlightMode.TAKEOFF or (
            self.mode is FlightMode.GUIDED and self._takeoff_z_m is not None
        ):
            return self._takeoff_command(truth)
        if self.mode is FlightMode.LAND:
            if truth.landed:
                return 0.0, 0.0
            return self._x_hold_theta(truth), climb_rate_thrust(
                self.params, truth, -self._land_speed_m_s()
            )
        if truth.landed and self.mode is not FlightMode.OFFBOARD:
            return 0.0, 0.0  # armed on the ground in a hold mode: rotors at idle, stays put
        if self.mode is FlightMode.OFFBOARD and self._px4_position_target:
            return hold_command(self.params, truth, self._hold_point or HoldPoint(0.0, truth.z_m))
        if self.mode is FlightMode.OFFBOARD:
            if self._climb_rate_sp_m_s is not None and self.flavour is Flavour.ARDUPILOT:
                return self._theta_sp_rad, climb_rate_thrust(
                    self.params, truth, self._climb_rate_sp_m_s
                )
            if self.throttle_map is not None and self._throttle_sp is not None:
                boost = "ATC_ANGLE_BOOST" not in self.store or self.store.get("ATC_ANGLE_BOOST") > 0
                return self._theta_sp_rad, self.throttle_map.thrust_n(
                    self._throttle_sp, truth.theta_rad, boost
                )
            return self._theta_sp_rad, self._thrust_sp_n
        if self._hold_point is None:
            self._hold_point = HoldPoint(truth.x_m, truth.z_m)
        if self.sitl and self.mode is FlightMode.GUIDED:
            return guided_command(
                self.params,
                truth,
                self._hold_point,
                self.store.get("WPNAV_SPEED"),
                self.store.get("WPNAV_ACCEL"),
            )
        return hold_command(self.params, truth, self._hold_point)

    def command3(self, truth: Truth) -> tuple[float, float, float, float]:
        """(roll_cmd_rad, theta_cmd_rad, yaw_cmd_rad (model frame), thrust_cmd_n) for the 3-D
        physics now: `command`'s pitch and thrust, the setpoint's roll and yaw in OFFBOARD,
        else an East-West hold by roll and the heading held."""
        theta, thrust = self.command(truth)
        offboard_attitude = self.mode is FlightMode.OFFBOARD and not self._px4_position_target
        if offboard_attitude and self.armed and not self.motors_stopped:
            self._hold_y_m = self._hold_yaw_rad = None
            return self._roll_sp_rad, theta, self._yaw_sp_rad, thrust
        if self._hold_yaw_rad is None:
            self._hold_yaw_rad = truth.yaw_rad
        if self._hold_y_m is None:
            self._hold_y_m = truth.y_m
        yaw = self._hold_yaw_rad
        if self.motors_stopped or not self.armed or truth.landed:
            return 0.0, theta, yaw, thrust
        # The holds tilt toward North (theta) and West (-roll); at a heading yaw the body
        # tilts the same world direction: the tilt vector turned into the heading frame.
        tilt_north, tilt_west = theta, -hold_y_roll(truth, self._hold_y_m)
        c, s = math.cos(yaw), math.sin(yaw)
        theta_body = c * tilt_north + s * tilt_west
        roll_body = -(-s * tilt_north + c * tilt_west)
        return roll_body, theta_body, yaw, thrust

    def _x_hold_theta(self, truth: Truth) -> float:
        point = self._hold_point or HoldPoint(truth.x_m, truth.z_m)
        self._hold_point = point
        return hold_x_theta(truth, point)

    def _land_speed_m_s(self) -> float:
        return self.store.get("MPC_LAND_SPEED") if self.flavour is Flavour.PX4 else 0.5

    def _takeoff_command(self, truth: Truth) -> tuple[float, float]:
        """Climb toward the take-off altitude at most at MPC_TKO_SPEED, holding x."""
        assert self._takeoff_z_m is not None
        cap = self.store.get("MPC_TKO_SPEED") if self.flavour is Flavour.PX4 else 1.5
        rate = min(cap, max(-cap, TAKEOFF_KP_PER_S * (self._takeoff_z_m - truth.z_m)))
        return self._x_hold_theta(truth), climb_rate_thrust(self.params, truth, rate)


def climb_rate_from_thrust(thrust: float, speed_up_cm_s: float, speed_dn_cm_s: float) -> float:
    """ArduCopter's reading of SET_ATTITUDE_TARGET thrust as a climb rate [m/s, up +]."""
    if thrust >= 0.5:
        return (thrust - 0.5) * 2.0 * speed_up_cm_s / 100.0
    return -(0.5 - thrust) * 2.0 * speed_dn_cm_s / 100.0

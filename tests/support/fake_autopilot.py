"""A minimal scripted autopilot on loopback UDP, to test the vehicle client's protocol logic.

Not a simulator: the state it reports is constant (the load hanging at `phi_rad`), except the
height during its own take-off and landing. It records what it receives (setpoints with their
wall receive time, commands), and comes in two styles:

- default, the plant simulator's wire rules: PX4 OFFBOARD only after >= 1 s of setpoints
  above 2 Hz; ArduPilot GUIDED_NOGPS = 20; heartbeat at 5 Hz and, on engagement, ACK, then
  HEARTBEAT, then the first bundle; in lockstep one bundle per step, waiting for a setpoint
  stamped >= the bundle.
- `px4_strict`, PX4 v1.16 as the first real flight met it: heartbeat at 1 Hz only (never an
  extra one after a mode change); the load vector only if `load_vector`; in OFFBOARD, no
  setpoint for COM_OF_LOSS_T -> POSCTL, with the STATUSTEXT "Failsafe activated\\t" and the
  EVENT commander_failsafe_enter_generic; arming announced ("Armed by external command").

Options for both: `on_ground` (landed at local down `ground_down_m`, home `home_amsl_m` AMSL;
NAV_TAKEOFF to an AMSL altitude climbs in AUTO.TAKEOFF, then AUTO.LOITER; NAV_LAND or
AUTO.LAND descends, lands and disarms 2 s later), `ack_delay_s` (link latency on every ACK),
`stale_heartbeats` (after the switch to OFFBOARD this many heartbeats still show the old
mode), `drop_setpoints_after_s` (engaged this long, the link loses every setpoint) and
`arm_refusal` (arming denied, with PX4's event "Arming denied: Resolve system health
failures first").

For the safety paths: `north_m` / `air_down_m` (the local position it reports while airborne,
so engagement happens away from the EKF origin), `load_angle` (phi as a function of the fake's
autopilot time, instead of the constant `phi_rad`), `take_over_after_s` (engaged this long,
the mode switches by itself to `take_over_mode`, POSCTL / ArduCopter LOITER by default, as a
pilot on the RC would; `take_over_disarms` disarms instead, a kill switch),
`telemetry_gap_s` (start after engagement, length: no state bundle in that wall-clock window,
heartbeats and ACKs go on; length `math.inf` = telemetry lost for good), `refuse_modes` (a
DO_SET_MODE to one of these custom modes is DENIED) and `unanswered_modes` (... gets no ACK at
all). Every COMMAND_LONG is logged with its confirmation number (`command_log`).
"""

from __future__ import annotations

import itertools
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mavlink_bridge import px4_events
from mavlink_bridge.dialect import mavlink, mavutil
from mavlink_bridge.modes import Flavour, FlightMode, wire_mode


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _px4(mode: FlightMode) -> int:
    return wire_mode(Flavour.PX4, mode).custom_mode


OFFBOARD, POSCTL, LOITER = (
    _px4(FlightMode.OFFBOARD),
    _px4(FlightMode.POSITION),
    _px4(FlightMode.LOITER),
)
TAKEOFF, LAND = _px4(FlightMode.TAKEOFF), _px4(FlightMode.LAND)
GUIDED_NOGPS = wire_mode(Flavour.ARDUPILOT, FlightMode.OFFBOARD).custom_mode
AP_LOITER = wire_mode(Flavour.ARDUPILOT, FlightMode.LOITER).custom_mode
AP_ALT_HOLD = wire_mode(Flavour.ARDUPILOT, FlightMode.ALTITUDE_HOLD).custom_mode
ON_GROUND, IN_AIR = mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR
TAKING_OFF, LANDING = mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_LANDING
DEFAULT_TAKEOFF_HEIGHT_M = 2.5  # PX4 MIS_TAKEOFF_ALT
AUTO_DISARM_S = 2.0  # PX4 COM_DISARM_LAND


# PX4 keeps offboard control while setpoints arrive above 2 Hz (a pause of 0.5 s or more loses
# it): the bound the setpoint-stream tests check (a stricter one would time the machine).
PX4_MAX_SETPOINT_GAP_S = 0.5


@dataclass
class Setpoint:
    stamp_ms: int
    q: tuple[float, ...]
    thrust: float
    engaged: bool
    received_s: float = 0.0  # wall clock (time.monotonic) when the fake received it


@dataclass(frozen=True)
class CommandRecord:
    received_s: float
    command: int
    params: tuple[float, ...]  # param1 .. param7
    confirmation: int = 0  # 0 on the first try, 1, 2 ... on retries


@dataclass
class FakeAutopilot:
    port: int
    ardupilot: bool = False
    lockstep: bool = False
    armed: bool = False
    accept_mode: bool = True
    phi_rad: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    setpoints: list[Setpoint] = field(default_factory=list)
    commands: list[tuple[int, float, float, float]] = field(default_factory=list)
    command_log: list[CommandRecord] = field(default_factory=list)
    custom_mode: int = 0
    step_ms: int = 20
    t_ms: int = 1000
    px4_strict: bool = False
    load_vector: bool = True
    on_ground: bool = False
    ack_delay_s: float = 0.0
    stale_heartbeats: int = 0
    drop_setpoints_after_s: float | None = None
    arm_refusal: bool = False
    home_amsl_m: float = 488.0
    ground_down_m: float = 0.5  # the take-off point lies 0.5 m below the local origin
    climb_m_s: float = 1.5
    descent_m_s: float = 1.0
    failsafes: int = 0
    texts_sent: list[str] = field(default_factory=list)
    max_height_m: float = 0.0  # above the take-off point
    north_m: float = 0.0  # LOCAL_POSITION_NED x (constant)
    air_down_m: float = 0.0  # LOCAL_POSITION_NED z of an airborne start (on_ground: ground_down_m)
    load_angle: Callable[[float], float] | None = None  # phi [rad] of autopilot time [s]
    take_over_after_s: float | None = None
    take_over_mode: int | None = None  # None: POSCTL (PX4), LOITER (ArduCopter)
    take_over_disarms: bool = False
    taken_over_s: float | None = None  # wall clock (time.monotonic) of the take-over
    telemetry_gap_s: tuple[float, float] | None = None  # (after engagement, length), wall
    gap_bundles: int = 0  # bundles not sent because of the gap
    refuse_modes: frozenset[int] = frozenset()
    unanswered_modes: frozenset[int] = frozenset()
    _stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        if not self.params:
            self.params = (
                {"MOT_THST_HOVER": 0.4, "GUID_OPTIONS": 0.0, "GUID_TIMEOUT": 3.0}
                if self.ardupilot
                else {"MPC_THR_HOVER": 0.5, "COM_OF_LOSS_T": 1.0}
            )
            self.params["SIM_LOCKSTEP"] = 1.0 if self.lockstep else 0.0
            self.params["SIM_STEP_HZ"] = 50.0
        self.custom_mode = 5 if self.ardupilot else LOITER
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.port}", source_system=1, source_component=1
        )
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._first_sp_s: float | None = None
        self._last_sp_s = 0.0
        self._engaged_at_ms: int | None = None
        self._engaged_wall_s: float | None = None
        self._answered_ms = -1
        self._acks_due: list[tuple[float, int, int]] = []
        self._stale_mode: int | None = None
        self._stale_left = 0
        self._event_seq = 0
        self._bundle_withheld = False
        self.down_m = self.ground_down_m if self.on_ground else self.air_down_m
        self.vd_m_s = 0.0
        self.landed_state = ON_GROUND if self.on_ground else IN_AIR
        self._target_down_m = self.down_m
        self._disarm_at_s: float | None = None
        self._last_move_s = time.monotonic()

    # -- control -------------------------------------------------------------------------------
    def start(self) -> FakeAutopilot:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.conn.close()

    @property
    def engaged(self) -> bool:
        return self.armed and self.custom_mode == (GUIDED_NOGPS if self.ardupilot else OFFBOARD)

    @property
    def engaged_at_ms(self) -> int | None:
        return self._engaged_at_ms

    @property
    def engaged_wall_s(self) -> float | None:
        """When the fake accepted the switch to offboard control (time.monotonic)."""
        return self._engaged_wall_s

    @property
    def heartbeat_period_s(self) -> float:
        return 1.0 if self.px4_strict else 0.2

    def commands_named(self, command: int) -> list[CommandRecord]:
        return [c for c in self.command_log if c.command == command]

    def mode_commands(self) -> list[tuple[int, int]]:
        """The DO_SET_MODE commands received, in order: (custom mode asked for, confirmation)."""
        return [
            (self._custom_mode_of(int(c.params[1]), int(c.params[2])), c.confirmation)
            for c in self.commands_named(mavlink.MAV_CMD_DO_SET_MODE)
        ]

    def _custom_mode_of(self, main: int, sub: int) -> int:
        return main if self.ardupilot else (main << 16) | (sub << 24)

    def in_telemetry_gap(self, now: float) -> bool:
        if self.telemetry_gap_s is None or self._engaged_wall_s is None:
            return False
        start, length = self.telemetry_gap_s
        return 0.0 <= now - self._engaged_wall_s - start < length

    def max_setpoint_gap_s(self, start_s: float, end_s: float) -> float:
        """The longest time in [start_s, end_s] (wall) without a setpoint received."""
        times = [start_s, *(s.received_s for s in self.setpoints if start_s < s.received_s < end_s)]
        times.append(end_s)
        return max(b - a for a, b in itertools.pairwise(times))

    # -- the loop ------------------------------------------------------------------------------
    def _run(self) -> None:
        next_hb = 0.0
        next_bundle = 0.0
        deadline = time.monotonic() + 60.0  # bounded even if a test forgets to stop it
        while not self._stop.is_set() and time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_hb:
                self._heartbeat()
                self._status()
                next_hb = now + self.heartbeat_period_s
            self._send_due_acks(now)
            self._move(now)
            self._check_offboard_loss(now)
            self._check_take_over(now)
            if self.lockstep and self.engaged:
                if self._answered_ms >= self.t_ms:
                    self.t_ms += round(1000 / self.params["SIM_STEP_HZ"])
                    self._bundle()
                elif self._bundle_withheld and not self.in_telemetry_gap(now):
                    self._bundle()  # the plant's step waits out the gap, then is sent
            elif now >= next_bundle:
                self._bundle()
                next_bundle = now + self.step_ms / 1e3
                if self.engaged or not self.lockstep:
                    self.t_ms += self.step_ms
            msg = self.conn.recv_match(blocking=True, timeout=0.002)
            while msg is not None:
                self._handle(msg)
                msg = self.conn.recv_match(blocking=False)

    # -- sending -------------------------------------------------------------------------------
    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        ap = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if self.ardupilot else mavlink.MAV_AUTOPILOT_PX4
        mode = self.custom_mode
        if self._stale_left > 0 and self._stale_mode is not None:
            mode = self._stale_mode
            self._stale_left -= 1
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, ap, base, mode, mavlink.MAV_STATE_ACTIVE
        )

    def _status(self) -> None:
        """Landed state, home and global position (at the heartbeat's rate)."""
        self.conn.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, self.landed_state)
        lat, lon = 473977420, 85455940
        alt_mm = round(self.home_amsl_m * 1000)
        self.conn.mav.home_position_send(
            lat, lon, alt_mm, 0.0, 0.0, self.ground_down_m, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0
        )
        relative_mm = round((self.ground_down_m - self.down_m) * 1000)
        self.conn.mav.global_position_int_send(
            self.t_ms, lat, lon, alt_mm + relative_mm, relative_mm, 0, 0,
            round(self.vd_m_s * 100), 0,
        )  # fmt: skip

    def _bundle(self) -> None:
        t = self.t_ms
        self._bundle_withheld = self.in_telemetry_gap(time.monotonic())
        if self._bundle_withheld:
            self.gap_bundles += 1
            return
        phi = self.phi_rad if self.load_angle is None else self.load_angle(t / 1e3)
        self.conn.mav.attitude_send(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.conn.mav.local_position_ned_send(
            t, self.north_m, 0.0, self.down_m, 0.0, 0.0, self.vd_m_s
        )
        if self.load_vector:
            self.conn.mav.debug_vect_send(b"LOAD", t * 1000, phi, 0.0, 9.81)

    def _ack(self, command: int, result: int) -> None:
        self._acks_due.append((time.monotonic() + self.ack_delay_s, command, result))
        self._send_due_acks(time.monotonic())

    def _send_due_acks(self, now: float) -> None:
        due = [a for a in self._acks_due if a[0] <= now]
        self._acks_due = [a for a in self._acks_due if a[0] > now]
        for _, command, result in due:
            self.conn.mav.command_ack_send(command, result)

    def _text(self, severity: int, text: str) -> None:
        self.texts_sent.append(text)
        self.conn.mav.statustext_send(severity, text.encode()[:50])

    def _event(self, name: str, *values: int, level: int = px4_events.LOG_INFO) -> None:
        self._event_seq += 1
        ev = px4_events.make_event(name, *values, sequence=self._event_seq, level=level)
        self.texts_sent.append(ev.text())
        msg = mavlink.MAVLink_event_message(
            0, 0, ev.id, self.t_ms, ev.sequence, ev.log_levels, list(ev.arguments)
        )
        self.conn.mav.send(msg)

    # -- time rules ----------------------------------------------------------------------------
    def _check_offboard_loss(self, now: float) -> None:
        """PX4: offboard_control_signal_lost once the newest setpoint is COM_OF_LOSS_T old."""
        if not (self.px4_strict and self.custom_mode == OFFBOARD):
            return
        if now - self._last_sp_s <= self.params["COM_OF_LOSS_T"]:
            return
        self.custom_mode = POSCTL  # COM_OBL_RC_ACT = 0: Position mode, no hold delay
        self.failsafes += 1
        self._text(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated\t")
        self._event(
            "commander_failsafe_enter_generic",
            OFFBOARD,
            px4_events.FAILSAFE_ACTION_POSITION,
            level=px4_events.LOG_CRITICAL,
        )

    def _check_take_over(self, now: float) -> None:
        """A pilot takes over (or disarms) `take_over_after_s` after the engagement."""
        after, engaged_s = self.take_over_after_s, self._engaged_wall_s
        if after is None or engaged_s is None or self.taken_over_s is not None:
            return
        if now - engaged_s < after:
            return
        self.taken_over_s = now
        if self.take_over_disarms:
            self.armed = False
        else:
            default = AP_LOITER if self.ardupilot else POSCTL
            self.custom_mode = default if self.take_over_mode is None else self.take_over_mode
        self._heartbeat()  # the autopilot publishes its new status at once

    def _move(self, now: float) -> None:
        """The vehicle's own take-off and landing (vertical only)."""
        dt, self._last_move_s = now - self._last_move_s, now
        self.vd_m_s = 0.0
        if self.custom_mode == TAKEOFF and self.armed:
            self.vd_m_s = -self.climb_m_s
            self.down_m = max(self._target_down_m, self.down_m - self.climb_m_s * dt)
            if self.down_m <= self._target_down_m:
                self.vd_m_s = 0.0
                self.custom_mode, self.landed_state = LOITER, IN_AIR
        elif self.custom_mode == LAND and self.armed and self.landed_state != ON_GROUND:
            self.vd_m_s = self.descent_m_s
            self.down_m = min(self.ground_down_m, self.down_m + self.descent_m_s * dt)
            if self.down_m >= self.ground_down_m:
                self.vd_m_s = 0.0
                self.landed_state = ON_GROUND
                self._disarm_at_s = now + AUTO_DISARM_S
        if self._disarm_at_s is not None and now >= self._disarm_at_s:
            self._disarm_at_s = None
            self.armed = False
            self._event("commander_disarmed_by", px4_events.ARM_REASON_LANDING)
        self.max_height_m = max(self.max_height_m, self.ground_down_m - self.down_m)

    # -- receiving -----------------------------------------------------------------------------
    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            self._setpoint(msg)
        elif kind == "PARAM_REQUEST_READ":
            if msg.param_id in self.params:
                self._param(msg.param_id)
        elif kind == "PARAM_SET":
            if msg.param_id in self.params:
                self.params[msg.param_id] = float(msg.param_value)
                self._param(msg.param_id)
        elif kind == "COMMAND_LONG":
            self._command(msg)

    def _setpoint(self, m: Any) -> None:
        now = time.monotonic()
        drop, engaged_s = self.drop_setpoints_after_s, self._engaged_wall_s
        if drop is not None and engaged_s is not None and now - engaged_s > drop:
            return  # lost on the link
        if self._first_sp_s is None or now - self._last_sp_s > 0.5:
            self._first_sp_s = now
        self._last_sp_s = now
        sp = Setpoint(m.time_boot_ms, tuple(m.q), m.thrust, self.engaged, now)
        self.setpoints.append(sp)
        if self.engaged:
            self._answered_ms = max(self._answered_ms, sp.stamp_ms)

    def _command(self, m: Any) -> None:
        cmd = int(m.command)
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self.commands.append((cmd, p[0], p[1], p[2]))
        self.command_log.append(CommandRecord(time.monotonic(), cmd, p, int(m.confirmation)))
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._arm(cmd, p[0] == 1.0)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            self._set_mode(cmd, int(p[1]), int(p[2]))
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            self._take_off(cmd, p[6])
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            ok = self.armed and self.landed_state != ON_GROUND
            if ok:
                self._enter(LAND)
            self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED)

    def _arm(self, cmd: int, arm: bool) -> None:
        if arm and self.arm_refusal:
            self._ack(cmd, mavlink.MAV_RESULT_DENIED)  # the reason follows the ACK, as in PX4
            self._event("commander_arm_denied_resolve_failures", level=px4_events.LOG_CRITICAL)
            return
        if arm and not self.armed and self.px4_strict:
            self._text(mavlink.MAV_SEVERITY_INFO, "Armed by external command")
            self._event("commander_armed_by", px4_events.ARM_REASON_EXTERNAL)
        self.armed = arm
        self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
        self._on_maybe_engaged()

    def _take_off(self, cmd: int, altitude_amsl_m: float) -> None:
        if not (self.armed and self.landed_state == ON_GROUND):
            self._ack(cmd, mavlink.MAV_RESULT_DENIED)
            return
        height = altitude_amsl_m - self.home_amsl_m
        if not math.isfinite(height):
            height = DEFAULT_TAKEOFF_HEIGHT_M
        self._target_down_m = self.ground_down_m - height
        self.landed_state = TAKING_OFF
        self._enter(TAKEOFF)
        self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)

    def _enter(self, mode: int) -> None:
        self.custom_mode = mode
        if mode == LAND:
            self.landed_state = LANDING

    def _set_mode(self, cmd: int, main: int, sub: int) -> None:
        mode = self._custom_mode_of(main, sub)
        if mode in self.unanswered_modes:
            return  # lost, or the autopilot is busy: no ACK at all
        if mode in self.refuse_modes:
            self._ack(cmd, mavlink.MAV_RESULT_DENIED)
            return
        wants_offboard = mode == (GUIDED_NOGPS if self.ardupilot else OFFBOARD)
        streamed = (
            self._first_sp_s is not None
            and time.monotonic() - self._first_sp_s >= 1.0
            and time.monotonic() - self._last_sp_s < 0.5
        )
        if wants_offboard and (not self.accept_mode or (not self.ardupilot and not streamed)):
            self._ack(cmd, mavlink.MAV_RESULT_DENIED)
            return
        if wants_offboard and self.stale_heartbeats:
            self._stale_mode, self._stale_left = self.custom_mode, self.stale_heartbeats
        self._enter(mode)
        self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
        self._on_maybe_engaged()

    def _on_maybe_engaged(self) -> None:
        if self.engaged and self._engaged_at_ms is None:
            self._engaged_at_ms = self.t_ms
            self._engaged_wall_s = time.monotonic()
            if not self.px4_strict:  # the plant: heartbeat, then the first bundle, at once
                self._heartbeat()
                self._bundle()

    def _param(self, name: str) -> None:
        integer = name in ("GUID_OPTIONS", "SIM_LOCKSTEP")
        kind = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
        self.conn.mav.param_value_send(name.encode(), self.params[name], kind, len(self.params), 0)

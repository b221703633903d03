"""The offboard computer's view of one autopilot: heartbeats, commands, parameters, modes.

`VehicleClient` wraps a `MavLink` and the `TelemetryDecoder`: it sends its own 1 Hz
heartbeat (component 191, an onboard controller), tracks the vehicle's heartbeat, landed
state and home altitude, sends COMMAND_LONG with ACK wait and retries, reads and sets
parameters, keeps the setpoint stream alive, and runs the engagement sequence of each
autopilot flavour:

- PX4: stream hold setpoints for >= 1 s (PX4 refuses OFFBOARD otherwise), arm if needed,
  switch to OFFBOARD with DO_SET_MODE. Engaged when that ACK says ACCEPTED.
- ArduPilot (ArduCopter): refuse unless GUID_OPTIONS has bit 3 (thrust is thrust, not a
  climb rate), arm if needed, switch to GUIDED_NOGPS. Engaged on the ACK.

**Keep-alive.** PX4 drops out of OFFBOARD as soon as its newest setpoint is older than
COM_OF_LOSS_T (1 s; checked at 10 Hz, no hysteresis), and ArduCopter levels after
GUID_TIMEOUT. While the keep-alive is on, every `pump()` sends the hold setpoint (level, hold
thrust, the newest received stamp) whenever 1/keepalive_hz has passed since the last setpoint
sent by anyone, so every wait (ACKs and their retries, heartbeats, parameters, take-off,
landing, hand-back) keeps the autopilot fed. It is checked *before* receiving, so no
keep-alive setpoint follows the receipt of an ACK within the same `pump()`: in lockstep the
caller turns it off on the ACK and the plant's first engaged bundle is answered by the
controller only.

**Only the vehicle talks.** The first heartbeat of the target system that `wait_for_vehicle`
sees locks the client onto that sender (its address on UDP, and its system id): from then
on messages from any other address or system are dropped before decoding, counted and
announced (rate-limited), and the link sends to the locked address only. A watched safety
parameter (`SAFETY_PARAMS`) whose value the vehicle announces changed (PARAM_VALUE, as PX4
sends on a change) without this process having asked is reported (`param_changes`, and as
a notice). See docs/security.md.

The heartbeat is not awaited: PX4 sends it at 1 Hz, and a second without setpoints is already
a failsafe. The control loop checks the heartbeats received after the ACK instead
(`engagement`, `heartbeats_after`). Every refusal or timeout raises `EngagementError` with a
message that says what to do and what the autopilot itself said (its warnings and events of
the last few seconds, `explain`).
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from slung_load_model.frames import planar_tilt_to_quaternion, quaternion_to_attitude3

from . import codec
from .ardupilot_wire import (
    AppliedThrottle,
    TerrainRequest,
    encode_position_target,
    terrain_answers,
)
from .codec import (
    CommandAck,
    ExtendedState,
    GlobalPosition,
    Heartbeat,
    HomePosition,
    ParamValue,
    StateEstimate,
    StatusText,
    ThrustScale,
    TimesyncReply,
)
from .errors import BridgeError, LinkError
from .link import MavLink
from .modes import (
    HOLD_MODES,
    Flavour,
    FlightMode,
    describe_custom_mode,
    mode_from_custom_mode,
    wire_mode,
)
from .px4_events import Event
from .vehicle_state import LandedState
from .wire import GUID_OPTIONS_THRUST_IS_THRUST as GUID_OPTIONS_THRUST_BIT

OFFBOARD_COMPONENT_ID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
OFFBOARD_SYSTEM_ID = 1
HEARTBEAT_PERIOD_S = 1.0
KEEPALIVE_HZ = 20.0
STREAM_GAP_S = 0.5  # PX4's "faster than 2 Hz": a longer gap restarts its stream count
REASON_WINDOW_S = 3.0  # the autopilot's messages this recent explain a refusal or a failsafe
REASON_SETTLE_S = 0.3  # texts often arrive just after the refusing ACK: listen this long
WARNING_LEVEL = 4  # syslog / MAV_SEVERITY warning: this or worse is a reason
ANNOUNCE_EVERY_S = 5.0  # strangers and refused (unsigned) frames: one warning per this
# Parameters that change how the vehicle flies or fails safe: a change is reported.
SAFETY_PARAMS = frozenset({
    "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "SIM_STEP_HZ", "SIM_LOCKSTEP",
    "SIM_SPEED", "MOT_THST_HOVER", "GUID_OPTIONS", "GUID_TIMEOUT", "WPNAV_SPEED_UP",
    "WPNAV_SPEED_DN",
})  # fmt: skip
# Arming and the switch to offboard control are tried this often (other commands 3 times;
# the hand-back falls back to the next hold mode after 3):
# on a lossy link a command and its ACK both have to arrive (20 % loss each way: 64 % a try;
# 3 tries fail 4.7 % of the time, 8 tries 0.03 %; 50 % loss one way: 12.5 % and 0.4 %).
ENGAGE_RETRIES = 8
# How often a PX4 "not available" refusal of the switch is answered by streaming on and asking
# again (each costs one pre-stream, 1.2 s).
OFFBOARD_REJECT_RETRIES = 2


class EngagementError(BridgeError):
    """The vehicle refused, or did not answer, a step of taking or handing back control."""


class NoVehicleError(LinkError):
    """No heartbeat from the vehicle: the link is open but nobody answers on it."""


@dataclass(frozen=True)
class VehicleSetup:
    """What the offboard process learnt from the autopilot before engaging."""

    hover_normalised: float
    hover_source: str  # the parameter name, or "--hover-thrust"
    lockstep: bool
    step_hz: float | None
    setpoint_timeout_s: float | None  # COM_OF_LOSS_T / GUID_TIMEOUT, if readable


@dataclass(frozen=True)
class ReceivedBundle:
    """A closed telemetry bundle, when it was received (wall clock), and its receive order."""

    estimate: StateEstimate
    received_s: float
    rx_seq: int  # position in the order of decoded messages (see VehicleClient.rx_seq)


@dataclass(frozen=True)
class VehicleNotice:
    """A text or an event from the autopilot, with the wall time it arrived."""

    wall_s: float
    text: str
    severity: int  # syslog level: 0 emergency .. 4 warning .. 7 debug
    source: str  # "text" (a status text) or "event" (a PX4 event)

    @property
    def is_warning(self) -> bool:
        return self.severity <= WARNING_LEVEL


@dataclass(frozen=True)
class Engagement:
    """The accepted switch to offboard control: when it was received and what it left."""

    ack_seq: int  # receive order of the ACCEPTED ACK: later heartbeats tell if control holds
    wall_s: float
    mode_before: int | None  # the custom mode the heartbeat showed before the switch
    target: str  # OFFBOARD / GUIDED_NOGPS


@dataclass(frozen=True)
class VehicleLock:
    """The one sender this client listens to: its address (None on serial / TCP) and system."""

    address: tuple[str, int] | None
    system: int

    def describe(self) -> str:
        where = "" if self.address is None else f" at {self.address[0]}:{self.address[1]}"
        return f"system {self.system}{where}"


@dataclass(frozen=True)
class ParamChange:
    """A safety parameter the vehicle announced with a new value nobody here asked for."""

    wall_s: float
    name: str
    old_value: float
    new_value: float

    def describe(self) -> str:
        return (
            f"{self.name} changed from {self.old_value:g} to {self.new_value:g} (not by this "
            "process)"
        )


class VehicleClient:
    """One autopilot over one link (see module docstring)."""

    def __init__(
        self,
        link: MavLink,
        *,
        autopilot: Flavour = Flavour.PX4,
        target_system: int = 1,
        target_component: int = 1,
        say: Callable[[str], None] = print,
        wall_clock_s: Callable[[], float] = time.monotonic,
        keepalive_hz: float | None = KEEPALIVE_HZ,
        on_notice: Callable[[VehicleNotice], None] | None = None,
        payload_system: int | None = None,
        answer_terrain: bool = False,
    ) -> None:
        self.link = link
        self.autopilot = autopilot
        self.target_system = target_system
        self.target_component = target_component
        self.say = say
        self._now = wall_clock_s
        self.keepalive_hz = keepalive_hz  # None: never (only to show what happens without)
        self.on_notice = on_notice
        self.decoder = codec.TelemetryDecoder(target_system, target_component)
        self.heartbeat: Heartbeat | None = None
        self.heartbeats_received = 0
        self.last_heartbeat_wall_s = -math.inf
        self._next_own_heartbeat_s = -math.inf
        self.params: dict[str, ParamValue] = {}
        self.acks: dict[int, CommandAck] = {}
        self.rx_seq = 0  # decoded messages so far: orders acks, heartbeats and bundles
        self.ack_seq: dict[int, int] = {}
        self.heartbeat_history: deque[tuple[int, Heartbeat]] = deque(maxlen=64)
        self.bundles: deque[ReceivedBundle] = deque(maxlen=1000)
        # TIMESYNC round trips (wall time of the answer, round trip [s]), newest last
        self.round_trips: deque[tuple[float, float]] = deque(maxlen=64)
        self.notices: deque[VehicleNotice] = deque(maxlen=200)
        self.landed_state: LandedState | None = None
        self.landed_state_seq = 0  # receive order of the newest landed state
        self.home_altitude_amsl_m: float | None = None
        self.newest_stamp_ms = 0
        self.scale: ThrustScale | None = None
        # The offboard mode was asked for: from then on the vehicle may be ours to hand back,
        # even if the ACK never came (a signal, a lost ACK).
        self.offboard_requested = False
        self.engagement: Engagement | None = None
        self._hold_thrust_n: float | None = None
        self.hold_yaw_ned_rad = 0.0  # heading of planar setpoints and the hold (3-D: held yaw)
        self._hold_stamp_ms: int | None = None  # frozen keep-alive stamp (lockstep switch)
        self._keepalive_on = False
        self._last_setpoint_s = -math.inf
        self._stream_start_s = math.inf
        self.lock: VehicleLock | None = None
        self._heartbeat_source: VehicleLock | None = None
        self.strangers: Counter[str] = Counter()  # messages ignored, by sender
        self._stranger_said_s: dict[str, float] = {}
        self._asking: set[str] = set()  # parameters being read or set by this process
        self.param_changes: list[ParamChange] = []
        self._refused_said = 0
        self._refused_said_s = -math.inf
        # A payload that reports its own position (a second system on the link, heard
        # through the vehicle): its messages are not strangers' (see `load_sources`).
        self.payload_system = payload_system
        self.payload_heartbeat: Heartbeat | None = None
        self.payload_messages = 0
        # Every GLOBAL_POSITION_INT (vehicle's and payload's) with its wall receive time.
        self.position_listeners: list[Callable[[GlobalPosition, float], None]] = []
        # Applied to each closed bundle before it is queued (a load source fills the load).
        self.bundle_filter: Callable[[StateEstimate], StateEstimate] | None = None
        self.applied_throttle: deque[tuple[float, AppliedThrottle]] = deque(maxlen=500)
        self.answer_terrain = answer_terrain
        self.terrain_requests = 0
        self.terrain_blocks_sent = 0
        self._terrain_warned = False
        self.rx_times: dict[tuple[int, str], deque[float]] = {}
        self.angle_boost_compensation = False  # ArduPilot boosts thrust by 1/cos(tilt) itself

    # -- receiving ---------------------------------------------------------------------------
    def pump(self, timeout_s: float = 0.0) -> int:
        """Own heartbeat and keep-alive if due; receive and decode. Returns the bundles received."""
        self.send_heartbeat_if_due()
        if self._keepalive_on:
            self._keepalive_if_due()
            timeout_s = min(timeout_s, max(0.0, self._keepalive_due_s() - self._now()))
        n = 0
        for msg in self.link.poll(timeout_s):
            sender = self._sender(msg)
            self._count_rx(sender.system, msg)
            if self.payload_system is not None and sender.system == self.payload_system:
                self._take_payload(msg)
                continue
            if self.lock is not None and sender != self.lock:
                self._ignore_stranger(sender, msg)
                continue
            rec = self.decoder.decode(msg)
            if rec is None:
                continue
            self.rx_seq += 1
            self.newest_stamp_ms = max(self.newest_stamp_ms, self.decoder.newest_stamp_ms)
            if isinstance(rec, StateEstimate):
                if self.bundle_filter is not None:
                    rec = self.bundle_filter(rec)
                self.bundles.append(ReceivedBundle(rec, self._now(), self.rx_seq))
                n += 1
            else:
                heartbeats = self.heartbeats_received
                self._take(rec)
                if self.heartbeats_received > heartbeats and self.lock is None:
                    self._heartbeat_source = sender
        self._say_refused_frames()
        return n

    # -- the payload, rates, terrain -----------------------------------------------------------
    def _take_payload(self, msg: Any) -> None:
        rec = codec.decode_other_system(msg)
        if rec is None:
            return
        self.payload_messages += 1
        if isinstance(rec, Heartbeat):
            self.payload_heartbeat = rec
            return
        now = self._now()
        for listener in self.position_listeners:
            listener(rec, now)

    def _count_rx(self, system: int, msg: Any) -> None:
        key = (system, str(msg.get_type()))
        times = self.rx_times.get(key)
        if times is None:
            times = self.rx_times[key] = deque(maxlen=400)
        times.append(self._now())

    def received_rate_hz(self, message: str, *, system: int | None = None,
                         window_s: float = 2.0) -> float:  # fmt: skip
        """How often `message` arrived over the last `window_s` (from the vehicle, or from
        `system`)."""
        times = self.rx_times.get((self.target_system if system is None else system, message))
        if not times:
            return 0.0
        since = self._now() - window_s
        return sum(1 for t in times if t >= since) / window_s

    def _take_terrain_request(self, req: TerrainRequest) -> None:
        self.terrain_requests += 1
        if not self.answer_terrain:
            if not self._terrain_warned:
                self._terrain_warned = True
                self.say(
                    "warning: the vehicle asks for terrain data (TERRAIN_REQUEST) and nobody "
                    "here answers it; ArduCopter SITL's slung payload stays without gravity "
                    "until a ground station does: pass --answer-terrain (flat terrain at home)"
                )
            return
        home_m = self.home_altitude_amsl_m
        if home_m is None:
            return  # answered once home is known (the vehicle asks again)
        for answer in terrain_answers(req, home_m):
            self.link.send(answer)
            self.terrain_blocks_sent += 1
        if self.terrain_requests == 1:
            self.say(f"answering the vehicle's terrain requests: flat at {home_m:.1f} m AMSL")

    # -- who is talking ----------------------------------------------------------------------
    def _sender(self, msg: Any) -> VehicleLock:
        source_of = getattr(self.link, "source_of", None)
        address = source_of(msg) if source_of is not None else None
        return VehicleLock(address, int(msg.get_srcSystem()))

    def lock_on_vehicle(self) -> VehicleLock | None:
        """Listen (and, on udpin, send) only to the sender of the vehicle's heartbeat."""
        if self.lock is None and self._heartbeat_source is not None:
            self.lock = self._heartbeat_source
            pin = getattr(self.link, "pin_peer", None)
            if pin is not None and self.lock.address is not None:  # UDP: say where it is
                pin(self.lock.address)
                self.say(f"locked onto the vehicle: {self.lock.describe()} (others ignored)")
        return self.lock

    def _ignore_stranger(self, sender: VehicleLock, msg: Any) -> None:
        who = sender.describe()
        if who not in self.strangers and len(self.strangers) >= 64:
            who = "others"
        self.strangers[who] += 1
        now = self._now()
        if now - self._stranger_said_s.get(who, -math.inf) >= ANNOUNCE_EVERY_S:
            self._stranger_said_s[who] = now
            assert self.lock is not None
            self.say(
                f"warning: ignoring {msg.get_type()} from {who}: not the vehicle "
                f"({self.lock.describe()}); {self.strangers[who]} ignored from it so far"
            )

    @property
    def strangers_ignored(self) -> int:
        return sum(self.strangers.values())

    def _say_refused_frames(self) -> None:
        stats = getattr(self.link, "stats", None)
        refused = getattr(stats, "rx_refused", 0)
        if stats is None or refused == self._refused_said:
            return
        if self._now() - self._refused_said_s < ANNOUNCE_EVERY_S:
            return
        self.say(
            f"warning: {refused - self._refused_said} frames not trusted: not signed with the "
            f"key (so far {stats.rx_unsigned} unsigned, {stats.rx_bad_signature} bad "
            f"signature, {stats.rx_replayed} replayed)"
        )
        self._refused_said, self._refused_said_s = refused, self._now()

    def _take_param(self, rec: ParamValue) -> None:
        old = self.params.get(rec.name)
        self.params[rec.name] = rec
        if rec.name not in SAFETY_PARAMS or rec.name in self._asking:
            return
        if old is None or old.value == rec.value:  # a first value (a parameter list) is no change
            return
        change = ParamChange(self._now(), rec.name, old.value, rec.value)
        self.param_changes.append(change)
        self.say(f"warning: the vehicle's {change.describe()}")
        self._notice(f"parameter {change.describe()}", WARNING_LEVEL, "param")

    def _take(self, rec: Any) -> None:
        if isinstance(rec, Heartbeat):
            self._take_heartbeat(rec)
        elif isinstance(rec, ParamValue):
            self._take_param(rec)
        elif isinstance(rec, CommandAck):
            self.acks[rec.command] = rec
            self.ack_seq[rec.command] = self.rx_seq
        elif isinstance(rec, TimesyncReply):
            now = self._now()
            rtt = now - rec.request_ns / 1e9
            if 0.0 <= rtt < 60.0:  # an answer to another process's request is not ours
                self.round_trips.append((now, rtt))
        elif isinstance(rec, StatusText):
            self._notice(rec.text, rec.severity, "text")
            self.say(f"[vehicle {rec.severity_name}] {rec.text}")
        elif isinstance(rec, Event):
            text = rec.text(self.autopilot)
            self._notice(text, rec.external_level, "event")
            self.say(f"[vehicle event] {text}")
        elif isinstance(rec, ExtendedState):
            if rec.landed_state is not None:
                self.landed_state, self.landed_state_seq = rec.landed_state, self.rx_seq
        elif isinstance(rec, HomePosition):
            self.home_altitude_amsl_m = rec.altitude_amsl_m
        elif isinstance(rec, GlobalPosition):
            if self.home_altitude_amsl_m is None:
                self.home_altitude_amsl_m = rec.home_altitude_amsl_m
            now = self._now()
            for listener in self.position_listeners:
                listener(rec, now)
        elif isinstance(rec, TerrainRequest):
            self._take_terrain_request(rec)
        elif isinstance(rec, AppliedThrottle):
            self.applied_throttle.append((self._now(), rec))

    def _take_heartbeat(self, rec: Heartbeat) -> None:
        if (
            rec.system_id == self.target_system
            and rec.component_id == self.target_component
            and not rec.is_gcs_or_companion
        ):
            self.heartbeat = rec
            self.heartbeats_received += 1
            self.heartbeat_history.append((self.rx_seq, rec))
            self.last_heartbeat_wall_s = self._now()

    def _notice(self, text: str, severity: int, source: str) -> None:
        notice = VehicleNotice(self._now(), text, severity, source)
        self.notices.append(notice)
        if self.on_notice is not None:
            self.on_notice(notice)

    def wall_s(self) -> float:
        """This client's wall clock (monotonic seconds)."""
        return self._now()

    def pump_for(self, duration_s: float) -> None:
        """Receive (and keep the stream alive) for `duration_s`."""
        end = self._now() + duration_s
        while (left := end - self._now()) > 0:
            self.pump(min(0.02, left))

    def take_bundles(self) -> list[ReceivedBundle]:
        """The bundles received since the last call, oldest first."""
        out = list(self.bundles)
        self.bundles.clear()
        return out

    def send_timesync(self) -> None:
        """Ask the vehicle for a TIMESYNC answer: its round trip lands in `round_trips`."""
        self.link.send(codec.encode_timesync_request(round(self._now() * 1e9)))

    def send_heartbeat_if_due(self) -> None:
        now = self._now()
        if now >= self._next_own_heartbeat_s:
            self.link.send(codec.encode_heartbeat())
            self._next_own_heartbeat_s = now + HEARTBEAT_PERIOD_S

    # -- what the autopilot said -------------------------------------------------------------
    def recent_reasons(self, window_s: float = REASON_WINDOW_S) -> list[str]:
        """The autopilot's warnings (texts and events) of the last `window_s`, oldest first."""
        since = self._now() - window_s
        texts = [n.text for n in self.notices if n.wall_s >= since and n.is_warning]
        return list(dict.fromkeys(texts))

    def explain(self, what: str, advice: str = "", *, settle_s: float = REASON_SETTLE_S) -> str:
        """`what`, then the autopilot's own recent reasons, then `advice`.

        Listens for `settle_s` first: PX4 sends its reasons around the refusing ACK.
        """
        self.pump_for(settle_s)
        text = what
        reasons = self.recent_reasons()
        if reasons:
            text += ". The autopilot said: " + "; ".join(f'"{r}"' for r in reasons)
        return f"{text}. {advice}" if advice else text

    # -- vehicle state -----------------------------------------------------------------------
    @property
    def vehicle_system(self) -> int:
        """The vehicle's MAVLink system id."""
        return self.target_system

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and self.heartbeat.armed

    @property
    def mode(self) -> str:
        if self.heartbeat is None:
            return "unknown"
        return describe_custom_mode(self.autopilot, self.heartbeat.custom_mode_value)

    def flight_mode(self, hb: Heartbeat | None) -> FlightMode | None:
        """A heartbeat's mode, flavour-neutral (None: no heartbeat, or not in the table)."""
        if hb is None:
            return None
        return mode_from_custom_mode(self.autopilot, hb.custom_mode_value)

    def describe(self, hb: Heartbeat) -> str:
        """A heartbeat's mode by the autopilot's name, with ", disarmed" if it is."""
        name = describe_custom_mode(self.autopilot, hb.custom_mode_value)
        return name if hb.armed else f"{name}, disarmed"

    def shows_engaged(self, hb: Heartbeat) -> bool:
        """Whether a heartbeat shows the vehicle armed and under offboard control."""
        if not hb.armed:
            return False
        return mode_from_custom_mode(self.autopilot, hb.custom_mode_value) is FlightMode.OFFBOARD

    def heartbeats_after(self, seq: int) -> list[tuple[int, Heartbeat]]:
        """The vehicle's heartbeats received after receive order `seq`, oldest first."""
        return [(s, hb) for s, hb in self.heartbeat_history if s > seq]

    def newest_heartbeat_after(self, seq: int) -> Heartbeat | None:
        """The newest heartbeat, if it was received after receive order `seq`.

        Use it to judge the effect of a command by its ACK's receive order: PX4 sends its
        heartbeat at 1 Hz, so the newest one may predate the command.
        """
        after = self.heartbeats_after(seq)
        return after[-1][1] if after else None

    def wait_for_vehicle(self, timeout_s: float = 10.0) -> Heartbeat:
        deadline = self._now() + timeout_s
        while self.heartbeat is None:
            if self._now() > deadline:
                raise NoVehicleError(
                    f"no heartbeat from system {self.target_system} component "
                    f"{self.target_component} on {self.link.url} within {timeout_s:.0f} s. "
                    "Is the autopilot (or `python -m plant_sim`) running and sending to this "
                    "address? PX4 SITL's onboard link sends to udp 14540 (--connect "
                    "udpin:127.0.0.1:14540); for a serial link give the device path and baud"
                )
            self.pump(0.05)
        hb = self.heartbeat
        self.lock_on_vehicle()
        if hb.is_ardupilot != (self.autopilot is Flavour.ARDUPILOT):
            seen = "ArduPilot" if hb.is_ardupilot else "PX4 (or another autopilot)"
            self.say(
                f"warning: the vehicle's heartbeat says {seen} but --autopilot is "
                f"{self.autopilot.value}; mode numbers may be wrong"
            )
        return hb

    def wait_for_landed_state(self, timeout_s: float = 3.0) -> LandedState | None:
        """The landed state the vehicle reports (EXTENDED_SYS_STATE), None if none comes."""
        deadline = self._now() + timeout_s
        while self.landed_state is None and self._now() < deadline:
            self.pump(0.05)
        return self.landed_state

    def wait_for_home(self, timeout_s: float = 3.0) -> float | None:
        """Home's altitude above mean sea level [m]; asks for HOME_POSITION if not known."""
        if self.home_altitude_amsl_m is None:
            self.link.send(
                codec.encode_command_long(
                    codec.CMD_REQUEST_MESSAGE,
                    codec.request_home_params(),
                    target_system=self.target_system,
                    target_component=self.target_component,
                )
            )
        deadline = self._now() + timeout_s
        while self.home_altitude_amsl_m is None and self._now() < deadline:
            self.pump(0.05)
        return self.home_altitude_amsl_m

    # -- commands ----------------------------------------------------------------------------
    def command(
        self,
        command: int,
        params: tuple[float, ...],
        *,
        timeout_s: float = 0.5,
        retries: int = 3,
    ) -> CommandAck:
        """Send COMMAND_LONG until its COMMAND_ACK (not IN_PROGRESS) arrives; return it.

        The wait pumps, so the keep-alive (if on) streams throughout, retries included.
        """
        name = codec.command_name(command)
        for attempt in range(retries):
            self.acks.pop(command, None)
            self.link.send(
                codec.encode_command_long(
                    command,
                    params,
                    confirmation=attempt,
                    target_system=self.target_system,
                    target_component=self.target_component,
                )
            )
            deadline = self._now() + timeout_s
            while self._now() < deadline:
                self.pump(min(0.02, timeout_s))
                ack = self.acks.get(command)
                if ack is not None and not ack.in_progress:
                    return ack
                if ack is not None:  # IN_PROGRESS: keep waiting, longer
                    deadline = max(deadline, self._now() + timeout_s)
        raise EngagementError(
            f"no COMMAND_ACK for {name} after {retries} tries of {timeout_s} s: the link may "
            "be one-way (check that the autopilot sends to this process's address) or the "
            "autopilot is busy"
        )

    def arm(self) -> None:
        """Arm; EngagementError naming the autopilot's reasons if it refuses."""
        self.say("arming ...")
        ack = self.command(codec.CMD_ARM_DISARM, (1.0,), retries=ENGAGE_RETRIES)
        if not ack.accepted:
            raise EngagementError(
                self.explain(
                    f"arming refused: the autopilot answered {ack.result_name}",
                    "Check its pre-arm messages (sensors, safety switch, RC) and retry",
                )
            )

    def take_off(self, altitude_m: float) -> int:
        """The autopilot's own take-off to `altitude_m` (PX4: AMSL; ArduCopter: above home).

        Returns the receive order of the accepting ACK.
        """
        ack = self.command(codec.CMD_NAV_TAKEOFF, codec.takeoff_params(altitude_m))
        if not ack.accepted:
            raise EngagementError(
                self.explain(
                    f"take-off refused: the autopilot answered {ack.result_name} to NAV_TAKEOFF "
                    f"to {altitude_m:.2f} m",
                    "Check its messages; take off with the RC or a ground station and hover, "
                    "then start again",
                )
            )
        return self.ack_seq[codec.CMD_NAV_TAKEOFF]

    def land(self) -> tuple[str, int]:
        """Land where the vehicle is (NAV_LAND, else the LAND mode).

        Returns what worked and the receive order of its accepting ACK.
        """
        ack = self.command(codec.CMD_NAV_LAND, codec.land_params())
        if ack.accepted:
            return "NAV_LAND", self.ack_seq[codec.CMD_NAV_LAND]
        row = wire_mode(self.autopilot, FlightMode.LAND)
        mode_ack = self.command(codec.CMD_DO_SET_MODE, (1.0, *row.command_params))
        if mode_ack.accepted:
            return row.name, self.ack_seq[codec.CMD_DO_SET_MODE]
        raise EngagementError(
            self.explain(
                f"landing refused: NAV_LAND {ack.result_name}, {row.name} {mode_ack.result_name}",
                "Land with the RC or a ground station now",
            )
        )

    # -- parameters --------------------------------------------------------------------------
    def read_param(self, name: str, *, timeout_s: float = 0.4, retries: int = 3) -> float | None:
        """The parameter's value, or None if the autopilot does not answer (no such parameter)."""
        request = codec.encode_param_request_read(
            name, target_system=self.target_system, target_component=self.target_component
        )
        return self._param_exchange(name, request, timeout_s, retries)

    def set_param(
        self, name: str, value: float, *, timeout_s: float = 0.5, retries: int = 3
    ) -> float:
        """Set a parameter and return the value the autopilot reports back."""
        integer = name in self.params and self.params[name].integer
        request = codec.encode_param_set(
            name,
            value,
            integer=integer,
            target_system=self.target_system,
            target_component=self.target_component,
        )
        confirmed = self._param_exchange(name, request, timeout_s, retries)
        if confirmed is not None:
            return confirmed
        raise EngagementError(
            f"the autopilot did not confirm {name} = {value} after {retries} tries; set it "
            "with a ground station and retry"
        )

    def _param_exchange(
        self, name: str, request: Any, timeout_s: float, retries: int
    ) -> float | None:
        """Send `request` until a PARAM_VALUE for `name` arrives; its value, or None."""
        self._asking.add(name)
        try:
            for _ in range(retries):
                self.params.pop(name, None)
                self.link.send(request)
                deadline = self._now() + timeout_s
                while self._now() < deadline:
                    self.pump(0.02)
                    if name in self.params:
                        return self.params[name].value
            return None
        finally:
            self._asking.discard(name)

    # -- setpoints ---------------------------------------------------------------------------
    def send_setpoint(self, theta_rad: float, thrust_n: float, stamp_ms: int) -> bool:
        """Send one attitude + thrust setpoint; True if the thrust had to be clamped.

        Planar: at the hold heading `hold_yaw_ned_rad` (0, North, unless the vehicle pointed
        elsewhere at the switch, or a 3-D flight set it), with theta still tilting the thrust
        toward North (`frames.planar_tilt_to_quaternion`): the planar model's x is North."""
        yaw = self.hold_yaw_ned_rad
        if yaw == 0.0 or theta_rad == 0.0:
            return self.send_setpoint3(0.0, theta_rad, yaw, thrust_n, stamp_ms)
        roll, theta_h, _ = quaternion_to_attitude3(planar_tilt_to_quaternion(theta_rad, yaw))
        return self.send_setpoint3(roll, theta_h, yaw, thrust_n, stamp_ms)

    def send_setpoint3(
        self, roll_rad: float, theta_rad: float, yaw_ned_rad: float, thrust_n: float,
        stamp_ms: int,
    ) -> bool:  # fmt: skip
        """Send one 3-D attitude (roll, model pitch, NED yaw) + thrust setpoint; True if the
        thrust had to be clamped."""
        if self.scale is None:
            raise EngagementError("prepare() must run before setpoints are sent (no thrust scale)")
        if self.angle_boost_compensation:
            # ArduPilot divides the thrust by cos(tilt) itself (angle boost): send the
            # thrust whose boosted value is thrust_n
            thrust_n *= max(math.cos(roll_rad) * math.cos(theta_rad), 0.5)
        msg, clamped = codec.encode_attitude_target3(
            roll_rad,
            theta_rad,
            yaw_ned_rad,
            thrust_n,
            self.scale,
            stamp_ms,
            target_system=self.target_system,
            target_component=self.target_component,
        )
        self.link.send(msg)
        now = self._now()
        if now - self._last_setpoint_s > STREAM_GAP_S:
            self._stream_start_s = now
        self._last_setpoint_s = now
        return clamped

    def send_position_target(
        self, p_ned_m: tuple[float, float, float], v_ned_m_s: tuple[float, float, float],
        stamp_ms: int,
    ) -> None:  # fmt: skip
        """A SET_POSITION_TARGET_LOCAL_NED at the held heading (the autopilot's own position
        controller flies it: ArduCopter GUIDED, PX4 OFFBOARD)."""
        self.link.send(
            encode_position_target(
                p_ned_m,
                v_ned_m_s,
                self.hold_yaw_ned_rad,
                stamp_ms,
                target_system=self.target_system,
                target_component=self.target_component,
            )
        )
        now = self._now()
        if now - self._last_setpoint_s > STREAM_GAP_S:
            self._stream_start_s = now
        self._last_setpoint_s = now

    def send_hold(self) -> None:
        """The hold setpoint: level, the hold thrust, the newest received stamp (during a
        lockstep switch: a stamp older than any bundle after it, see `engage`)."""
        if self._hold_thrust_n is None:
            raise EngagementError("no hold thrust: start_keepalive() must run first")
        stamp = self.newest_stamp_ms if self._hold_stamp_ms is None else self._hold_stamp_ms
        self.send_setpoint(0.0, self._hold_thrust_n, stamp)

    def start_keepalive(self, hold_thrust_n: float) -> None:
        """Keep the setpoint stream alive in every `pump()` (unless keepalive_hz is None)."""
        self._hold_thrust_n = hold_thrust_n
        self._keepalive_on = self.keepalive_hz is not None

    def stop_keepalive(self) -> None:
        self._keepalive_on = False

    @property
    def keepalive_on(self) -> bool:
        return self._keepalive_on

    def streaming_s(self) -> float:
        """How long setpoints have streamed without a gap (0 if they are not streaming)."""
        now = self._now()
        if now - self._last_setpoint_s > STREAM_GAP_S:
            return 0.0
        return now - self._stream_start_s

    def _keepalive_due_s(self) -> float:
        if self.keepalive_hz is None:
            return math.inf
        return self._last_setpoint_s + 1.0 / self.keepalive_hz

    def _keepalive_if_due(self) -> None:
        if self._now() >= self._keepalive_due_s():
            self.send_hold()

    def stream_hold(self, duration_s: float, hz: float = KEEPALIVE_HZ) -> None:
        """Send hold setpoints at `hz` for `duration_s` (also with the keep-alive off)."""
        end = self._now() + duration_s
        while True:
            self.send_hold()
            if self._now() >= end:
                return
            self.pump(min(1.0 / hz, max(0.0, end - self._now())))

    # -- set-up and engagement ---------------------------------------------------------------
    def prepare(
        self,
        *,
        hover_thrust_n: float,
        hover_normalised_override: float | None = None,
        loop_rate_hz: float | None = None,
        set_guid_options: bool = False,
        thrust_is_thrust_needed: bool = True,
    ) -> VehicleSetup:
        """Read the parameters engagement needs; in lockstep set the plant's step rate.

        ArduPilot: GUID_OPTIONS must have bit 3 (thrust is thrust) when attitude setpoints
        will be flown (`thrust_is_thrust_needed`); with `set_guid_options` this process sets
        it, otherwise a vehicle without it is refused."""
        ardupilot = self.autopilot is Flavour.ARDUPILOT
        if ardupilot:
            if thrust_is_thrust_needed:
                self._check_guid_options(set_guid_options)
            self.angle_boost_compensation = True
        hover_param = "MOT_THST_HOVER" if ardupilot else "MPC_THR_HOVER"
        if hover_normalised_override is not None:
            hover, source = hover_normalised_override, "--hover-thrust"
        else:
            # required: asked as persistently as the engagement (a busy or lossy link)
            read = self.read_param(hover_param, retries=ENGAGE_RETRIES)
            if read is None:
                raise EngagementError(
                    f"cannot read {hover_param} (the hover throttle) from the autopilot; pass "
                    "--hover-thrust X (the normalised thrust, 0..1, at which it hovers)"
                )
            hover, source = read, hover_param
        self.scale = ThrustScale(hover_thrust_n=hover_thrust_n, hover_normalised=hover)
        # Optional parameters (a real autopilot has no SIM_LOCKSTEP and says nothing): asked
        # twice, so one lost or late answer on a busy machine does not change the mode flown.
        timeout = self.read_param("GUID_TIMEOUT" if ardupilot else "COM_OF_LOSS_T", retries=2)
        lockstep = self.read_param("SIM_LOCKSTEP", retries=2) == 1.0
        step_hz: float | None = None
        if lockstep:
            step_hz = self.read_param("SIM_STEP_HZ")
            if loop_rate_hz is not None and step_hz != loop_rate_hz:
                step_hz = self.set_param("SIM_STEP_HZ", loop_rate_hz)
                if not math.isclose(step_hz, loop_rate_hz, rel_tol=1e-6):
                    raise EngagementError(
                        f"the simulator kept SIM_STEP_HZ = {step_hz} instead of "
                        f"{loop_rate_hz}; run the offboard with --rate {step_hz:g}"
                    )
        return VehicleSetup(
            hover_normalised=hover,
            hover_source=source,
            lockstep=lockstep,
            step_hz=step_hz,
            setpoint_timeout_s=timeout,
        )

    def use_hover_throttle(self, hover_normalised: float) -> None:
        """Map the hover thrust to this throttle from now on (the in-flight calibration)."""
        if self.scale is None:
            raise EngagementError("prepare() must run before the hover throttle is set")
        self.scale = ThrustScale(self.scale.hover_thrust_n, hover_normalised)

    def _check_guid_options(self, set_bit: bool) -> None:
        options = self.read_param("GUID_OPTIONS")
        if options is None:
            raise EngagementError(
                "cannot read GUID_OPTIONS from the autopilot: refusing to fly, because "
                "without bit 3 (value 8) ArduCopter reads the thrust as a climb rate. "
                "Check the link and that this is ArduCopter 4.x"
            )
        if not int(options) & GUID_OPTIONS_THRUST_BIT:
            fixed = int(options) | GUID_OPTIONS_THRUST_BIT
            if set_bit:
                self._asking.add("GUID_OPTIONS")
                got = self.set_param("GUID_OPTIONS", fixed)
                if not int(got) & GUID_OPTIONS_THRUST_BIT:
                    raise EngagementError(
                        f"the autopilot kept GUID_OPTIONS = {int(got)} (asked {fixed}): "
                        "set it with a ground station and retry"
                    )
                self.say(
                    f"GUID_OPTIONS set from {int(options)} to {int(got)} (--set-guid-options: "
                    "bit 3, thrust is thrust; set it back with a ground station if wanted)"
                )
                return
            raise EngagementError(
                f"ArduPilot GUID_OPTIONS = {int(options)} lacks bit 3 (value 8), so "
                "ArduCopter would read the thrust of each setpoint as a climb rate: "
                f"refusing to fly. Set GUID_OPTIONS to {fixed} (e.g. `param set GUID_OPTIONS "
                f"{fixed}` in MAVProxy), or pass --set-guid-options to let this process set "
                "it, and retry"
            )

    def engage(
        self, *, hold_thrust_n: float, prestream_s: float = 1.2, lockstep: bool = False
    ) -> Engagement:
        """Take control (see module docstring); engaged when the switch's ACK is ACCEPTED.

        Bundles received before that ACK are discarded, so the next bundle in `bundles` is
        the first of offboard control. In `lockstep` the keep-alive is off on return, so
        that only the controller answers the plant's bundles.

        ArduCopter in GUIDED (its position hold after the take-off): no attitude target
        before the switch (GUIDED would take it and leave its position hold); the
        keep-alive starts with the accepted switch to GUIDED_NOGPS.
        """
        px4 = self.autopilot is Flavour.PX4
        in_guided = not px4 and self.flight_mode(self.heartbeat) is FlightMode.GUIDED
        if in_guided:
            self._hold_thrust_n = hold_thrust_n
            self.stop_keepalive()
        else:
            self.start_keepalive(hold_thrust_n)
        if px4 and (missing := prestream_s - self.streaming_s()) > 0:
            self.say(f"streaming hold setpoints for {missing:.1f} s (PX4 needs >= 1 s) ...")
            self.stream_hold(missing)
        if not self.armed:
            self.arm()
            if px4:
                self.stream_hold(0.3)
        offboard = wire_mode(self.autopilot, FlightMode.OFFBOARD)
        mode_before = None if self.heartbeat is None else self.heartbeat.custom_mode_value
        yaw = self.decoder.yaw_ned_rad
        if math.isfinite(yaw) and abs(yaw) > 1e-6:
            self.hold_yaw_ned_rad = yaw
            self.say(f"holding the heading: {math.degrees(yaw):.1f} deg")
        self.say(f"switching to {offboard.name} ...")
        # A fresh setpoint just before the switch: on a fast link the keep-alive is then not
        # due again before the ACK, so nothing of ours but the controller's answers follows
        # the plant's engagement in lockstep. In lockstep the keep-alive's stamp is frozen
        # before the switch (older than any bundle after it), so when the ACK is lost and
        # the switch retried, the keep-alive cannot answer (release) the plant's first steps.
        if lockstep:
            self._hold_stamp_ms = max(0, self.newest_stamp_ms - 1)
        try:
            if not in_guided:
                self.send_hold()
            self.offboard_requested = True
            ack = self.command(
                codec.CMD_DO_SET_MODE, (1.0, *offboard.command_params), retries=ENGAGE_RETRIES
            )
            # PX4 refuses the switch while its setpoint stream is younger than 1 s; a gap of
            # over 0.5 s (a loaded machine, a lossy link) restarts that clock. Stream on and
            # ask again, as a pilot would, a bounded number of times.
            for attempt in range(1, OFFBOARD_REJECT_RETRIES + 1):
                if not (px4 and ack.temporarily_rejected):
                    break
                self.say(
                    f"PX4 refused OFFBOARD for now ({ack.result_name}): streaming setpoints "
                    f"{prestream_s:.1f} s more and asking again ({attempt} of "
                    f"{OFFBOARD_REJECT_RETRIES})"
                )
                self.stream_hold(prestream_s)
                ack = self.command(
                    codec.CMD_DO_SET_MODE, (1.0, *offboard.command_params), retries=ENGAGE_RETRIES
                )
        finally:
            self._hold_stamp_ms = None
        if not ack.accepted:
            raise EngagementError(self._mode_refusal(offboard.name, ack))
        if in_guided and not lockstep:
            self.start_keepalive(hold_thrust_n)
            self.send_hold()
        if lockstep:
            self.stop_keepalive()
        ack_seq = self.ack_seq[codec.CMD_DO_SET_MODE]
        kept = [b for b in self.bundles if b.rx_seq > ack_seq]
        self.bundles.clear()
        self.bundles.extend(kept)
        self.engagement = Engagement(ack_seq, self._now(), mode_before, offboard.name)
        self.say(f"engaged: {offboard.name}, armed (switch acknowledged)")
        return self.engagement

    def _mode_refusal(self, target: str, ack: CommandAck) -> str:
        hint = (
            "PX4 needs setpoints streaming above 2 Hz for 1 s before the switch, and "
            "position/attitude estimates it trusts"
            if self.autopilot is Flavour.PX4
            else "ArduCopter accepts GUIDED_NOGPS only when armed or armable; check its messages"
        )
        return self.explain(
            f"{target} refused: the autopilot rejected DO_SET_MODE (result {ack.result_name})",
            hint,
        )

    def hold_modes(self) -> tuple[FlightMode, ...]:
        """Where the vehicle is handed back, in order: an ArduCopter taken from GUIDED (its
        take-off hover) goes back to GUIDED first (position hold where it is), then to the
        flavour's hold modes."""
        if self.autopilot is Flavour.ARDUPILOT and self._taken_from_guided():
            return (FlightMode.GUIDED, *HOLD_MODES[self.autopilot])
        return HOLD_MODES[self.autopilot]

    def _taken_from_guided(self) -> bool:
        before = self.engagement.mode_before if self.engagement is not None else None
        if before is None and self.heartbeat is not None and not self.offboard_requested:
            before = self.heartbeat.custom_mode_value
        guided = wire_mode(self.autopilot, FlightMode.GUIDED).custom_mode
        return before == guided or self.flight_mode(self.heartbeat) is FlightMode.GUIDED

    def release(self, *, timeout_s: float = 0.5) -> str:
        """Hand the vehicle back to a hold mode; returns the mode name now shown.

        The keep-alive streams until the hold mode is acknowledged, then stops.
        """
        if self._hold_thrust_n is not None:
            self.start_keepalive(self._hold_thrust_n)
        modes = self.hold_modes()
        names = " else ".join(wire_mode(self.autopilot, m).name for m in modes)
        self.say(f"handing the vehicle back ({names}) ...")
        results = []
        for mode in modes:
            row = wire_mode(self.autopilot, mode)
            name, params = row.name, (1.0, *row.command_params)
            try:
                ack = self.command(codec.CMD_DO_SET_MODE, params, timeout_s=timeout_s)
            except EngagementError as exc:
                results.append(f"{name}: {exc}")
                continue
            if ack.accepted:
                self.stop_keepalive()
                self.say(f"handed back: {name}")
                return name
            results.append(f"{name}: {ack.result_name}")
        raise EngagementError(
            self.explain(
                "could not hand the vehicle back to a hold mode (" + "; ".join(results) + ")",
                "Take over with the RC or a ground station now",
            )
        )

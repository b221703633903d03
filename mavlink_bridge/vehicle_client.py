"""The offboard computer's view of one autopilot: heartbeats, commands, parameters, modes.

`VehicleClient` wraps a `MavLink` and the `TelemetryDecoder`: it sends its own 1 Hz
heartbeat (component 191, an onboard controller), tracks the vehicle's heartbeat, sends
COMMAND_LONG with ACK wait and retries, reads and sets parameters, and runs the engagement
sequence of each autopilot flavour:

- PX4: stream hold setpoints for >= 1 s (PX4 refuses OFFBOARD otherwise), arm if needed,
  switch to OFFBOARD with DO_SET_MODE, confirm from the heartbeat.
- ArduPilot (ArduCopter): refuse unless GUID_OPTIONS has bit 3 (thrust is thrust, not a
  climb rate), arm if needed, switch to GUIDED_NOGPS, confirm from the heartbeat.

The mode switch is always the last step, so it is the moment offboard control begins. No
setpoint is sent between that command and its ACK, so in lockstep the plant's first engaged
telemetry can only be answered by the controller. Every refusal or timeout raises
`EngagementError` with a message that says what to do.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from . import codec
from .codec import CommandAck, Heartbeat, ParamValue, StateEstimate, StatusText, ThrustScale
from .errors import BridgeError
from .link import MavLink
from .modes import (
    HOLD_MODES,
    Flavour,
    FlightMode,
    describe_custom_mode,
    mode_from_custom_mode,
    wire_mode,
)
from .wire import GUID_OPTIONS_THRUST_IS_THRUST as GUID_OPTIONS_THRUST_BIT

OFFBOARD_COMPONENT_ID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
OFFBOARD_SYSTEM_ID = 1
HEARTBEAT_PERIOD_S = 1.0


class EngagementError(BridgeError):
    """The vehicle refused, or did not answer, a step of taking or handing back control."""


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
    ) -> None:
        self.link = link
        self.autopilot = autopilot
        self.target_system = target_system
        self.target_component = target_component
        self.say = say
        self._now = wall_clock_s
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
        self.status_texts: list[StatusText] = []
        self.newest_stamp_ms = 0
        self.scale: ThrustScale | None = None

    # -- receiving ---------------------------------------------------------------------------
    def pump(self, timeout_s: float = 0.0) -> int:
        """Send the own heartbeat if due; receive and decode. Returns the bundles received."""
        self.send_heartbeat_if_due()
        n = 0
        for msg in self.link.poll(timeout_s):
            rec = self.decoder.decode(msg)
            if rec is None:
                continue
            self.rx_seq += 1
            if isinstance(rec, StateEstimate):
                self.newest_stamp_ms = max(self.newest_stamp_ms, rec.stamp_ms)
                self.bundles.append(ReceivedBundle(rec, self._now(), self.rx_seq))
                n += 1
            elif isinstance(rec, Heartbeat):
                if (
                    rec.system_id == self.target_system
                    and rec.component_id == self.target_component
                    and not rec.is_gcs_or_companion
                ):
                    self.heartbeat = rec
                    self.heartbeats_received += 1
                    self.heartbeat_history.append((self.rx_seq, rec))
                    self.last_heartbeat_wall_s = self._now()
            elif isinstance(rec, ParamValue):
                self.params[rec.name] = rec
            elif isinstance(rec, CommandAck):
                self.acks[rec.command] = rec
                self.ack_seq[rec.command] = self.rx_seq
            elif isinstance(rec, StatusText):
                self.status_texts.append(rec)
                self.say(f"[vehicle {rec.severity_name}] {rec.text}")
        return n

    def take_bundles(self) -> list[ReceivedBundle]:
        """The bundles received since the last call, oldest first."""
        out = list(self.bundles)
        self.bundles.clear()
        return out

    def send_heartbeat_if_due(self) -> None:
        now = self._now()
        if now >= self._next_own_heartbeat_s:
            self.link.send(codec.encode_heartbeat())
            self._next_own_heartbeat_s = now + HEARTBEAT_PERIOD_S

    # -- vehicle state -----------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and self.heartbeat.armed

    @property
    def mode(self) -> str:
        if self.heartbeat is None:
            return "unknown"
        return describe_custom_mode(self.autopilot, self.heartbeat.custom_mode_value)

    def engaged(self) -> bool:
        """Whether the newest heartbeat shows the vehicle armed and under offboard control."""
        return self.heartbeat is not None and self._is_engaged(self.heartbeat)

    def wait_for_vehicle(self, timeout_s: float = 10.0) -> Heartbeat:
        deadline = self._now() + timeout_s
        while self.heartbeat is None:
            if self._now() > deadline:
                raise EngagementError(
                    f"no heartbeat from system {self.target_system} component "
                    f"{self.target_component} on {self.link.url} within {timeout_s:.0f} s. "
                    "Is the autopilot (or `python -m plant_sim`) running and sending to this "
                    "address? PX4 SITL's onboard link sends to udp 14540 (--connect "
                    "udpin:127.0.0.1:14540); for a serial link give the device path and baud"
                )
            self.pump(0.05)
        hb = self.heartbeat
        if hb.is_ardupilot != (self.autopilot is Flavour.ARDUPILOT):
            seen = "ArduPilot" if hb.is_ardupilot else "PX4 (or another autopilot)"
            self.say(
                f"warning: the vehicle's heartbeat says {seen} but --autopilot is "
                f"{self.autopilot.value}; mode numbers may be wrong"
            )
        return hb

    # -- commands ----------------------------------------------------------------------------
    def command(
        self,
        command: int,
        params: tuple[float, ...],
        *,
        timeout_s: float = 0.5,
        retries: int = 3,
        between_tries: Callable[[], None] | None = None,
    ) -> CommandAck:
        """Send COMMAND_LONG until its COMMAND_ACK (not IN_PROGRESS) arrives; return it."""
        name = codec.command_name(command)
        for attempt in range(retries):
            if attempt and between_tries is not None:
                between_tries()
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
        for _ in range(retries):
            self.params.pop(name, None)
            self.link.send(request)
            deadline = self._now() + timeout_s
            while self._now() < deadline:
                self.pump(0.02)
                if name in self.params:
                    return self.params[name].value
        return None

    # -- setpoints ---------------------------------------------------------------------------
    def send_setpoint(self, theta_rad: float, thrust_n: float, stamp_ms: int) -> bool:
        """Send one attitude + thrust setpoint; True if the thrust had to be clamped."""
        if self.scale is None:
            raise EngagementError("prepare() must run before setpoints are sent (no thrust scale)")
        msg, clamped = codec.encode_attitude_target(
            theta_rad,
            thrust_n,
            self.scale,
            stamp_ms,
            target_system=self.target_system,
            target_component=self.target_component,
        )
        self.link.send(msg)
        return clamped

    # -- set-up and engagement ---------------------------------------------------------------
    def prepare(
        self,
        *,
        hover_thrust_n: float,
        hover_normalised_override: float | None = None,
        loop_rate_hz: float | None = None,
    ) -> VehicleSetup:
        """Read the parameters engagement needs; in lockstep set the plant's step rate."""
        ardupilot = self.autopilot is Flavour.ARDUPILOT
        if ardupilot:
            options = self.read_param("GUID_OPTIONS")
            if options is None:
                raise EngagementError(
                    "cannot read GUID_OPTIONS from the autopilot: refusing to fly, because "
                    "without bit 3 (value 8) ArduCopter reads the thrust as a climb rate. "
                    "Check the link and that this is ArduCopter 4.x"
                )
            if not int(options) & GUID_OPTIONS_THRUST_BIT:
                raise EngagementError(
                    f"ArduPilot GUID_OPTIONS = {int(options)} lacks bit 3 (value 8), so "
                    "ArduCopter would read the thrust of each setpoint as a climb rate: "
                    "refusing to fly. Set GUID_OPTIONS to "
                    f"{int(options) | GUID_OPTIONS_THRUST_BIT} (e.g. `param set GUID_OPTIONS "
                    f"{int(options) | GUID_OPTIONS_THRUST_BIT}` in MAVProxy) and retry"
                )
        hover_param = "MOT_THST_HOVER" if ardupilot else "MPC_THR_HOVER"
        if hover_normalised_override is not None:
            hover, source = hover_normalised_override, "--hover-thrust"
        else:
            read = self.read_param(hover_param)
            if read is None:
                raise EngagementError(
                    f"cannot read {hover_param} (the hover throttle) from the autopilot; pass "
                    "--hover-thrust X (the normalised thrust, 0..1, at which it hovers)"
                )
            hover, source = read, hover_param
        self.scale = ThrustScale(hover_thrust_n=hover_thrust_n, hover_normalised=hover)
        timeout = self.read_param("GUID_TIMEOUT" if ardupilot else "COM_OF_LOSS_T", retries=1)
        lockstep = self.read_param("SIM_LOCKSTEP", retries=1) == 1.0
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

    def engage(
        self,
        *,
        hold_thrust_n: float,
        prestream_s: float = 1.2,
        stream_hz: float = 20.0,
        confirm_timeout_s: float = 3.0,
    ) -> None:
        """Take control (see module docstring). On return the heartbeat confirms the mode.

        Bundles received before the confirming heartbeat are discarded, so the next bundle
        in `bundles` is the first of offboard control.
        """

        def stream_for(duration_s: float) -> None:
            end = self._now() + duration_s
            while True:
                self.send_setpoint(0.0, hold_thrust_n, self.newest_stamp_ms)
                if self._now() >= end:
                    return
                self.pump(min(1.0 / stream_hz, max(0.0, end - self._now())))

        def stream_once() -> None:
            self.send_setpoint(0.0, hold_thrust_n, self.newest_stamp_ms)

        if self.autopilot is Flavour.PX4:
            self.say(f"streaming hold setpoints for {prestream_s:.1f} s (PX4 needs >= 1 s) ...")
            stream_for(prestream_s)
        if not self.armed:
            self.say("arming ...")
            ack = self.command(codec.CMD_ARM_DISARM, (1.0,), between_tries=stream_once)
            if not ack.accepted:
                raise EngagementError(
                    f"arming refused: the autopilot answered {ack.result_name}. Check its "
                    "pre-arm messages above (sensors, safety switch, RC) and retry"
                )
            stream_for(0.3 if self.autopilot is Flavour.PX4 else 0.0)
        offboard = wire_mode(self.autopilot, FlightMode.OFFBOARD)
        target, params = offboard.name, (1.0, *offboard.command_params)
        self.say(f"switching to {target} ...")
        ack = self.command(codec.CMD_DO_SET_MODE, params, between_tries=stream_once)
        if not ack.accepted:
            hint = (
                "PX4 needs setpoints streaming above 2 Hz for 1 s before the switch, and "
                "position/attitude estimates it trusts"
                if self.autopilot is Flavour.PX4
                else "ArduCopter accepts GUIDED_NOGPS only when armed or armable; check its "
                "messages above"
            )
            raise EngagementError(
                f"{target} refused: the autopilot rejected DO_SET_MODE (result "
                f"{ack.result_name}); {hint}"
            )
        ack_seq = self.ack_seq[codec.CMD_DO_SET_MODE]
        deadline = self._now() + confirm_timeout_s
        answered: set[int] = set()
        while (confirm_seq := self._confirming_heartbeat(after=ack_seq)) is None:
            if self._now() > deadline:
                raise EngagementError(
                    f"{target} was acknowledged but the heartbeat still shows {self.mode}"
                    f"{'' if self.armed else ', disarmed'} after {confirm_timeout_s:.0f} s: "
                    "another component may have changed the mode; check the autopilot's messages"
                )
            # Until the heartbeat confirms, keep PX4 fed by answering new telemetry with hold.
            for b in self.bundles:
                if b.rx_seq > ack_seq and b.estimate.stamp_ms not in answered:
                    answered.add(b.estimate.stamp_ms)
                    self.send_setpoint(0.0, hold_thrust_n, b.estimate.stamp_ms)
            self.pump(0.02)
        # Keep only the bundles that arrived after the confirming heartbeat.
        kept = [b for b in self.bundles if b.rx_seq > confirm_seq]
        self.bundles.clear()
        self.bundles.extend(kept)
        self.say(f"engaged: {self.mode}, armed")

    def _is_engaged(self, hb: Heartbeat) -> bool:
        if not hb.armed:
            return False
        return mode_from_custom_mode(self.autopilot, hb.custom_mode_value) is FlightMode.OFFBOARD

    def _confirming_heartbeat(self, *, after: int) -> int | None:
        """Receive order of the first heartbeat after the ACK that shows the vehicle engaged."""
        for seq, hb in self.heartbeat_history:
            if seq > after and self._is_engaged(hb):
                return seq
        return None

    def release(self, *, timeout_s: float = 0.5) -> str:
        """Hand the vehicle back to a hold mode; returns the mode name now shown."""
        results = []
        for mode in HOLD_MODES[self.autopilot]:
            row = wire_mode(self.autopilot, mode)
            name, params = row.name, (1.0, *row.command_params)
            try:
                ack = self.command(codec.CMD_DO_SET_MODE, params, timeout_s=timeout_s)
            except EngagementError as exc:
                results.append(f"{name}: {exc}")
                continue
            if ack.accepted:
                self.say(f"handed back: {name}")
                return name
            results.append(f"{name}: {ack.result_name}")
        raise EngagementError(
            "could not hand the vehicle back to a hold mode ("
            + "; ".join(results)
            + "). Take over with the RC or a ground station now"
        )

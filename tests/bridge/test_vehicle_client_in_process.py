"""`VehicleClient` in process against a scripted autopilot, one documented rule per test.

The client's link is `ScriptedAutopilot`: real pymavlink messages of `mavlink_bridge.dialect`
that the "autopilot" (system 1, component 1) sends at given times of an injected wall clock,
plus answers to what the client sends (COMMAND_ACKs per try, PARAM_VALUEs). `poll()` jumps
to the next scripted message, else waits its timeout, so no test sleeps. Everything the
client sends is recorded with its time and decoded with the real codec. The rules are those
of the module docstring of `mavlink_bridge/vehicle_client.py` and of docs/offboard.md.
"""

from __future__ import annotations

import heapq
import itertools
import math
from typing import Any

import pytest

from mavlink_bridge import codec
from mavlink_bridge.codec import ThrustScale
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.link import MavLink
from mavlink_bridge.modes import Flavour, FlightMode, wire_mode
from mavlink_bridge.vehicle_client import (
    OFFBOARD_REJECT_RETRIES,
    EngagementError,
    NoVehicleError,
    VehicleClient,
    VehicleNotice,
)
from mavlink_bridge.wire import param_bytewise

T0 = 1000.0  # the injected wall clock's start
HOVER_N = 49.05
URL = "udpin:127.0.0.1:14540"
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
NOT_NOW = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
PX4_OFFBOARD = wire_mode(Flavour.PX4, FlightMode.OFFBOARD)
PX4_LOITER = wire_mode(Flavour.PX4, FlightMode.LOITER)
PX4_POSCTL = wire_mode(Flavour.PX4, FlightMode.POSITION)
AP_NOGPS = wire_mode(Flavour.ARDUPILOT, FlightMode.OFFBOARD)

Answer = tuple[float, int] | None  # (delay after the command, MAV_RESULT), None: no answer


class ScriptedAutopilot:
    """The client's link and wall clock: a script of messages and answers (module docstring)."""

    url = URL

    def __init__(self) -> None:
        self.t = T0
        self._seq = itertools.count()
        self._script: list[tuple[float, int, Any]] = []
        self.sent: list[tuple[float, Any]] = []
        self.params: dict[str, tuple[float, int]] = {}
        self.kept: dict[str, float] = {}  # PARAM_SET answered with this value instead
        self.answers: dict[int, list[list[Answer]]] = {}  # command -> per try: its messages
        self.param_delay_s = 0.05
        self.source = (1, 1)  # who answers: the autopilot's system and component

    def __call__(self) -> float:
        return self.t

    # -- what the autopilot sends ----------------------------------------------------------
    def at(
        self, t_s: float, msg: Any, *, system: int | None = None, component: int | None = None
    ) -> None:
        """Send `msg` at wall time T0 + `t_s` from (`system`, `component`) (default: source)."""
        src = (self.source[0] if system is None else system,
               self.source[1] if component is None else component)  # fmt: skip
        msg.pack(mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
        heapq.heappush(self._script, (T0 + t_s, next(self._seq), msg))

    def later(self, delay_s: float, msg: Any) -> None:
        self.at(self.t - T0 + delay_s, msg)

    def answer(self, command: int, *tries: list[Answer]) -> None:
        """The COMMAND_ACKs answering each next COMMAND_LONG of `command`, in order (once they
        are used up: ACCEPTED after 50 ms)."""
        self.answers[command] = list(tries)

    # -- the link --------------------------------------------------------------------------
    def send(self, msg: Any) -> bytes:
        self.sent.append((self.t, msg))
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            tries = self.answers.get(msg.command, [])
            acks = tries.pop(0) if tries else [(0.05, ACCEPTED)]
            for a in acks:
                if a is not None:
                    self.later(a[0], mavlink.MAVLink_command_ack_message(msg.command, a[1]))
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id
            if name in self.params:
                self._param(name)
        elif kind == "PARAM_SET" and msg.param_id in self.params:
            value = msg.param_value
            if msg.param_type == INT32:  # PX4 bytewise
                value = float(codec.param_from_wire(value, True))
            value = self.kept.get(msg.param_id, value)
            self.params[msg.param_id] = (value, self.params[msg.param_id][1])
            self._param(msg.param_id)
        return b""

    def _param(self, name: str) -> None:
        value, kind = self.params[name]
        wire = param_bytewise(value, kind == INT32)
        self.later(
            self.param_delay_s,
            mavlink.MAVLink_param_value_message(name.encode(), wire, kind, len(self.params), 0),
        )

    def poll(self, timeout_s: float = 0.0, max_messages: int = 1000) -> list[Any]:
        if self._script and self._script[0][0] <= self.t + timeout_s:
            self.t = max(self.t, self._script[0][0])
        else:
            # Rounded to the nanosecond (never below the exact sum), so that 50 pumps of 20 ms
            # make 1 s, as they would on a real clock.
            t = self.t + timeout_s
            self.t = max(t, round(t, 9))
        out = []
        while self._script and self._script[0][0] <= self.t:
            out.append(heapq.heappop(self._script)[2])
        return out

    # -- what the client sent --------------------------------------------------------------
    def sent_of(self, kind: str) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.sent if m.get_type() == kind]

    def commands(self) -> list[tuple[int, tuple[float, ...]]]:
        return [
            (m.command, (m.param1, m.param2, m.param3)) for _, m in self.sent_of("COMMAND_LONG")
        ]

    def setpoint_times(self) -> list[float]:
        return [t - T0 for t, _ in self.sent_of("SET_ATTITUDE_TARGET")]


def heartbeat(
    custom_mode: int = PX4_POSCTL.custom_mode,
    *,
    armed: bool = True,
    vehicle_type: int = mavlink.MAV_TYPE_QUADROTOR,
    autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
) -> Any:
    return mavlink.MAVLink_heartbeat_message(
        vehicle_type, autopilot, ARMED if armed else 0, custom_mode, 4, 3
    )


def text(words: str, severity: int = mavlink.MAV_SEVERITY_CRITICAL) -> Any:
    return mavlink.MAVLink_statustext_message(severity, words.encode())


def bundle(ap: ScriptedAutopilot, t_s: float, t_boot_ms: int) -> None:
    """Attitude, position and load vector at T0 + t_s: one closed telemetry bundle."""
    ap.at(t_s, mavlink.MAVLink_attitude_message(t_boot_ms, 0, 0, 0, 0, 0, 0))
    ap.at(t_s, mavlink.MAVLink_local_position_ned_message(t_boot_ms, 0, 0, -2, 0, 0, 0))
    ap.at(t_s, mavlink.MAVLink_debug_vect_message(b"LOAD", t_boot_ms * 1000, 0, 0, 9.81))


def client(
    ap: ScriptedAutopilot, flavour: Flavour = Flavour.PX4, **kw: Any
) -> tuple[VehicleClient, list[str]]:
    log: list[str] = []
    c = VehicleClient(
        ap,  # type: ignore[arg-type]  # the scripted link stands in for a MavLink
        autopilot=flavour,
        say=log.append,
        wall_clock_s=ap,
        **kw,
    )
    c.scale = ThrustScale(hover_thrust_n=HOVER_N, hover_normalised=0.5)
    return c, log


def with_heartbeat(ap: ScriptedAutopilot, c: VehicleClient, hb: Any | None = None) -> None:
    ap.at(0.0, hb if hb is not None else heartbeat())
    c.pump(0.0)
    assert c.heartbeat is not None


# -- own heartbeat and keep-alive ------------------------------------------------------------
def test_own_heartbeat_is_an_onboard_controller_at_1_hz() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    c.pump_for(2.5)
    sent = ap.sent_of("HEARTBEAT")
    assert [t - T0 for t, _ in sent] == pytest.approx([0.0, 1.0, 2.0], abs=0.05)
    assert len(sent) == 3
    assert all(m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER for _, m in sent)
    assert ap.setpoint_times() == []  # no keep-alive before start_keepalive()


def test_keepalive_streams_the_level_hold_at_20_hz_with_the_newest_stamp_until_stopped() -> None:
    """While on, every pump sends the hold whenever 1/keepalive_hz passed since the last."""
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    bundle(ap, 0.0, 4321)
    c.pump(0.0)
    c.start_keepalive(HOVER_N * 0.8)
    assert c.keepalive_on
    c.pump_for(1.0)
    times = ap.setpoint_times()
    assert times == pytest.approx([0.05 * i for i in range(20)], abs=1e-9)
    assert c.scale is not None
    for _, m in ap.sent_of("SET_ATTITUDE_TARGET"):
        theta, thrust, stamp = codec.decode_attitude_target(m, c.scale)
        assert theta == pytest.approx(0.0) and thrust == pytest.approx(HOVER_N * 0.8, rel=1e-6)
        assert stamp == 4321
    assert c.streaming_s() == pytest.approx(1.0)
    c.stop_keepalive()
    assert not c.keepalive_on
    c.pump_for(1.0)
    assert len(ap.setpoint_times()) == 20
    assert c.streaming_s() == 0.0  # a gap of more than 0.5 s ends the stream


def test_keepalive_setpoints_follow_the_last_setpoint_of_anyone() -> None:
    """A setpoint sent by the caller postpones the keep-alive by a full period."""
    ap = ScriptedAutopilot()
    c, _ = client(ap, keepalive_hz=10.0)
    c.start_keepalive(HOVER_N)
    c.pump(0.0)
    ap.t += 0.06
    c.send_setpoint(0.1, HOVER_N, 7)
    c.pump_for(0.3)
    assert ap.setpoint_times() == pytest.approx([0.0, 0.06, 0.16, 0.26], abs=1e-9)


def test_keepalive_hz_none_never_streams() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, keepalive_hz=None)
    c.start_keepalive(HOVER_N)
    assert not c.keepalive_on
    c.pump_for(0.5)
    assert ap.setpoint_times() == []


def test_setpoints_need_the_thrust_scale_and_the_hold_thrust() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with pytest.raises(EngagementError, match="start_keepalive"):
        c.send_hold()
    c.scale = None
    with pytest.raises(EngagementError, match="prepare"):
        c.send_setpoint(0.0, HOVER_N, 0)
    assert ap.setpoint_times() == []


def test_stream_hold_sends_at_hz_for_the_duration() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, keepalive_hz=None)
    c.start_keepalive(HOVER_N)
    c.stream_hold(0.5, hz=10.0)
    assert ap.setpoint_times() == pytest.approx([0.1 * i for i in range(6)], abs=1e-9)


# -- heartbeats ---------------------------------------------------------------------------
def test_only_the_target_systems_autopilot_heartbeat_counts() -> None:
    """Heartbeats of other systems, other components, ground stations and companions are not
    the vehicle's."""
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.at(0.1, heartbeat(), system=2)
    ap.at(0.2, heartbeat(), component=2)
    ap.at(0.3, heartbeat(vehicle_type=mavlink.MAV_TYPE_GCS))
    ap.at(0.4, heartbeat(vehicle_type=mavlink.MAV_TYPE_ONBOARD_CONTROLLER))
    c.pump_for(0.5)
    assert c.heartbeat is None and c.heartbeats_received == 0 and c.mode == "unknown"
    assert not c.armed and c.flight_mode(c.heartbeat) is None
    ap.at(0.6, heartbeat(PX4_LOITER.custom_mode, armed=False))
    c.pump_for(0.2)
    assert c.heartbeats_received == 1 and c.last_heartbeat_wall_s == T0 + 0.6
    assert c.mode == "AUTO.LOITER" and not c.armed
    assert c.flight_mode(c.heartbeat) is FlightMode.LOITER
    assert c.heartbeat is not None and c.describe(c.heartbeat) == "AUTO.LOITER, disarmed"
    assert not c.shows_engaged(c.heartbeat)
    seq = c.rx_seq
    ap.at(0.9, heartbeat(PX4_OFFBOARD.custom_mode))
    c.pump_for(0.2)
    assert c.describe(c.heartbeat) == "OFFBOARD" and c.shows_engaged(c.heartbeat)
    assert [hb.custom_mode_value for _, hb in c.heartbeats_after(seq)] == [PX4_OFFBOARD.custom_mode]
    assert c.newest_heartbeat_after(seq) is c.heartbeat
    assert c.newest_heartbeat_after(c.rx_seq) is None
    ap.at(1.2, heartbeat(PX4_POSCTL.custom_mode))
    c.pump_for(0.4)
    assert not c.shows_engaged(c.heartbeat)  # armed, but not offboard


def test_no_heartbeat_names_the_link_url_after_the_timeout() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with pytest.raises(NoVehicleError) as err:
        c.wait_for_vehicle(2.0)
    assert URL in str(err.value) and "within 2 s" in str(err.value)
    assert "system 1 component 1" in str(err.value)
    assert 2.0 < ap.t - T0 <= 2.1


def test_wait_for_vehicle_warns_when_the_heartbeat_is_of_the_other_flavour() -> None:
    ap = ScriptedAutopilot()
    c, log = client(ap, Flavour.ARDUPILOT)
    ap.at(1.0, heartbeat(autopilot=mavlink.MAV_AUTOPILOT_PX4))
    hb = c.wait_for_vehicle(5.0)
    assert hb is c.heartbeat and ap.t - T0 == pytest.approx(1.0)
    assert any("PX4 (or another autopilot)" in line and "ardupilot" in line for line in log)
    ap2 = ScriptedAutopilot()
    c2, log2 = client(ap2, Flavour.PX4)
    ap2.at(0.0, heartbeat(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA))
    c2.wait_for_vehicle()
    assert any("says ArduPilot" in line for line in log2)
    ap3 = ScriptedAutopilot()
    c3, log3 = client(ap3, Flavour.PX4)
    ap3.at(0.0, heartbeat())
    c3.wait_for_vehicle()
    assert log3 == []


def test_landed_state_and_home_altitude() -> None:
    """Home comes from HOME_POSITION (asked for with REQUEST_MESSAGE), else the global position."""
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    assert c.wait_for_landed_state(0.5) is None
    ap.later(0.1, mavlink.MAVLink_extended_sys_state_message(0, 0))  # undefined: ignored
    ap.later(0.2, mavlink.MAVLink_extended_sys_state_message(0, 1))
    assert c.wait_for_landed_state(1.0) is not None
    assert c.landed_state_seq == c.rx_seq == 2
    ap.later(
        0.1, mavlink.MAVLink_home_position_message(0, 0, 488_000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
    )
    assert c.wait_for_home(1.0) == pytest.approx(488.0)
    assert ap.commands()[-1][0] == codec.CMD_REQUEST_MESSAGE
    n = len(ap.commands())
    assert c.wait_for_home(1.0) == pytest.approx(488.0)
    assert len(ap.commands()) == n  # known: not asked again
    ap2 = ScriptedAutopilot()
    c2, _ = client(ap2)
    assert c2.wait_for_home(0.3) is None and ap2.t - T0 == pytest.approx(0.3, abs=0.021)
    ap2.later(
        0.1, mavlink.MAVLink_global_position_int_message(10, 0, 0, 500_000, 12_000, 0, 0, 0, 0)
    )
    ap2.later(
        0.2, mavlink.MAVLink_global_position_int_message(20, 0, 0, 600_000, 12_000, 0, 0, 0, 0)
    )
    assert c2.wait_for_home(1.0) == pytest.approx(488.0)
    c2.pump_for(0.3)
    assert c2.home_altitude_amsl_m == pytest.approx(488.0)  # the first estimate is kept


# -- commands -----------------------------------------------------------------------------
def test_an_unanswered_command_is_sent_3_times_then_names_the_tries() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.answer(codec.CMD_ARM_DISARM, [None], [None], [None])
    with pytest.raises(EngagementError, match=r"after 3 tries of 0.5 s"):
        c.command(codec.CMD_ARM_DISARM, (1.0,))
    sent = ap.sent_of("COMMAND_LONG")
    assert [round(t - T0, 6) for t, _ in sent] == [0.0, 0.5, 1.0]
    assert [m.confirmation for _, m in sent] == [0, 1, 2]
    assert all(m.target_system == 1 and m.target_component == 1 for _, m in sent)
    assert 1.5 <= ap.t - T0 < 1.53


def test_a_command_answered_on_the_second_try_returns_its_ack() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.answer(codec.CMD_ARM_DISARM, [None], [(0.1, DENIED)])
    ack = c.command(codec.CMD_ARM_DISARM, (1.0,), timeout_s=0.3, retries=2)
    assert ack.result == DENIED and len(ap.commands()) == 2
    assert ap.t - T0 == pytest.approx(0.4)
    assert c.ack_seq[codec.CMD_ARM_DISARM] == c.rx_seq


def test_in_progress_extends_the_wait_without_a_retry() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.answer(codec.CMD_NAV_TAKEOFF, [(0.4, IN_PROGRESS), (0.8, IN_PROGRESS), (1.2, ACCEPTED)])
    ack = c.command(codec.CMD_NAV_TAKEOFF, (0.0,))
    assert ack.accepted and len(ap.commands()) == 1
    assert ap.t - T0 == pytest.approx(1.2)


def test_the_keepalive_streams_through_the_command_wait() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    c.start_keepalive(HOVER_N)
    ap.answer(codec.CMD_ARM_DISARM, [None], [(0.1, ACCEPTED)])
    c.command(codec.CMD_ARM_DISARM, (1.0,))
    times = ap.setpoint_times()
    assert times == pytest.approx([0.05 * i for i in range(12)], abs=1e-9)


def test_arming_refused_names_the_result_and_the_autopilots_recent_warnings() -> None:
    """A refusal lists the warnings of the last 3 s (listening 0.3 s more), not older ones
    nor infos, each once."""
    ap = ScriptedAutopilot()
    c, log = client(ap)
    notices: list[VehicleNotice] = []
    c.on_notice = notices.append
    ap.at(0.0, text("too old"))
    ap.at(3.1, text("just info", mavlink.MAV_SEVERITY_INFO))
    ap.at(3.2, text("Preflight Fail: baro"))
    ap.at(3.3, text("Preflight Fail: baro"))
    ap.at(3.6, text("Arming denied: safety", mavlink.MAV_SEVERITY_WARNING))
    ap.at(3.95, text("too late"))
    c.pump_for(3.3)
    ap.answer(codec.CMD_ARM_DISARM, [(0.05, DENIED)])
    with pytest.raises(EngagementError) as err:
        c.arm()
    msg = str(err.value)
    assert "arming refused: the autopilot answered DENIED" in msg
    assert '"Preflight Fail: baro"; "Arming denied: safety". Check its pre-arm' in msg
    assert "too old" not in msg and "info" not in msg and "too late" not in msg
    assert ap.t - T0 == pytest.approx(3.65, abs=0.021)
    assert ap.commands() == [(codec.CMD_ARM_DISARM, (1.0, 0.0, 0.0))]
    assert "[vehicle CRITICAL] too old" in log and "arming ..." in log
    assert [n.text for n in notices][:2] == ["too old", "just info"]
    assert notices[0].source == "text" and notices[0].wall_s == T0 and notices[0].is_warning
    assert not notices[1].is_warning


def test_explain_without_reasons_or_advice() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    assert c.explain("x refused") == "x refused"
    assert c.explain("x refused", "do y", settle_s=0.0) == "x refused. do y"
    assert ap.t - T0 == pytest.approx(0.3)


def test_take_off_and_land_with_the_land_mode_fallback() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    assert c.take_off(12.5) == c.ack_seq[codec.CMD_NAV_TAKEOFF] == 1
    ap.answer(codec.CMD_NAV_TAKEOFF, [(0.05, DENIED)])
    with pytest.raises(EngagementError, match=r"DENIED to NAV_TAKEOFF to 12.50 m"):
        c.take_off(12.5)
    assert c.land() == ("NAV_LAND", c.ack_seq[codec.CMD_NAV_LAND])
    ap.answer(codec.CMD_NAV_LAND, [(0.05, DENIED)])
    name, seq = c.land()
    land = wire_mode(Flavour.PX4, FlightMode.LAND)
    assert name == "AUTO.LAND" and seq == c.ack_seq[codec.CMD_DO_SET_MODE]
    assert ap.commands()[-1] == (codec.CMD_DO_SET_MODE, (1.0, *land.command_params))
    ap.answer(codec.CMD_NAV_LAND, [(0.05, DENIED)])
    ap.answer(codec.CMD_DO_SET_MODE, [(0.05, DENIED)])
    with pytest.raises(EngagementError, match=r"NAV_LAND DENIED, AUTO\.LAND DENIED"):
        c.land()


# -- parameters ---------------------------------------------------------------------------
def test_read_param_decodes_px4_bytewise_integers_and_floats() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.params = {"SYS_AUTOSTART": (4001.0, INT32), "MPC_THR_HOVER": (0.42, REAL32)}
    assert c.read_param("SYS_AUTOSTART") == 4001.0
    assert c.params["SYS_AUTOSTART"].integer
    assert c.read_param("MPC_THR_HOVER") == pytest.approx(0.42)
    req = ap.sent_of("PARAM_REQUEST_READ")[-1][1]
    assert req.param_id == "MPC_THR_HOVER" and req.param_index == -1
    assert req.target_system == 1 and req.target_component == 1


def test_an_unanswered_parameter_is_none_after_3_tries() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    assert c.read_param("NO_SUCH") is None
    assert [round(t - T0, 6) for t, _ in ap.sent_of("PARAM_REQUEST_READ")] == [0.0, 0.4, 0.8]
    assert ap.t - T0 == pytest.approx(1.2, abs=0.021)


def test_set_param_sends_integers_as_integers_and_returns_the_confirmed_value() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.params = {"SIM_STEP_HZ": (250.0, INT32), "MPC_THR_HOVER": (0.5, REAL32)}
    c.read_param("SIM_STEP_HZ")
    assert c.set_param("SIM_STEP_HZ", 50.0) == 50.0
    assert ap.sent_of("PARAM_SET")[-1][1].param_type == INT32
    assert c.set_param("MPC_THR_HOVER", 0.4) == pytest.approx(0.4)
    last = ap.sent_of("PARAM_SET")[-1][1]
    assert last.param_type == REAL32 and last.target_system == 1 and last.target_component == 1
    ap.kept["MPC_THR_HOVER"] = 0.3
    assert c.set_param("MPC_THR_HOVER", 0.4) == pytest.approx(0.3)
    with pytest.raises(EngagementError, match=r"did not confirm NO_SUCH = 1.0 after 2 tries"):
        c.set_param("NO_SUCH", 1.0, retries=2)
    assert len([m for _, m in ap.sent_of("PARAM_SET") if m.param_id == "NO_SUCH"]) == 2


# -- prepare ------------------------------------------------------------------------------
def test_prepare_px4_reads_the_hover_throttle_and_sets_the_lockstep_step_rate() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    c.scale = None
    ap.params = {
        "MPC_THR_HOVER": (0.4, REAL32),
        "COM_OF_LOSS_T": (1.0, REAL32),
        "SIM_LOCKSTEP": (1.0, INT32),
        "SIM_STEP_HZ": (250.0, INT32),
    }
    setup = c.prepare(hover_thrust_n=HOVER_N, loop_rate_hz=50.0)
    assert setup.hover_normalised == pytest.approx(0.4) and setup.hover_source == "MPC_THR_HOVER"
    assert setup.lockstep and setup.step_hz == 50.0 and setup.setpoint_timeout_s == 1.0
    assert c.scale == ThrustScale(hover_thrust_n=HOVER_N, hover_normalised=setup.hover_normalised)
    assert ap.params["SIM_STEP_HZ"][0] == 50.0
    # Already at the rate: not set again; no rate asked: not set.
    n = len(ap.sent_of("PARAM_SET"))
    assert c.prepare(hover_thrust_n=HOVER_N, loop_rate_hz=50.0).step_hz == 50.0
    assert c.prepare(hover_thrust_n=HOVER_N).step_hz == 50.0
    assert len(ap.sent_of("PARAM_SET")) == n


def test_prepare_refuses_a_step_rate_the_simulator_kept() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.params = {
        "MPC_THR_HOVER": (0.4, REAL32),
        "SIM_LOCKSTEP": (1.0, INT32),
        "SIM_STEP_HZ": (250.0, INT32),
    }
    ap.kept["SIM_STEP_HZ"] = 250.0
    with pytest.raises(
        EngagementError, match=r"kept SIM_STEP_HZ = 250.0 instead of 50.0.*--rate 250"
    ):
        c.prepare(hover_thrust_n=HOVER_N, loop_rate_hz=50.0)


def test_prepare_without_lockstep_or_timeout_and_with_the_hover_override() -> None:
    """The hover override skips the read; COM_OF_LOSS_T and SIM_LOCKSTEP, unanswered, are
    asked twice each (one lost answer must not change the mode flown), 0.4 s a try."""
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.params = {"SIM_STEP_HZ": (250.0, INT32)}
    setup = c.prepare(hover_thrust_n=HOVER_N, hover_normalised_override=0.55, loop_rate_hz=50.0)
    assert setup.hover_normalised == 0.55 and setup.hover_source == "--hover-thrust"
    assert not setup.lockstep and setup.step_hz is None and setup.setpoint_timeout_s is None
    asked = [m.param_id for _, m in ap.sent_of("PARAM_REQUEST_READ")]
    assert asked == ["COM_OF_LOSS_T", "COM_OF_LOSS_T", "SIM_LOCKSTEP", "SIM_LOCKSTEP"]
    assert ap.sent_of("PARAM_SET") == []
    assert ap.t - T0 == pytest.approx(1.6, abs=0.05)
    # SIM_LOCKSTEP 0 is not lockstep either.
    ap.params = {"SIM_LOCKSTEP": (0.0, INT32), "SIM_STEP_HZ": (250.0, INT32)}
    assert not c.prepare(hover_thrust_n=HOVER_N, hover_normalised_override=0.5).lockstep


def test_prepare_without_the_hover_throttle_asks_for_the_override() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with pytest.raises(EngagementError, match=r"cannot read MPC_THR_HOVER.*--hover-thrust"):
        c.prepare(hover_thrust_n=HOVER_N)


@pytest.mark.parametrize("options", [None, 0, 7, 16])
def test_prepare_ardupilot_refuses_without_guid_options_bit_3(options: int | None) -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, Flavour.ARDUPILOT)
    ap.params = {"MOT_THST_HOVER": (0.35, REAL32)}
    if options is not None:
        ap.params["GUID_OPTIONS"] = (float(options), INT32)
    with pytest.raises(EngagementError) as err:
        c.prepare(hover_thrust_n=HOVER_N)
    msg = str(err.value)
    if options is None:
        assert "cannot read GUID_OPTIONS" in msg
    else:
        assert f"GUID_OPTIONS = {options} lacks bit 3" in msg
        assert (
            f"Set GUID_OPTIONS to {options | 8} (e.g. `param set GUID_OPTIONS {options | 8}`" in msg
        )
    assert "MOT_THST_HOVER" not in [m.param_id for _, m in ap.sent_of("PARAM_REQUEST_READ")]


def test_prepare_ardupilot_with_bit_3_reads_its_hover_throttle_and_guid_timeout() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, Flavour.ARDUPILOT)
    ap.params = {
        "GUID_OPTIONS": (9.0, INT32),
        "MOT_THST_HOVER": (0.35, REAL32),
        "GUID_TIMEOUT": (3.0, REAL32),
    }
    setup = c.prepare(hover_thrust_n=HOVER_N)
    assert setup.hover_source == "MOT_THST_HOVER" and setup.hover_normalised == pytest.approx(0.35)
    assert setup.setpoint_timeout_s == 3.0


# -- engagement ---------------------------------------------------------------------------
def test_px4_engagement_prestreams_arms_switches_and_keeps_only_bundles_after_the_ack() -> None:
    """>= 1 s of hold setpoints, arm, 0.3 s more, a fresh hold, DO_SET_MODE (1, 6, 0);
    engaged on ACCEPTED, the bundles before the ACK discarded."""
    ap = ScriptedAutopilot()
    c, log = client(ap)
    with_heartbeat(ap, c, heartbeat(PX4_POSCTL.custom_mode, armed=False))
    bundle(ap, 0.5, 500)
    ap.answer(codec.CMD_DO_SET_MODE, [(0.1, ACCEPTED)])
    bundle(ap, 1.2 + 0.05 + 0.3 + 0.08, 1500)  # before the ACK (sent at ~1.55 s, ACK ~1.65 s)
    bundle(ap, 1.7, 1700)  # after it
    e = c.engage(hold_thrust_n=HOVER_N)
    assert ap.commands() == [
        (codec.CMD_ARM_DISARM, (1.0, 0.0, 0.0)),
        (codec.CMD_DO_SET_MODE, (1.0, 6.0, 0.0)),
    ]
    arm_t, mode_t = (t - T0 for t, _ in ap.sent_of("COMMAND_LONG"))
    times = ap.setpoint_times()
    assert times[0] == 0.0 and arm_t == pytest.approx(1.2)
    assert len([t for t in times if t <= arm_t + 1e-9]) == 25  # 20 Hz for 1.2 s
    assert mode_t == pytest.approx(arm_t + 0.05 + 0.3, abs=0.051)  # ACK, 0.3 s
    assert max(t for t in times if t <= mode_t) == mode_t  # a fresh hold just before the switch
    assert e.target == "OFFBOARD" and e.mode_before == PX4_POSCTL.custom_mode
    assert e.ack_seq == c.ack_seq[codec.CMD_DO_SET_MODE] and e.wall_s == ap.t
    assert c.engagement is e and c.offboard_requested and c.keepalive_on
    assert [b.estimate.stamp_ms for b in c.bundles] == []  # the 1.7 s bundle is not received yet
    c.pump_for(0.1)
    assert [b.estimate.stamp_ms for b in c.take_bundles()] == [1700]
    assert c.take_bundles() == []
    assert any("streaming hold setpoints for 1.2 s" in line for line in log)
    assert "switching to OFFBOARD ..." in log
    assert "engaged: OFFBOARD, armed (switch acknowledged)" in log


def test_bundles_received_before_the_ack_are_discarded() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, Flavour.ARDUPILOT)
    with_heartbeat(ap, c, heartbeat(5, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA))
    ap.answer(codec.CMD_DO_SET_MODE, [None])
    bundle(ap, 0.01, 10)
    ap.at(0.02, mavlink.MAVLink_command_ack_message(codec.CMD_DO_SET_MODE, ACCEPTED))
    bundle(ap, 0.02, 30)  # received in the same poll as the ACK, after it
    e = c.engage(hold_thrust_n=HOVER_N)
    assert [b.estimate.stamp_ms for b in c.bundles] == [30]
    assert all(b.rx_seq > e.ack_seq for b in c.bundles)


def test_ardupilot_engagement_does_not_prestream_and_asks_for_guided_nogps() -> None:
    ap = ScriptedAutopilot()
    c, log = client(ap, Flavour.ARDUPILOT)
    with_heartbeat(ap, c, heartbeat(5, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA))
    e = c.engage(hold_thrust_n=HOVER_N, lockstep=True)
    assert ap.commands() == [(codec.CMD_DO_SET_MODE, (1.0, *AP_NOGPS.command_params))]
    assert AP_NOGPS.command_params == (20.0, 0.0)
    assert ap.setpoint_times() == [0.0]  # only the fresh hold before the switch
    assert e.target == "GUIDED_NOGPS" and e.mode_before == 5
    assert not c.keepalive_on  # lockstep: the controller alone answers from now on
    assert not any("streaming" in line for line in log)


def test_px4_already_armed_and_streaming_goes_straight_to_the_switch() -> None:
    ap = ScriptedAutopilot()
    c, log = client(ap)
    with_heartbeat(ap, c)
    c.start_keepalive(HOVER_N)
    c.pump_for(1.25)
    n = len(ap.setpoint_times())
    c.engage(hold_thrust_n=HOVER_N, prestream_s=1.2)
    assert ap.commands() == [(codec.CMD_DO_SET_MODE, (1.0, 6.0, 0.0))]
    assert ap.sent_of("COMMAND_LONG")[0][0] - T0 == pytest.approx(1.25)
    assert not any("streaming" in line for line in log)
    assert len(ap.setpoint_times()) in (n + 1, n + 2)


def test_px4_partial_prestream_streams_only_what_is_missing() -> None:
    ap = ScriptedAutopilot()
    c, log = client(ap)
    with_heartbeat(ap, c)
    c.start_keepalive(HOVER_N)
    c.pump_for(0.8)
    c.engage(hold_thrust_n=HOVER_N, prestream_s=1.2)
    assert ap.sent_of("COMMAND_LONG")[0][0] - T0 == pytest.approx(1.2)
    assert any("streaming hold setpoints for 0.4 s" in line for line in log)


def test_a_refused_switch_names_the_result_the_reasons_and_the_px4_hint() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with_heartbeat(ap, c)
    ap.answer(codec.CMD_DO_SET_MODE, [(0.05, DENIED)])
    ap.at(1.3, text("Offboard: no position estimate"))
    with pytest.raises(EngagementError) as err:
        c.engage(hold_thrust_n=HOVER_N, prestream_s=1.2)
    msg = str(err.value)
    assert "OFFBOARD refused: the autopilot rejected DO_SET_MODE (result DENIED)" in msg
    assert '"Offboard: no position estimate"' in msg and "above 2 Hz for 1 s" in msg
    assert c.offboard_requested and c.engagement is None and c.keepalive_on


def test_px4_not_available_yet_is_answered_by_streaming_on_and_asking_again() -> None:
    """PX4 says TEMPORARILY_REJECTED while its setpoint stream is younger than 1 s (a gap of
    over 0.5 s on a loaded machine restarts that clock): stream a pre-stream more, ask again."""
    ap = ScriptedAutopilot()
    c, log = client(ap)
    with_heartbeat(ap, c)
    ap.answer(codec.CMD_DO_SET_MODE, [(0.05, NOT_NOW)])
    n0 = len(ap.setpoint_times())
    engagement = c.engage(hold_thrust_n=HOVER_N, prestream_s=1.2)
    assert engagement is not None and c.engagement is engagement
    switches = [t - T0 for t, m in ap.sent_of("COMMAND_LONG") if m.command == codec.CMD_DO_SET_MODE]
    assert len(switches) == 2
    # between the refusal and the second request, setpoints streamed for a pre-stream
    assert switches[1] - switches[0] >= 1.2
    between = [t for t in ap.setpoint_times()[n0:] if switches[0] < t < switches[1]]
    assert len(between) >= 1.2 * 2  # above PX4's 2 Hz
    assert any("refused OFFBOARD for now (TEMPORARILY_REJECTED)" in line for line in log)


def test_px4_refusing_for_good_ends_with_the_refusal_after_bounded_retries() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with_heartbeat(ap, c)
    ap.answer(codec.CMD_DO_SET_MODE, *([[(0.05, NOT_NOW)]] * 10))
    with pytest.raises(EngagementError) as err:
        c.engage(hold_thrust_n=HOVER_N, prestream_s=1.2)
    assert "result TEMPORARILY_REJECTED" in str(err.value)
    switches = [m for _, m in ap.sent_of("COMMAND_LONG") if m.command == codec.CMD_DO_SET_MODE]
    assert len(switches) == 1 + OFFBOARD_REJECT_RETRIES
    assert c.engagement is None


def test_a_refused_ardupilot_switch_has_the_ardupilot_hint() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, Flavour.ARDUPILOT)
    with_heartbeat(ap, c)
    ap.answer(codec.CMD_DO_SET_MODE, [(0.05, DENIED)])
    with pytest.raises(EngagementError, match=r"GUIDED_NOGPS refused.*armed or armable"):
        c.engage(hold_thrust_n=HOVER_N)


# -- hand-back ----------------------------------------------------------------------------
def test_release_asks_for_loiter_streaming_until_the_ack_then_stops() -> None:
    ap = ScriptedAutopilot()
    c, log = client(ap)
    c.start_keepalive(HOVER_N)
    c.stop_keepalive()
    ap.answer(codec.CMD_DO_SET_MODE, [(0.12, ACCEPTED)])
    assert c.release() == "AUTO.LOITER"
    assert ap.commands() == [(codec.CMD_DO_SET_MODE, (1.0, *PX4_LOITER.command_params))]
    assert ap.setpoint_times() == pytest.approx([0.0, 0.05, 0.1], abs=1e-9)
    assert not c.keepalive_on
    assert "handing the vehicle back (AUTO.LOITER else POSCTL) ..." in log
    assert "handed back: AUTO.LOITER" in log


def test_release_falls_back_to_the_next_hold_mode_after_a_refusal_or_silence() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.answer(codec.CMD_DO_SET_MODE, [None], [None], [None], [(0.05, ACCEPTED)])
    assert c.release(timeout_s=0.2) == "POSCTL"
    assert [p for _, p in ap.commands()] == [(1.0, *PX4_LOITER.command_params)] * 3 + [
        (1.0, *PX4_POSCTL.command_params)
    ]
    assert ap.sent_of("COMMAND_LONG")[3][0] - T0 == pytest.approx(0.6, abs=0.041)
    assert ap.setpoint_times() == []  # never started: nothing to keep alive


def test_release_failing_everywhere_lists_each_result_and_says_take_over() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, Flavour.ARDUPILOT)
    c.start_keepalive(HOVER_N)
    ap.answer(codec.CMD_DO_SET_MODE, [(0.05, DENIED)], [None], [None], [None])
    ap.at(0.5, text("Mode change failed"))
    with pytest.raises(EngagementError) as err:
        c.release(timeout_s=0.2)
    msg = str(err.value)
    assert msg.startswith(
        "could not hand the vehicle back to a hold mode (LOITER: DENIED; ALT_HOLD: "
    )
    assert "no COMMAND_ACK for" in msg and '"Mode change failed"' in msg
    assert msg.endswith("Take over with the RC or a ground station now")
    assert c.keepalive_on  # still feeding the autopilot
    assert math.isclose(ap.setpoint_times()[-1], ap.t - T0, abs_tol=0.05)


def test_a_real_link_satisfies_the_scripted_links_interface() -> None:
    """The script stands in for exactly these members of MavLink."""
    for name in ("send", "poll", "url"):
        assert hasattr(MavLink, name) or name in MavLink.__init__.__code__.co_names


# -- the whole wording, addressing, and boundaries ------------------------------------------
def test_every_message_is_addressed_to_the_target_system_and_component() -> None:
    """Commands, parameter reads and sets, setpoints and the home request go to the target
    (here system 7, component 2), and only its telemetry is decoded."""
    ap = ScriptedAutopilot()
    c, _ = client(ap, target_system=7, target_component=2)
    ap.source = (7, 2)
    ap.params = {"MPC_THR_HOVER": (0.5, REAL32)}
    c.read_param("MPC_THR_HOVER")
    c.set_param("MPC_THR_HOVER", 0.5)
    c.command(codec.CMD_ARM_DISARM, (1.0,))
    c.send_setpoint(0.0, HOVER_N, 0)
    c.wait_for_home(0.1)
    for _, m in ap.sent:
        if m.get_type() != "HEARTBEAT":
            assert (m.target_system, m.target_component) == (7, 2), m.get_type()
    kinds = {m.get_type() for _, m in ap.sent}
    assert kinds == {"HEARTBEAT", "COMMAND_LONG", "PARAM_REQUEST_READ", "PARAM_SET",
                     "SET_ATTITUDE_TARGET"}  # fmt: skip
    for system, component in ((7, 1), (7, 2)):
        ap.at(ap.t - T0, mavlink.MAVLink_attitude_message(10, 0, 0, 0, 0, 0, 0), system=system)
        ap.at(
            ap.t - T0,
            mavlink.MAVLink_local_position_ned_message(10, 0, 0, 0, 0, 0, 0),
            system=system,
        )
        ap.at(
            ap.t - T0,
            mavlink.MAVLink_debug_vect_message(b"LOAD", 10_000, 0, 0, 0),
            system=system,
            component=component,
        )
    ap.at(ap.t - T0, heartbeat(), system=7, component=2)
    assert c.pump(0.0) == 2  # bundles of system 7 (any component closes the bundle)
    assert c.heartbeats_received == 1


def test_the_replies_of_another_system_are_not_the_autopilots() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, target_system=7, target_component=2)
    ap.params = {"MPC_THR_HOVER": (0.5, REAL32)}  # answered from system 1: not the target
    assert c.read_param("MPC_THR_HOVER", retries=1) is None


def test_pump_returns_the_bundles_received_and_counts_heartbeats() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    assert c.pump() == 0 and ap.t == T0  # pump() does not wait
    bundle(ap, 0.0, 10)
    bundle(ap, 0.0, 20)
    ap.at(0.0, heartbeat())
    ap.at(0.0, heartbeat())
    assert c.pump() == 2 and c.heartbeats_received == 2
    assert len(c.heartbeats_after(0)) == 2


def test_initial_state_before_anything_is_received() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    assert c.last_heartbeat_wall_s == -math.inf and c.landed_state_seq == 0
    assert c.newest_stamp_ms == 0 and not c.offboard_requested and c.engagement is None
    assert c.heartbeat_history.maxlen == 64 and c.bundles.maxlen == 1000
    assert c.notices.maxlen == 200
    c.start_keepalive(HOVER_N)
    c.pump()
    assert c.scale is not None
    assert codec.decode_attitude_target(ap.sent_of("SET_ATTITUDE_TARGET")[0][1], c.scale)[2] == 0


def test_events_are_notices_passed_to_on_notice() -> None:
    from mavlink_bridge import px4_events

    ap = ScriptedAutopilot()
    got: list[VehicleNotice] = []
    c, log = client(ap, on_notice=got.append)
    ev = px4_events.make_event("commander_arm_denied_resolve_failures", level=px4_events.LOG_ERROR)
    ap.at(
        0.0,
        mavlink.MAVLink_event_message(
            0, 0, ev.id, 0, ev.sequence, ev.log_levels, list(ev.arguments)
        ),
    )
    ap.at(0.0, text("hello"))
    c.pump()
    assert [n.source for n in got] == ["event", "text"]
    assert got[0].text == ev.text(Flavour.PX4) and got[0].is_warning
    assert log[0] == f"[vehicle event] {ev.text(Flavour.PX4)}"


def test_the_own_heartbeat_is_due_exactly_each_second() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    c.pump()
    ap.t = T0 + 1.0
    c.pump()
    ap.t = T0 + 1.999
    c.pump()
    assert [t - T0 for t, _ in ap.sent_of("HEARTBEAT")] == [0.0, 1.0]


def test_pump_for_waits_in_steps_of_20_ms() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    c.pump()
    ap.t = T0 + 0.99
    c.pump_for(0.5)
    assert [t - T0 for t, _ in ap.sent_of("HEARTBEAT")][1] == pytest.approx(1.01, abs=1e-6)


def test_recent_reasons_include_a_warning_exactly_3_s_old() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.at(0.5, text("a"))
    ap.at(0.75, text("b"))
    c.pump_for(1.0)
    ap.t = T0 + 3.5
    assert c.recent_reasons() == ["a", "b"]
    ap.t = T0 + 3.625
    assert c.recent_reasons() == ["b"]
    assert c.explain("x", settle_s=0.0) == 'x. The autopilot said: "b"'


def test_the_stream_continues_across_a_gap_of_exactly_half_a_second() -> None:
    """PX4's "faster than 2 Hz": only a gap longer than 0.5 s restarts the stream."""
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    c.send_setpoint(0.0, HOVER_N, 0)
    ap.t = T0 + 0.5
    assert c.streaming_s() == 0.5
    c.send_setpoint(0.0, HOVER_N, 0)
    ap.t = T0 + 1.0
    assert c.streaming_s() == 1.0
    ap.t = T0 + 1.5 + 2**-20
    assert c.streaming_s() == 0.0
    c.send_setpoint(0.0, HOVER_N, 0)
    assert c.streaming_s() == 0.0


def test_engagement_with_exactly_the_prestream_needed_streams_no_more() -> None:
    ap = ScriptedAutopilot()
    c, log = client(ap)
    with_heartbeat(ap, c)
    c.send_setpoint(0.0, HOVER_N, 0)
    ap.t = T0 + 0.5
    c.send_setpoint(0.0, HOVER_N, 0)
    c.engage(hold_thrust_n=HOVER_N, prestream_s=0.5)
    assert not any("streaming" in line for line in log)
    assert ap.setpoint_times()[:3] == [0.0, 0.5, 0.5]  # the fresh hold before the switch
    assert ap.sent_of("COMMAND_LONG")[0][0] == T0 + 0.5


def test_stream_hold_ends_exactly_at_its_duration() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, keepalive_hz=None)
    c.start_keepalive(HOVER_N)
    c.stream_hold(0.25, hz=8.0)
    assert ap.setpoint_times() == [0.0, 0.125, 0.25]


def test_a_step_rate_confirmed_within_a_millionth_is_accepted() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.params = {"SIM_LOCKSTEP": (1.0, INT32), "SIM_STEP_HZ": (250.0, REAL32)}
    ap.kept["SIM_STEP_HZ"] = 50.00002
    setup = c.prepare(hover_thrust_n=HOVER_N, hover_normalised_override=0.5, loop_rate_hz=50.0)
    assert setup.step_hz == pytest.approx(50.0, rel=1e-6) and setup.step_hz != 50.0


def test_default_timeouts_of_the_waits() -> None:
    """wait_for_vehicle 10 s, wait_for_landed_state and wait_for_home 3 s (in 50 ms pumps),
    set_param 3 tries of 0.5 s, release 3 tries of 0.5 s per hold mode."""
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with pytest.raises(NoVehicleError, match="within 10 s"):
        c.wait_for_vehicle()
    assert ap.t - T0 == pytest.approx(10.05, abs=0.051)
    for wait in (c.wait_for_landed_state, c.wait_for_home):
        start = ap.t
        assert wait() is None
        assert ap.t - start == pytest.approx(3.0, abs=1e-6)
    for timeout in (0.5, 0.25):
        start = ap.t
        assert c.wait_for_home(timeout) is None
        assert ap.t - start == pytest.approx(timeout, abs=1e-6)
    start = ap.t
    with pytest.raises(EngagementError):
        c.set_param("NO_SUCH", 1.0)
    sets = [t - start for t, _ in ap.sent_of("PARAM_SET")]
    assert sets == pytest.approx([0.0, 0.5, 1.0], abs=0.021)
    assert ap.t - start == pytest.approx(1.5, abs=0.021)
    start = ap.t
    silent: list[Answer] = [None]
    ap.answer(codec.CMD_DO_SET_MODE, *[silent] * 6)
    with pytest.raises(EngagementError):
        c.release()
    assert ap.t - start == pytest.approx(3.0 + 0.3, abs=0.05)


def test_the_full_wording_of_each_refusal() -> None:
    """Each message says what happened and what to do (docs/offboard.md)."""
    ap = ScriptedAutopilot()
    c, _ = client(ap, Flavour.ARDUPILOT)
    with pytest.raises(NoVehicleError) as no_vehicle:
        c.wait_for_vehicle(0.1)
    assert str(no_vehicle.value) == (
        f"no heartbeat from system 1 component 1 on {URL} within 0 s. Is the autopilot (or "
        "`python -m plant_sim`) running and sending to this address? PX4 SITL's onboard link "
        "sends to udp 14540 (--connect udpin:127.0.0.1:14540); for a serial link give the "
        "device path and baud"
    )
    ap.answer(codec.CMD_DO_SET_MODE, [None])
    with pytest.raises(EngagementError) as no_ack:
        c.command(codec.CMD_DO_SET_MODE, (1.0,), timeout_s=0.1, retries=1)
    assert str(no_ack.value) == (
        "no COMMAND_ACK for DO_SET_MODE after 1 tries of 0.1 s: the link may be one-way "
        "(check that the autopilot sends to this process's address) or the autopilot is busy"
    )
    ap.t += 10.0  # no recent reasons below
    ap.answer(codec.CMD_NAV_TAKEOFF, [(0.05, DENIED)])
    with pytest.raises(EngagementError) as takeoff:
        c.take_off(3.0)
    assert str(takeoff.value) == (
        "take-off refused: the autopilot answered DENIED to NAV_TAKEOFF to 3.00 m. Check its "
        "messages; take off with the RC or a ground station and hover, then start again"
    )
    ap.answer(codec.CMD_NAV_LAND, [(0.05, DENIED)])
    ap.answer(codec.CMD_DO_SET_MODE, [(0.05, DENIED)], [(0.05, DENIED)], [(0.05, DENIED)])
    with pytest.raises(EngagementError) as land:
        c.land()
    assert str(land.value) == (
        "landing refused: NAV_LAND DENIED, LAND DENIED. Land with the RC or a ground station now"
    )
    with pytest.raises(EngagementError) as nogps:
        c.engage(hold_thrust_n=HOVER_N)
    assert str(nogps.value) == (
        "GUIDED_NOGPS refused: the autopilot rejected DO_SET_MODE (result DENIED). ArduCopter "
        "accepts GUIDED_NOGPS only when armed or armable; check its messages"
    )
    with pytest.raises(EngagementError) as no_set:
        c.set_param("NO_SUCH", 2.5, timeout_s=0.1, retries=1)
    assert str(no_set.value) == (
        "the autopilot did not confirm NO_SUCH = 2.5 after 1 tries; set it with a ground "
        "station and retry"
    )
    with pytest.raises(EngagementError) as no_guid:
        c.prepare(hover_thrust_n=HOVER_N)
    assert str(no_guid.value) == (
        "cannot read GUID_OPTIONS from the autopilot: refusing to fly, because without bit 3 "
        "(value 8) ArduCopter reads the thrust as a climb rate. Check the link and that this "
        "is ArduCopter 4.x"
    )
    ap.params = {"GUID_OPTIONS": (1.0, INT32)}
    with pytest.raises(EngagementError) as bit3:
        c.prepare(hover_thrust_n=HOVER_N)
    assert str(bit3.value) == (
        "ArduPilot GUID_OPTIONS = 1 lacks bit 3 (value 8), so ArduCopter would read the thrust "
        "of each setpoint as a climb rate: refusing to fly. Set GUID_OPTIONS to 9 (e.g. "
        "`param set GUID_OPTIONS 9` in MAVProxy), or pass --set-guid-options to let this "
        "process set it, and retry"
    )
    c.scale = None
    with pytest.raises(EngagementError) as no_scale:
        c.send_setpoint(0.0, HOVER_N, 0)
    assert str(no_scale.value) == "prepare() must run before setpoints are sent (no thrust scale)"
    c2, _ = client(ScriptedAutopilot())
    with pytest.raises(EngagementError) as no_hold:
        c2.send_hold()
    assert str(no_hold.value) == "no hold thrust: start_keepalive() must run first"


def test_the_full_wording_of_px4_refusals() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with pytest.raises(EngagementError) as no_hover:
        c.prepare(hover_thrust_n=HOVER_N)
    assert str(no_hover.value) == (
        "cannot read MPC_THR_HOVER (the hover throttle) from the autopilot; pass --hover-thrust "
        "X (the normalised thrust, 0..1, at which it hovers)"
    )
    ap.at(ap.t - T0, heartbeat(autopilot=mavlink.MAV_AUTOPILOT_GENERIC))
    c2, log2 = client(ap, Flavour.ARDUPILOT)
    c2.wait_for_vehicle()
    assert log2 == [
        "warning: the vehicle's heartbeat says PX4 (or another autopilot) but --autopilot is "
        "ardupilot; mode numbers may be wrong"
    ]
    ap.t += 10.0
    ap.answer(codec.CMD_DO_SET_MODE, [(0.05, DENIED)], [(0.05, DENIED)], [(0.05, DENIED)])
    with_heartbeat(ap, c)
    with pytest.raises(EngagementError) as offboard:
        c.engage(hold_thrust_n=HOVER_N)
    assert str(offboard.value) == (
        "OFFBOARD refused: the autopilot rejected DO_SET_MODE (result DENIED). PX4 needs "
        "setpoints streaming above 2 Hz for 1 s before the switch, and position/attitude "
        "estimates it trusts"
    )
    ap.at(ap.t - T0, text("no"))
    with pytest.raises(EngagementError) as release:
        c.release(timeout_s=0.1)
    assert str(release.value) == (
        "could not hand the vehicle back to a hold mode (AUTO.LOITER: DENIED; POSCTL: DENIED). "
        'The autopilot said: "no". Take over with the RC or a ground station now'
    )


def test_stream_hold_sends_its_last_setpoint_at_the_end_not_a_period_later() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap, keepalive_hz=None)
    c.start_keepalive(HOVER_N)
    c.stream_hold(0.2, hz=8.0)
    assert ap.setpoint_times() == pytest.approx([0.0, 0.125, 0.2], abs=1e-9)


def test_the_own_heartbeat_keeps_its_second_during_a_long_command_wait() -> None:
    """The ACK wait pumps in steps of at most 20 ms, so the own 1 Hz heartbeat stays on time."""
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    ap.answer(codec.CMD_ARM_DISARM, [None])
    with pytest.raises(EngagementError):
        c.command(codec.CMD_ARM_DISARM, (1.0,), timeout_s=2.0, retries=1)
    beats = [t - T0 for t, _ in ap.sent_of("HEARTBEAT")]
    assert beats[:2] == pytest.approx([0.0, 1.0], abs=1e-6)

"""The autopilot state machine and the vehicle-side codec, without sockets (fast)."""

from __future__ import annotations

import math

import pytest

from mavlink_bridge.autopilot_side import VehicleDecoder, VehicleEncoder
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.modes import Flavour, FlightMode, wire_mode
from mavlink_bridge.vehicle_events import (
    ArmRequest,
    AttitudeSetpoint,
    ModeRequest,
    ParamSetRequest,
    Peer,
    Result,
    Stream,
    StreamIntervalRequest,
    UnsupportedCommand,
)
from mavlink_bridge.wire import param_bytewise, param_from_wire
from plant_sim.autopilot import Autopilot, climb_rate_from_thrust
from plant_sim.clock import PlantClock
from plant_sim.params import ParamError, ParamStore
from plant_sim.physics import PlantPhysics
from slung_load_model import Params, frames, load_scenario

GCS = Peer(245, 190)


def _ap(params: Params, flavour: Flavour = Flavour.PX4) -> Autopilot:
    return Autopilot(flavour, params, ParamStore(flavour))


def _sp(theta: float = 0.0, thrust: float | None = 0.5, **kw: object) -> AttitudeSetpoint:
    q = kw.pop("q", tuple(frames.theta_to_quaternion(theta)))
    fields = {"stamp_ms": 0, "to_system": 1, "to_component": 1, "peer": GCS} | kw
    return AttitudeSetpoint(q_wxyz=q, thrust=thrust, **fields)  # type: ignore[arg-type]


def _offboard(ap: Autopilot, now: float) -> Result:
    return ap.on_mode(ModeRequest(FlightMode.OFFBOARD, "offboard", GCS, 176), now, None)


def test_offboard_entry_needs_one_second_of_setpoints_above_2_hz(params: Params) -> None:
    ap = _ap(params)
    assert _offboard(ap, 0.0) is Result.TEMPORARILY_REJECTED
    for k in range(10):  # 0.0 .. 0.9 s at 10 Hz: not yet 1 s
        assert ap.on_setpoint(_sp(), 0.1 * k)
    assert _offboard(ap, 0.95) is Result.TEMPORARILY_REJECTED
    ap.on_setpoint(_sp(), 1.0)
    assert _offboard(ap, 1.05) is Result.ACCEPTED
    assert ap.mode is FlightMode.OFFBOARD and not ap.engaged


def test_a_gap_over_half_a_second_restarts_the_stream(params: Params) -> None:
    ap = _ap(params)
    for t in (0.0, 0.4, 0.8, 1.4, 1.8, 2.2):  # 0.6 s gap between 0.8 and 1.4 (< 2 Hz)
        ap.on_setpoint(_sp(), t)
    assert _offboard(ap, 2.25) is Result.TEMPORARILY_REJECTED
    ap.on_setpoint(_sp(), 2.4)
    assert _offboard(ap, 2.45) is Result.ACCEPTED
    # and a stream that stopped more than 0.5 s ago does not count either
    ap2 = _ap(params)
    for k in range(15):
        ap2.on_setpoint(_sp(), 0.1 * k)
    assert _offboard(ap2, 2.2) is Result.TEMPORARILY_REJECTED


def test_engagement_and_setpoint_loss_failsafe(params: Params) -> None:
    ap = _ap(params)
    for k in range(12):
        ap.on_setpoint(_sp(), 0.1 * k)
    assert ap.on_arm(ArmRequest(True, False, GCS, 400), 1.15, None, True) is Result.ACCEPTED
    assert not ap.take_engagement()
    assert _offboard(ap, 1.2) is Result.ACCEPTED
    assert ap.engaged and ap.take_engagement() and not ap.take_engagement()
    ap.tick(2.0, None)
    assert ap.mode is FlightMode.OFFBOARD  # 0.9 s of silence < COM_OF_LOSS_T = 1 s
    ap.take_notices()
    ap.tick(2.2, None)
    assert ap.mode is FlightMode.POSITION and ap.failsafe and not ap.engaged
    assert any("Failsafe" in n.text for n in ap.take_notices())
    ap.store.set("COM_OBL_RC_ACT", 5)  # Hold
    for k in range(12):
        ap.on_setpoint(_sp(), 3.0 + 0.1 * k)
    assert _offboard(ap, 4.15) is Result.ACCEPTED and ap.take_engagement()
    ap.tick(5.3, None)
    assert ap.mode is FlightMode.LOITER
    assert ap.counters.failsafes == 2 and ap.counters.engagements == 2


@pytest.mark.parametrize(
    ("setpoint", "kind"),
    [
        (_sp(thrust=math.nan), "thrust"),
        (_sp(thrust=1.01), "thrust"),
        (_sp(thrust=-0.01), "thrust"),
        (_sp(q=(1.0, 0.0, math.nan, 0.0)), "quaternion"),
        (_sp(q=(1.002, 0.0, 0.0, 0.0)), "quaternion"),
        (_sp(to_system=2), "target"),
        (_sp(to_component=191), "target"),
    ],
)
def test_invalid_setpoints_are_rejected_and_the_previous_kept(
    params: Params, setpoint: AttitudeSetpoint, kind: str
) -> None:
    ap = _ap(params)
    assert ap.on_setpoint(_sp(theta=0.1, thrust=0.6), 0.0)
    assert not ap.on_setpoint(setpoint, 0.1)
    assert ap.counters.setpoints_rejected == 1 and ap.counters.rejected_reasons == {kind: 1}
    ap.mode = FlightMode.OFFBOARD
    ap.armed = True
    theta, thrust = ap.command(PlantPhysics(params, load_scenario("hover")).truth())
    assert theta == pytest.approx(0.1)
    assert thrust == pytest.approx(0.6 / 0.5 * params.physics.hover_thrust_n)


def test_rejection_warnings_are_rate_limited(params: Params) -> None:
    ap = _ap(params)
    for k in range(100):
        ap.on_setpoint(_sp(thrust=2.0), 0.01 * k)  # 1 s of garbage at 100 Hz
    warnings = [n for n in ap.take_notices() if "rejected" in n.text]
    assert len(warnings) == 1 and ap.counters.setpoints_rejected == 100


def test_broadcast_component_and_ignore_flags(params: Params) -> None:
    ap = _ap(params)
    assert ap.on_setpoint(_sp(theta=0.2, thrust=0.7, to_component=0), 0.0)
    assert ap.on_setpoint(_sp(theta=-0.3, thrust=None), 0.1)  # thrust ignored: keep 0.7
    assert ap.on_setpoint(_sp(q=None, thrust=0.4), 0.2)  # attitude ignored: keep -0.3
    ap.mode, ap.armed = FlightMode.OFFBOARD, True
    theta, thrust = ap.command(PlantPhysics(params, load_scenario("hover")).truth())
    assert theta == pytest.approx(-0.3)
    assert thrust == pytest.approx(0.4 / 0.5 * params.physics.hover_thrust_n)


def test_thrust_mapping_is_linear_through_zero_with_the_hover_parameter(params: Params) -> None:
    ap = _ap(params)
    ap.store.set("MPC_THR_HOVER", 0.4)
    ap.mode, ap.armed = FlightMode.OFFBOARD, True
    truth = PlantPhysics(params, load_scenario("hover")).truth()
    for thrust in (0.0, 0.2, 0.4, 0.9):
        ap.on_setpoint(_sp(thrust=thrust), 0.0)
        assert ap.command(truth)[1] == pytest.approx(thrust * params.physics.hover_thrust_n / 0.4)


def test_disarm_in_flight_is_denied_unless_forced(params: Params) -> None:
    ap = _ap(params)
    ap.allow_forced_disarm = True
    ap.on_arm(ArmRequest(True, False, GCS, 400), 0.0, None, True)
    assert ap.on_arm(ArmRequest(False, False, GCS, 400), 0.1, None, True) is Result.DENIED
    assert ap.armed
    assert ap.on_arm(ArmRequest(False, True, GCS, 400), 0.2, None, True) is Result.ACCEPTED
    assert not ap.armed and ap.motors_stopped


def test_forced_disarm_in_flight_is_refused_unless_allowed(params: Params) -> None:
    ap = _ap(params)  # allow_forced_disarm is off by default (--allow-forced-disarm)
    ap.on_arm(ArmRequest(True, False, GCS, 400), 0.0, None, True)
    assert ap.on_arm(ArmRequest(False, True, GCS, 400), 0.1, None, True) is Result.DENIED
    assert ap.armed and not ap.motors_stopped
    assert ap.counters.forced_disarms_refused == 1
    assert any("Forced disarm refused" in n.text for n in ap.take_notices())
    # on the ground a forced disarm is an ordinary disarm
    assert ap.on_arm(ArmRequest(False, True, GCS, 400), 0.2, None, False) is Result.ACCEPTED
    assert not ap.armed and not ap.motors_stopped


def test_ardupilot_guided_nogps_climb_rate_and_thrust_modes(params: Params) -> None:
    ap = _ap(params, Flavour.ARDUPILOT)
    truth = PlantPhysics(params, load_scenario("hover")).truth()
    assert not ap.on_setpoint(_sp(), 0.0)  # not in a guided mode: ignored, not rejected
    assert ap.counters.setpoints_ignored == 1 and ap.counters.setpoints_rejected == 0
    ap.on_arm(ArmRequest(True, False, GCS, 400), 0.0, truth, True)
    assert _offboard(ap, 0.0) is Result.ACCEPTED and ap.engaged  # no entry rule
    assert ap.on_setpoint(_sp(thrust=0.5), 0.1)  # climb rate 0: thrust from the speed loop
    assert ap.command(truth)[1] == pytest.approx(params.physics.hover_thrust_n)
    ap.on_setpoint(_sp(thrust=1.0), 0.2)
    assert ap.command(truth)[1] > params.physics.hover_thrust_n
    ap.store.set("GUID_OPTIONS", 8)
    ap.on_setpoint(_sp(theta=0.1, thrust=0.35), 0.3)  # MOT_THST_HOVER = 0.35
    assert ap.command(truth) == pytest.approx((0.1, params.physics.hover_thrust_n))
    ap.take_notices()
    ap.tick(0.3 + 3.01, truth)  # GUID_TIMEOUT = 3 s
    assert ap.mode is FlightMode.OFFBOARD and ap.engaged
    assert ap.command(truth) == pytest.approx((0.0, params.physics.hover_thrust_n))
    assert any("timeout" in n.text for n in ap.take_notices())


def test_ardupilot_climb_rate_reading() -> None:
    assert climb_rate_from_thrust(0.5, 250, 150) == 0.0
    assert climb_rate_from_thrust(1.0, 250, 150) == pytest.approx(2.5)
    assert climb_rate_from_thrust(0.0, 250, 150) == pytest.approx(-1.5)


def test_param_store_ranges_types_and_read_only() -> None:
    store = ParamStore(Flavour.PX4)
    assert store.get("MPC_THR_HOVER") == 0.5 and store.get("COM_OF_LOSS_T") == 1.0
    assert store.set("SIM_STEP_HZ", 100) == 100
    with pytest.raises(ParamError, match="integer"):
        store.set("SIM_STEP_HZ", 10.5)
    with pytest.raises(ParamError, match="range"):
        store.set("MPC_THR_HOVER", 0.95)
    with pytest.raises(ParamError, match="read-only"):
        store.set("SIM_LOCKSTEP", 1)
    with pytest.raises(ParamError, match="unknown"):
        store.set("NOPE", 1)
    assert "GUID_OPTIONS" in ParamStore(Flavour.ARDUPILOT) and "GUID_OPTIONS" not in store


def test_param_refusal_is_announced(params: Params) -> None:
    ap = _ap(params)
    ap.on_param_set(ParamSetRequest("MPC_THR_HOVER", 3.0, GCS))
    assert ap.store.get("MPC_THR_HOVER") == 0.5
    assert any("refused" in n.text for n in ap.take_notices())


def test_int_params_bytewise_and_c_cast() -> None:
    wire = param_bytewise(50, integer=True)
    assert wire != 50.0 and param_from_wire(wire, True) == 50.0  # PX4 bytewise
    assert param_from_wire(50.0, True) == 50.0  # C cast (ArduPilot, lenient PX4)
    assert param_from_wire(0.25, False) == 0.25


def test_decoder_commands_with_nan_params_and_targets() -> None:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    dec = VehicleDecoder(Flavour.PX4)

    def decode(msg: object) -> object:
        raw = msg.pack(mav)  # type: ignore[attr-defined]
        return dec.decode(mav.parse_char(raw))

    nan = math.nan
    arm = decode(
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1.0, nan, nan, nan, nan, nan, nan)
    )
    assert arm == ArmRequest(True, False, GCS, 400)
    mode = decode(
        mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1.0, 6.0, nan, nan, nan, nan, nan)
    )
    assert isinstance(mode, ModeRequest) and mode.mode is FlightMode.OFFBOARD
    hold = decode(mavlink.MAVLink_command_long_message(1, 0, 176, 0, 1.0, 4.0, 3.0, 0, 0, 0, 0))
    assert isinstance(hold, ModeRequest) and hold.mode is FlightMode.LOITER
    other = decode(mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0))
    assert other is None  # for another system
    bad = decode(mavlink.MAVLink_command_long_message(1, 1, 400, 0, nan, 0, 0, 0, 0, 0, 0))
    assert bad == UnsupportedCommand(GCS, 400, denied=True)
    interval = decode(mavlink.MAVLink_command_long_message(1, 1, 511, 0, 331, -1, nan, 0, 0, 0, 0))
    assert isinstance(interval, StreamIntervalRequest) and interval.interval_s == math.inf
    assert decode(mavlink.MAVLink_command_long_message(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)) == (
        UnsupportedCommand(GCS, 31000)
    )
    sp = decode(
        mavlink.MAVLink_set_attitude_target_message(
            1234, 1, 1, 7 | 64, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, nan
        )
    )
    assert isinstance(sp, AttitudeSetpoint) and sp.thrust is None and sp.stamp_ms == 1234


def test_encoder_modes_and_heartbeat(params: Params) -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    assert wire_mode(Flavour.PX4, FlightMode.OFFBOARD).custom_mode == 6 << 16
    assert wire_mode(Flavour.PX4, FlightMode.LOITER).custom_mode == (3 << 24) | (4 << 16)
    assert wire_mode(Flavour.ARDUPILOT, FlightMode.OFFBOARD).custom_mode == 20
    ap = _ap(params)
    ap.armed = True
    truth = PlantPhysics(params, load_scenario("damping")).truth()
    hb = VehicleEncoder(mav, Flavour.PX4).stream(Stream.LIVENESS, truth, ap.status, 0)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert (
        hb.system_status == mavlink.MAV_STATE_ACTIVE and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    )


def test_boot_clock_before_and_after_engagement() -> None:
    wall = [100.0]
    clock = PlantClock(speed=2.0, wall_s=lambda: wall[0])
    wall[0] = 103.0
    assert clock.boot_s(0.0) == pytest.approx(3.0)
    clock.start()
    wall[0] = 104.0
    assert clock.realtime_target_s() == pytest.approx(2.0)  # x2
    assert clock.boot_s(1.5) == pytest.approx(4.5)  # engagement at 3 s + sim 1.5 s
    clock.anchor(1.5)
    wall[0] = 105.0
    assert clock.realtime_target_s() == pytest.approx(3.5)

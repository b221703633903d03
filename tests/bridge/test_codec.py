"""The offboard codec on real MAVLink 2 bytes: frames, signs, thrust normalisation, bundles,
the vehicle's status (events, landed state, home and altitude) and the take-off commands."""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest

from mavlink_bridge import codec, px4_events
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.errors import CodecError
from mavlink_bridge.modes import Flavour, FlightMode, describe_custom_mode, wire_mode
from mavlink_bridge.vehicle_state import LandedState
from slung_load_model import frames

HOVER_N = 49.05


def wire(msg: Any, src_system: int = 1, src_component: int = 1) -> Any:
    """Pack `msg` as a MAVLink 2 packet from (src_system, src_component) and parse it back."""
    sender = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    sender.WIRE_PROTOCOL_VERSION = "2.0"
    data = msg.pack(sender)
    assert data[0] == 0xFD  # MAVLink 2
    receiver = mavlink.MAVLink(None)
    parsed = receiver.parse_buffer(bytearray(data))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def scale() -> codec.ThrustScale:
    return codec.ThrustScale(hover_thrust_n=HOVER_N, hover_normalised=0.5)


# -- setpoints ---------------------------------------------------------------------------------
@pytest.mark.parametrize("theta_deg", [-40.0, -5.0, 0.0, 3.0, 30.0])
def test_setpoint_round_trip_and_pitch_sign(theta_deg: float) -> None:
    theta = math.radians(theta_deg)
    msg, clamped = codec.encode_attitude_target(theta, 40.0, scale(), 12345)
    got = wire(msg, 1, 191)
    assert got.get_type() == "SET_ATTITUDE_TARGET" and not clamped
    assert (got.target_system, got.target_component, got.time_boot_ms) == (1, 1, 12345)
    roll, pitch, yaw = frames.quaternion_to_euler(list(got.q))
    # theta > 0 tilts thrust toward +North = nose DOWN = negative FRD pitch.
    assert pitch == pytest.approx(-theta, abs=1e-6)
    assert roll == pytest.approx(0.0, abs=1e-7) and yaw == pytest.approx(0.0, abs=1e-7)
    if theta_deg > 0:
        assert pitch < 0  # nose down
    elif theta_deg < 0:
        assert pitch > 0  # nose up
    assert frames.quaternion_norm(list(got.q)) == pytest.approx(1.0, abs=1e-6)
    theta_back, thrust_back, stamp = codec.decode_attitude_target(got, scale())
    assert theta_back == pytest.approx(theta, abs=1e-6)
    assert thrust_back == pytest.approx(40.0, rel=1e-6)
    assert stamp == 12345


def test_type_mask_ignores_rates_and_uses_attitude_and_thrust() -> None:
    got = wire(codec.encode_attitude_target(0.1, HOVER_N, scale(), 0)[0])
    assert got.type_mask & 0b111 == 0b111  # roll, pitch, yaw rates ignored
    assert not got.type_mask & 64  # thrust used
    assert not got.type_mask & 128  # attitude used
    assert not got.type_mask & 32  # thrust is collective, not a 3D body thrust vector


def test_thrust_normalisation_is_linear_through_zero_and_maps_hover() -> None:
    s = codec.ThrustScale(hover_thrust_n=HOVER_N, hover_normalised=0.62)
    assert s.to_normalised(HOVER_N) == (pytest.approx(0.62), False)
    assert s.to_normalised(0.0) == (0.0, False)
    assert s.to_normalised(HOVER_N / 2)[0] == pytest.approx(0.31)
    assert got_thrust(s, 30.0) == pytest.approx(30.0 * 0.62 / HOVER_N, rel=1e-6)


def got_thrust(s: codec.ThrustScale, thrust_n: float) -> float:
    return float(wire(codec.encode_attitude_target(0.0, thrust_n, s, 0)[0]).thrust)


def test_thrust_outside_0_1_is_clamped_and_counted() -> None:
    s = scale()  # 0.5 at hover: 1.0 at twice hover
    msg, clamped = codec.encode_attitude_target(0.0, 3 * HOVER_N, s, 0)
    assert clamped and wire(msg).thrust == pytest.approx(1.0)
    msg, clamped = codec.encode_attitude_target(0.0, -5.0, s, 0)
    assert clamped and wire(msg).thrust == 0.0
    assert s.clamped_count == 2


def test_non_finite_commands_are_refused() -> None:
    with pytest.raises(CodecError, match="thrust is not finite"):
        codec.encode_attitude_target(0.0, math.nan, scale(), 0)
    with pytest.raises(CodecError, match="pitch command is not finite"):
        codec.encode_attitude_target(math.inf, HOVER_N, scale(), 0)


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.2, math.nan])
def test_bad_hover_throttle_names_the_fix(bad: float) -> None:
    with pytest.raises(CodecError, match="--hover-thrust"):
        codec.ThrustScale(hover_thrust_n=HOVER_N, hover_normalised=bad)


# -- telemetry ---------------------------------------------------------------------------------
def bundle(t_ms: int, *, north: float, down: float, vn: float, vd: float, pitch: float,
           phi: float, omega: float, tension: float = 12.0) -> list[Any]:  # fmt: skip
    return [
        mavlink.MAVLink_attitude_message(t_ms, 0.0, pitch, 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_local_position_ned_message(t_ms, north, 0.0, down, vn, 0.0, vd),
        mavlink.MAVLink_debug_vect_message(b"LOAD", t_ms * 1000, phi, omega, tension),
    ]


def test_bundle_decodes_to_model_frame() -> None:
    dec = codec.TelemetryDecoder()
    msgs = bundle(2040, north=1.5, down=-2.0, vn=0.3, vd=0.4, pitch=-0.2, phi=0.7, omega=-1.1)
    out = [dec.decode(wire(m)) for m in msgs]
    assert out[0] is None and out[1] is None  # the bundle closes on the load vector
    est = out[2]
    assert isinstance(est, codec.StateEstimate)
    # NED z down -> model z up; vd down -> vz up; FRD pitch -0.2 (nose down) -> theta +0.2.
    np.testing.assert_allclose(est.x, [1.5, 2.0, 0.3, -0.4, 0.7, -1.1], rtol=1e-6)
    assert est.theta_rad == pytest.approx(0.2, rel=1e-6)  # nose down = theta > 0
    assert est.t_boot_s == pytest.approx(2.04) and est.stamp_ms == 2040
    assert est.bundle_complete and est.load_valid
    assert est.cable_tension_n == pytest.approx(12.0)
    assert est.position_age_s == 0.0 and est.attitude_age_s == 0.0 and est.load_age_s == 0.0


def test_attitude_quaternion_gives_the_same_theta() -> None:
    dec = codec.TelemetryDecoder()
    q = frames.theta_to_quaternion(0.3)
    dec.decode(wire(mavlink.MAVLink_attitude_quaternion_message(100, *q, 0.0, 0.0, 0.0)))
    dec.decode(wire(mavlink.MAVLink_local_position_ned_message(100, 0, 0, 0, 0, 0, 0)))
    est = dec.decode(wire(mavlink.MAVLink_debug_vect_message(b"LOAD", 100_000, 0.0, 0.0, 9.0)))
    assert isinstance(est, codec.StateEstimate)
    assert est.theta_rad == pytest.approx(0.3, abs=1e-6)


def test_stale_parts_and_lost_load_are_reported() -> None:
    dec = codec.TelemetryDecoder()
    for m in bundle(1000, north=0, down=0, vn=0, vd=0, pitch=0, phi=0.1, omega=0):
        dec.decode(wire(m))
    # Position stops; attitude and load continue for 0.7 s.
    dec.decode(wire(mavlink.MAVLink_attitude_message(1700, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
    est = dec.decode(wire(mavlink.MAVLink_debug_vect_message(b"LOAD", 1_700_000, 0.1, 0, 9)))
    assert isinstance(est, codec.StateEstimate)
    assert est.position_age_s == pytest.approx(0.7) and not est.bundle_complete
    # A NaN load angle (sensor lost) makes the estimate unusable for control.
    est = dec.decode(wire(mavlink.MAVLink_debug_vect_message(b"LOAD", 1_720_000, math.nan, 0, 0)))
    assert isinstance(est, codec.StateEstimate) and not est.load_valid


def test_without_a_load_sensor_the_position_closes_bundles() -> None:
    """A stock PX4 sends no load vector: bundles close on the position, the load flagged."""
    dec = codec.TelemetryDecoder()
    out = []
    for t_ms in range(1000, 2001, 100):  # ATTITUDE and LOCAL_POSITION_NED only, for 1 s
        dec.decode(wire(mavlink.MAVLink_attitude_message(t_ms - 4, 0.0, 0.0, 0.0, 0, 0, 0)))
        out.append(dec.decode(wire(mavlink.MAVLink_local_position_ned_message(
            t_ms, 0.5, 0, -3.0, 0, 0, 0))))  # fmt: skip
    closed = [e for e in out if isinstance(e, codec.StateEstimate)]
    # None within the first 0.5 s (a load vector may still come), then one per position.
    assert [e.stamp_ms for e in closed] == list(range(1600, 2001, 100))
    est = closed[-1]
    assert est.t_boot_s == pytest.approx(2.0) and est.t_boot_us == 2_000_000
    assert not est.load_valid and not est.bundle_complete and est.load_age_s == math.inf
    assert est.x[1] == pytest.approx(3.0) and est.attitude_age_s == pytest.approx(0.004)
    # Once the load vector comes, it closes the bundles again; the position does not.
    assert dec.decode(wire(mavlink.MAVLink_debug_vect_message(b"LOAD", 2_000_000, 0.1, 0, 9)))
    late = mavlink.MAVLink_local_position_ned_message(2020, 0.5, 0, -3.0, 0, 0, 0)
    assert dec.decode(wire(late)) is None


def test_latest_without_load_is_flagged_and_other_sources_are_ignored() -> None:
    dec = codec.TelemetryDecoder()
    dec.decode(wire(mavlink.MAVLink_attitude_message(50, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0)))
    dec.decode(wire(mavlink.MAVLink_local_position_ned_message(50, 1, 0, 0, 0, 0, 0)))
    # Another system's load vector, and a differently named vector, do not count.
    assert dec.decode(wire(mavlink.MAVLink_debug_vect_message(b"LOAD", 50_000, 0, 0, 0), 2)) is None
    assert dec.decode(wire(mavlink.MAVLink_debug_vect_message(b"WIND", 50_000, 0, 0, 0))) is None
    est = dec.latest()
    assert est is not None and not est.load_valid and est.load_age_s == math.inf
    assert not np.isfinite(est.x[4])


def test_params_acks_statustext_and_heartbeat() -> None:
    dec = codec.TelemetryDecoder()
    pv = dec.decode(wire(mavlink.MAVLink_param_value_message(
        b"MPC_THR_HOVER", 0.42, mavlink.MAV_PARAM_TYPE_REAL32, 30, 7)))  # fmt: skip
    assert pv == codec.ParamValue("MPC_THR_HOVER", pytest.approx(0.42), 7, 30, False)
    # PX4 bit-casts integers into the float; ArduPilot converts them. Both read as the integer.
    bitcast = struct.unpack("<f", struct.pack("<i", 8))[0]
    for raw in (bitcast, 8.0):
        pv = dec.decode(wire(mavlink.MAVLink_param_value_message(
            b"GUID_OPTIONS", raw, mavlink.MAV_PARAM_TYPE_INT32, 30, 1)))  # fmt: skip
        assert isinstance(pv, codec.ParamValue) and pv.value == 8.0 and pv.integer
    ack = dec.decode(wire(mavlink.MAVLink_command_ack_message(176, mavlink.MAV_RESULT_DENIED)))
    assert isinstance(ack, codec.CommandAck) and not ack.accepted and ack.result_name == "DENIED"
    text = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, b"Failsafe: lost")
    st = dec.decode(wire(text))
    assert isinstance(st, codec.StatusText) and st.text == "Failsafe: lost"
    assert st.severity_name == "WARNING"
    hb = dec.decode(wire(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        wire_mode(Flavour.PX4, FlightMode.OFFBOARD).custom_mode,
        mavlink.MAV_STATE_ACTIVE, 3)))  # fmt: skip
    assert isinstance(hb, codec.Heartbeat) and hb.armed and not hb.is_ardupilot
    assert describe_custom_mode(Flavour.PX4, hb.custom_mode_value) == "OFFBOARD"
    assert describe_custom_mode(Flavour.PX4, (3 << 24) | (4 << 16)) == "AUTO.LOITER"
    assert describe_custom_mode(Flavour.PX4, 4 << 16) == "AUTO.LOITER"  # bare AUTO = Hold
    assert describe_custom_mode(Flavour.PX4, 9 << 16) == "MAIN9"
    assert describe_custom_mode(Flavour.ARDUPILOT, 20) == "GUIDED_NOGPS"
    assert describe_custom_mode(Flavour.ARDUPILOT, 99) == "MODE99"


def test_own_heartbeat_is_an_onboard_controller() -> None:
    hb = wire(codec.encode_heartbeat(), 1, 191)
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert hb.get_srcComponent() == 191


def test_command_and_param_encoders() -> None:
    cmd = wire(codec.encode_command_long(codec.CMD_DO_SET_MODE, (1.0, 6.0, 0.0)))
    assert (cmd.command, cmd.param1, cmd.param2, cmd.param3, cmd.param7) == (176, 1, 6, 0, 0)
    ps = wire(codec.encode_param_set("SIM_STEP_HZ", 50.0))
    assert ps.param_id == "SIM_STEP_HZ" and ps.param_value == 50.0
    with pytest.raises(CodecError, match="1-16 ASCII"):
        codec.encode_param_request_read("A_VERY_LONG_PARAMETER_NAME")


# -- the vehicle's status ----------------------------------------------------------------------
def test_px4_event_decodes_to_plain_words() -> None:
    offboard = wire_mode(Flavour.PX4, FlightMode.OFFBOARD).custom_mode
    sent = px4_events.make_event(
        "commander_failsafe_enter_generic", offboard, px4_events.FAILSAFE_ACTION_POSITION,
        sequence=9, level=px4_events.LOG_CRITICAL,
    )  # fmt: skip
    msg = mavlink.MAVLink_event_message(
        0, 0, sent.id, 5000, sent.sequence, sent.log_levels, list(sent.arguments)
    )
    data = msg.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    assert data[0] == 0xFD and data[7:10] == bytes([410 & 0xFF, 410 >> 8, 0])  # msgid 410
    got = codec.TelemetryDecoder().decode(wire(msg))
    assert isinstance(got, px4_events.Event)
    assert (got.id, got.sequence, got.log_levels) == (sent.id, 9, sent.log_levels)
    assert len(got.arguments) == 40 and got.arguments[:5] == sent.arguments
    assert got.external_level == px4_events.LOG_CRITICAL
    assert got.name == "commander_failsafe_enter_generic"
    assert got.text() == "Failsafe activated: switching to Position mode"
    unknown = mavlink.MAVLink_event_message(0, 0, 0x01ABCDEF, 5000, 10, 0x66, [])
    other = codec.TelemetryDecoder().decode(wire(unknown))
    assert isinstance(other, px4_events.Event) and "0x01ABCDEF" in other.text()


def test_statustext_loses_px4s_trailing_tab() -> None:
    msg = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, b"Failsafe activated\t")
    st = codec.TelemetryDecoder().decode(wire(msg))
    assert isinstance(st, codec.StatusText) and st.text == "Failsafe activated"
    assert st.severity_name == "CRITICAL"


@pytest.mark.parametrize(
    ("wire_state", "expected"),
    [
        (mavlink.MAV_LANDED_STATE_UNDEFINED, None),
        (mavlink.MAV_LANDED_STATE_ON_GROUND, LandedState.ON_GROUND),
        (mavlink.MAV_LANDED_STATE_IN_AIR, LandedState.IN_AIR),
        (mavlink.MAV_LANDED_STATE_TAKEOFF, LandedState.TAKEOFF),
        (mavlink.MAV_LANDED_STATE_LANDING, LandedState.LANDING),
    ],
)
def test_extended_sys_state_landed_state(wire_state: int, expected: LandedState | None) -> None:
    msg = mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_MC, wire_state)
    assert codec.TelemetryDecoder().decode(wire(msg)) == codec.ExtendedState(expected)


def test_home_and_global_position_altitudes() -> None:
    dec = codec.TelemetryDecoder()
    home = mavlink.MAVLink_home_position_message(
        473977420, 85455940, 488_123, 0.0, 0.0, 0.5, [1, 0, 0, 0], 0.0, 0.0, 0.0, 1_000_000
    )
    got = dec.decode(wire(home))
    assert got == codec.HomePosition(altitude_amsl_m=pytest.approx(488.123), down_m=0.5)
    glob = mavlink.MAVLink_global_position_int_message(
        2500, 473977420, 85455940, 491_250, 3_000, 0, 0, -150, 0
    )
    gp = dec.decode(wire(glob))
    assert isinstance(gp, codec.GlobalPosition) and gp.t_boot_s == pytest.approx(2.5)
    assert gp.altitude_amsl_m == pytest.approx(491.25) and gp.relative_altitude_m == 3.0
    assert gp.home_altitude_amsl_m == pytest.approx(488.25)
    # Another system's status is not this vehicle's.
    assert dec.decode(wire(home, src_system=7)) is None


def test_takeoff_land_and_home_request_commands() -> None:
    cmd = wire(codec.encode_command_long(codec.CMD_NAV_TAKEOFF, codec.takeoff_params(491.0)))
    assert cmd.command == 22 and cmd.param1 == 0.0 and cmd.param7 == 491.0  # AMSL for PX4
    assert all(math.isnan(v) for v in (cmd.param4, cmd.param5, cmd.param6))  # yaw, lat, lon
    land = wire(codec.encode_command_long(codec.CMD_NAV_LAND, codec.land_params()))
    assert land.command == 21 and all(
        math.isnan(v) for v in (land.param4, land.param5, land.param6, land.param7)
    )
    req = wire(codec.encode_command_long(codec.CMD_REQUEST_MESSAGE, codec.request_home_params()))
    assert req.command == 512 and req.param1 == 242  # HOME_POSITION

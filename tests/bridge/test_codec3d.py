"""The wire in 3-D on real MAVLink 2 bytes: the plant's 3-D telemetry (roll, yaw, East, the
load's direction in DEBUG_FLOAT_ARRAY LOAD3) into the offboard's 3-D estimate, and the full
quaternion of SET_ATTITUDE_TARGET into roll, pitch, yaw and thrust.

Conventions pinned here: quaternions are [w, x, y, z] (scalar first, Hamilton, NED -> FRD);
a model yaw (North toward West) of +30 deg is NED yaw -30 deg on the wire; roll + = right side
down (thrust toward East = -y); the model's y is -East. Tolerances: float32 on the wire (a
relative 6e-8, so 1e-6 on numbers of order one).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from mavlink_bridge import codec
from mavlink_bridge.autopilot_side import VehicleDecoder, VehicleEncoder
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.modes import Flavour, FlightMode
from mavlink_bridge.vehicle_events import BUNDLE, BUNDLE3, AttitudeSetpoint, Stream
from mavlink_bridge.vehicle_state import VehicleStatus
from mavlink_bridge.wire import LOAD3_ARRAY_NAME
from plant_sim.contact import Contact
from plant_sim.physics import Truth
from plant_sim.plant3d import Truth3dView
from slung_load_model import frames
from slung_load_model.layout3d import S3, cable_from_swing, exact_to_angles, state3

HOVER_N = 49.05
F32 = 1e-6
STATUS = VehicleStatus(Flavour.PX4, FlightMode.OFFBOARD, True, True, False, False)


def scale() -> codec.ThrustScale:
    return codec.ThrustScale(hover_thrust_n=HOVER_N, hover_normalised=0.5)


def wire(msg: Any, src_system: int = 1, src_component: int = 1) -> Any:
    sender = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    data = msg.pack(sender)
    assert data[0] == 0xFD  # MAVLink 2
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(data))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def truth3(roll_deg: float = 4.0, theta_deg: float = -3.0, yaw_deg: float = 30.0) -> Truth3dView:
    """A 3-D truth off every axis: displaced, moving, swinging toward North-West."""
    x3 = state3((1.5, 2.0, 4.0), (0.4, -0.3, 0.1), cable_from_swing(0.5, 0.8), (0.2, 0.3, 0.4))
    roll, theta, yaw = (math.radians(v) for v in (roll_deg, theta_deg, yaw_deg))
    q = frames.attitude3_to_quaternion(roll, theta, frames.yaw_model_to_ned(yaw))
    p3 = exact_to_angles(x3)
    return Truth3dView(
        t_s=1.0,
        state=np.array([x3[0], x3[2], x3[3], x3[5], p3[6], p3[8]]),
        theta_rad=theta,
        theta_rate_rad_s=0.05,
        attitude_q_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        rotor_speeds_rad_s=(100.0, 100.0, 100.0, 100.0),
        thrust_n=HOVER_N,
        tension_n=12.5,
        disturbance=np.zeros(3),
        theta_cmd_rad=0.0,
        thrust_cmd_n=HOVER_N,
        contact=Contact.TAUT,
        exact_state=x3,
        roll_angle_rad=roll,
        yaw_angle_rad=yaw,
        body_rates_frd=(0.1, -0.05, 0.02),
    )


def bundle(vehicle: Any, streams: tuple[Stream, ...], boot_ms: int = 5000) -> codec.StateEstimate:
    enc = VehicleEncoder(mavlink.MAVLink(None, srcSystem=1, srcComponent=1), Flavour.PX4)
    dec = codec.TelemetryDecoder()
    est = None
    for s in streams:
        est = dec.decode(wire(enc.stream(s, vehicle, STATUS, boot_ms)))
    assert isinstance(est, codec.StateEstimate)
    return est


def test_3d_bundle_gives_the_exact_state_and_attitude() -> None:
    t = truth3()
    est = bundle(t, BUNDLE3)
    assert est.bundle_complete and est.load_valid and est.load3_from_vehicle
    np.testing.assert_allclose(est.x3, t.exact_state, rtol=F32, atol=F32)
    assert est.roll_rad == pytest.approx(t.roll_rad, abs=F32)
    assert est.theta_rad == pytest.approx(t.theta_rad, abs=F32)
    assert est.yaw_rad == pytest.approx(t.yaw_rad, abs=F32)
    # the planar fields stay the x-z projection (the planar load vector, LOAD)
    np.testing.assert_allclose(est.x, t.state, rtol=F32, atol=F32)
    assert est.cable_tension_n == pytest.approx(12.5, rel=F32)


def test_frames_on_the_wire_yaw_sign_east_and_quaternion_order() -> None:
    t = truth3(roll_deg=0.0, theta_deg=0.0, yaw_deg=30.0)
    enc = VehicleEncoder(mavlink.MAVLink(None), Flavour.PX4)
    att = wire(enc.stream(Stream.EULER_ANGLES, t, STATUS, 1))
    assert att.yaw == pytest.approx(math.radians(-30.0), abs=F32)  # model +30 = NED -30
    quat = wire(enc.stream(Stream.QUATERNION, t, STATUS, 1))
    # [w, x, y, z]: a pure yaw of -30 deg about NED down = (cos 15, 0, 0, -sin 15)
    expected = (math.cos(math.radians(15)), 0.0, 0.0, -math.sin(math.radians(15)))
    np.testing.assert_allclose([quat.q1, quat.q2, quat.q3, quat.q4], expected, atol=F32)
    pos = wire(enc.stream(Stream.LOCAL_NED, t, STATUS, 1))
    assert pos.y == pytest.approx(-2.0, abs=F32) and pos.vy == pytest.approx(0.3, abs=F32)
    gpi = wire(enc.stream(Stream.GLOBAL_FIX, t, STATUS, 1))
    assert gpi.hdg == 33000  # compass 330 deg, centi-degrees
    load = wire(enc.stream(Stream.LOAD_DIRECTION, t, STATUS, 1))
    assert load.get_type() == "DEBUG_FLOAT_ARRAY" and load.name == LOAD3_ARRAY_NAME
    q_model = t.load_direction
    # data[0:3] = the direction in NED: North = x, East = -y, Down = -z
    np.testing.assert_allclose(load.data[:3], [q_model[0], -q_model[1], -q_model[2]], atol=F32)
    assert load.data[6] == pytest.approx(12.5, rel=F32) and load.time_usec == 1000


def test_a_planar_vehicle_gets_its_cable_in_the_plane() -> None:
    t = Truth(
        t_s=0.0,
        state=np.array([1.0, 3.0, 0.2, -0.1, 0.4, -0.7]),
        theta_rad=0.05,
        theta_rate_rad_s=0.0,
        attitude_q_wxyz=tuple(frames.theta_to_quaternion(0.05)),  # type: ignore[arg-type]
        rotor_speeds_rad_s=(0.0, 0.0, 0.0, 0.0),
        thrust_n=HOVER_N,
        tension_n=10.0,
        disturbance=np.zeros(3),
        theta_cmd_rad=0.0,
        thrust_cmd_n=HOVER_N,
    )
    est = bundle(t, BUNDLE)
    assert est.bundle_complete and not est.load3_from_vehicle
    expected = state3((1.0, 0.0, 3.0), (0.2, 0.0, -0.1), (math.sin(0.4), 0.0, -math.cos(0.4)))
    expected[S3.QDX : S3.QDZ + 1] = (-0.7 * math.cos(0.4), 0.0, -0.7 * math.sin(0.4))
    np.testing.assert_allclose(est.x3, expected, rtol=F32, atol=F32)
    assert est.roll_rad == 0.0 and est.yaw_rad == 0.0


def test_a_lost_load3_leaves_the_bundle_incomplete() -> None:
    """Once the vehicle sends LOAD3, a bundle without its own LOAD3 (same stamp) is not
    complete: lockstep does not answer it, the plant re-sends."""
    t = truth3()
    enc = VehicleEncoder(mavlink.MAVLink(None), Flavour.PX4)
    dec = codec.TelemetryDecoder()
    for s in BUNDLE3:
        dec.decode(wire(enc.stream(s, t, STATUS, 1000)))
    est = None
    for s in BUNDLE3:
        if s is not Stream.LOAD_DIRECTION:
            est = dec.decode(wire(enc.stream(s, t, STATUS, 1020)))
    assert isinstance(est, codec.StateEstimate)
    assert not est.bundle_complete and not est.load3_from_vehicle


@pytest.mark.parametrize(
    ("roll_deg", "theta_deg", "yaw_ned_deg"),
    [(0.0, 0.0, 0.0), (10.0, -5.0, 30.0), (-20.0, 15.0, -120.0), (5.0, 5.0, 179.0)],
)
def test_setpoint3_round_trip_through_the_vehicle_decoder(
    roll_deg: float, theta_deg: float, yaw_ned_deg: float
) -> None:
    roll, theta, yaw = (math.radians(v) for v in (roll_deg, theta_deg, yaw_ned_deg))
    msg, clamped = codec.encode_attitude_target3(roll, theta, yaw, 40.0, scale(), 777)
    got = wire(msg, 1, 191)
    assert not clamped and got.time_boot_ms == 777
    r_frd, pitch_frd, yaw_frd = frames.quaternion_to_euler(list(got.q))
    assert r_frd == pytest.approx(roll, abs=F32)  # roll + = right side down, unchanged
    assert pitch_frd == pytest.approx(-theta, abs=F32)  # theta + = nose down = FRD pitch -
    assert yaw_frd == pytest.approx(yaw, abs=F32)
    back = codec.decode_attitude_target3(got, scale())
    np.testing.assert_allclose(back[:4], (roll, theta, yaw, 40.0), rtol=F32, atol=F32)
    ev = VehicleDecoder(Flavour.PX4).decode(got)
    assert isinstance(ev, AttitudeSetpoint) and ev.q_wxyz is not None
    assert frames.quaternion_to_attitude3(ev.q_wxyz)[2] == pytest.approx(yaw, abs=F32)


def test_setpoint3_at_roll_0_yaw_0_is_the_planar_message() -> None:
    planar, _ = codec.encode_attitude_target(0.2, 45.0, scale(), 99)
    three_d, _ = codec.encode_attitude_target3(0.0, 0.2, 0.0, 45.0, scale(), 99)
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    assert planar.pack(sender) == three_d.pack(mavlink.MAVLink(None, srcSystem=1,
                                                               srcComponent=191))  # fmt: skip


def test_setpoint3_refuses_a_non_finite_yaw() -> None:
    with pytest.raises(codec.CodecError, match="yaw"):
        codec.encode_attitude_target3(0.0, 0.0, math.nan, 40.0, scale(), 1)

"""The offboard's wire for ArduPilot's ways: stream requests, terrain answers, the applied
throttle, position targets and the heading-holding attitude quaternion, as real MAVLink bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavlink_bridge import ardupilot_wire as aw
from mavlink_bridge.codec import FrameParser, TelemetryDecoder, ThrustScale, encode_attitude_target
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.vehicle_readiness import plain_words
from slung_load_model import frames


def roundtrip(msg: object) -> object:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    data = msg.pack(mav)  # type: ignore[attr-defined]
    parsed = FrameParser().parse(bytes(data))
    assert parsed is not None
    return parsed


def test_message_interval_asks_by_id_in_microseconds() -> None:
    p = aw.message_interval_params("ATTITUDE", 50.0)
    assert p == (float(mavlink.MAVLINK_MSG_ID_ATTITUDE), 20000.0)
    msg = roundtrip(aw.encode_request_data_stream(aw.MESSAGE_GROUPS["ATTITUDE"], 49.6))
    assert msg.req_stream_id == mavlink.MAV_DATA_STREAM_EXTRA1  # type: ignore[attr-defined]
    assert msg.req_message_rate == 50 and msg.start_stop == 1  # type: ignore[attr-defined]


def test_terrain_request_is_answered_block_by_block_with_flat_terrain() -> None:
    req_msg = roundtrip(mavlink.MAVLink_terrain_request_message(473977420, 85455940, 100,
                                                                 0b1000_0000_0101))  # fmt: skip
    req = aw.decode("TERRAIN_REQUEST", req_msg)
    assert isinstance(req, aw.TerrainRequest) and req.blocks == [0, 2, 11]
    answers = [roundtrip(m) for m in aw.terrain_answers(req, 488.4)]
    assert [a.gridbit for a in answers] == [0, 2, 11]  # type: ignore[attr-defined]
    for a in answers:
        assert list(a.data) == [488] * 16  # type: ignore[attr-defined]
        assert (a.lat, a.lon, a.grid_spacing) == (473977420, 85455940, 100)  # type: ignore[attr-defined]


def test_applied_throttle_from_attitude_target_and_vfr_hud() -> None:
    at = roundtrip(mavlink.MAVLink_attitude_target_message(1234, 0, [1, 0, 0, 0], 0, 0, 0, 0.424))
    rec = aw.decode("ATTITUDE_TARGET", at)
    assert isinstance(rec, aw.AppliedThrottle) and rec.throttle == pytest.approx(0.424)
    assert rec.t_boot_s == pytest.approx(1.234)
    hud = roundtrip(mavlink.MAVLink_vfr_hud_message(0, 0, 0, 42, 10.0, 0.0))
    rec2 = aw.decode("VFR_HUD", hud)
    assert isinstance(rec2, aw.AppliedThrottle) and rec2.throttle == pytest.approx(0.42)


def test_position_target_in_local_ned_uses_position_velocity_and_yaw() -> None:
    msg = roundtrip(aw.encode_position_target((2.0, 0.0, -3.0), (0.0, 0.0, 0.0), 0.5, 777))
    assert msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED  # type: ignore[attr-defined]
    assert (msg.x, msg.y, msg.z, msg.yaw) == pytest.approx((2.0, 0.0, -3.0, 0.5))  # type: ignore[attr-defined]
    mask = msg.type_mask  # type: ignore[attr-defined]
    assert not mask & mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    assert not mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    assert mask & mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE


@pytest.mark.parametrize("yaw_deg", [0.0, 37.0, 90.0, -150.0])
def test_attitude_at_a_held_heading_tilts_the_thrust_toward_north(yaw_deg: float) -> None:
    """Whatever the heading, theta tilts the thrust toward North by theta (body -z in NED =
    (sin theta, 0, -cos theta)), and the quaternion carries the heading."""
    theta = math.radians(12.0)
    scale = ThrustScale(hover_thrust_n=49.05, hover_normalised=0.42)
    msg, _ = encode_attitude_target(theta, 49.05, scale, 10, yaw_ned_rad=math.radians(yaw_deg))
    q = np.array(roundtrip(msg).q)  # type: ignore[attr-defined]
    w, x, y, z = q
    # body z axis in NED: third column of the rotation matrix of q (body -> NED)
    body_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    assert body_z == pytest.approx([-math.sin(theta), 0.0, math.cos(theta)], abs=1e-6)
    assert frames.quaternion_to_euler(q)[2] == pytest.approx(math.radians(yaw_deg), abs=1e-6)


def test_the_decoder_keeps_the_heading_and_a_position_can_close_the_bundle() -> None:
    dec = TelemetryDecoder(position_closes_bundle=True)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    att = mavlink.MAVLink_attitude_message(1000, 0.0, 0.0, 0.7, 0, 0, 0)
    pos = mavlink.MAVLink_local_position_ned_message(1000, 0, 0, -3, 0, 0, 0)
    assert dec.decode(FrameParser().parse(bytes(att.pack(mav)))) is None
    assert dec.yaw_ned_rad == pytest.approx(0.7)
    est = dec.decode(FrameParser().parse(bytes(pos.pack(mav))))
    assert est is not None and est.x[1] == pytest.approx(3.0)  # type: ignore[union-attr]


def test_arming_refusals_in_plain_words() -> None:
    assert plain_words("PreArm: Need Position Estimate").startswith("its EKF has no position")
    assert "waiting for home" in plain_words("AHRS: waiting for home")
    assert plain_words("Something new") == '"Something new"'

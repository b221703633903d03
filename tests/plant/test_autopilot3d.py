"""The autopilot in 3-D (`Autopilot.command3`): a setpoint's full quaternion is flown as roll,
pitch and yaw; outside OFFBOARD the hold keeps East-West by roll and the heading it had,
tilting the right world direction at any heading. Real events, the real 3-D plant's truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavlink_bridge.modes import Flavour, FlightMode
from mavlink_bridge.vehicle_events import (
    ArmRequest,
    AttitudeSetpoint,
    ModeRequest,
    Peer,
    PositionTarget,
)
from plant_sim.autopilot import Autopilot
from plant_sim.params import ParamStore
from plant_sim.plant3d import Plant3d, Truth3dView
from slung_load_model import default_params, frames, load_scenario

PARAMS = default_params()
GCS = Peer(1, 191)


def _truth(y_m: float = 0.0, yaw_rad: float = 0.0) -> Truth3dView:
    t = Plant3d(PARAMS, load_scenario("hover")).truth()
    x3 = t.exact_state.copy()
    x3[1] = y_m
    return dataclasses.replace(t, exact_state=x3, yaw_angle_rad=yaw_rad)


def _setpoint(roll: float, theta: float, yaw_ned: float, t_ms: int) -> AttitudeSetpoint:
    q = frames.attitude3_to_quaternion(roll, theta, yaw_ned)
    return AttitudeSetpoint(t_ms, tuple(q), 0.5, 1, 1, GCS)


def test_offboard_flies_the_setpoint_roll_pitch_and_yaw() -> None:
    ap = Autopilot(Flavour.PX4, PARAMS, ParamStore(Flavour.PX4))
    truth = _truth()
    roll, theta, yaw_ned = math.radians(8.0), math.radians(-4.0), math.radians(30.0)
    for k in range(7):  # > 1 s of setpoints at 5 Hz: OFFBOARD is available
        assert ap.on_setpoint(_setpoint(roll, theta, yaw_ned, 200 * k), 0.2 * k)
    ap.on_arm(ArmRequest(True, False, GCS, 400), 1.2, truth, True)
    ap.on_mode(ModeRequest(FlightMode.OFFBOARD, "offboard", GCS, 176), 1.2, truth)
    assert ap.engaged
    r, th, yaw, thrust = ap.command3(truth)
    assert (r, th) == pytest.approx((roll, theta), abs=1e-12)
    assert yaw == pytest.approx(-yaw_ned, abs=1e-12)  # model yaw: North toward West
    assert thrust == pytest.approx(PARAMS.physics.hover_thrust_n, rel=1e-12)  # 0.5 = hover


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0])
def test_the_hold_brings_it_back_east_at_any_heading(yaw_deg: float) -> None:
    """Displaced 1 m West (y = +1) from where the hold began: the thrust tilts East (-y)."""
    ap = Autopilot(Flavour.PX4, PARAMS, ParamStore(Flavour.PX4))
    yaw = math.radians(yaw_deg)
    ap.on_arm(ArmRequest(True, False, GCS, 400), 0.0, _truth(yaw_rad=yaw), True)
    ap.command3(_truth(yaw_rad=yaw))  # the hold point: y = 0, this heading
    roll, theta, yaw_cmd, _ = ap.command3(_truth(y_m=1.0, yaw_rad=yaw))
    assert yaw_cmd == pytest.approx(yaw)
    # the world-frame thrust direction of (roll, theta) at this heading
    tilt = frames.rotate_about_z((math.cos(roll) * math.sin(theta), -math.sin(roll), 0.0), yaw)
    assert tilt[1] < 0.0  # toward East
    assert abs(tilt[0]) < 1e-3 * abs(tilt[1]) + 1e-12  # not North or South
    np.testing.assert_allclose(abs(tilt[1]), 0.08, rtol=1e-2)  # HOLD_KP_RAD_PER_M x 1 m


def test_px4_offboard_flies_position_targets_and_they_keep_the_stream() -> None:
    """PX4 OFFBOARD with SET_POSITION_TARGET_LOCAL_NED (the position baseline): the target
    2 m East is flown by the position hold (the thrust tilts East), the targets feed the
    offboard stream (no failsafe), an attitude setpoint takes attitude control back."""
    ap = Autopilot(Flavour.PX4, PARAMS, ParamStore(Flavour.PX4))
    truth = _truth()
    for k in range(7):
        assert ap.on_setpoint(_setpoint(0.0, 0.0, 0.0, 200 * k), 0.2 * k)
    ap.on_arm(ArmRequest(True, False, GCS, 400), 1.2, truth, True)
    ap.on_mode(ModeRequest(FlightMode.OFFBOARD, "offboard", GCS, 176), 1.2, truth)
    assert ap.engaged
    target = PositionTarget((0.0, 2.0, -truth.z_m), (0.0, 0.0, 0.0), True, 1, 1, GCS)
    t_s = 1.2
    for _ in range(30):  # 3 s of targets at 10 Hz, no attitude setpoint
        t_s += 0.1
        assert ap.on_position_target(target, t_s, truth)
        ap.tick(t_s, truth)
    assert ap.mode is FlightMode.OFFBOARD and ap.counters.failsafes == 0
    roll, theta, _, _ = ap.command3(truth)
    assert roll > 0.0  # roll right: toward East
    assert theta == pytest.approx(0.0, abs=1e-12)
    assert ap.counters.position_targets == 30
    assert ap.on_setpoint(_setpoint(math.radians(3.0), 0.0, 0.0, 9000), t_s + 0.05)
    assert ap.command3(truth)[0] == pytest.approx(math.radians(3.0), abs=1e-12)
    bad = PositionTarget(None, (1.0, 0.0, 0.0), False, 1, 1, GCS)
    assert not ap.on_position_target(bad, t_s + 0.1, truth)

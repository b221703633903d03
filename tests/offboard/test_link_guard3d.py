"""The delay guard and the delay compensation with the 3-D prediction (`StatePredictor3d`):
restricted to the x-z plane it is the planar prediction; off the plane it follows the exact
3-D model; the guard judges the cable direction's rate, the compensation predicts with the
3-D commands still on their way."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.controller_api import Command, Command3d
from offboard.delay_compensation import CompensationMode, DelayCompensator3d
from offboard.link_guard import GuardConfig, LinkGuard
from offboard.state_prediction import Segment, StatePredictor, StatePredictor3d
from slung_load_model import default_params
from slung_load_model.dynamics import ModelKind
from slung_load_model.dynamics3d import build_model3d
from slung_load_model.layout3d import S3, state3

PERIOD_S = 0.02
HOVER_N = default_params().physics.hover_thrust_n
HOVER3 = Command3d(0.0, 0.0, HOVER_N)
# a 30-deg swing at azimuth 45 deg with a sideways rate: an elliptical, non-planar swing
SWING3 = state3(
    q=(math.sin(math.radians(30.0)) * math.sqrt(0.5), math.sin(math.radians(30.0)) * math.sqrt(0.5),
       -math.cos(math.radians(30.0))),
    qdot_1_s=(0.3, -0.4, 0.0),
)  # fmt: skip


@pytest.fixture(scope="module")
def predictor3() -> StatePredictor3d:
    return StatePredictor3d(default_params())


def _in_plane(x: float, z: float, vx: float, vz: float, phi: float, omega: float) -> np.ndarray:
    return state3(p_m=(x, 0.0, z), v_m_s=(vx, 0.0, vz), q=(math.sin(phi), 0.0, -math.cos(phi)),
                  qdot_1_s=(omega * math.cos(phi), 0.0, omega * math.sin(phi)))  # fmt: skip


def test_in_the_plane_the_3d_prediction_is_the_planar_one(predictor3: StatePredictor3d) -> None:
    planar = StatePredictor(default_params())
    x = np.array([0.3, 5.0, 0.2, -0.1, math.radians(40.0), 0.5])
    segs = (Segment(0.0, Command(0.1, 52.0)), Segment(0.15, Command(-0.05, 47.0)))
    segs3 = tuple(Segment(s.start_s, Command3d(0.0, s.command.theta_rad, s.command.thrust_n))
                  for s in segs)  # fmt: skip
    a, theta = planar.predict(x, 0.02, segs, 0.4)
    b, (roll, theta3) = predictor3.predict(_in_plane(*x), (0.0, 0.02), segs3, 0.4)
    # the same flow in other coordinates (the angle; the unit vector), each RK4 off the exact
    # flow by its own step error: equal within the planar RK4's error against 0.5 ms steps
    fine, _ = StatePredictor(default_params(), max_step_s=0.0005).predict(x, 0.02, segs, 0.4)
    rk4_error = float(np.max(np.abs(_in_plane(*a) - _in_plane(*fine))))
    assert np.max(np.abs(b - _in_plane(*a))) <= rk4_error
    assert b[S3.Y] == b[S3.VY] == b[S3.QY] == b[S3.QDY] == 0.0
    assert theta3 == theta and roll == 0.0


def test_off_the_plane_the_prediction_follows_the_exact_3d_model(
    predictor3: StatePredictor3d,
) -> None:
    """Against a fine explicit integration of the exact model with the lagged roll and pitch:
    RK4 in 20 ms steps against 0.5 ms ones, over 0.4 s."""
    params = default_params()
    cmds = (Segment(0.0, Command3d(0.1, -0.05, 50.0)), Segment(0.2, Command3d(-0.08, 0.06, 47.0)))
    got, (roll, theta) = predictor3.predict(SWING3, (0.02, -0.01), cmds, 0.4)
    fine, (roll_f, theta_f) = StatePredictor3d(params, max_step_s=0.0005).predict(
        SWING3, (0.02, -0.01), cmds, 0.4
    )
    assert np.max(np.abs(got - fine)) < 1e-3
    assert roll == pytest.approx(roll_f, abs=1e-12) and theta == pytest.approx(theta_f, abs=1e-12)
    # the lag (tau = [mpc] attitude_lag_s) from the measured roll toward each command
    tau = params.mpc.attitude_lag_s
    roll_02 = 0.1 + (0.02 - 0.1) * math.exp(-0.2 / tau)
    assert roll == pytest.approx(-0.08 + (roll_02 + 0.08) * math.exp(-0.2 / tau))
    # on the cable constraint, and the swing really moved out of its plane
    q, qd = got[S3.QX : S3.QZ + 1], got[S3.QDX : S3.QDZ + 1]
    assert float(np.linalg.norm(q)) == pytest.approx(1.0, abs=1e-12)
    assert float(q @ qd) == pytest.approx(0.0, abs=1e-12)
    assert build_model3d(ModelKind.EXACT, params.physics).nx == got.size


def _fly3(predictor3: StatePredictor3d, guard: LinkGuard, n: int, *, kick: float = 0.0,
          rtt_s: float | None = None) -> str:  # fmt: skip
    """n cycles of a 3-D vehicle that follows the model exactly (plus `kick` rad/s of
    unexplained cable rate across the swing, alternating); returns the guard's verdict."""
    x, verdict = SWING3.copy(), ""
    for k in range(n):
        t = k * PERIOD_S
        if rtt_s is not None:
            guard.add_round_trips([rtt_s])
        verdict = guard.on_cycle(t, 100.0 + t, x, (0.0, 0.0), HOVER3, PERIOD_S)
        if verdict:
            return verdict
        x, _ = predictor3.predict(x, (0.0, 0.0), (Segment(0.0, HOVER3),), PERIOD_S)
        x[S3.QDY] += kick * (1 if k % 2 else -1)
    return verdict


def test_a_3d_vehicle_that_follows_the_model_never_trips_one_off_it_does(
    predictor3: StatePredictor3d,
) -> None:
    guard = LinkGuard(GuardConfig(), predictor3)
    assert _fly3(predictor3, guard, 300, rtt_s=0.002) == ""
    assert guard.stats().max_prediction_error_rad_s < 1e-6  # projection rounding only
    cfg = GuardConfig(max_prediction_error_rad_s=0.06, trip_after_s=1.0)
    off = LinkGuard(cfg, predictor3)
    verdict = _fly3(predictor3, off, 500, kick=0.2)
    assert "does not follow the model" in verdict and "for 1.0 s" in verdict
    assert _fly3(predictor3, LinkGuard(cfg, predictor3), 500, kick=0.02) == ""


def test_a_slow_round_trip_trips_the_3d_guard(predictor3: StatePredictor3d) -> None:
    verdict = _fly3(predictor3, LinkGuard(GuardConfig(), predictor3), 200, rtt_s=0.21)
    assert "round trip to the vehicle is 210 ms (limit 160 ms)" in verdict


def test_3d_compensation_predicts_with_the_commands_still_on_their_way(
    predictor3: StatePredictor3d,
) -> None:
    comp = DelayCompensator3d(CompensationMode(fixed_s=0.2), predictor3)
    a, b = Command3d(0.1, 0.05, 52.0), Command3d(-0.1, -0.02, 46.0)
    received = 50.0
    comp.note_sent(received - 0.30, HOVER3)  # acts from -0.11: in effect at the stamp
    comp.note_sent(received - 0.10, a)  # from +0.09
    comp.note_sent(received - 0.05, b)  # from +0.14
    now = received + 0.01  # L = 0.19
    x, attitude = comp.compensate3(SWING3, (0.01, 0.0), received, now, None)
    expect = (Segment(0.0, HOVER3), Segment(0.09, a), Segment(0.14, b))
    want, want_att = predictor3.predict(SWING3, (0.01, 0.0), expect, 0.2)
    assert np.allclose(x, want, atol=1e-12) and attitude == pytest.approx(want_att)
    assert comp.compensated == 1 and comp.last_horizon_s == pytest.approx(0.2)
    with pytest.raises(TypeError):
        comp.compensate(np.zeros(6), 0.0, received, now, None)  # the planar entry is not it
    auto = DelayCompensator3d(CompensationMode(auto=True), predictor3)
    auto.note_sent(received - 0.01, a)
    same, att = auto.compensate3(SWING3, (0.0, 0.0), received, now, None)  # no round trip yet
    assert np.array_equal(same, SWING3) and att == (0.0, 0.0)

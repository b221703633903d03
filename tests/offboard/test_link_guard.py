"""The delay guard's pieces (running minimum, excess-delay estimator, prediction error,
persistence) and the known-delay compensation, on synthetic inputs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.controller_api import Command
from offboard.delay_compensation import CompensationMode, DelayCompensator
from offboard.link_guard import (
    ROUND_TRIP_LIMIT_S,
    DelayEstimator,
    GuardConfig,
    LinkGuard,
    RunningMinimum,
)
from offboard.state_prediction import Segment, StatePredictor
from slung_load_model import default_params

PERIOD_S = 0.02
HOVER = Command(theta_rad=0.0, thrust_n=default_params().physics.hover_thrust_n)
SWING = np.array([0.0, 0.0, 0.0, 0.0, math.radians(30.0), 0.0])


@pytest.fixture(scope="module")
def predictor() -> StatePredictor:
    return StatePredictor(default_params())


def test_running_minimum_forgets_what_left_its_window() -> None:
    m = RunningMinimum(window_s=10.0)
    assert m.push(0.0, 5.0) == 5.0
    assert m.push(1.0, 3.0) == 3.0
    assert m.push(2.0, 4.0) == 3.0
    assert m.push(10.5, 6.0) == 3.0  # 1.0 is still inside (10.5 - 10)
    assert m.push(11.5, 7.0) == 4.0  # 3.0 (t = 1) left; 4.0 (t = 2) is the oldest minimum
    assert m.push(12.5, 8.0) == 6.0
    assert len(m) <= 3  # bounded by the window's monotone run, not by the samples


def test_delay_estimator_sees_excess_delay_not_the_offset() -> None:
    est = DelayEstimator(window_s=30.0, calibration_s=3.0)
    offset = 1234.5  # the two clocks' offset: invisible
    for k in range(200):  # 4 s at 50 Hz with 10 ms of one-way delay: the clock rate is 1
        t = k * PERIOD_S
        assert est.observe(t, t + offset + 0.010) == pytest.approx(0.0, abs=1e-9)
    assert est.active and est.clock_rate == pytest.approx(1.0)
    for k in range(200, 300):  # the link slows down by 80 ms
        t = k * PERIOD_S
        excess = est.observe(t, t + offset + 0.090)
    assert excess == pytest.approx(0.080, abs=1e-9)
    assert est.max_excess_s == pytest.approx(0.080, abs=1e-9)
    for k in range(300, 300 + 50 * 31):  # 31 s later the slow link is the new normal
        t = k * PERIOD_S
        excess = est.observe(t, t + offset + 0.090)
    assert excess == pytest.approx(0.0, abs=1e-9)


def test_a_clock_at_another_rate_switches_the_excess_delay_off() -> None:
    """An autopilot clock at half speed drifts 0.5 s per second against ours: not delay."""
    est = DelayEstimator(calibration_s=3.0)
    for k in range(500):
        wall = k * PERIOD_S
        assert est.observe(0.5 * wall, wall) == 0.0
    assert est.clock_rate == pytest.approx(0.5) and not est.active


def test_the_prediction_matches_a_finer_integration(predictor: StatePredictor) -> None:
    fine = StatePredictor(default_params(), max_step_s=0.001)
    segs = (Segment(0.0, Command(0.1, 52.0)), Segment(0.15, Command(-0.05, 47.0)))
    a, theta_a = predictor.predict(SWING, 0.0, segs, 0.4)
    b, theta_b = fine.predict(SWING, 0.0, segs, 0.4)
    # RK4 error ~ h^4: 20 ms steps against 1 ms ones over 0.4 s
    assert np.max(np.abs(a - b)) < 1e-3
    assert theta_a == pytest.approx(theta_b, abs=1e-12)
    # the pitch lag: tau = 0.1 s, 0.25 s after the second command
    tau = default_params().mpc.attitude_lag_s
    theta_015 = 0.1 * (1 - math.exp(-0.15 / tau))
    assert theta_a == pytest.approx(-0.05 + (theta_015 + 0.05) * math.exp(-0.25 / tau))
    same, th = predictor.predict(SWING, 0.2, segs, 0.0)
    assert np.array_equal(same, SWING) and th == 0.2


def _fly(predictor: StatePredictor, guard: LinkGuard, n: int, *, kick: float = 0.0,
         rtt_s: float | None = None) -> str:  # fmt: skip
    """n cycles of a vehicle that follows the model exactly (plus `kick` rad/s of
    unexplained load rate every cycle); returns the guard's verdict."""
    x, verdict = SWING.copy(), ""
    for k in range(n):
        t = k * PERIOD_S
        if rtt_s is not None:
            guard.add_round_trips([rtt_s])
        verdict = guard.on_cycle(t, 100.0 + t, x, 0.0, HOVER, PERIOD_S)
        if verdict:
            return verdict
        x, _ = predictor.predict(x, 0.0, (Segment(0.0, HOVER),), PERIOD_S)
        x[5] += kick * (1 if k % 2 else -1)
    return verdict


def test_a_vehicle_that_follows_the_model_on_a_fast_link_never_trips(
    predictor: StatePredictor,
) -> None:
    guard = LinkGuard(GuardConfig(), predictor)
    assert _fly(predictor, guard, 300, rtt_s=0.002) == ""
    s = guard.stats()
    assert s.max_prediction_error_rad_s < 1e-6 and s.tripped == ""
    assert s.round_trip_s == pytest.approx(0.002)


def test_a_vehicle_off_the_model_trips_after_the_persistence(predictor: StatePredictor) -> None:
    cfg = GuardConfig(max_prediction_error_rad_s=0.06, trip_after_s=1.0)
    guard = LinkGuard(cfg, predictor)
    verdict = _fly(predictor, guard, 500, kick=0.2)
    assert "does not follow the model" in verdict and "for 1.0 s" in verdict
    assert guard.stats().max_prediction_error_rad_s > 0.06
    # below the limit: never
    calm = LinkGuard(cfg, predictor)
    assert _fly(predictor, calm, 500, kick=0.02) == ""


def test_a_slow_round_trip_trips_with_the_limit_of_the_mode(predictor: StatePredictor) -> None:
    slow = ROUND_TRIP_LIMIT_S[False] + 0.05
    guard = LinkGuard(GuardConfig(), predictor)
    verdict = _fly(predictor, guard, 200, rtt_s=slow)
    assert "round trip to the vehicle is 210 ms (limit 160 ms)" in verdict
    # with the delay compensation, the same round trip is within its limit
    compensated = LinkGuard(GuardConfig(), predictor, compensated=True)
    assert _fly(predictor, compensated, 200, rtt_s=slow) == ""
    # disabled: measured, never tripped
    off = LinkGuard(GuardConfig(enabled=False), predictor)
    assert _fly(predictor, off, 200, rtt_s=1.0) == "" and off.stats().round_trip_s == 1.0


def test_a_short_excursion_does_not_trip(predictor: StatePredictor) -> None:
    """Persistence: 0.5 s over the limit, then back, then 0.5 s again: never 1 s in a row."""
    guard = LinkGuard(GuardConfig(), predictor)
    verdict, x = "", SWING.copy()
    for k in range(350):  # calibrated on 4 s of a steady link, then the excursions
        t = k * PERIOD_S
        late = 0.3 if (225 <= k < 250 or 275 <= k < 300) else 0.0
        verdict = verdict or guard.on_cycle(t, 100.0 + t + late, x, 0.0, HOVER, PERIOD_S)
        x, _ = predictor.predict(x, 0.0, (Segment(0.0, HOVER),), PERIOD_S)
    assert verdict == "" and guard.stats().max_excess_delay_s == pytest.approx(0.3)
    # the same lateness for longer trips it, on the delay
    guard = LinkGuard(GuardConfig(), predictor)
    for k in range(350):
        t = k * PERIOD_S
        late = 0.3 if k >= 225 else 0.0
        verdict = verdict or guard.on_cycle(t, 100.0 + t + late, x, 0.0, HOVER, PERIOD_S)
        x, _ = predictor.predict(x, 0.0, (Segment(0.0, HOVER),), PERIOD_S)
    assert "telemetry arrives 300 ms later than its best (limit 100 ms) for 1.0 s" in verdict


def test_compensation_modes_parse() -> None:
    assert CompensationMode.parse("auto").auto and CompensationMode.parse("off").off
    assert CompensationMode.parse("120").fixed_s == pytest.approx(0.12)
    assert CompensationMode.parse("80ms").fixed_s == pytest.approx(0.08)
    for bad in ("soon", "-5", "5000"):
        with pytest.raises(ValueError):
            CompensationMode.parse(bad)


def test_compensation_predicts_with_the_commands_still_on_their_way(
    predictor: StatePredictor,
) -> None:
    comp = DelayCompensator(CompensationMode(fixed_s=0.2), predictor)
    a, b = Command(0.1, 52.0), Command(-0.1, 46.0)
    received = 50.0
    comp.note_sent(received - 0.30, HOVER)  # acts from -0.30 + L = -0.11: in effect at t_k
    comp.note_sent(received - 0.10, a)  # from +0.09
    comp.note_sent(received - 0.05, b)  # from +0.14
    now = received + 0.01  # 10 ms spent so far: L = 0.19
    x, theta = comp.compensate(SWING, 0.0, received, now, None)
    expect = (Segment(0.0, HOVER), Segment(0.09, a), Segment(0.14, b))
    got = comp.segments(received, 0.19, 0.2)
    assert [s.command for s in got] == [s.command for s in expect]
    assert [s.start_s for s in got] == pytest.approx([s.start_s for s in expect])
    want, want_theta = predictor.predict(SWING, 0.0, expect, 0.2)
    assert np.allclose(x, want, atol=1e-12) and theta == pytest.approx(want_theta)
    assert comp.last_horizon_s == pytest.approx(0.2) and comp.compensated == 1
    # off: the measurement itself; auto before any round trip: nothing to predict with
    assert comp.horizon_s(received, now, None) == pytest.approx(0.2)
    auto = DelayCompensator(CompensationMode(auto=True), predictor)
    auto.note_sent(received - 0.01, a)
    same, _ = auto.compensate(SWING, 0.0, received, now, None)
    assert np.array_equal(same, SWING)
    auto.note_solve(0.004)
    assert auto.horizon_s(received, now, 0.1) == pytest.approx(0.1 + 0.01 + 0.004)

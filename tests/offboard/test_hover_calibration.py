"""The in-flight hover-throttle calibration: steady samples only, the parameter not trusted."""

from __future__ import annotations

import math

import pytest

from offboard.hover_calibration import MIN_SAMPLES, HoverThrottleMeter


def test_the_measured_mean_beats_a_lagging_parameter() -> None:
    """ArduCopter SITL with a 0.5 kg payload: flown at 0.424, MOT_THST_HOVER read 0.39."""
    meter = HoverThrottleMeter()
    for k in range(50):
        wobble = 0.002 * math.sin(k)
        assert meter.add(0.424 + wobble, vz_m_s=0.02, tilt_rad=0.01, reported_by="ATTITUDE_TARGET")
    cal = meter.result("MOT_THST_HOVER", 0.39)
    assert cal is not None and cal.measured
    assert cal.hover_throttle == pytest.approx(0.424, abs=0.001)
    assert cal.samples == 50
    assert "+8.7 %" in cal.describe()


def test_climbing_or_tilted_samples_do_not_count() -> None:
    meter = HoverThrottleMeter()
    assert not meter.add(0.6, vz_m_s=1.0, tilt_rad=0.0, reported_by="VFR_HUD")
    assert not meter.add(0.5, vz_m_s=0.0, tilt_rad=math.radians(10), reported_by="VFR_HUD")
    assert not meter.add(math.nan, vz_m_s=0.0, tilt_rad=0.0, reported_by="VFR_HUD")
    assert meter.rejected == 3


def test_too_few_samples_fall_back_to_the_parameter_said_so() -> None:
    meter = HoverThrottleMeter()
    for _ in range(MIN_SAMPLES - 1):
        meter.add(0.42, 0.0, 0.0, "ATTITUDE_TARGET")
    cal = meter.result("MOT_THST_HOVER", 0.39)
    assert cal is not None and not cal.measured
    assert cal.hover_throttle == 0.39
    assert "not measured" in cal.describe()
    assert meter.result("MOT_THST_HOVER", None) is None


def test_an_override_wins() -> None:
    meter = HoverThrottleMeter()
    for _ in range(20):
        meter.add(0.42, 0.0, 0.0, "ATTITUDE_TARGET")
    cal = meter.result("MPC_THR_HOVER", 0.5, override=0.45)
    assert cal is not None and cal.hover_throttle == 0.45 and cal.source == "--hover-thrust"


def test_a_settling_climb_does_not_bias_the_hover_throttle() -> None:
    """The take-off's settling: a vehicle slowing its climb (decelerating at 0.054 m/s^2, as
    ArduCopter's flavour did over its 2.3 s calibration window) flies below its hover throttle;
    the mean vertical acceleration is taken out of the mean (thrust ~ g + a)."""
    true_hover, g, accel = 0.424, 9.81, -0.054
    meter = HoverThrottleMeter(g)
    for k in range(115):
        t = 0.02 * k
        vz = 0.08 + accel * t
        meter.add(true_hover * (g + accel) / g, vz, 0.0, "ATTITUDE_TARGET", t_s=t)
    cal = meter.result("MOT_THST_HOVER", 0.39)
    assert cal is not None and cal.measured
    uncorrected = true_hover * (g + accel) / g  # what the plain mean read: 0.4217
    assert abs(uncorrected - true_hover) > 0.002
    assert cal.hover_throttle == pytest.approx(true_hover, rel=1e-6)
    assert cal.accel_m_s2 == pytest.approx(accel, rel=1e-6)
    assert "corrected for a mean vertical acceleration of -0.054" in cal.describe()


def test_untimed_samples_are_not_corrected() -> None:
    meter = HoverThrottleMeter()
    for k in range(20):
        meter.add(0.42, 0.1 - 0.01 * k, 0.0, "ATTITUDE_TARGET")
    cal = meter.result("MOT_THST_HOVER", 0.39)
    assert cal is not None and cal.hover_throttle == pytest.approx(0.42) and cal.accel_m_s2 == 0.0

"""The payload load source: time alignment, the 10 Hz predictor, slack-line detection.

Records are built as the codec decodes GLOBAL_POSITION_INT (lat/lon in degrees, altitude AMSL,
NED velocities); truths come from the pendulum integrated independently (scipy, tight
tolerances), so the tolerances below are the prediction's, not the test's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavlink_bridge.codec import GlobalPosition, StateEstimate
from offboard.errors import ConfigurationError
from offboard.load_sources import LoadSourceKind, check_load_source
from offboard.load_sources.geodesy import EARTH_RADIUS_M
from offboard.load_sources.payload import (
    MAX_HORIZON_S,
    SLACK_TOLERATED_S,
    PayloadLoadSource,
    pendulum_rates,
    predict_cable,
)

LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0
G = 9.81
CABLE_M = 1.5
PAYLOAD_SYSID = 2


def record(system: int, t_s: float, p_ned: np.ndarray, v_ned: np.ndarray) -> GlobalPosition:
    lat = LAT0 + math.degrees(p_ned[0] / EARTH_RADIUS_M)
    lon = LON0 + math.degrees(p_ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(LAT0))))
    alt = ALT0 - p_ned[2]
    return GlobalPosition(
        t_boot_s=t_s,
        altitude_amsl_m=alt,
        relative_altitude_m=alt - ALT0,
        latitude_deg=lat,
        longitude_deg=lon,
        v_ned_m_s=(float(v_ned[0]), float(v_ned[1]), float(v_ned[2])),
        system_id=system,
        component_id=1 if system == 1 else 35,
    )


def bundle(t_s: float) -> StateEstimate:
    return StateEstimate(
        t_boot_s=t_s,
        t_boot_us=round(t_s * 1e6),
        stamp_ms=round(t_s * 1e3),
        x=np.array([0.0, 5.0, 0.0, 0.0, math.nan, math.nan]),
        theta_rad=0.0,
        cable_tension_n=math.nan,
        attitude_age_s=0.0,
        position_age_s=0.0,
        load_age_s=math.inf,
        load_valid=False,
        bundle_complete=False,
    )


def source() -> PayloadLoadSource:
    return PayloadLoadSource(PAYLOAD_SYSID, cable_length_m=CABLE_M, gravity_m_s2=G)


def swinging(t_end_s: float, phi0_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """A planar pendulum on a fixed pivot: times and (phi, omega), integrated tightly."""

    def f(_t: float, y: np.ndarray) -> list[float]:
        return [y[1], -G / CABLE_M * math.sin(y[0])]

    t = np.arange(0.0, t_end_s + 1e-9, 0.002)
    sol = solve_ivp(f, (0.0, t_end_s), [phi0_rad, 0.0], t_eval=t, rtol=1e-11, atol=1e-12)
    return t, sol.y.T


def load_ned(phi: float, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """The load's NED offset and velocity from the pivot (model x = North, z up)."""
    p = CABLE_M * np.array([math.sin(phi), 0.0, math.cos(phi)])  # down = l cos phi
    v = CABLE_M * omega * np.array([math.cos(phi), 0.0, -math.sin(phi)])
    return p, v


def test_streams_aligned_in_time_for_a_moving_vehicle() -> None:
    """The vehicle flies North at 3 m/s with the load hanging straight below; payload samples
    arrive 120 ms late. Paired with the vehicle's position of the same instant the cable is
    vertical; paired with the newest vehicle position it would lean 13 deg."""
    src = source()
    v = np.array([3.0, 0.0, 0.0])
    for k in range(101):
        t = k * 0.02
        src.on_position(record(1, t, v * t, v), received_s=100.0 + t)
        if k % 5 == 0 and t >= 0.12:
            tp = t - 0.12  # the payload sample of 120 ms ago arrives now
            src.on_position(record(PAYLOAD_SYSID, tp, v * tp + [0, 0, CABLE_M], v), 100.0 + t)
    out = src.fill(bundle(2.0))
    assert out.load_valid
    assert src.stats().clock == "shared"
    # a straight hanging line stays straight: only the flat-earth rounding is left
    assert abs(out.x[4]) < 1e-6
    assert abs(out.x[5]) < 1e-6
    lean_if_unaligned = math.degrees(math.atan2(3.0 * 0.12, CABLE_M))
    assert lean_if_unaligned > 10.0


def test_a_payload_with_its_own_clock_is_mapped_onto_the_vehicle_clock() -> None:
    """A payload booted 250 s earlier than the vehicle: its stamps are mapped by the least
    delayed sample, so the swing reads as with a shared clock (within the jitter, 5 ms)."""
    t, y = swinging(4.0, math.radians(25.0))
    results = []
    for payload_clock_offset in (0.0, 250.0):
        src = source()
        for k in range(0, len(t), 10):  # vehicle at 50 Hz, hovering at 5 m
            ti = t[k]
            src.on_position(record(1, ti, np.array([0.0, 0.0, -5.0]), np.zeros(3)), 50.0 + ti)
            if k % 50 == 0 and ti > 0.2:
                # sent at ti, received 30-35 ms later (jitter), stamped on the payload's clock
                p, v = load_ned(*y[k])
                delay = 0.030 + 0.005 * ((k // 50) % 2)
                src.on_position(
                    record(PAYLOAD_SYSID, ti + payload_clock_offset, p + [0, 0, -5.0], v),
                    50.0 + ti + delay,
                )
        results.append((src.fill(bundle(t[-1])), src.stats()))
    (shared, s_stats), (mapped, m_stats) = results
    assert s_stats.clock == "shared"
    assert m_stats.clock.startswith("mapped")
    truth_phi = y[-1][0]
    assert shared.x[4] == pytest.approx(truth_phi, abs=1e-6)
    # mapped: the offset carries the least delay (30 ms): the sample is predicted 30 ms too
    # little, so the error is at most omega_max * 30 ms
    omega_max = float(np.max(np.abs(y[:, 1])))
    assert abs(mapped.x[4] - truth_phi) <= omega_max * 0.031


def test_predictor_carries_a_delayed_10_hz_sample_to_the_bundle_time() -> None:
    """A 30 deg swing sampled at 10 Hz; each 20 ms bundle is filled from the newest sample
    (0-100 ms old). Predicted with the pendulum, the angle is right to 1e-4 rad (RK4 at 10 ms
    steps); held, it is off by up to omega * 100 ms."""
    t, y = swinging(3.0, math.radians(30.0))
    src = source()
    worst_predicted, worst_held = 0.0, 0.0
    newest_sample = None
    for k in range(len(t)):
        ti = t[k]
        if k % 10 == 0:
            src.on_position(record(1, ti, np.array([0.0, 0.0, -5.0]), np.zeros(3)), ti)
        if k % 50 == 0:
            p, v = load_ned(*y[k])
            src.on_position(record(PAYLOAD_SYSID, ti, p + [0, 0, -5.0], v), ti)
            newest_sample = y[k]
        if k % 10 == 5 and ti > 0.5 and newest_sample is not None:
            out = src.fill(bundle(ti))
            assert out.load_valid
            worst_predicted = max(worst_predicted, abs(out.x[4] - y[k][0]))
            worst_held = max(worst_held, abs(newest_sample[0] - y[k][0]))
    assert worst_predicted < 1e-4
    assert worst_held > 0.1  # the predictor matters: a held sample is off by > 5 deg


def test_prediction_conserves_the_pendulum_energy() -> None:
    q = np.array([math.sin(0.5), 0.0, -math.cos(0.5)])
    qd = 1.2 * np.array([math.cos(0.5), 0.0, math.sin(0.5)])
    q2, qd2 = predict_cable(q, qd, np.zeros(3), 0.4, gravity_m_s2=G, cable_m=CABLE_M)

    def energy(q: np.ndarray, qd: np.ndarray) -> float:
        return 0.5 * CABLE_M**2 * float(qd @ qd) + G * CABLE_M * float(q[2])

    assert abs(float(np.linalg.norm(q2)) - 1.0) < 1e-12
    assert abs(float(q2 @ qd2)) < 1e-12
    assert energy(q2, qd2) == pytest.approx(energy(q, qd), rel=1e-6)
    # a pivot accelerating North swings the hanging load South (phi grows negative)
    a = pendulum_rates(np.array([0.0, 0.0, -1.0]), np.zeros(3), np.array([2.0, 0, 0]), G, CABLE_M)
    assert a[0] == pytest.approx(-2.0 / CABLE_M)


def test_slack_line_detected_brief_slack_tolerated_long_slack_is_no_load() -> None:
    """The payload 1.0 m below the vehicle on a 1.5 m line: slack. For up to 0.5 s (the
    elastic line bouncing) the measured direction is kept; slack for longer (resting on the
    ground) the load counts as lost; taut again at 1.5 m, it is back."""
    said: list[str] = []
    src = PayloadLoadSource(PAYLOAD_SYSID, cable_length_m=CABLE_M, gravity_m_s2=G, say=said.append)
    t = 0.0
    for k in range(60):
        t = k * 0.02
        src.on_position(record(1, t, np.array([0.0, 0.0, -1.2]), np.zeros(3)), t)
        if k % 5 == 0 and k >= 15:  # 10 Hz payload samples from t = 0.3 s, 1.0 m below
            src.on_position(record(PAYLOAD_SYSID, t, np.array([0.0, 0.0, -0.2]), np.zeros(3)), t)
        if k == 30:  # slack for 0.3 s: tolerated
            brief = src.fill(bundle(t + 0.01))
            assert brief.load_valid and brief.x[4] == pytest.approx(0.0, abs=1e-6)
            assert src.latest is not None and src.latest.slack
            assert src.latest.distance_m == pytest.approx(1.0, abs=1e-6)
    lost = src.fill(bundle(t + 0.01))  # slack for 0.85 s
    assert not lost.load_valid
    assert src.latest is not None and src.latest.slack_for_s > SLACK_TOLERATED_S
    for k in range(60, 80):
        t = k * 0.02
        src.on_position(record(1, t, np.array([0.0, 0.0, -1.8]), np.zeros(3)), t)
    src.on_position(record(PAYLOAD_SYSID, t, np.array([0.0, 0.0, -0.3]), np.zeros(3)), t)
    taut = src.fill(bundle(t + 0.02))
    assert taut.load_valid
    assert taut.x[4] == pytest.approx(0.0, abs=1e-6)
    stats = src.stats()
    assert stats.slack_samples == 9 and stats.slack_episodes == 1
    assert stats.line_length_mean_m == pytest.approx(1.5, abs=1e-6)
    assert any("slack line" in s for s in said) and any("taut again" in s for s in said)


def test_an_old_sample_is_not_used() -> None:
    src = source()
    for k in range(60):
        t = k * 0.02
        src.on_position(record(1, t, np.array([0.0, 0.0, -5.0]), np.zeros(3)), t)
    src.on_position(record(PAYLOAD_SYSID, 0.1, np.array([0.0, 0.0, -3.5]), np.zeros(3)), 0.1)
    assert src.fill(bundle(0.1 + MAX_HORIZON_S * 0.9)).load_valid
    assert not src.fill(bundle(0.1 + MAX_HORIZON_S * 1.1)).load_valid


def test_other_systems_and_positions_before_the_vehicle_are_ignored() -> None:
    src = source()
    src.on_position(record(PAYLOAD_SYSID, 0.0, np.array([0, 0, -3.5]), np.zeros(3)), 0.0)
    src.on_position(record(7, 0.0, np.array([0, 0, -3.5]), np.zeros(3)), 0.0)
    assert src.stats().unusable_samples == 1
    assert src.stats().payload_samples == 1
    assert not src.fill(bundle(0.05)).load_valid


def test_load_source_choices() -> None:
    check_load_source(LoadSourceKind.MESSAGE, None)
    check_load_source(LoadSourceKind.PAYLOAD, 2)
    check_load_source(LoadSourceKind.ESTIMATE, None)  # the estimator flies (issue 12)
    with pytest.raises(ConfigurationError, match="only used"):
        check_load_source(LoadSourceKind.ESTIMATE, 2)
    with pytest.raises(ConfigurationError, match="--payload-sysid"):
        check_load_source(LoadSourceKind.PAYLOAD, None)
    with pytest.raises(ConfigurationError, match="only used"):
        check_load_source(LoadSourceKind.MESSAGE, 2)

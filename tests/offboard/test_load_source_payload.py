"""The payload load source: time alignment, the 10 Hz predictor, slack-line detection; in
3-D the cable direction and rate (model frame NWU) from a known load position and motion.

Records are built as the codec decodes GLOBAL_POSITION_INT (lat/lon in degrees, altitude AMSL,
NED velocities); truths come from the pendulum integrated independently (scipy, tight
tolerances), so the tolerances below are the prediction's, not the test's.
"""

from __future__ import annotations

import dataclasses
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
from slung_load_model.frames import compass_to_model_rad, model3_to_ned, ned_to_model3
from slung_load_model.layout3d import S3, cable_from_swing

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
    check_load_source(LoadSourceKind.ESTIMATE, 2)  # ... and fuses the payload's position
    check_load_source(LoadSourceKind.ESTIMATE, 2, fuse_payload=False)
    with pytest.raises(ConfigurationError, match="--payload-sysid"):
        check_load_source(LoadSourceKind.PAYLOAD, None)
    with pytest.raises(ConfigurationError, match="only used"):
        check_load_source(LoadSourceKind.MESSAGE, 2)
    with pytest.raises(ConfigurationError, match="--fuse-payload is only used"):
        check_load_source(LoadSourceKind.PAYLOAD, 2, fuse_payload=False)


# -- 3-D: the cable direction and rate in the model frame (x North, y West, z up) ------------
def bundle3(t_s: float, p_ned: np.ndarray) -> StateEstimate:
    """A vehicle bundle whose 3-D state has the vehicle's position and no cable yet."""
    x3 = np.full(12, math.nan)
    x3[0:3] = ned_to_model3(*p_ned)
    x3[3:6] = 0.0
    return dataclasses.replace(bundle(t_s), x3=x3)


def conical(t_s: float, swing_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """The conical pendulum on a fixed pivot (an exact solution of the taut line: the load
    circles at w^2 = g / (l cos swing)): q and q' in the model frame at `t_s`."""
    w = math.sqrt(G / (CABLE_M * math.cos(swing_rad)))
    s, c = math.sin(swing_rad), math.cos(swing_rad)
    q = np.array([s * math.cos(w * t_s), s * math.sin(w * t_s), -c])
    qd = w * s * np.array([-math.sin(w * t_s), math.cos(w * t_s), 0.0])
    return q, qd


def ned_array(v_model: np.ndarray) -> np.ndarray:
    ned = model3_to_ned(*(float(c) for c in v_model))
    return np.array([ned.north_m, ned.east_m, ned.down_m])


def payload_record(t_s: float, p_vehicle_ned: np.ndarray, v_vehicle_ned: np.ndarray,
                   q: np.ndarray, qd: np.ndarray) -> GlobalPosition:  # fmt: skip
    """The payload's GLOBAL_POSITION_INT for a model-frame cable (q, q') below a vehicle."""
    p = p_vehicle_ned + CABLE_M * ned_array(q)
    v = v_vehicle_ned + CABLE_M * ned_array(qd)
    return record(PAYLOAD_SYSID, t_s, p, v)


def test_a_known_load_position_gives_the_known_3d_cable_direction() -> None:
    """The load 1.5 m from the vehicle at 30 deg from hanging toward North-East (bearing 45
    deg): in the model frame (y West) q = (sin 30 cos 45, -sin 30 sin 45, -cos 30); the
    planar phi is its projection on x-z. Only the flat-earth rounding is left (1e-6)."""
    src = source()
    p_vehicle = np.array([10.0, -4.0, -5.0])
    for k in range(11):
        src.on_position(record(1, k * 0.02, p_vehicle, np.zeros(3)), k * 0.02)
    swing, bearing = math.radians(30.0), math.radians(45.0)
    s, c = math.sin(swing), math.cos(swing)
    offset_ned = CABLE_M * np.array([s * math.cos(bearing), s * math.sin(bearing), c])
    src.on_position(record(PAYLOAD_SYSID, 0.2, p_vehicle + offset_ned, np.zeros(3)), 0.2)
    out = src.fill(bundle3(0.2, p_vehicle))
    q_expected = cable_from_swing(swing, compass_to_model_rad(45.0))
    assert q_expected[1] < 0.0  # East is -y
    assert out.load_valid and not out.load3_from_vehicle
    np.testing.assert_allclose(out.x3[S3.QX : S3.QZ + 1], q_expected, atol=1e-6)
    np.testing.assert_allclose(out.x3[S3.QDX : S3.QDZ + 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(out.x3[0:3], ned_to_model3(*p_vehicle))  # untouched
    assert out.x[4] == pytest.approx(math.atan2(q_expected[0], -q_expected[2]), abs=1e-6)


def test_3d_cable_rate_matches_the_finite_difference_of_the_direction() -> None:
    """A load circling (conical pendulum) below a vehicle that flies East at 2 m/s: the
    source's q' (from the relative velocity) against the central difference of its own q
    at samples 2 ms apart. The difference's error is |q'''| h^2 / 6 ~ w^3 h^2 / 6 < 1e-5."""
    src = source()
    v_vehicle = np.array([0.0, 2.0, 0.0])
    swing = math.radians(25.0)
    h = 0.002
    for k in range(31):
        t = k * 0.01
        src.on_position(record(1, t, v_vehicle * t + [0, 0, -5.0], v_vehicle), t)
    qs = {}
    for t in (0.2 - h, 0.2, 0.2 + h):
        q, qd = conical(t, swing)
        src.on_position(payload_record(t, v_vehicle * t + [0, 0, -5.0], v_vehicle, q, qd), t)
        out = src.fill(bundle3(t, v_vehicle * t + [0, 0, -5.0]))  # horizon 0: no prediction
        assert out.load_valid
        qs[t] = (out.x3[S3.QX : S3.QZ + 1], out.x3[S3.QDX : S3.QDZ + 1])
    q_minus, q_plus = qs[0.2 - h][0], qs[0.2 + h][0]
    finite_difference = (q_plus - q_minus) / (2 * h)
    np.testing.assert_allclose(qs[0.2][1], finite_difference, atol=1e-5)
    # and both are the conical pendulum's own rate
    np.testing.assert_allclose(qs[0.2][1], conical(0.2, swing)[1], atol=1e-6)


def test_3d_prediction_carries_a_circling_load_forward() -> None:
    """A conical pendulum sampled once, the bundle 100 ms later: the 3-D pendulum predictor
    lands on the circle (RK4 at 10 ms: 1e-5); the sample held would be off by w s 100 ms."""
    src = source()
    swing = math.radians(35.0)
    for k in range(31):
        src.on_position(record(1, k * 0.01, np.array([0.0, 0.0, -5.0]), np.zeros(3)), k * 0.01)
    q, qd = conical(0.2, swing)
    src.on_position(payload_record(0.2, np.array([0.0, 0.0, -5.0]), np.zeros(3), q, qd), 0.2)
    out = src.fill(bundle3(0.3, np.array([0.0, 0.0, -5.0])))
    q_true, qd_true = conical(0.3, swing)
    np.testing.assert_allclose(out.x3[S3.QX : S3.QZ + 1], q_true, atol=1e-5)
    np.testing.assert_allclose(out.x3[S3.QDX : S3.QDZ + 1], qd_true, atol=1e-4)
    assert float(np.linalg.norm(q - q_true)) > 0.1  # the prediction matters


def test_3d_slack_line_brief_keeps_the_direction_long_is_no_cable() -> None:
    """The payload 1.0 m from the vehicle toward South-West on a 1.5 m line: slack. Briefly,
    the measured 3-D direction is kept; for longer than SLACK_TOLERATED_S the 3-D cable is
    NaN (the loop holds) and the load counts as lost."""
    src = source()
    p_vehicle = np.array([0.0, 0.0, -1.2])
    offset_ned = np.array([-0.5, -0.5, math.sqrt(1.0 - 0.5)])  # 1.0 m toward SW and down
    q_expected = np.array(ned_to_model3(*offset_ned))
    t = 0.0
    for k in range(60):
        t = k * 0.02
        src.on_position(record(1, t, p_vehicle, np.zeros(3)), t)
        if k % 5 == 0 and k >= 15:
            src.on_position(record(PAYLOAD_SYSID, t, p_vehicle + offset_ned, np.zeros(3)), t)
        if k == 30:
            brief = src.fill(bundle3(t + 0.01, p_vehicle))
            assert brief.load_valid
            assert src.latest is not None and src.latest.slack
            np.testing.assert_allclose(brief.x3[S3.QX : S3.QZ + 1], q_expected, atol=1e-6)
            assert src.latest.swing_deg == pytest.approx(
                math.degrees(math.acos(offset_ned[2])), abs=1e-4
            )
    lost = src.fill(bundle3(t + 0.01, p_vehicle))
    assert not lost.load_valid
    assert np.all(np.isnan(lost.x3[S3.QX :])) and np.all(np.isfinite(lost.x3[: S3.QX]))

"""`--load-source estimate`'s source (offboard/load_sources/estimate.py) on decoded bundles:
the accelerometer's reading turned into the model frame, a stale one not used, a vehicle
without any IMU flown on its differentiated velocity (with the sigma that deserves), and the
3-D disturbance turned into the heading frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavlink_bridge.codec import GlobalPosition, StateEstimate
from offboard.estimation import Estimate
from offboard.load_sources.estimate import (
    IMU_STALE_S,
    IMU_WAIT_S,
    EstimateLoadSource,
    heading_disturbance,
    imu_accel_m_s2,
)
from offboard.load_sources.geodesy import EARTH_RADIUS_M
from slung_load_model import default_params
from slung_load_model.frames import model3_to_ned

G = default_params().physics.gravity_m_s2


def bundle(t_s: float, force: tuple[float, float, float] | None, imu_age_s: float = 0.0,
           theta_rad: float = 0.0) -> StateEstimate:  # fmt: skip
    x = np.array([0.0, 3.0, 0.0, 0.0, math.nan, math.nan])
    return StateEstimate(
        t_boot_s=t_s, t_boot_us=round(t_s * 1e6), stamp_ms=round(t_s * 1e3), x=x,
        theta_rad=theta_rad, cable_tension_n=math.nan, attitude_age_s=0.0, position_age_s=0.0,
        load_age_s=math.inf, load_valid=False, bundle_complete=False,
        specific_force_frd_m_s2=force, imu_age_s=imu_age_s if force else math.inf,
        imu_source="HIGHRES_IMU" if force else "",
    )  # fmt: skip


def test_the_accelerometer_reading_is_the_vehicle_acceleration_without_gravity() -> None:
    assert imu_accel_m_s2(bundle(0.0, (0.0, 0.0, -G)), G) == pytest.approx([0, 0, 0], abs=1e-12)
    # pitched nose down by theta, the thrust's specific force tilts toward North
    th = math.radians(10.0)
    f = (0.0, 0.0, -G / math.cos(th))
    a = imu_accel_m_s2(bundle(0.0, f, theta_rad=th), G)
    assert a is not None and a == pytest.approx([G * math.tan(th), 0.0, 0.0], abs=1e-9)
    assert imu_accel_m_s2(bundle(0.0, f, imu_age_s=IMU_STALE_S * 1.5), G) is None


def test_hovering_at_rest_the_estimate_hangs_still_at_the_nominal_hover_thrust() -> None:
    params = default_params()
    src = EstimateLoadSource(params, three_d=False, say=lambda _: None)
    e = None
    for k in range(100):
        src.flown(0.0, 0.0, params.physics.hover_thrust_n)
        e = src.update(0.02 * k, bundle(0.02 * k, (0.0, 0.0, -G)), np.array([0.0, 0.0, 3.0]),
                       np.zeros(3))  # fmt: skip
    assert e is not None and e.valid
    # noise-free: the filter stays where it started, hanging, at the nominal hover thrust
    assert abs(e.x[4]) < 1e-6 and abs(e.x[5]) < 1e-6
    assert e.hover_thrust_n == pytest.approx(params.physics.hover_thrust_n, rel=1e-6)
    stats = src.stats()
    assert stats.acceleration_from == "HIGHRES_IMU" and stats.updates == 100
    assert stats.invalid_updates == 0 and stats.samples_without_accel == 0


def test_without_any_imu_the_velocity_is_differentiated() -> None:
    params = default_params()
    said: list[str] = []
    src = EstimateLoadSource(params, three_d=False, say=said.append)
    sigma0 = src.tuning.accel_sigma_m_s2
    n = round(2 * IMU_WAIT_S / 0.02)
    for k in range(n):
        src.update(0.02 * k, bundle(0.02 * k, None), np.array([0.0, 0.0, 3.0]), np.zeros(3))
    stats = src.stats()
    assert stats.acceleration_from == "differentiated velocity"
    assert len(said) == 1 and "differentiated" in said[0]
    # sqrt(2) sigma_v / dt: the difference of two velocity fixes 20 ms apart
    assert src.tuning.accel_sigma_m_s2 == pytest.approx(math.sqrt(2) * 0.03 / 0.02)
    assert src.tuning.accel_sigma_m_s2 > sigma0
    # before the switch the filter ran on position and velocity alone
    assert stats.samples_without_accel == sum(1 for k in range(n) if 0.02 * k < IMU_WAIT_S)
    assert src.last is not None and src.last.valid


def test_the_3d_disturbance_turns_into_the_heading_frame() -> None:
    d = np.array([1.0, 0.0, -2.0, 0.5, 0.0, 0.0])
    h = heading_disturbance(d, math.radians(90.0))
    assert h == pytest.approx([0.0, -1.0, -2.0, 0.0, -0.5, 0.0], abs=1e-12)


# -- a payload's position, fused (ArduPilot's payload as its own system) ----------------------
LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0
PAYLOAD_SYSID = 2


def _position(system: int, t_s: float, p_model: np.ndarray, v_model: np.ndarray) -> GlobalPosition:
    """A GLOBAL_POSITION_INT as the codec decodes it, from a model-frame position."""
    pos, vel = model3_to_ned(*p_model), model3_to_ned(*v_model)
    n, e, d = pos.north_m, pos.east_m, pos.down_m
    vn, ve, vd = vel.north_m, vel.east_m, vel.down_m
    lat = LAT0 + math.degrees(n / EARTH_RADIUS_M)
    lon = LON0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(LAT0))))
    return GlobalPosition(
        t_boot_s=t_s, altitude_amsl_m=ALT0 - d, relative_altitude_m=-d, latitude_deg=lat,
        longitude_deg=lon, v_ned_m_s=(vn, ve, vd), system_id=system,
        component_id=1 if system == 1 else 35,
    )  # fmt: skip


def _fly_with_payload(
    payload_until_s: float | None, seconds: float = 6.0
) -> tuple[list[tuple[float, float, Estimate]], EstimateLoadSource]:
    """A 30 deg swing flown open loop (hover thrust, level) on the plant, its telemetry through
    the plant's sensors and the wire (`realistic` noise, HIGHRES_IMU); the payload's
    GLOBAL_POSITION_INT at 10 Hz (its true position, the vehicle's at 50 Hz) until
    `payload_until_s` (None: no payload source at all). Returns (t, true phi, estimate) per
    bundle and the source."""
    from wire_roundtrip import SensedWire

    from offboard.load_sources.payload import PayloadLoadSource
    from plant_sim.physics import PlantPhysics
    from slung_load_model.scenario import scenario_from_dict

    params = default_params()
    p = params.physics
    scenario = scenario_from_dict(
        {
            "name": "swing",
            "duration_s": seconds,
            "initial_state": {"phi_deg": 30.0},
            "reference": [{"t_s": 0.0, "x_m": 0.0, "z_m": 0.0}],
        }
    )
    plant = PlantPhysics(params, scenario)
    wire = SensedWire(params, params, "realistic", seed=4)
    payload = None
    if payload_until_s is not None:
        payload = PayloadLoadSource(PAYLOAD_SYSID, cable_length_m=p.cable_length_m,
                                    gravity_m_s2=p.gravity_m_s2)  # fmt: skip
    src = EstimateLoadSource(params, three_d=False, say=lambda _: None, payload=payload)
    out = []
    for k in range(round(seconds / 0.02)):
        truth = plant.truth()
        t = 1.0 + 0.02 * k  # the vehicle's boot clock
        seen = wire.telemetry(truth, p, round(t * 1e3))
        s = truth.state
        p_vehicle = np.array([s[0], 0.0, s[1]])
        v_vehicle = np.array([s[2], 0.0, s[3]])
        if payload is not None:
            payload.on_position(_position(1, t, p_vehicle, v_vehicle), t)
            if k % 5 == 0 and payload_until_s is not None and t < payload_until_s:
                q = np.array([math.sin(s[4]), 0.0, -math.cos(s[4])])
                qd = s[5] * np.array([math.cos(s[4]), 0.0, math.sin(s[4])])
                payload.on_position(
                    _position(PAYLOAD_SYSID, t, p_vehicle + p.cable_length_m * q,
                              v_vehicle + p.cable_length_m * qd), t)  # fmt: skip
        xs = np.asarray(seen.x, dtype=float)
        e = src.update(t, seen, np.array([xs[0], 0.0, xs[1]]), np.array([xs[2], 0.0, xs[3]]))
        out.append((t, float(s[4]), e))
        src.flown(0.0, 0.0, p.hover_thrust_n)
        plant.advance(0.02, 0.0, p.hover_thrust_n)
    return out, src


def _rms_deg(rows: list[tuple[float, float, Estimate]], t0: float, t1: float) -> float:
    err = [phi - float(e.x[4]) for t, phi, e in rows if t0 <= t < t1]
    return math.degrees(math.sqrt(float(np.mean(np.square(err)))))


def test_a_payload_position_is_fused_when_it_arrives_and_not_needed_when_it_stops() -> None:
    """The payload's 10 Hz samples are fused once each (as a cable direction), which brings
    the swing estimate to the payload's accuracy (its angle sigma 0.01 rad: within 1 deg RMS,
    against the IMU alone over the same first seconds); when the payload falls silent at
    3.0 s the estimate stays valid and goes on, on the vehicle's telemetry alone, no worse
    than the IMU-only flight (its 3 deg bound of tests/offboard/test_estimation_slack.py)."""
    fused, src = _fly_with_payload(payload_until_s=3.0)
    imu_only, _ = _fly_with_payload(payload_until_s=None)
    assert all(e.valid for _, _, e in fused)
    stats = src.stats()
    sent = sum(1 for k in range(300) if k % 5 == 0 and 1.0 + 0.02 * k < 3.0)
    assert stats.payload == f"system {PAYLOAD_SYSID}"
    assert stats.payload_fused + stats.payload_unused == sent and stats.payload_fused >= sent - 1
    fused_rows = [t for t, _, e in fused if "phi" in e.innovations]
    assert len(fused_rows) == stats.payload_fused and max(fused_rows) < 3.0
    with_payload = _rms_deg(fused, 1.5, 3.0)
    without = _rms_deg(imu_only, 1.5, 3.0)
    assert with_payload <= 1.0 and with_payload < without
    assert _rms_deg(fused, 4.0, 7.0) <= 3.0
    assert "samples fused" in stats.describe()


def test_a_command_sent_after_the_next_bundle_was_measured_is_not_taken_as_flown() -> None:
    """At 50 Hz a cycle whose solve took 33 ms sends its command after the next bundle was
    measured: that bundle was flown with the command before (the real-time loop gives each
    command's send time on the vehicle's clock; it takes effect APPLY_DELAY_S later)."""
    params = default_params()
    src = EstimateLoadSource(params, three_d=False, say=lambda _: None)
    src.flown(0.0, 0.1, 47.0, sent_t_s=0.007)  # after the bundle at 0.000: 7 ms
    assert src.command_flown_before(0.020).thrust_n == 47.0
    src.flown(0.0, -0.3, 20.0, sent_t_s=0.020 + 0.033)  # after the bundle at 0.020: 33 ms
    late = src.command_flown_before(0.040)  # measured before the 20 N took effect
    assert late is not None and late.thrust_n == 47.0
    assert src.command_flown_before(0.060).thrust_n == 20.0  # ... and after
    # without send times (lockstep, in process) the last one sent counts, as always
    src.flown(0.0, 0.0, 30.0)
    assert src.command_flown_before(0.061).thrust_n == 30.0
    # counted by the updates that used an earlier command than the last sent
    src.flown(0.0, 0.0, 31.0, sent_t_s=0.100)
    src.update(0.080, bundle(0.080, (0.0, 0.0, -G)), np.zeros(3), np.zeros(3))
    src.update(0.120, bundle(0.120, (0.0, 0.0, -G)), np.zeros(3), np.zeros(3))
    assert src.stats().late_commands == 1

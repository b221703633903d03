"""`--load-source estimate`'s source (offboard/load_sources/estimate.py) on decoded bundles:
the accelerometer's reading turned into the model frame, a stale one not used, a vehicle
without any IMU flown on its differentiated velocity (with the sigma that deserves), and the
3-D disturbance turned into the heading frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavlink_bridge.codec import StateEstimate
from offboard.load_sources.estimate import (
    IMU_STALE_S,
    IMU_WAIT_S,
    EstimateLoadSource,
    heading_disturbance,
    imu_accel_m_s2,
)
from slung_load_model import default_params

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

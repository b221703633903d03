"""The offboard codec reads the accelerometer (issue 12) from real MAVLink 2 bytes:
HIGHRES_IMU's specific force [m/s^2], SCALED_IMU's (milli-g) only where no HIGHRES_IMU comes,
a gyro-only HIGHRES_IMU ignored; the bundle carries the newest reading and its age."""

from __future__ import annotations

import math
from typing import Any

import pytest

from mavlink_bridge import codec
from mavlink_bridge.dialect import mavlink

SENDER = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def wire(msg: Any) -> Any:
    SENDER.WIRE_PROTOCOL_VERSION = "2.0"
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(msg.pack(SENDER)))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def highres(t_ms: int, acc: tuple[float, float, float], updated: int = 0b111111) -> Any:
    nan = math.nan
    return wire(SENDER.highres_imu_encode(t_ms * 1000, *acc, 0.0, 0.0, 0.0,
                                          nan, nan, nan, nan, nan, nan, nan, updated))  # fmt: skip


def scaled(t_ms: int, acc_mg: tuple[int, int, int]) -> Any:
    return wire(SENDER.scaled_imu_encode(t_ms, *acc_mg, 0, 0, 0, 0, 0, 0))


def bundle_at(dec: codec.TelemetryDecoder, t_ms: int) -> codec.StateEstimate:
    dec.decode(wire(SENDER.attitude_encode(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
    est = dec.decode(wire(SENDER.local_position_ned_encode(t_ms, 1.0, 0.0, -3.0, 0.0, 0.0, 0.0)))
    assert isinstance(est, codec.StateEstimate)
    return est


def test_highres_imu_gives_the_specific_force_in_the_bundle() -> None:
    dec = codec.TelemetryDecoder(position_closes_bundle=True)
    assert dec.decode(highres(1000, (0.25, -0.5, -9.75))) is None  # a part, not a record
    est = bundle_at(dec, 1020)
    assert est.specific_force_frd_m_s2 == pytest.approx((0.25, -0.5, -9.75), abs=1e-6)
    assert est.imu_source == "HIGHRES_IMU"
    assert est.imu_age_s == pytest.approx(0.020, abs=1e-9)
    assert not est.load_valid  # no load message: the estimator's job


def test_scaled_imu_is_the_fallback_in_milli_g() -> None:
    dec = codec.TelemetryDecoder(position_closes_bundle=True)
    dec.decode(scaled(1000, (10, 0, -1000)))
    est = bundle_at(dec, 1000)
    g = codec.STANDARD_GRAVITY_M_S2
    assert est.specific_force_frd_m_s2 == pytest.approx((0.01 * g, 0.0, -g), rel=1e-9)
    assert est.imu_source == "SCALED_IMU" and est.imu_age_s == 0.0
    dec.decode(highres(1020, (0.0, 0.0, -9.8)))
    dec.decode(scaled(1040, (500, 0, -1000)))  # ignored once HIGHRES_IMU streams
    est = bundle_at(dec, 1040)
    assert est.imu_source == "HIGHRES_IMU"
    assert est.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -9.8), abs=1e-6)


def test_gyro_only_or_nan_highres_imu_is_no_reading() -> None:
    dec = codec.TelemetryDecoder(position_closes_bundle=True)
    dec.decode(highres(1000, (1.0, 2.0, 3.0), updated=0b111000))  # gyro bits only
    dec.decode(highres(1000, (math.nan, 0.0, -9.8)))
    est = bundle_at(dec, 1000)
    assert est.specific_force_frd_m_s2 is None and est.imu_source == ""
    assert est.imu_age_s == math.inf

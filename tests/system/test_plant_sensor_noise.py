"""`slung-plant-sim --sensor-noise LEVEL`: the telemetry a real process sends over loopback
carries the documented noise (plant_sim/sensors.py), the default none the truth exactly;
an unknown level is a usage error (exit 2).

About 100 samples per run: a sample standard deviation is then within 7 % (one sigma) of
the true one, so the bounds below (+/- 30 %) fail only on a wrong noise model."""

from __future__ import annotations

import statistics
import subprocess
import sys
from pathlib import Path

import pytest
from plant_harness import ROOT, plant

from plant_sim.sensors import noise_level


def _spread(args: list[str], tmp_path: Path) -> dict[str, float]:
    with plant(["--scenario", "hover", *args], tmp_path) as (_, c):
        c.engage_px4()  # the plant's time runs: a new sample, a new draw, every step
        c.seen.clear()
        c.stream(0.0, 0.5, 2.0)
        pos = [m for m in c.seen if m.get_type() == "LOCAL_POSITION_NED"]
        att = [m for m in c.seen if m.get_type() == "ATTITUDE"]
    assert len(pos) > 50 and len(att) > 50
    return {
        "x": statistics.pstdev(m.x for m in pos),
        "z": statistics.pstdev(m.z for m in pos),
        "vx": statistics.pstdev(m.vx for m in pos),
        "pitch": statistics.pstdev(m.pitch for m in att),
    }


@pytest.mark.slow
def test_realistic_noise_reaches_the_wire_and_none_is_the_truth(tmp_path: Path) -> None:
    level = noise_level("realistic")
    noisy = _spread(["--sensor-noise", "realistic", "--sensor-seed", "4"], tmp_path)
    assert noisy["x"] == pytest.approx(level.position_m, rel=0.3)
    assert noisy["z"] == pytest.approx(level.position_m, rel=0.3)
    assert noisy["vx"] == pytest.approx(level.velocity_m_s, rel=0.3)
    assert noisy["pitch"] == pytest.approx(level.attitude_rad, rel=0.3)
    exact = _spread([], tmp_path)
    assert max(exact.values()) < 1e-6  # hover: the truth does not move


def test_an_unknown_noise_level_is_a_usage_error() -> None:
    run = subprocess.run(
        [sys.executable, "-m", "plant_sim", "--sensor-noise", "loud"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert run.returncode == 2
    assert "realistic" in run.stderr and "Traceback" not in run.stderr


def test_px4_streams_highres_imu_with_the_accelerometer(tmp_path: Path) -> None:
    """HIGHRES_IMU at the state's rate (PX4's onboard link). Hovering at rest the vehicle's
    acceleration is zero, so the accelerometer reads -g on its down axis: the thrust
    (M + m) g less the cable's pull m g, over the vehicle's mass M."""
    with plant(["--scenario", "hover"], tmp_path) as (_, c):
        c.engage_px4(thrust=0.5)
        c.seen.clear()
        c.stream(0.0, 0.5, 1.0)
        imu = [m for m in c.seen if m.get_type() == "HIGHRES_IMU"]
        att = [m for m in c.seen if m.get_type() == "ATTITUDE"]
    assert len(imu) >= 0.8 * len(att) > 20
    assert all(m.fields_updated & 0b111111 == 0b111111 for m in imu)
    assert statistics.fmean(m.zacc for m in imu) == pytest.approx(-9.81, abs=1e-3)
    assert abs(statistics.fmean(m.xacc for m in imu)) < 1e-3

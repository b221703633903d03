"""Anchoring at engagement (docs/offboard.md, "Frames"): "positions are anchored at engagement
... so a real vehicle is never sent to the EKF origin".

The scripted autopilot reports a local position far from its EKF origin, on either side of it
on both axes; the offboard process (in this process, LQR, lockstep, real UDP on loopback)
must treat that point as the mission's start (0, 0 for `--reference`). The LQR's command is a
known function of the state it is given, so the setpoints the fake receives say which state the
controller saw: a `--reference 0,0` hold must give exactly the hover command (level, hover
thrust), and `--reference 2,0` exactly the command for "2 m north of here, same height". Without
the anchoring (or with its sign flipped) the controller sees the vehicle 7.3 m, 14.6 m, ...
from its target and pitches and throttles hard toward the origin (or beyond it).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fake_autopilot import FakeAutopilot, Setpoint, free_udp_port

from mavlink_bridge.codec import ThrustScale
from offboard.__main__ import main
from offboard.controllers import LqrController
from offboard.mission import Mission
from slung_load_model import Params, frames, state

HOVER_NORMALISED = 0.5  # the fake's MPC_THR_HOVER
# North, down of the engagement point [m] (LOCAL_POSITION_NED): both signs on both axes.
AWAY_FROM_ORIGIN = [(7.3, -4.1), (-5.2, 2.6)]
FLOAT32_RESOLUTION = 1e-6  # setpoints travel as float32 (quaternion, normalised thrust)


def fly_from(
    north_m: float, down_m: float, tmp_path: Path, reference: str
) -> tuple[FakeAutopilot, dict[str, object]]:
    fake = FakeAutopilot(free_udp_port(), lockstep=True, north_m=north_m, air_down_m=down_m)
    summary = tmp_path / "summary.json"
    fake.start()
    try:
        rc = main(["--connect", f"udpin:127.0.0.1:{fake.port}", "--controller", "lqr",
                   "--reference", reference, "--duration", "0.5",
                   "--summary", str(summary)])  # fmt: skip
    finally:
        fake.stop()
    assert rc == 0
    return fake, json.loads(summary.read_text())


def pitch_and_thrust(sp: Setpoint) -> tuple[float, float]:
    """The model-frame pitch (+ = nose down, toward North) and normalised thrust sent."""
    return -frames.quaternion_to_euler(sp.q)[1], sp.thrust


def expected_command(params: Params, x_ref_m: float, z_ref_m: float) -> tuple[float, float]:
    """The LQR's command at the mission's start (0, 0, at rest, load hanging)."""
    reference = Mission.fixed(x_ref_m, z_ref_m, params).reference(0.0)
    cmd = LqrController(params).step(0.0, state(), reference).command
    normalised, _ = ThrustScale(params.physics.hover_thrust_n, HOVER_NORMALISED).to_normalised(
        cmd.thrust_n
    )
    return cmd.theta_rad, normalised


def engaged(fake: FakeAutopilot) -> list[Setpoint]:
    out = [s for s in fake.setpoints if s.engaged]
    assert len(out) >= 25, "the loop should have answered every step of 0.5 s at 50 Hz"
    return out


@pytest.mark.parametrize(("north_m", "down_m"), AWAY_FROM_ORIGIN)
def test_a_hold_reference_keeps_the_vehicle_where_it_engaged(
    north_m: float, down_m: float, tmp_path: Path, params: Params
) -> None:
    fake, summary = fly_from(north_m, down_m, tmp_path, "0,0")
    for sp in engaged(fake):
        theta, thrust = pitch_and_thrust(sp)
        assert theta == pytest.approx(0.0, abs=FLOAT32_RESOLUTION)  # level: no pull anywhere
        assert thrust == pytest.approx(HOVER_NORMALISED, abs=FLOAT32_RESOLUTION)  # hover
    metrics = summary["metrics"]
    assert isinstance(metrics, dict)
    assert metrics["max_abs_x_m"] == 0.0  # the mission frame put the vehicle at its target


@pytest.mark.parametrize(("north_m", "down_m"), AWAY_FROM_ORIGIN)
def test_a_2_m_reference_is_2_m_north_of_the_engagement_point(
    north_m: float, down_m: float, tmp_path: Path, params: Params
) -> None:
    fake, summary = fly_from(north_m, down_m, tmp_path, "2,0")
    theta_expected, thrust_expected = expected_command(params, 2.0, 0.0)
    assert theta_expected > 0.1  # toward North (the LQR saturates at pi/4 for 2 m)
    assert thrust_expected == pytest.approx(HOVER_NORMALISED, abs=0.05)  # the same height
    for sp in engaged(fake):
        theta, thrust = pitch_and_thrust(sp)
        assert theta == pytest.approx(theta_expected, abs=FLOAT32_RESOLUTION)
        assert thrust == pytest.approx(thrust_expected, abs=FLOAT32_RESOLUTION)
    metrics = summary["metrics"]
    assert isinstance(metrics, dict)
    # The vehicle (which the fake holds still) is exactly 2 m short of the target all along.
    assert metrics["rms_x_m"] == pytest.approx(2.0) and metrics["max_abs_x_m"] == 2.0

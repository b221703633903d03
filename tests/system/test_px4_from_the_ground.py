"""PX4 v1.16 as it is, over real UDP: the plant's PX4 flavour starts landed, keeps a 1 Hz
heartbeat and (like a stock PX4) can leave the load angle out; the offboard process takes off
from the ground, engages OFFBOARD from a hover, flies, and hands back or lands.

The first test is the regression test of the real-PX4 failure (docs/real-autopilot.md): a
client that stops streaming while it waits for the heartbeat after the mode switch is thrown
out of OFFBOARD after COM_OF_LOSS_T; the offboard must not be.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fake_autopilot import free_udp_port
from processes import Proc, fly, offboard_args, plant_args

from mavlink_bridge.exit_codes import ExitCode

pytestmark = pytest.mark.slow
TAKEOFF_M = 3.0


def _no_failsafe(plant: Proc) -> dict[str, object]:
    ex = plant.exit_summary()
    assert ex["failsafes"] == 0, plant.text
    return ex


@pytest.mark.parametrize("start", ["air", "ground"])
def test_px4_keeps_offboard_without_a_load_angle_and_with_its_1_hz_heartbeat(
    tmp_path: Path, start: str
) -> None:
    """The real-PX4 failure: `--reference 0,2` against a stock PX4 (no load angle). In the air
    this is the exact sequence that failed (no take-off); from the ground with a take-off."""
    port = free_udp_port()
    plant = Proc(plant_args(port, "hover", "--start", start, "--no-load-sensor", "--speed", "2"))
    offboard: Proc | None = None
    takeoff = ["--takeoff-height", str(TAKEOFF_M)] if start == "ground" else []
    try:
        args = ["--reference", "0,2", "--duration", "4", *takeoff]
        offboard = Proc(offboard_args(port, "mpc", *args))
        rc = offboard.wait(150.0)
    finally:
        if offboard is not None:
            offboard.stop()
        plant.stop()
    assert rc == ExitCode.OK, offboard.text
    assert "left offboard control" not in offboard.text
    assert "handed back: AUTO.LOITER" in offboard.text
    ex = _no_failsafe(plant)
    assert ex["engagements"] == 1 and ex["mode"] == "AUTO.LOITER"
    if start == "ground":
        assert "Takeoff detected" in plant.text


@pytest.mark.parametrize(
    ("scenario", "settle_limit_s"),
    [("damping", 3.5), ("step", None)],
)
def test_takes_off_flies_the_scenario_from_a_hover_and_hands_back(
    tmp_path: Path, scenario: str, settle_limit_s: float | None
) -> None:
    rc, summary, plant, offboard = fly(
        tmp_path, scenario, "nmpc",
        plant_extra=("--start", "ground", "--lockstep", "--speed", "3"),
        offboard_extra=("--duration", "8", "--takeoff-height", str(TAKEOFF_M)),
        timeout_s=180.0,
    )  # fmt: skip
    assert rc == ExitCode.OK, offboard.text
    assert "Takeoff detected" in plant.text
    assert "handed back: AUTO.LOITER" in offboard.text
    ex = _no_failsafe(plant)
    assert ex["engagements"] == 1 and ex["mode"] == "AUTO.LOITER"
    assert summary["solver"]["failures"] == 0
    m = summary["metrics"]
    if settle_limit_s is not None:  # the 75 deg push at engagement is damped as in the air
        assert m["settle_5deg_s"] is not None and m["settle_5deg_s"] <= settle_limit_s
        assert m["final_abs_phi_deg"] < 1.0
    else:  # the 2 m step, relative to the hover point: the vehicle gets there
        assert m["rms_x_m"] is not None and m["max_abs_x_m"] < 3.0


def test_takes_off_flies_and_lands_until_px4_disarms(tmp_path: Path) -> None:
    rc, _, plant, offboard = fly(
        tmp_path, "hover", "lqr",
        plant_extra=("--start", "ground", "--speed", "2"),
        offboard_extra=("--duration", "2", "--takeoff-height", str(TAKEOFF_M), "--land"),
        timeout_s=180.0,
    )  # fmt: skip
    assert rc == ExitCode.OK, offboard.text
    assert "Landing detected" in plant.text and "Disarmed by landing" in plant.text
    ex = _no_failsafe(plant)
    assert ex["armed"] is False

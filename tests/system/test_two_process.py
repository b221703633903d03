"""Two real processes over loopback UDP: the plant simulator and the offboard process.

PX4 flavour end to end (engage, fly the damping scenario, hand back) in lockstep and in real
time; lockstep determinism and equality with the in-process simulator; the setpoint-loss
failsafe when the offboard process is SIGKILLed; ArduPilot refusal without GUID_OPTIONS bit 3
and success with it. Every process is bounded in time and stopped in `finally`.
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fake_autopilot import free_udp_port
from processes import Proc, fly, offboard_args, plant_args

from mavlink_bridge.exit_codes import ExitCode

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def damping_nmpc(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, ...]]:
    tmp = tmp_path_factory.mktemp("damping")
    log = tmp / "offboard.mcap"
    yield (*fly(tmp, "damping", "nmpc", offboard_extra=("--duration", "8", "--log", str(log))),
           log)  # fmt: skip


def test_px4_lockstep_damping_end_to_end(damping_nmpc: tuple[Any, ...]) -> None:
    rc, summary, plant, offboard, log = damping_nmpc
    assert rc == 0, offboard.text
    assert "engaged: OFFBOARD, armed" in offboard.text
    assert "handed back: AUTO.LOITER" in offboard.text
    m = summary["metrics"]
    # The NMPC brings the 75 deg swing under 5 deg and keeps it there (issue 6: <= 3.5 s).
    assert m["settle_5deg_s"] is not None and m["settle_5deg_s"] <= 3.5
    assert m["final_abs_phi_deg"] < 1.0
    assert summary["solver"]["failures"] == 0
    assert summary["solver"]["calls"] == 8 * 50 + 1
    ex = plant.exit_summary()
    assert ex["mode"] == "AUTO.LOITER" and ex["engagements"] == 1 and ex["failsafes"] == 0
    # the last answer and the hand-back can share a datagram batch: one step fewer (see below)
    assert ex["lockstep_steps"] in (8 * 50, 8 * 50 + 1) and ex["setpoints_rejected"] == 0
    assert log.exists() and log.stat().st_size > 0


def test_lockstep_equals_in_process(damping_nmpc: tuple[Any, ...]) -> None:
    _, summary, _, _, _ = damping_nmpc
    from closed_loop import run_closed_loop

    from slung_load_model import default_params, load_scenario

    result = run_closed_loop(default_params(), load_scenario("damping"), "nmpc", duration_s=8.0)
    ref = result.summary().to_dict()
    # docs/offboard.md: the in-process loop rounds through the same MAVLink encoders (float32
    # telemetry, quaternion, normalised thrust), so the metrics "agree exactly": bit for bit.
    assert summary["metrics"] == ref["metrics"]
    assert summary["solver"]["calls"] == ref["solver"]["calls"]


def test_lockstep_runs_are_identical(tmp_path: Path) -> None:
    runs = [
        fly(tmp_path, "step", "lqr", offboard_extra=("--duration", "3", "--rate", "25"))
        for _ in range(2)
    ]
    for rc, _, _, offboard in runs:
        assert rc == 0, offboard.text
    a, b = runs[0][1], runs[1][1]
    assert a["metrics"] == b["metrics"]
    assert a["solver"]["calls"] == b["solver"]["calls"] == 3 * 25 + 1
    # The last answer and the hand-back can arrive in one datagram batch: the plant then
    # leaves lockstep before taking the final step, so it counts one step fewer.
    for _, _, plant, _ in runs:
        assert plant.exit_summary()["lockstep_steps"] in (3 * 25, 3 * 25 + 1)


def test_px4_real_time_end_to_end(tmp_path: Path) -> None:
    rc, summary, plant, offboard = fly(
        tmp_path, "damping", "lqr", plant_extra=(), offboard_extra=("--duration", "2")
    )
    assert rc == 0, offboard.text
    assert "real time" in offboard.text and "handed back: AUTO.LOITER" in offboard.text
    # About 50 Hz on the wall clock (not a performance assertion: a generous band).
    assert 60 <= summary["solver"]["calls"] <= 130
    assert summary["loop"]["latency_p99_ms"] is not None
    assert plant.exit_summary()["mode"] == "AUTO.LOITER"


# The loop's first cycle prints a progress line (the controller has answered telemetry): the
# event to wait for before a signal, instead of a sleep after "flying ...", which is printed
# before the loop starts.
FIRST_CYCLE = "theta_cmd="


def test_setpoint_loss_failsafe_when_offboard_is_killed(tmp_path: Path) -> None:
    port = free_udp_port()
    plant = Proc(plant_args(port, "hover"))
    offboard: Proc | None = None
    try:
        offboard = Proc(offboard_args(port, "lqr", "--reference", "0,0"))
        assert offboard.wait_for(FIRST_CYCLE, 60.0), offboard.text
        offboard.p.send_signal(signal.SIGKILL)
        offboard.p.wait(5.0)
        killed_at = time.monotonic()
        assert plant.wait_for("Failsafe", 10.0), plant.text
        # COM_OF_LOSS_T = 1 s: not before, and soon after (loose bound, no timing assert).
        assert time.monotonic() - killed_at >= 0.8
    finally:
        if offboard is not None:
            offboard.stop()
        plant.stop()
    ex = plant.exit_summary()
    assert ex["failsafes"] == 1 and ex["mode"] == "POSCTL"


def test_ardupilot_refuses_without_guid_options_bit_3(tmp_path: Path) -> None:
    rc, summary, plant, offboard = fly(
        tmp_path, "hover", "lqr", plant_extra=("--lockstep", "--autopilot", "ardupilot"),
        offboard_extra=("--autopilot", "ardupilot", "--duration", "1"),
    )  # fmt: skip
    assert rc == ExitCode.ENGAGE and summary == {}
    assert "lacks bit 3" in offboard.text and "refusing to fly" in offboard.text
    ex = plant.exit_summary()
    assert ex["engagements"] == 0 and ex["setpoints_accepted"] == 0


def test_ardupilot_flies_with_guid_options_bit_3(tmp_path: Path) -> None:
    rc, summary, plant, offboard = fly(
        tmp_path, "damping", "nmpc",
        plant_extra=("--lockstep", "--autopilot", "ardupilot", "--param", "GUID_OPTIONS=8"),
        offboard_extra=("--autopilot", "ardupilot", "--duration", "4"),
    )  # fmt: skip
    assert rc == 0, offboard.text
    assert "engaged: GUIDED_NOGPS, armed" in offboard.text
    assert "MOT_THST_HOVER" in offboard.text
    assert summary["solver"]["calls"] == 4 * 50 + 1
    # The thrust is thrust (GUID_OPTIONS bit 3), so the NMPC damps the 75 deg swing as on PX4.
    # Left alone the pendulum's envelope decays only at alpha / 2 = 0.05 1/s: its largest
    # |phi| over the last 2 s (longer than half its ~2.5 s period, so a peak is in it) would be
    # at least 75 exp(-0.05 * 4) = 61 deg; the NMPC leaves ~20 deg (in process: 19.9).
    m = summary["metrics"]
    undamped_deg = 75.0 * math.exp(-0.05 * 4.0)
    assert m["final_abs_phi_deg"] < undamped_deg / 2
    assert m["settle_5deg_s"] is not None and m["settle_5deg_s"] <= 3.5  # as on PX4 (issue 6)
    ex = plant.exit_summary()
    assert ex["engagements"] == 1 and ex["mode"] in ("LOITER", "ALT_HOLD")


def test_sigterm_hands_back_and_closes_the_log(tmp_path: Path) -> None:
    from mavlink_bridge.flight_log import open_flight_log

    port = free_udp_port()
    log = tmp_path / "offboard.mcap"
    # Not a timing test: a setpoint-loss timeout of 5 s instead of 1 s, so that a loaded
    # machine (a slow start of the log, a late hand-back) cannot fail the vehicle safe.
    plant = Proc(plant_args(port, "hover", "--param", "COM_OF_LOSS_T=5"))
    offboard: Proc | None = None
    try:
        offboard = Proc(offboard_args(port, "lqr", "--reference", "0,0", "--log", str(log)))
        assert offboard.wait_for(FIRST_CYCLE, 60.0), offboard.text
        offboard.p.send_signal(signal.SIGTERM)
        assert offboard.wait(20.0) == 0, offboard.text
    finally:
        if offboard is not None:
            offboard.stop()
        plant.stop()
    assert "interrupted: handing the vehicle back" in offboard.text
    assert "handed back: AUTO.LOITER" in offboard.text
    ex = plant.exit_summary()
    assert ex["mode"] == "AUTO.LOITER" and ex["failsafes"] == 0
    topics = {m.topic for m in open_flight_log(log).messages()}
    assert {"/offboard/diagnostics", "/offboard/summary"} <= topics

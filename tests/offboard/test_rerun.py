"""`slung-rerun`: an offboard flight (against the scripted autopilot) fed again to a controller."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fake_autopilot import FakeAutopilot, free_udp_port

from mavlink_bridge.exit_codes import ExitCode
from offboard.__main__ import main as offboard_main
from offboard.rerun.__main__ import main


@pytest.fixture(scope="module")
def lqr_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rerun") / "offboard.mcap"
    # The load swings (a new angle every cycle), so a cycle misaligned by rerun would differ.
    fake = FakeAutopilot(
        free_udp_port(), lockstep=True, load_angle=lambda t: 0.3 * math.sin(2.86 * t)
    )
    fake.start()
    try:
        rc = offboard_main(["--connect", f"udpin:127.0.0.1:{fake.port}", "--controller", "lqr",
                            "--scenario", "hover", "--duration", "1", "--rate", "25",
                            "--log", str(path)])  # fmt: skip
    finally:
        fake.stop()
    assert rc == 0
    return path


def test_the_same_controller_reproduces_the_setpoints(
    lqr_flight: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([str(lqr_flight)]) == ExitCode.OK  # the logged controller: lqr
    out = capsys.readouterr().out
    assert "26 controller cycles compared" in out
    assert "theta  max 0.0000 deg" in out and "same commands within tolerance" in out
    from mavlink_bridge.flight_log import open_flight_log

    states = [m.json()["state"][4] for m in open_flight_log(lqr_flight).messages(
        ["/offboard/diagnostics"])]  # fmt: skip
    assert len(set(states)) == len(states)  # the load angle changed every cycle


@pytest.mark.slow
def test_another_controller_differs_and_fails(
    lqr_flight: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([str(lqr_flight), "--controller", "mpc"]) == ExitCode.FAILED
    assert "commands DIFFER beyond tolerance" in capsys.readouterr().out


def test_a_log_without_diagnostics_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mavlink_bridge.flight_log import FlightLogWriter

    path = tmp_path / "plain.mcap"
    with FlightLogWriter(path, process="t", link_name="x", metadata={"hover_thrust": "0.5"}):
        pass
    assert main([str(path), "--controller", "lqr"]) == ExitCode.FILE
    assert "no /offboard/diagnostics channel" in capsys.readouterr().err

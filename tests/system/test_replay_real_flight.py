"""`slung-replay plot` and `animate` on a real flight (plant + offboard LQR, two processes,
lockstep): t = 0 at engagement, the thrust in newtons about the hover thrust, the reference
on x and z, and a GIF of the flight from each log."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image
from two_process import fly

from mavlink_bridge.flight_log import open_flight_log
from mavlink_bridge.replay.__main__ import EXIT_OK, main
from mavlink_bridge.replay.flight_series import extract_flight
from slung_load_model import default_params

FLIGHT_S = 3.0
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def flight_logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    flight = fly("damping", "lqr", tmp_path_factory.mktemp("real"), duration_s=FLIGHT_S)
    assert flight.returncode == 0
    return flight.plant_log, flight.offboard_log


@pytest.mark.parametrize("which", [0, 1], ids=["plant", "offboard"])
def test_the_plot_starts_at_engagement_with_newtons_and_the_reference(
    flight_logs: tuple[Path, Path], which: int, tmp_path: Path
) -> None:
    path = flight_logs[which]
    flight = extract_flight(open_flight_log(path))
    assert flight.engaged and flight.hover_throttle is not None
    # the flight after t = 0 lasts the commanded duration (a little telemetry lag allowed)
    assert FLIGHT_S - 0.3 <= flight.x_m.t_s[-1] <= FLIGHT_S + 2.0
    assert abs(min(flight.x_m.t_s, key=abs)) < 0.1  # a sample at engagement
    hover_n = default_params().physics.hover_thrust_n
    engaged = [v for t, v in zip(flight.thrust_setpoint_n.t_s, flight.thrust_setpoint_n.values,
                                 strict=True) if t >= 0.0]  # fmt: skip
    assert engaged and 0.5 * hover_n < sum(engaged) / len(engaged) < 1.5 * hover_n
    assert len(flight.x_reference_m) and len(flight.z_reference_m)
    # the reference is drawn where the vehicle is (one frame): within a metre at engagement
    i = min(range(len(flight.x_m)), key=lambda k: abs(flight.x_m.t_s[k]))
    assert abs(flight.x_reference_m.values[0] - flight.x_m.values[i]) < 1.0
    assert abs(flight.z_reference_m.values[0] - flight.z_m.values[i]) < 1.0
    png = tmp_path / "flight.png"
    assert main(["plot", str(path), "-o", str(png)]) == EXIT_OK and png.stat().st_size > 20_000


def test_both_logs_animate(flight_logs: tuple[Path, Path], tmp_path: Path) -> None:
    plant, offboard = flight_logs
    out = tmp_path / "flight.gif"
    args = ["animate", str(plant), "--offboard", str(offboard), "--out", str(out)]
    assert main([*args, "--fps", "5", "--speed", "2"]) == EXIT_OK
    with Image.open(out) as gif:
        assert gif.size == (800, 360) and gif.n_frames >= FLIGHT_S / 2 * 5

"""The 3-D choices at the command lines: a planar controller refuses a 3-D scenario (CONFIG,
naming the 3-D controllers), the plant refuses to fly one on its planar physics, and the
3-D mission (start, reference, heading) of a scenario and of a fixed point."""

from __future__ import annotations

import numpy as np
import pytest

from mavlink_bridge.exit_codes import ExitCode
from offboard.__main__ import main as offboard_main
from offboard.mission import Mission
from plant_sim.__main__ import main as plant_main
from slung_load_model import default_params, load_scenario


def test_a_planar_controller_refuses_a_3d_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    rc = offboard_main(["--controller", "nmpc", "--scenario", "damping_3d"])
    out = capsys.readouterr().out
    assert rc == ExitCode.CONFIG
    assert "is 3-D" in out and "nmpc3d" in out and "lqr3d" in out
    assert "Traceback" not in out


def test_the_planar_physics_refuses_a_3d_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    rc = plant_main(["--scenario", "figure8", "--physics", "planar", "--link",
                     "udpout:127.0.0.1:9"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == ExitCode.CONFIG and "--physics 3d" in err and "Traceback" not in err


def test_3d_mission_of_a_scenario_and_of_a_fixed_point() -> None:
    params = default_params()
    wind = Mission.from_scenario("wind_3d", params)
    assert wind.is_3d and wind.yaw_rad == pytest.approx(np.radians(-45.0))  # compass 45 deg
    assert wind.start_xyz_m == (0.0, 0.0, 0.0)
    step = Mission.from_scenario("step_3d", params)
    p, v = step.reference3(np.array([0.5, 1.0, 2.0]))
    np.testing.assert_array_equal(p, [[0, 0, 0], [2, -2, 0], [2, -2, 0]])  # East = -y
    np.testing.assert_array_equal(v, 0.0)
    fixed = Mission.fixed(1.0, 2.0, params)
    assert not fixed.is_3d and fixed.yaw_rad == 0.0
    p, v = fixed.reference3(np.array([0.0, 5.0]))
    np.testing.assert_array_equal(p, [[1, 0, 2], [1, 0, 2]])
    planar = Mission.from_scenario("damping", params)
    assert not planar.is_3d
    np.testing.assert_array_equal(planar.start_xyz_m, load_scenario("damping").initial_state3[:3])


def test_the_3d_excitation_needs_a_3d_flight(capsys: pytest.CaptureFixture[str]) -> None:
    """Tilt doublets roll the vehicle: a planar controller cannot fly them (CONFIG, naming
    the 3-D controllers); the planar pitch doublets are the planar controller's."""
    rc = offboard_main(["--controller", "nmpc", "--scenario", "hover", "--excite",
                        "tilt-doublets"])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == ExitCode.CONFIG
    assert "tilt-doublets" in out and "nmpc3d" in out and "pitch-doublets" in out
    assert "Traceback" not in out

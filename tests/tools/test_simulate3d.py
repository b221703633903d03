"""simulate.py and the in-process 3-D loop (issue 11): 3-D controllers on 3-D and planar
scenarios, the summary's 3-D metrics, the 3-D plot, the heading frame, and the planar system
as the special case (nmpc3d in the x-z plane = the planar nmpc, within the issue's 1 %)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import simulate
from closed_loop3d import IdentityWire3d, run_closed_loop3d

from mavlink_bridge.exit_codes import ExitCode
from offboard.summary import RunSummary
from slung_load_model import default_params, load_scenario
from slung_load_model.frames import rotate_about_z
from slung_load_model.scenario import scenario_from_dict

CONTROL_PERIOD_S = 0.02  # simulate's default 50 Hz


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = simulate.main([*args, "-q"])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.slow  # nmpc3d's solver is compiled on first use (then cached)
def test_nmpc3d_flies_damping_3d_with_a_3d_summary_and_plot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    summary, plot = tmp_path / "d3.json", tmp_path / "d3.png"
    rc, out, _ = _run(
        ["--scenario", "damping_3d", "--controller", "nmpc3d", "--duration", "2",
         "--summary", str(summary), "--plot", str(plot)],
        capsys,
    )  # fmt: skip
    assert rc == ExitCode.OK
    s = RunSummary.read(summary)
    m = s.metrics
    assert s.scenario == "damping_3d" and s.controller == "nmpc3d" and s.duration_s == 2.0
    # released at 60 deg at t = 0 (read through the wire's float32: 1e-4 deg)
    assert m.max_swing_deg == pytest.approx(60.0, abs=1e-4)
    assert m.rms_xy_m is not None and 0.0 < m.rms_xy_m < 1.0
    assert m.swing_settle_s is None  # not under 5 deg for good within 2 s
    assert s.solver.calls == 101 and s.solver.failures == 0
    assert "RMS xy" in out and "max swing" in out
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(summary.read_text())["metrics"]["rms_xy_m"] == m.rms_xy_m


def test_lqr3d_flies_the_figure8_from_the_curve(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two seconds of the figure eight: the metric window (the second lap on) is not reached,
    so its metrics are null; the vehicle starts on the curve, moving with it."""
    summary = tmp_path / "f8.json"
    rc, _, _ = _run(
        ["--scenario", "figure8", "--controller", "lqr3d", "--duration", "2",
         "--summary", str(summary), "--plot", str(tmp_path / "f8.png")],
        capsys,
    )  # fmt: skip
    assert rc == ExitCode.OK
    m = RunSummary.read(summary).metrics
    assert m.rms_xy_m is None and m.max_swing_deg is None and m.window_start_s == 15.0
    assert m.max_abs_x_m is not None and m.max_abs_x_m < 0.5  # chases the curve, stays near


def test_a_planar_controller_on_a_3d_scenario_is_a_config_error(
    capsys: pytest.CaptureFixture[str],
) -> None:
    rc, _, err = _run(["--scenario", "figure8", "--controller", "nmpc"], capsys)
    assert rc == ExitCode.CONFIG
    assert "3-D" in err and "nmpc3d, mpc3d, lqr3d" in err
    assert "Traceback" not in err
    rc, _, err = _run(["--scenario", "hover", "--controller", "nmpc3d", "--solver", "nope"], capsys)
    assert rc == ExitCode.CONFIG and "unknown solver 'nope'" in err


@pytest.mark.slow
def test_nmpc3d_on_the_planar_damping_gives_the_planar_metrics_within_1_percent(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The planar damping (75 deg) for 5 s: the planar nmpc on the planar plant and nmpc3d on
    the 3-D plant in the x-z plane, both in float64.

    The 3-D plant's rotors have a reaction torque (k != 0; the planar plant has none): without
    it (k = 0) the 3-D flight is the planar one to the solvers' tolerance (1e-6 relative).
    With it, every metric within the issue's 1 %, the settle times within one control period
    (they are sample times), and CE, a signed integral that nearly cancels (0.38 deg s of a
    pitch command with RMS 8.6 deg), within 1 % of its integrand's scale, RMS theta x 5 s."""
    planar, k0, three_d = tmp_path / "p.json", tmp_path / "k0.json", tmp_path / "3.json"
    common = ["--scenario", "damping", "--duration", "5", "--float64"]
    no_torque = ["--plant-set", "airframe.rotor_torque_coeff_n_m_s2=0"]
    assert _run([*common, "--controller", "nmpc", "--summary", str(planar)], capsys)[0] == 0
    assert _run([*common, *no_torque, "--controller", "nmpc3d", "--summary", str(k0)],
                capsys)[0] == 0  # fmt: skip
    assert _run([*common, "--controller", "nmpc3d", "--summary", str(three_d)], capsys)[0] == 0
    a = RunSummary.read(planar).metrics
    b0, b = RunSummary.read(k0).metrics, RunSummary.read(three_d).metrics
    print(f"\nplanar nmpc: {a}\nnmpc3d in the plane, k = 0: {b0}\nnmpc3d in the plane: {b}")
    assert a.settle_5deg_s is not None and a.swing_settle_s is not None  # settles within 5 s
    assert a.rms_theta_deg is not None
    for key, va in vars(a).items():
        assert getattr(b0, key) == pytest.approx(va, rel=1e-6, abs=1e-9), key
        vb = getattr(b, key)
        if key in ("settle_5deg_s", "swing_settle_s"):
            assert vb == pytest.approx(va, abs=CONTROL_PERIOD_S + 1e-9), key
        elif key == "ce_deg_s":
            assert vb == pytest.approx(va, abs=0.01 * a.rms_theta_deg * 5.0), key
        else:
            assert vb == pytest.approx(va, rel=0.01, abs=1e-6), key


def _turned_scenario(turn_deg: float) -> dict[str, Any]:
    """A 3-D scenario whose every direction is turned by `turn_deg` (compass): the heading,
    the initial swing, the wind, the waypoint."""
    p = rotate_about_z((0.05, 0.03, 0.0), -math.radians(turn_deg))  # compass + = model -
    return {
        "name": f"turned_{turn_deg:g}",
        "duration_s": 2.0,
        "yaw_deg": 20.0 + turn_deg,
        "initial_state": {
            "swing_deg": 3.0, "swing_azimuth_deg": 70.0 + turn_deg, "swing_sideways_deg_s": 3.0,
        },
        "reference": [{"t_s": 0.0, "x_m": p[0], "y_m": p[1], "z_m": 0.02}],
        "disturbance": {"wind_from_deg": 200.0 + turn_deg, "wind_force_n": 0.3,
                        "wind_load_force_n": 0.03},
    }  # fmt: skip


def test_the_heading_frame_makes_a_turned_scenario_fly_the_turned_flight() -> None:
    """The same scenario turned by 100 deg (heading, swing, wind, waypoint alike) is, in the
    heading frame, the same problem: the flight is the first one turned, to rounding."""
    params = default_params()
    flights = [
        run_closed_loop3d(
            params, scenario_from_dict(_turned_scenario(d)), "lqr3d", wire=IdentityWire3d()
        )  # float64: equal to rounding
        for d in (0.0, 100.0)
    ]
    turn = -math.radians(100.0)
    for k in range(0, flights[0].t_s.size, 10):
        x0, x1 = flights[0].states3[k], flights[1].states3[k]
        for i in range(0, 12, 3):
            np.testing.assert_allclose(rotate_about_z(x0[i : i + 3].tolist(), turn), x1[i : i + 3],
                                       atol=1e-9)  # fmt: skip
    # the heading is held: the yaw at the end is the scenario's (model yaw = -compass)
    for f, d in zip(flights, (0.0, 100.0), strict=True):
        yaw_err = (f.attitude_rad[-1, 2] + math.radians(20.0 + d) + math.pi) % (2 * math.pi)
        assert abs(yaw_err - math.pi) < math.radians(1.0)
    np.testing.assert_allclose(flights[0].command[:, :2], flights[1].command[:, :2], atol=1e-9)


def test_a_planar_scenario_in_3d_stays_in_the_x_z_plane() -> None:
    """The planar disturbance scenario (wind, gust and the torque on the load) on the 3-D
    plant for 4 s: without the rotors' reaction torque (k = 0) nothing acts out of the plane,
    and y, the roll command, the yaw and the cable's y component stay zero to rounding. With
    it, the pitch differential changes the sum of the front and rear rotors' squared speeds,
    a yaw torque the yaw loop holds: y stays under a millimetre."""
    params = default_params()
    scenario = load_scenario("disturbance")
    no_torque = params.replace(airframe={"rotor_torque_coeff_n_m_s2": 0.0})
    f0 = run_closed_loop3d(params, scenario, "lqr3d", duration_s=4.0, plant_params=no_torque,
                           wire=IdentityWire3d())  # fmt: skip
    for out_of_plane in (f0.states3[:, 1], f0.command[:, 0], f0.attitude_rad[:, 2],
                         f0.states3[:, 7]):  # fmt: skip
        assert np.max(np.abs(out_of_plane)) < 1e-12
    f = run_closed_loop3d(params, scenario, "lqr3d", duration_s=4.0)
    assert 0.0 < np.max(np.abs(f.states3[:, 1])) < 1e-3
    assert np.max(np.abs(f.attitude_rad[:, 2])) < math.radians(0.5)

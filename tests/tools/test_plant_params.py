"""Model mismatch: the plant flies other parameters than the controller predicts with.

Physics to check against: the hover LQR has no integrator, so on a plant whose load is
heavier by dm it holds a steady height error set by its own gains. If the autopilot's hover
throttle is right for the plant (calibrated, the default) the normalised thrust scales to the
plant's own hover thrust and the error is zero: the heavier vehicle looks nominal. If the
thrust arrives in newtons (uncalibrated) the controller must ask dT = dm g more, which its
proportional gains give only at e = -K^-1 [0, dT] (the theta row balances x against z).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import paper_report
import pytest
import simulate
from closed_loop import run_closed_loop
from plant_params import (
    apply_overrides,
    params_to_toml,
    parse_override,
    plant_params,
    write_params,
)
from two_process import fly

from mavlink_bridge.exit_codes import ExitCode
from offboard.controllers import hover_lqr_gain
from slung_load_model import ConfigError, S, load_params, load_scenario

HEAVIER_LOAD_KG = 1.3
# The hover loop's slowest closed-loop pole is ~-1.1 1/s (K_z = 10, K_vz = 8.9, 5.3 kg): after
# 20 s its error is e^-22 of the start; the rest is the wire's float32 position (~1e-7 m).
STEADY_TOL_M = 1e-4


def test_override_syntax_and_ranges() -> None:
    p = load_params()
    o = parse_override("physics.load_mass_kg=1.3")
    assert (o.section, o.key, o.value) == ("physics", "load_mass_kg", 1.3)
    assert apply_overrides(p, [o]).physics.load_mass_kg == 1.3
    q = plant_params(p, None, ["inner_loop.derivative_on_measurement=false",
                               "mpc.q_diag=[1, 1, 1, 1, 1, 1]"])  # fmt: skip
    assert q.inner_loop.derivative_on_measurement is False and q.mpc.q_diag == (1.0,) * 6
    for bad, words in (
        ("physics.load_mass_kg=-1", "out of range"),
        ("physics.load_mas=1", "unknown key"),
        ("physic.load_mass_kg=1", "unknown section"),
        ("physics.load_mass_kg", "SECTION.KEY=VALUE"),
        ("physics.load_mass_kg=heavy", "not a number"),
    ):
        with pytest.raises(ConfigError, match=words):
            plant_params(p, None, [bad])


def test_params_file_round_trip(tmp_path: Path) -> None:
    p = plant_params(
        load_params(), None, ["physics.cable_length_m=2.25", "limits.pitch_limit_rad=0.5"]
    )
    assert load_params(write_params(p, tmp_path / "p.toml")) == p
    assert "cable_length_m = 2.25" in params_to_toml(p)


@pytest.mark.parametrize("wire", [True, False])
def test_heavier_load_height_offset_as_physics_predicts(wire: bool) -> None:
    params = load_params()
    plant = params.replace(physics={"load_mass_kg": HEAVIER_LOAD_KG})
    scenario = load_scenario("hover")
    k = hover_lqr_gain(params)
    d_thrust = plant.physics.hover_thrust_n - params.physics.hover_thrust_n
    ex, ez = np.linalg.solve(k[:, :2], [0.0, -d_thrust])  # rows theta, T; columns x, z
    assert ez == pytest.approx(-0.2943, abs=1e-4)  # dm g / K_z = 0.3 * 9.81 / 10

    def steady(calibrated: bool) -> np.ndarray:
        r = run_closed_loop(params, scenario, "lqr", duration_s=20.0, plant_params=plant,
                            hover_calibrated=calibrated, wire=wire)  # fmt: skip
        return r.states[-1]

    uncal, cal = steady(False), steady(True)
    assert uncal[S.Z] == pytest.approx(ez, abs=STEADY_TOL_M)
    assert uncal[S.X] == pytest.approx(ex, abs=STEADY_TOL_M)
    assert abs(cal[S.Z]) < STEADY_TOL_M  # the heavier vehicle looks nominal in the vertical
    nominal = run_closed_loop(params, scenario, "lqr", duration_s=20.0, wire=wire).states[-1]
    assert abs(nominal[S.Z]) < STEADY_TOL_M


def test_simulate_cli_flies_the_plant_params(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.json"
    args = ["--scenario", "damping", "--controller", "lqr", "--duration", "3", "-q"]
    assert simulate.main([*args, "--summary", str(out)]) == ExitCode.OK
    nominal = json.loads(out.read_text())["metrics"]
    plant_file = write_params(load_params().replace(physics={"cable_length_m": 3.0}),
                              tmp_path / "plant.toml")  # fmt: skip
    assert simulate.main([*args, "--summary", str(out), "--plant-params", str(plant_file)]) == 0
    assert "plant differs: physics.cable_length_m: 1.5 -> 3.0" in capsys.readouterr().out
    longer = json.loads(out.read_text())["metrics"]
    assert longer != nominal
    assert simulate.main([*args, "--plant-set", "physics.cable_length_m=0"]) == ExitCode.CONFIG
    assert "out of range" in capsys.readouterr().err


@pytest.mark.slow
def test_two_processes_fly_the_plant_params(tmp_path: Path) -> None:
    """The plant process really flies --plant-params: its flight equals, bit for bit, the
    in-process flight on the same mismatch (calibrated hover throttle, as the plant's
    autopilot reads its own MPC_THR_HOVER), and differs from the nominal flight."""
    params = load_params()
    plant = params.replace(physics={"load_mass_kg": HEAVIER_LOAD_KG, "cable_length_m": 2.0})
    plant_file = write_params(plant, tmp_path / "plant.toml")
    flight = fly("step", "lqr", tmp_path / "logs", lockstep=True, duration_s=4.0,
                 plant_params_file=str(plant_file))  # fmt: skip
    assert flight.returncode == 0 and flight.summary is not None, flight.offboard_output[-2000:]
    scenario = load_scenario("step")
    mismatch = run_closed_loop(params, scenario, "lqr", duration_s=4.0, plant_params=plant)
    nominal = run_closed_loop(params, scenario, "lqr", duration_s=4.0)
    assert flight.summary.metrics == mismatch.summary().metrics
    assert flight.summary.metrics != nominal.summary().metrics


@pytest.mark.slow
def test_paper_report_with_plant_set_and_limit_column(tmp_path: Path) -> None:
    argv = ["--out", str(tmp_path), "--scenarios", "damping", "--controllers", "lqr",
            "--duration", "2", "--plant-set", "physics.load_mass_kg=1.3"]  # fmt: skip
    assert paper_report.main(argv) == ExitCode.OK
    assert load_params(tmp_path / "plant_params.toml").physics.load_mass_kg == 1.3
    results = json.loads((tmp_path / "results.json").read_text())
    lim = results["limits"]["damping"]
    assert 0.5 < lim["x_free_s"] < lim["x_bounded_s"] < 5.0
    tables = (tmp_path / "tables.md").read_text()
    assert f"| {lim['x_free_s']:.2f} / {lim['x_bounded_s']:.2f} |" in tables
    assert "physics.load_mass_kg: 1.0 -> 1.3" in tables
    assert paper_report.main([*argv[:2], "--via", "mavlink", "--uncalibrated-hover"]) == 2

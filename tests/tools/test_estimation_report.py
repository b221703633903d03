"""slung-estimation-report, shortened: the mass-step figure end to end, the JSON it writes,
and its exit codes for a bad command line and a bad parameter file."""

from __future__ import annotations

import json
from pathlib import Path

import estimation_report
import numpy as np
import pytest
from closed_loop import run_closed_loop
from controller_support import compiled_controller

from slung_load_model import Params, load_scenario


@pytest.mark.slow
def test_mass_step_figure_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "est.json"
    code = estimation_report.main(
        ["--only", "mass", "--duration", "9", "--quiet", "--json", str(out)]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "payload mass +30 %" in text and "estimator time per update" in text
    data = json.loads(out.read_text())
    mass = data["mass"]
    assert mass["true_hover_n"] == pytest.approx(5.3 * 9.81)
    # the estimate-fed NMPC re-learns the hover thrust; the truth-fed one sinks further
    assert mass["hover_within_s"] is not None and mass["hover_within_s"] <= 3.0
    assert mass["height_error_m"] < mass["truth_height_error_m"]
    assert data["median_update_ms"] > 0.0


def test_figures_from_a_flight(params: Params) -> None:
    r = run_closed_loop(
        params,
        load_scenario("wind_steady"),
        "nmpc",
        duration_s=12.0,
        controller=compiled_controller("nmpc"),
        load_source="estimate",
        sensor_noise="none",
    )
    phi_err, om_err = estimation_report.swing_errors(r)  # over the window, 10-12 s
    assert 0.0 <= phi_err < 2.0 and 0.0 <= om_err < 5.0
    assert estimation_report.steady_offset_m(r) == pytest.approx(
        abs(float(np.mean(r.states[r.t_s >= 7.0, 0] - r.x_ref_m[r.t_s >= 7.0]))), abs=1e-12
    )
    assert estimation_report.within_target(1.05, 1.0)
    assert estimation_report.within_target(0.5, 1.0)  # better counts
    assert not estimation_report.within_target(1.07, 1.0)
    assert not estimation_report.within_target(None, None)


@pytest.mark.parametrize(
    ("argv", "code"), [(["--seeds", "0"], 2), (["--params", "/nonexistent/params.toml"], 3)]
)
def test_exit_codes(argv: list[str], code: int, capsys: pytest.CaptureFixture[str]) -> None:
    assert estimation_report.main([*argv, "--quiet"]) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_an_unknown_noise_level_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        estimation_report.main(["--noise", "loud"])
    assert exc.value.code == 2
    assert "realistic" in capsys.readouterr().err


@pytest.mark.slow
def test_the_3d_comparison_on_the_3d_estimate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """step_3d, shortened to 3 s (the metric window from 1 s): nmpc3d on the 3-D estimate
    against the truth-fed nmpc3d, with the 3-D swing errors and the update's CPU time."""
    out = tmp_path / "est3d.json"
    argv = ["--only", "comparison3d", "--scenario3d", "step_3d", "--duration", "3"]
    assert estimation_report.main([*argv, "--quiet", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| step_3d |" in text and "load average" in text
    data = json.loads(out.read_text())
    (row,) = data["comparison3d"]
    assert row["scenario"] == "step_3d"
    # the swing errors' targets (issue 12: 2 deg, 5 deg/s) hold on the step's first seconds
    assert 0.0 < row["angle_rms_error_deg"] < 2.0
    assert 0.0 < row["rate_rms_error_deg_s"] < 5.0
    # the step's 2.8 m diagonal: both controllers' RMS position error is most of it early on
    assert 0.5 < row["truth_rms_m"] < 2.8 and 0.5 < row["estimate_rms_m"] < 2.8
    assert data["median_update_cpu_ms"] > 0.0
    assert all(np.isfinite(data["load_average"]))

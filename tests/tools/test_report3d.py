"""paper_report.py --3d (tools/report3d.py): the issue's figures are checked against the
numbers as the issue states them, and a short run writes the tables, JSON and figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import paper_report
import pytest
from closed_loop3d import ClosedLoop3dResult
from report3d import (
    CONTROLLERS3D,
    NO_TORQUE,
    PLANAR_SCENARIOS,
    SCENARIOS3D,
    Cell,
    figure8_trade_off,
    figure_checks,
    max_xy_error_m,
    tables_markdown,
)

from mavlink_bridge.exit_codes import ExitCode
from offboard.summary import LoopStats, RunMetrics, RunSummary, SolverStats
from slung_load_model import default_params, load_scenario

FIGURE8 = load_scenario("figure8")

BASE: dict[str, Any] = dict.fromkeys(f.name for f in RunMetrics.__dataclass_fields__.values())


def _cell(scenario: str, controller: str, duration_s: float = 20.0, **metrics: Any) -> Cell:
    values = {**BASE, "window_start_s": 0.0, "window_end_s": 6.0, **metrics}
    summary = RunSummary(
        scenario, controller, duration_s, RunMetrics(**values), SolverStats(1, 1.0, 1.0, 1.0, 0),
        LoopStats(None, 0),
    )  # fmt: skip
    return Cell(scenario, controller, summary, 0.0, None)


PLANAR = {"rms_x_m": 0.25, "rms_phi_dev_deg": 26.6, "rms_theta_deg": 8.6, "ce_deg_s": 0.38,
          "settle_5deg_s": 3.06, "max_abs_x_m": 0.61, "max_abs_phi_deg": 75.0}  # fmt: skip


def test_the_figures_are_checked_as_the_issue_states_them() -> None:
    cells = [
        _cell("damping_3d", "nmpc3d", swing_settle_s=2.9),
        _cell("damping_3d", "mpc3d", swing_settle_s=None),  # not within 20 s: >= 20 s
        _cell("figure8", "nmpc3d", rms_xy_m=0.05, max_swing_deg=7.1),
        _cell("damping", "nmpc", **PLANAR),
        # 0.5 % off, the settle one period later, CE off by 0.02 deg s (of RMS theta x 6 s)
        _cell(
            "damping",
            "nmpc3d",
            **{**PLANAR, "rms_x_m": 0.25125, "settle_5deg_s": 3.08, "ce_deg_s": 0.40},
        ),
        _cell("damping", NO_TORQUE, **{**PLANAR, "rms_x_m": 0.25 * (1 + 1e-9)}),
        _cell("step", "nmpc", **PLANAR),
        _cell("step", "nmpc3d", **{**PLANAR, "settle_5deg_s": 3.12}),  # three periods later
    ]
    checks = {k: v["met"] for k, v in figure_checks(cells, 50.0).items()}
    assert checks == {
        "damping_3d nmpc3d swing < 5 deg for good within 3.0 s": True,
        "damping_3d mpc3d settles at least 2x later than nmpc3d": True,
        "figure8 nmpc3d RMS xy <= 0.10 m": True,
        "figure8 nmpc3d swing <= 5 deg": False,
        "damping: nmpc3d in the plane = planar nmpc within 1 %": True,
        "damping: nmpc3d, plant without rotor torque (k = 0) = planar nmpc within 1e-6": True,
        "step: nmpc3d in the plane = planar nmpc within 1 %": False,
    }
    table = tables_markdown(cells, "note", 50.0, figure8_trade_off(FIGURE8, default_params()))
    assert "| figure8 nmpc3d swing <= 5 deg | 7.100 | NO |" in table
    assert "outside: settle_5deg_s 3.06 vs 3.12" in table and "**7.25 deg**" in table
    slow = [_cell("damping_3d", "nmpc3d", swing_settle_s=3.2),
            _cell("damping_3d", "mpc3d", swing_settle_s=5.0)]  # fmt: skip
    assert not any(v["met"] for v in figure_checks(slow, 50.0).values())


def test_the_max_xy_error_is_the_largest_horizontal_distance_in_the_window() -> None:
    """From the trace (the summary has the RMS only): the window's samples, both axes, the
    reference's horizontal position; samples outside the window do not count."""
    t = np.arange(0.0, 8.0, 0.5)
    states = np.zeros((t.size, 12))
    ref = np.zeros((t.size, 3))
    ref[:, 0] = 1.0  # the reference 1 m North, its height not part of the error
    ref[:, 2] = 5.0
    states[:, 0] = 1.0
    states[t == 2.0, 0:2] = [1.3, -0.4]  # 0.5 m off, in the window
    states[t == 7.0, 0] = 3.0  # 2 m off, after the window
    trace = ClosedLoop3dResult(
        FIGURE8, "nmpc3d", 2.0, False, t, states, np.zeros((t.size, 3)),
        np.zeros((t.size, 4)), ref, np.zeros((t.size, 3)),
    )  # fmt: skip
    cell = _cell("damping_3d", "nmpc3d", window_end_s=6.0)
    assert max_xy_error_m(trace, cell.summary) == pytest.approx(0.5, rel=1e-12)
    assert max_xy_error_m(None, cell.summary) is None
    table = tables_markdown([cell], "note", 50.0)
    row = next(r for r in table.splitlines() if r.startswith("| damping_3d | nmpc3d | 0-6 |"))
    assert "| max xy error [m] |" in table and row.count("|") == 11  # a column of its own


def test_the_figure8_targets_cannot_both_hold_on_the_curve() -> None:
    """The physics argument the report prints: following the curve exactly swings the load
    more than 5 deg; the scaled curve that swings 5 deg is far more than 0.10 m RMS from it,
    and 0.10 m RMS at the curve's own harmonics cannot buy the missing degrees."""
    tr = figure8_trade_off(FIGURE8, default_params())
    assert tr.on_curve_deg > 5.0 and tr.quasi_static_deg > 5.0
    assert tr.on_curve_deg * tr.scale == pytest.approx(5.0, rel=1e-12)
    assert tr.scaled_rms_m > 0.10
    assert max(tr.per_harmonic_deg) < tr.on_curve_deg - 5.0


@pytest.mark.slow
def test_a_short_3d_report_writes_its_tables_json_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "r3d"
    assert paper_report.main(["--3d", "--out", str(out), "--duration", "0.4"]) == ExitCode.OK
    doc = json.loads((out / "results3d.json").read_text())
    expected = {f"{s}/{c}" for s in SCENARIOS3D for c in CONTROLLERS3D}
    expected |= {f"{s}/{c}" for s in PLANAR_SCENARIOS for c in ("nmpc", "nmpc3d", NO_TORQUE)}
    assert set(doc["runs"]) == expected and doc["params"] == "paper"
    for run in doc["runs"].values():
        assert RunSummary.from_dict(run).duration_s == pytest.approx(0.4)
    assert doc["runs"]["damping_3d/nmpc3d"]["metrics"]["max_swing_deg"] == pytest.approx(60.0)
    table = (out / "three_d.md").read_text()
    assert "## The planar system as the special case" in table and "parameters **paper**" in table
    for name in SCENARIOS3D:
        assert (out / f"fig_{name}.png").read_bytes()[:4] == b"\x89PNG"


def test_3d_refuses_what_it_does_not_do(tmp_path: Path) -> None:
    rc = paper_report.main(["--3d", "--out", str(tmp_path / "x"), "--via", "mavlink"])
    assert rc == ExitCode.USAGE

"""A shortened paper grid: files, schema, and the physics the paper's findings rest on.

Expectations come from the physics (docs/model.md §1-3), not from printed values: the NMPC, which
predicts the swing, damps 75 deg to under 5 deg within 3.5 s; the load-blind MPC leaves the
lightly damped pendulum (alpha = 0.1 1/s) swinging at least twice as long; both predictive
controllers reach a 2 m waypoint; the hover LQR is only good near hover.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import paper_report
import pytest

from offboard.summary import RunSummary

DURATION_S = 12.0


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report")
    assert paper_report.main(["--out", str(out), "--duration", str(DURATION_S), "--jobs", "2"]) == 0
    return out


def runs(report: Path) -> dict[str, dict]:
    return json.loads((report / "results.json").read_text())["runs"]


def trace(report: Path, cell: str) -> dict[str, np.ndarray]:
    with np.load(report / "traces" / f"{cell.replace('/', '_')}.npz") as z:
        return {k: z[k] for k in z.files}


@pytest.mark.slow
def test_files_and_schema(report: Path) -> None:
    r = runs(report)
    assert sorted(r) == sorted(
        f"{s}/{c}" for s in paper_report.SCENARIOS for c in paper_report.CONTROLLERS
    )
    for key, summary in r.items():
        RunSummary.from_dict(summary)
        assert [summary["scenario"], summary["controller"]] == key.split("/")
        assert summary["duration_s"] == pytest.approx(DURATION_S)
    for name in ("tables.md", "fig5_disturbance.png", "fig6_step.png", "fig7_damping.png"):
        assert (report / name).stat().st_size > 1000, name
    tables = (report / "tables.md").read_text()
    for title in ("Table II", "Table III", "Table IV", "29.23", "198.4"):
        assert title in tables


@pytest.mark.slow
def test_no_solver_failures(report: Path) -> None:
    assert {k: v["solver"]["failures"] for k, v in runs(report).items()} == dict.fromkeys(
        runs(report), 0
    )


@pytest.mark.slow
def test_nmpc_damps_the_swing_and_the_load_blind_mpc_does_not(report: Path) -> None:
    r = runs(report)
    nmpc = r["damping/nmpc"]["metrics"]
    mpc = r["damping/mpc"]["metrics"]
    assert nmpc["settle_5deg_s"] is not None and nmpc["settle_5deg_s"] <= 3.5
    assert mpc["settle_5deg_s"] is None or mpc["settle_5deg_s"] >= 2 * nmpc["settle_5deg_s"]
    assert nmpc["final_abs_phi_deg"] < 1.0


@pytest.mark.slow
def test_step_reaches_the_waypoint_with_less_swing_for_the_nmpc(report: Path) -> None:
    for c in ("nmpc", "mpc"):
        tr = trace(report, f"step/{c}")
        last = tr["t_s"] >= DURATION_S - 2.0
        assert np.max(np.abs(tr["x_m"][last] - 2.0)) < 0.25, c
    r = runs(report)
    assert (
        r["step/nmpc"]["metrics"]["final_abs_phi_deg"]
        < r["step/mpc"]["metrics"]["final_abs_phi_deg"]
    )


@pytest.mark.slow
def test_lqr_is_good_near_hover_and_fails_far_from_it(report: Path) -> None:
    r = runs(report)
    assert r["disturbance/lqr"]["metrics"]["rms_x_m"] < 0.1
    assert r["damping/lqr"]["metrics"]["max_abs_x_m"] > 2.0


@pytest.mark.slow
def test_via_mavlink_matches_in_process(tmp_path: Path) -> None:
    """Two real processes in lockstep over loopback UDP give the in-process metrics exactly, as
    docs/paper-reproduction.md promises ("identical metrics"): the in-process path rounds
    through the same MAVLink encoders (float32 fields, quaternion, normalised thrust) and both
    run the same deterministic computation, so every number is equal bit for bit, even for
    the LQR, whose unstable closed loop would amplify any difference."""
    common = ["--scenarios", "damping,step", "--controllers", "nmpc,lqr", "--duration", "6"]
    for via in ("process", "mavlink"):
        assert paper_report.main(["--out", str(tmp_path / via), "--via", via, *common]) == 0
    local, wire = runs(tmp_path / "process"), runs(tmp_path / "mavlink")
    assert sorted(local) == sorted(wire)
    for cell, summary in local.items():
        assert wire[cell]["metrics"] == summary["metrics"], cell
        assert wire[cell]["solver"]["calls"] == summary["solver"]["calls"], cell
    assert (tmp_path / "mavlink" / "logs" / "damping_nmpc_offboard.mcap").exists()

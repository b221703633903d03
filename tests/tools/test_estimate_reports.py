"""The estimate's report tools: `paper_report.py --load-source estimate` (each cell also on
the estimate, the table beside the truth-fed one) and `slung-estimate-check`'s command line
(the success path, on two real logs, is in tests/system/test_estimate_process.py)."""

from __future__ import annotations

import json
from pathlib import Path

import estimate_check
import paper_report
import pytest

from mavlink_bridge.exit_codes import ExitCode


@pytest.mark.slow
def test_paper_report_flies_the_cells_on_the_estimate_too(tmp_path: Path) -> None:
    args = ["--out", str(tmp_path), "--scenarios", "step", "--controllers", "lqr",
            "--duration", "4", "--load-source", "estimate"]  # fmt: skip
    assert paper_report.main(args) == ExitCode.OK
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["runs"]) == {"step/lqr", "step/lqr/estimate"}
    phi_err, omega_err = results["estimate_errors_deg"]["step/lqr/estimate"]
    assert 0.0 < phi_err < 90.0 and omega_err > 0.0  # an estimate, not the truth itself
    tables = (tmp_path / "tables.md").read_text()
    assert "## On the estimate (no load sensor)" in tables
    assert "| step | LQR (hover) |" in tables
    assert (tmp_path / "traces" / "step_lqr_estimate.npz").is_file()


def test_paper_report_estimate_is_in_process_only(tmp_path: Path) -> None:
    args = ["--out", str(tmp_path), "--load-source", "estimate", "--via", "mavlink"]
    assert paper_report.main(args) == ExitCode.USAGE


def test_estimate_check_command_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = str(tmp_path / "none.mcap")
    assert estimate_check.main(["--offboard", missing, "--plant", missing]) == ExitCode.FILE
    err = capsys.readouterr().err
    assert err.startswith("slung-estimate-check: error:") and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    bad = ["--offboard", missing, "--plant", missing, "--from", "-1"]
    assert estimate_check.main(bad) == ExitCode.USAGE


def test_estimate_check_needs_estimates() -> None:
    with pytest.raises(estimate_check.CheckError, match="--load-source estimate"):
        estimate_check.compare([], estimate_check.Truth([]))

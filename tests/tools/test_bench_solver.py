"""`tools/bench_solver.py` prints what issue 13 asks of it: each configuration's median beside
the fastest converged one's (t/best) and IPOPT's, its closed-loop cost against IPOPT's, the
step's CPU time and the load average, the same numbers as its JSON; bad input is a one-line
error with the documented exit code."""

from __future__ import annotations

import json
import math
from pathlib import Path

import bench_solver
import pytest

from mavlink_bridge.exit_codes import ExitCode


def _row(out: str, name: str) -> list[str]:
    rows = [line.split() for line in out.splitlines() if line.split()[:1] == [name]]
    table = [r for r in rows if len(r) == 11]  # the results table's row (not the profile's)
    assert len(table) == 1, (name, rows)
    return table[0]


def test_bench_prints_ratios_and_cost_against_ipopt(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_json = tmp_path / "bench.json"
    argv = ["--configs", "riccati_ip,fatrop,sqp_qrqp_rti", "--configs3d", "", "--calls", "3",
            "--no-compile-check", "--json", str(out_json)]  # fmt: skip
    assert bench_solver.main(argv) == ExitCode.OK
    out = capsys.readouterr().out
    data = json.loads(out_json.read_text())
    assert "t/best t/ipopt cost/ipopt" in out
    assert list(data["configs"]) == ["riccati_ip", "fatrop", "sqp_qrqp_rti", "ipopt"]
    # the best is the fastest converged configuration: RTI (one step, whatever its residual)
    # is not one, however fast
    converged = [
        c for n, c in data["configs"].items() if c["failures"] == 0 and n != "sqp_qrqp_rti"
    ]
    best = min(c["median_ms"] for c in converged)
    ipopt = data["configs"]["ipopt"]
    for name, cfg in data["configs"].items():
        assert cfg["calls"] == 3 * len(data["episodes"]), name
        assert cfg["median_ratio_to_best"] == pytest.approx(cfg["median_ms"] / best)
        assert cfg["cost_ratio_to_ipopt"] == pytest.approx(cfg["cost"] / ipopt["cost"])
        row = _row(out, name)
        # the printed ratios are the JSON's, rounded as printed
        assert float(row[8]) == pytest.approx(cfg["median_ratio_to_best"], abs=0.006)
        assert float(row[10]) == pytest.approx(cfg["cost_ratio_to_ipopt"], abs=6e-6)
        assert cfg["step_cpu_p99_ms"] >= cfg["step_cpu_median_ms"] > 0.0
        assert f"{name:14s} median {cfg['step_cpu_median_ms']:.3f} ms" in out
    assert min(c["median_ratio_to_best"] for c in converged) == 1.0
    # the same optimum for every converged configuration: the same closed-loop cost to the
    # solvers' tolerance (fatrop's KKT tolerance 1e-6 against the cost's size ~1-40)
    for cfg in converged:
        assert cfg["cost_ratio_to_ipopt"] == pytest.approx(1.0, abs=1e-4)
    assert data["configs"]["sqp_qrqp_rti"]["iterations_max"] == 1
    load = data["load_average"]
    assert all(math.isfinite(v) and v >= 0.0 for v in (load["start"], load["end"]))
    assert f"load average: {load['start']:.2f} at the start" in out
    assert "targets for the default configuration (riccati_ip)" in out


@pytest.mark.parametrize(
    ("argv", "code", "message"),
    [
        (["--configs", "nope"], ExitCode.USAGE, "unknown config(s) nope"),
        (["--calls", "0"], ExitCode.USAGE, "--calls must be at least 1"),
        (["--rate-hz", "0"], ExitCode.USAGE, "--rate-hz must be a positive number"),
        (["--params", "/nonexistent/params.toml"], ExitCode.CONFIG, "file not found"),
    ],
)
def test_bench_rejects_bad_input(
    argv: list[str], code: int, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        assert bench_solver.main(argv) == code
    except SystemExit as exc:  # argparse's usage errors
        assert exc.code == code
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()[-1]) > 0

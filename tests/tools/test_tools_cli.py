"""The tools' CLIs, called through `main(argv)` as a user would run them."""

from __future__ import annotations

import json
from pathlib import Path

import demo
import pytest
import simulate
from PIL import Image

from mavlink_bridge.exit_codes import ExitCode
from offboard.summary import RunSummary


@pytest.mark.slow
def test_demo_flies_and_leaves_summary_logs_and_plot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert demo.main(["--duration", "4", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "=== demo summary ===" in out and "plot:" in out and "animation:" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    RunSummary.from_dict(summary)
    assert summary["scenario"] == "damping" and summary["controller"] == "nmpc"
    assert summary["duration_s"] == pytest.approx(4.0)
    assert summary["solver"]["failures"] == 0
    for name in ("offboard.mcap", "plant.mcap", "flight.png", "flight.gif"):
        assert (tmp_path / name).stat().st_size > 1000, name
    with Image.open(tmp_path / "flight.gif") as gif:
        assert gif.n_frames >= 4 * demo.DEMO_GIF_FPS  # at least the 4 s flown, at 10 fps


def test_simulate_writes_summary_and_plot(tmp_path: Path) -> None:
    summary_path, plot_path = tmp_path / "s.json", tmp_path / "p.png"
    argv = ["--scenario", "hover", "--controller", "lqr", "--duration", "2", "-q",
            "--summary", str(summary_path), "--plot", str(plot_path)]  # fmt: skip
    assert simulate.main(argv) == 0
    summary = json.loads(summary_path.read_text())
    RunSummary.from_dict(summary)
    # hovering with the load hanging is an equilibrium: nothing moves
    assert summary["metrics"]["max_abs_x_m"] < 1e-6
    assert summary["metrics"]["rms_theta_deg"] < 1e-6
    assert plot_path.stat().st_size > 1000


def test_simulate_rejects_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert simulate.main(["--scenario", "nope", "--controller", "lqr"]) == ExitCode.CONFIG
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[physics]\ngravity_m_s2 = 9.81\n")
    args = ["--scenario", "hover", "--controller", "lqr", "--params", str(bad)]
    assert simulate.main(args) == ExitCode.CONFIG
    assert "missing required key" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_solver_writes_the_documented_json(tmp_path: Path) -> None:
    import bench_solver

    out = tmp_path / "bench.json"
    argv = ["--configs", "fatrop,ipopt", "--calls", "5", "--no-compile-check", "--json", str(out)]
    assert bench_solver.main(argv) == 0
    data = json.loads(out.read_text())
    assert data["default"] == "riccati_ip"
    for name in ("fatrop", "ipopt"):
        cfg = data["configs"][name]
        for key in ("median_ms", "p99_ms", "max_ms", "failures", "cost"):
            assert key in cfg, (name, key)
        assert cfg["failures"] == 0 and cfg["median_ms"] > 0
        # where the time goes: the Hessian is one of CasADi's timed functions of each solver
        assert cfg["profile_ms"]["nlp_hess_l"] > 0 and cfg["profile_ms"]["solver_rest"] >= 0
    best = min(data["configs"][n]["median_ms"] for n in ("fatrop", "ipopt"))
    for name in ("fatrop", "ipopt"):
        cfg = data["configs"][name]
        assert cfg["median_ratio_to_best"] == pytest.approx(cfg["median_ms"] / best)
    # the same optimum: the closed-loop costs agree to the solvers' tolerance
    assert data["configs"]["fatrop"]["cost"] == pytest.approx(
        data["configs"]["ipopt"]["cost"], rel=1e-3
    )
    # the 3-D problems beside the planar ones, nmpc3d on IPOPT as their cost reference
    for name in ("nmpc3d", "mpc3d", "nmpc3d_ipopt"):
        cfg = data["configs3d"][name]
        assert cfg["failures"] == 0 and cfg["median_ms"] > 0, name
        # beside the solver's wall time, the CPU time of each whole step (solver + controller)
        assert cfg["step_cpu_p99_ms"] >= cfg["step_cpu_median_ms"] > 0, name
    assert data["configs3d"]["nmpc3d"]["cost"] == pytest.approx(
        data["configs3d"]["nmpc3d_ipopt"]["cost"], rel=1e-3
    )

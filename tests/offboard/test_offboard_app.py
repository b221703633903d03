"""The offboard process (in this process) against the scripted autopilot: CLI, loop, hold,
summary schema, hand-back. The plant simulator is used in test_offboard_integration.py."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fake_autopilot import FakeAutopilot, free_udp_port

from mavlink_bridge.exit_codes import ExitCode
from offboard.__main__ import main, parse_options
from offboard.__main__ import parse_options as _parse_cli_options
from offboard.summary import LoopStats, RunSummary, build_summary
from slung_load_model import frames, load_scenario, state
from slung_load_model.params import PRESETS, load_params, resolve_params_path


def fly(fake: FakeAutopilot, tmp_path: Path, *extra: str) -> tuple[int, dict[str, object]]:
    summary = tmp_path / "summary.json"
    fake.start()
    try:
        rc = main(["--connect", f"udpin:127.0.0.1:{fake.port}", "--controller", "lqr",
                   "--summary", str(summary), *extra])  # fmt: skip
    finally:
        fake.stop()
    return rc, json.loads(summary.read_text()) if summary.exists() else {}


def test_lockstep_answers_every_bundle_and_hands_back(tmp_path: Path) -> None:
    fake = FakeAutopilot(free_udp_port(), lockstep=True, phi_rad=math.radians(10.0))
    rc, summary = fly(fake, tmp_path, "--scenario", "hover", "--duration", "1", "--rate", "25")
    assert rc == 0
    RunSummary.from_dict(summary)  # follows the schema
    assert summary["scenario"] == "hover" and summary["controller"] == "lqr"
    assert summary["duration_s"] == pytest.approx(1.0)
    engaged = [s for s in fake.setpoints if s.engaged]
    stamps = sorted({s.stamp_ms for s in engaged})
    assert fake.engaged_at_ms is not None
    # Every step answered, 40 ms apart (SIM_STEP_HZ was set to --rate), t = 0 .. 1 s.
    assert stamps == [fake.engaged_at_ms + 40 * k for k in range(26)]
    assert fake.params["SIM_STEP_HZ"] == 25.0
    assert summary["solver"]["calls"] == 26  # type: ignore[index]
    # The load hangs 10 deg toward +North: the LQR pitches toward it (theta > 0 = nose down).
    pitch = frames.quaternion_to_euler(engaged[0].q)[1]
    assert pitch < 0
    assert fake.custom_mode == (4 << 16) | (3 << 24)  # handed back to AUTO.LOITER


def test_lost_load_sensor_sends_level_hover_thrust(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = FakeAutopilot(free_udp_port(), lockstep=True, phi_rad=math.nan)
    rc, summary = fly(fake, tmp_path, "--reference", "0,0", "--duration", "0.5")
    assert rc == 0
    engaged = [s for s in fake.setpoints if s.engaged]
    assert len(engaged) >= 25
    for s in engaged:
        assert s.thrust == pytest.approx(0.5)  # hover thrust at MPC_THR_HOVER = 0.5
        assert abs(frames.quaternion_to_euler(s.q)[1]) < 1e-6  # level
    assert "load sensor lost" in capsys.readouterr().out
    assert summary["solver"]["calls"] == 0  # type: ignore[index]
    assert summary["metrics"]["rms_x_m"] is None  # type: ignore[index]


def test_engagement_refusal_exits_engage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = FakeAutopilot(free_udp_port(), ardupilot=True)  # GUID_OPTIONS = 0
    rc, summary = fly(fake, tmp_path, "--autopilot", "ardupilot")
    assert rc == ExitCode.ENGAGE and summary == {}
    assert "refusing to fly" in capsys.readouterr().out
    assert not fake.setpoints


def test_cli_options() -> None:
    o = parse_options(["--controller", "nmpc", "--reference", "2,-1", "--rate", "20"])
    assert o.reference_xz_m == (2.0, -1.0) and o.scenario is None and o.rate_hz == 20.0
    assert o.connect == "udpin:127.0.0.1:14540"
    assert parse_options(["--controller", "mpc"]).scenario == "hover"
    assert main(["--controller", "nmpc", "--reference", "two"]) == ExitCode.USAGE
    assert main(["--controller", "nmpc", "--scenario", "a", "--reference", "0,0"]) == 2
    assert main(["--controller", "nmpc", "--scenario", "no_such_scenario"]) == ExitCode.CONFIG


def test_build_summary_schema_and_values() -> None:
    sc = load_scenario("damping")
    t = np.arange(0, 10.001, 0.02)
    phi = np.radians(75.0) * np.exp(-t) * np.cos(3 * t)
    states = np.array([state(x_m=0.1, phi_rad=p) for p in phi])
    s = build_summary("damping", "nmpc", 10.0, t, states, np.full(t.size, 0.01), np.zeros(t.size),
                      [0.001, 0.002, 0.003], 1, LoopStats(4.5, 2), sc.metric_window)  # fmt: skip
    assert RunSummary.from_json(s.to_json()) == s  # the file format round-trips
    assert s.metrics.rms_x_m == pytest.approx(0.1)
    assert s.metrics.settle_5deg_s is not None and 1.0 < s.metrics.settle_5deg_s < 4
    assert s.to_dict()["solver"] == {"calls": 3, "median_ms": pytest.approx(2.0),
                                     "p99_ms": pytest.approx(2.98), "max_ms": pytest.approx(3.0),
                                     "failures": 1}  # fmt: skip
    assert s.loop == LoopStats(latency_p99_ms=4.5, overruns=2)
    empty = build_summary("hover", "lqr", 0.0, [], np.zeros((0, 6)), [], [], [], 0, None)
    assert RunSummary.from_json(empty.to_json()) == empty
    assert empty.solver.median_ms is None and empty.loop.latency_p99_ms is None


def test_a_summary_file_that_does_not_follow_the_schema_is_refused() -> None:
    good = build_summary("hover", "lqr", 0.0, [], np.zeros((0, 6)), [], [], [], 0, None).to_dict()
    with pytest.raises(ValueError, match="summary lacks 'scenario'"):
        RunSummary.from_dict({k: v for k, v in good.items() if k != "scenario"})
    with pytest.raises(ValueError, match=r"summary\['solver'\] keys"):
        RunSummary.from_dict({**good, "solver": {"calls": 1}})
    with pytest.raises(ValueError, match="not JSON"):
        RunSummary.from_json("{")


def test_loop_timer_counts_latency_overruns_and_resends() -> None:
    from offboard.timing import LoopTimer

    timer = LoopTimer(period_s=0.02)
    timer.record(0.000, 0.001)
    timer.record(0.020, 0.045)  # 25 ms from telemetry to setpoint: an overrun
    timer.record(0.020, 0.075, fresh=False)  # a re-send: no latency sample, not an overrun
    assert timer.overruns == 1 and timer.resends == 1 and len(timer.latencies_s) == 2
    assert timer.stats().latency_p99_ms == pytest.approx(24.76, abs=0.01)
    std, worst = timer.jitter_ms()
    assert worst == pytest.approx(24.0) and std is not None


def test_a_preset_name_resolves_to_its_packaged_file_in_every_cli() -> None:
    """`--params tuned` works in the two processes as in the tools (issue 13's presets)."""
    assert resolve_params_path("tuned") == PRESETS["tuned"]
    assert resolve_params_path("my.toml") == Path("my.toml")
    opts = _parse_cli_options(["--controller", "lqr", "--params", "tuned"])
    assert opts.params_path == PRESETS["tuned"]
    assert load_params(opts.params_path) == load_params("tuned") != load_params("paper")

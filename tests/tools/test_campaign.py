"""Monte-Carlo campaigns: seeded draws, the Dask paths (LocalCluster and a separately started
scheduler + worker), the JSON-lines file, interruption and --resume.

Every flight is deterministic, so a flight on a Dask worker must give exactly the record that
`--replay` (in this process) gives for the same (seed, index): that is what the Dask tests
compare. Flights are short (2 s) and few.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import campaign
import pytest
from campaign_sample import CampaignConfig, draw, draw_sample, fly_sample, parse_spreads
from processes import REPO, Proc

from mavlink_bridge.exit_codes import ExitCode
from slung_load_model import ConfigError, S

SPREAD = "load_mass=0.3,cable_length=0.3,vehicle_mass=0.2"
DURATION_S = "2"
START_TIMEOUT_S = 120.0  # a bound far above a cluster start on a loaded 2-core machine


def config(spread: str = SPREAD, seed: int = 7) -> CampaignConfig:
    return CampaignConfig("damping", "lqr", parse_spreads(spread), seed, duration_s=2.0)


def comparable(rec: dict[str, Any]) -> dict[str, Any]:
    """A record without what depends on the machine (wall time) or the solver's timing."""
    return {k: v for k, v in rec.items() if k not in ("wall_s", "cpu_s", "solver_median_ms")}


def lines(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines()]


def argv(path: Path, samples: int, *extra: str) -> list[str]:
    return ["--scenario", "damping", "--controller", "lqr", "--samples", str(samples),
            "--spread", SPREAD, "--seed", "7", "--duration", DURATION_S, "--json", str(path),
            "-q", *extra]  # fmt: skip


def test_spreads_parse_and_reject() -> None:
    assert parse_spreads("vehicle_mass=0.2, load_mass=0.3") == (
        ("load_mass", 0.3),
        ("vehicle_mass", 0.2),
    )
    for bad in ("mass=0.3", "load_mass", "load_mass=2", "load_mass=-0.1", "wind=x"):
        with pytest.raises(ConfigError, match="--spread"):
            parse_spreads(bad)


def test_draws_are_seeded_per_sample_and_per_spread() -> None:
    a, b = draw_sample(config(), 3), draw_sample(config(), 3)
    assert a.draws == b.draws and a.plant == b.plant
    assert draw_sample(config(), 4).draws != a.draws
    assert draw_sample(config(seed=8), 3).draws != a.draws
    # a spread's draw does not depend on the other spreads given
    alone = draw_sample(config("load_mass=0.3"), 3)
    assert alone.draws["load_mass"] == a.draws["load_mass"]
    assert alone.plant.physics.cable_length_m == 1.5
    # within the spread, and applied to the plant
    u = a.draws["load_mass"]
    assert abs(u) <= 0.3 and a.plant.physics.load_mass_kg == pytest.approx(1.0 * (1 + u))
    draws = [draw(7, i, "vehicle_mass", 0.2) for i in range(200)]
    assert max(map(abs, draws)) <= 0.2 and min(draws) < -0.15 and max(draws) > 0.15


def test_wind_swing_and_gains_spreads() -> None:
    c = CampaignConfig("damping", "lqr", parse_spreads("wind=0.1,swing=0.2,inner_gains=0.3"), 1)
    s = draw_sample(c, 0)
    weight_n = s.plant.physics.hover_thrust_n
    assert s.scenario.disturbance.fx_n == pytest.approx(s.draws["wind"] * weight_n)
    assert math.degrees(s.scenario.initial_state[S.PHI]) == pytest.approx(
        75.0 * (1 + s.draws["swing"])
    )
    assert s.plant.inner_loop.kp == pytest.approx(-8800.0 * (1 + s.draws["inner_gains"]))


def test_report_percentiles_and_worst() -> None:
    recs = [
        {"index": i, "status": "ok", "solver_failures": 0, "unstable": i == 3,
         "metrics": {**dict.fromkeys(campaign.METRICS, 1.0), "settle_5deg_s": float(i)}}
        for i in range(4)
    ]  # fmt: skip
    recs[2]["metrics"]["settle_5deg_s"] = None
    recs.append({"index": 4, "status": "exception", "error": "ValueError: x"})
    rep = campaign.build_report(recs, worst=2)
    assert rep["flights"] == 5 and rep["exceptions"] == 1 and rep["unstable"] == 1
    assert rep["never_settled"] == 1 and rep["metrics"]["settle_5deg_s"]["max"] == float("inf")
    assert rep["worst"] == [4, 2]


@pytest.mark.slow
def test_local_cluster_matches_replay_and_resume_skips_finished(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "c.jsonl"
    assert campaign.main(argv(path, 3, "--workers", "2")) == ExitCode.OK
    out = capsys.readouterr().out
    assert "campaign: damping / lqr, 3 flights" in out and "replay: python tools/campaign.py" in out
    header, *records = lines(path)
    assert header["campaign"] == config().to_dict()
    by_index = {r["index"]: r for r in records}
    assert sorted(by_index) == [0, 1, 2]
    for i, rec in by_index.items():  # a worker's flight is the in-process replay's, exactly
        assert comparable(rec) == comparable(fly_sample(config(), i))
    # resume: 2 more samples; the 3 finished lines stay as they were
    before = path.read_text()
    assert campaign.main(argv(path, 5, "--workers", "1", "--resume")) == ExitCode.OK
    assert "2 flights to fly (3 already in" in capsys.readouterr().err
    assert path.read_text().startswith(before)
    assert sorted(r["index"] for r in lines(path)[1:]) == [0, 1, 2, 3, 4]
    # another campaign's file is refused with --resume
    other = argv(path, 5, "--resume")
    other[other.index("7")] = "8"
    assert campaign.main(other) == ExitCode.FILE
    assert "another campaign" in capsys.readouterr().err


@pytest.mark.slow
def test_replay_prints_the_record(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert campaign.main(argv(tmp_path / "x.jsonl", 5, "--replay", "4")) == ExitCode.OK
    rec = json.loads(capsys.readouterr().out)
    assert comparable(rec) == comparable(fly_sample(config(), 4))
    assert not (tmp_path / "x.jsonl").exists()  # a replay writes no results
    assert campaign.main(argv(tmp_path / "x.jsonl", 5, "--replay", "5")) == ExitCode.USAGE


def _env() -> dict[str, str]:
    """A worker started by hand needs the project importable (docs/campaigns.md)."""
    path = os.pathsep.join([str(REPO), str(REPO / "tools")])
    return {**os.environ, "PYTHONPATH": path, "PYTHONUNBUFFERED": "1"}


@pytest.mark.slow
def test_campaign_on_a_separately_started_scheduler(tmp_path: Path) -> None:
    sched_file = tmp_path / "scheduler.json"
    env = _env()
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
         "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    worker: subprocess.Popen[bytes] | None = None
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not sched_file.exists() and time.monotonic() < deadline:
            assert scheduler.poll() is None, "the scheduler exited"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
             "--nworkers", "1", "--no-dashboard"],
            env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        path = tmp_path / "remote.jsonl"
        cmd = [sys.executable, str(REPO / "tools" / "campaign.py"),
               *argv(path, 2, "--scheduler", address)]  # fmt: skip
        run = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True,
                             timeout=START_TIMEOUT_S)  # fmt: skip
        assert run.returncode == 0, run.stderr[-3000:]
        assert f"on {address}" in run.stderr
        records = {r["index"]: r for r in lines(path)[1:]}
        assert sorted(records) == [0, 1]
        for i, rec in records.items():
            assert comparable(rec) == comparable(fly_sample(config(), i))
    finally:
        for p in (worker, scheduler):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(20.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5.0)


def test_unreachable_scheduler_is_a_configuration_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from fake_autopilot import free_udp_port

    address = f"tcp://127.0.0.1:{free_udp_port()}"  # nothing listens there (TCP)
    rc = campaign.main(argv(tmp_path / "c.jsonl", 1, "--scheduler", address))
    assert rc == ExitCode.CONFIG
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err


@pytest.mark.slow
def test_interrupted_campaign_keeps_finished_flights_and_resumes(tmp_path: Path) -> None:
    """SIGINT (and SIGTERM) mid-campaign: exit 130, the finished flights are in the file, and
    --resume flies only the others."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        path = tmp_path / f"int-{sig.name}.jsonl"
        samples = 40  # far more than fly before the signal
        proc = Proc(["tools/campaign.py", *argv(path, samples, "--workers", "1")])
        try:
            deadline = time.monotonic() + START_TIMEOUT_S
            while time.monotonic() < deadline and proc.p.poll() is None:
                if path.exists() and len(path.read_text().splitlines()) >= 3:
                    break
                time.sleep(0.05)
            assert proc.p.poll() is None, proc.text
            proc.p.send_signal(sig)
            assert proc.wait(60.0) == ExitCode.INTERRUPTED, proc.text
        finally:
            proc.stop()
        assert "rerun with --resume" in proc.text
        kept = {r["index"] for r in lines(path)[1:]}
        assert 2 <= len(kept) < samples
    # resume it with a few more samples than it kept: only the missing indices fly
    samples = max(kept) + 3
    run = subprocess.run(
        [sys.executable, "tools/campaign.py", *argv(path, samples, "--workers", "1", "--resume")],
        cwd=REPO, env=_env(), capture_output=True, text=True, timeout=START_TIMEOUT_S,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    missing = samples - len(kept)
    assert f"{missing} flights to fly ({len(kept)} already in" in run.stderr
    indices = [r["index"] for r in lines(path)[1:]]
    assert len(indices) == len(set(indices)) == samples  # nothing flown twice


def test_adaptation_is_refused_for_a_controller_without_a_cable(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert campaign.main(argv(tmp_path / "a.jsonl", 2, "--adapt-cable")) == ExitCode.CONFIG
    assert "adapt_cable" in capsys.readouterr().err
    assert not (tmp_path / "a.jsonl").exists()


@pytest.mark.slow
def test_adaptive_nmpc_learns_each_sample_cable_from_the_nominal() -> None:
    """With --adapt-cable the campaign's controller starts every flight from the nominal
    params (it is reset between flights) and ends it predicting with that sample's cable
    (the tolerance: the central differences' truncation at 50 Hz for the third harmonic of
    the swing, as in tests/offboard/test_cable_adaptation.py)."""
    from campaign_sample import worker_controller

    from offboard.controllers import PredictiveController

    adaptive = CampaignConfig(
        "damping", "nmpc", parse_spreads("cable_length=0.3"), 7, duration_s=3.0, adapt_cable=True
    )
    assert adaptive.to_dict()["adapt_cable"] is True
    nmpc = worker_controller(adaptive)
    assert isinstance(nmpc, PredictiveController)
    lengths = []
    for i in (0, 1):
        rec = fly_sample(adaptive, i)
        assert rec["status"] == "ok" and rec["solver_failures"] == 0
        true_m = rec["plant_physics"]["cable_length_m"]
        lengths.append(true_m)
        w = math.sqrt(9.81 * 5.0 / (4.0 * true_m))  # the coupled swing's frequency
        assert abs(nmpc.cable_length_m - true_m) / true_m <= (3 * w * 0.02) ** 2 / 6
    assert abs(lengths[0] - lengths[1]) > 0.01  # two different cables, each learned
    nmpc.reset()
    assert nmpc.cable_length_m == 1.5

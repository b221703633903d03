"""`campaign.py --profile N`: where a flight's CPU goes; and the load average beside a wall time.

The profile flies the real flights (the same records as a worker's), so its figures are a
split of real flights' CPU time: the parts add up to each flight's own CPU time.
"""

from __future__ import annotations

import math
import time

import campaign
import pytest
from campaign_profile import PARTS, format_profile, profile_flights
from campaign_sample import CampaignConfig, fly_sample, parse_spreads
from closed_loop import ClosedLoopResult
from wire_roundtrip import WireRoundTrip

from mavlink_bridge.exit_codes import ExitCode
from plant_sim.physics import PlantPhysics

SPREAD = "load_mass=0.3,cable_length=0.3,vehicle_mass=0.2"


def config() -> CampaignConfig:
    return CampaignConfig("damping", "lqr", parse_spreads(SPREAD), 7, duration_s=2.0)


def test_profile_splits_each_flight_cpu_into_its_parts() -> None:
    originals = (
        PlantPhysics.advance,
        PlantPhysics.truth,
        WireRoundTrip.telemetry,
        ClosedLoopResult.summary,
    )
    profile = profile_flights(config(), [1, 2])
    assert [f.index for f in profile.flights] == [1, 2]
    for f in profile.flights:
        assert set(f.parts_s) == set(PARTS)
        assert all(v >= 0.0 for v in f.parts_s.values())
        # the remainder is the loop's own: the parts add up to the flight's CPU time
        assert math.isclose(sum(f.parts_s.values()), f.cpu_s, rel_tol=1e-9, abs_tol=1e-9)
        for part in ("controller step", "plant physics", "wire"):
            assert f.parts_s[part] > 0.0, part
        # the profiled flight is the real one: the settle time a worker's record gives
        assert f.settle_s == fly_sample(config(), f.index)["metrics"]["settle_5deg_s"]
    assert profile.controller_build_s >= 0.0
    # the wrapped methods are the classes' own again
    assert originals == (
        PlantPhysics.advance,
        PlantPhysics.truth,
        WireRoundTrip.telemetry,
        ClosedLoopResult.summary,
    )
    text = format_profile(profile, workers=2, samples=200)
    for part in PARTS:
        assert part in text
    assert f"CPU per flight {profile.mean_cpu_s:.3f} s" in text


def test_profile_on_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["--scenario", "damping", "--controller", "lqr", "--samples", "10", "--spread",
            SPREAD, "--seed", "7", "--duration", "2", "-q"]  # fmt: skip
    assert campaign.main([*args, "--profile", "2"]) == ExitCode.OK
    out = capsys.readouterr().out
    assert out.startswith("profile: 2 flight(s) in this process")
    assert "plant physics" in out and "10 such flights over" in out
    for bad in ("0", "10"):
        assert campaign.main([*args, "--profile", bad]) == ExitCode.USAGE
        assert "--profile must be in [1, 10)" in capsys.readouterr().err


def test_load_sampler_samples_the_load_average_while_it_runs() -> None:
    with campaign.LoadSampler(period_s=0.05) as load:
        deadline = time.monotonic() + 5.0
        while len(load.samples) < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
    assert len(load.samples) >= 4  # at least three while running, one at the end
    summary = load.summary()
    assert summary is not None
    assert summary["min"] <= summary["mean"] <= summary["max"]
    assert all(math.isfinite(v) and v >= 0.0 for v in load.samples)
    assert campaign.LoadSampler().summary() is None  # never started: no samples

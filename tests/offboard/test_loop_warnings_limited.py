"""A flickering load sensor (usable, lost, usable, ... every cycle) in the real control loop:
the hold warning and the resume line are each said at most every 5 s of wall time, with the
count of the repeats, instead of every cycle (the issue saw 143 lines in 5 s). The loop runs
on the scripted vehicle of test_loop_in_process.py, in lockstep."""

from __future__ import annotations

from test_loop_in_process import Clock, ScriptedVehicle, estimate, make_loop

from mavlink_bridge.rate_limit import DEFAULT_EVERY_S
from offboard.loop import LoopConfig
from slung_load_model import Params, default_params

CYCLE_S = 0.02


def test_a_flickering_sensor_is_warned_once_per_interval() -> None:
    params: Params = default_params()
    v = ScriptedVehicle(Clock())
    n = 600  # 12 s of 50 Hz bundles, the load sensor lost every other one
    for k in range(n):
        v.bundle_at(k * CYCLE_S, estimate(k * CYCLE_S, load_valid=k % 2 == 0))
    loop, _, said = make_loop(params, v, LoopConfig(lockstep=True, duration_s=(n - 1) * CYCLE_S))
    loop.run()
    holds = [s for s in said if s.startswith("warning: load sensor lost")]
    resumes = [s for s in said if s.startswith("telemetry usable again")]
    assert loop.record.hold_cycles == n // 2  # every lost cycle held, said or not
    wall_s = (n - 1) * CYCLE_S
    most = int(wall_s / DEFAULT_EVERY_S) + 1
    assert 1 <= len(holds) <= most and 1 <= len(resumes) <= most
    assert "[repeated" in holds[-1] and "more times in the last 5 s]" in holds[-1]
    assert len(said) < 20  # was 600: one line per cycle

"""The offboard's 3-D flight record is bounded like the planar one: it keeps only the rows the
3-D metrics need (rms_xy_m, max_swing_deg, swing_settle_s and the planar projection's), and
their metrics equal those of the whole flight exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_loop3d import ClosedLoop3dResult, IdentityWire3d, run_closed_loop3d

from offboard.controller_api import Command3d
from offboard.flight_record3d import FlightRecord3d
from slung_load_model import compute_metrics3, default_params, load_scenario
from slung_load_model.layout3d import S3, state3
from slung_load_model.metrics import FINAL_SPAN_S
from slung_load_model.scenario import MetricWindow


def _record(run: ClosedLoop3dResult) -> tuple[FlightRecord3d, int]:
    """The run's samples into a record, one command per sample as the offboard records."""
    n = run.t_s.size - 1
    record = FlightRecord3d(run.scenario.metric_window, run.scenario.reference3)
    for k in range(n):
        roll, theta, yaw, thrust = (float(v) for v in run.command[k])
        record.add(float(run.t_s[k]), run.states3[k], Command3d(roll, theta, thrust, yaw))
    return record, n


@pytest.mark.parametrize(
    ("scenario", "controller", "duration_s"),
    [("damping_3d", "lqr3d", 30.0), ("wind_3d", "lqr3d", 40.0), ("figure8", "lqr3d", 45.0)],
)
def test_the_kept_rows_give_the_3d_metrics_of_the_whole_flight(
    scenario: str, controller: str, duration_s: float
) -> None:
    sc = load_scenario(scenario)
    run = run_closed_loop3d(default_params(), sc, controller, duration_s=duration_s,
                            wire=IdentityWire3d())  # fmt: skip
    record, n = _record(run)
    kept = record.array()
    assert record.samples == n and kept.shape[0] < n  # something was forgotten
    t, xs, theta = run.t_s[:n], run.states3[:n], run.command[:n, 1]
    full = compute_metrics3(t, xs, theta, run.p_ref_m[:n], sc.metric_window).as_dict()
    p_ref_kept, _ = sc.reference3(kept[:, 0])  # what the offboard's summary evaluates
    bounded = compute_metrics3(kept[:, 0], kept[:, 1:13], kept[:, 14], p_ref_kept,
                               sc.metric_window).as_dict()  # fmt: skip
    assert bounded == full  # exactly: the same samples enter every sum and maximum


def test_a_long_3d_flight_keeps_a_bounded_number_of_rows() -> None:
    rate_hz, window = 50.0, MetricWindow(0.0, 10.0)
    record = FlightRecord3d(window)
    rng = np.random.default_rng(7)
    kept_counts = []
    hold = Command3d(0.0, 0.0, 49.05)
    for k in range(int(1800 * rate_hz)):  # half an hour at 50 Hz
        swing = math.radians(6.0 if k % 997 == 0 else 1.0)  # now and then above 5 deg
        az = rng.uniform(-math.pi, math.pi)
        q = (math.sin(swing) * math.cos(az), math.sin(swing) * math.sin(az), -math.cos(swing))
        x = state3(p_m=(rng.normal(0.0, 0.1), rng.normal(0.0, 0.1), 0.0), q=q)
        record.add(k / rate_hz, x, hold)
        if k % 10000 == 0:
            kept_counts.append(record.kept_samples)
    bound = (window.end_s - window.start_s + FINAL_SPAN_S) * rate_hz + 12
    assert record.samples == 1800 * 50
    assert max(kept_counts + [record.kept_samples]) <= bound
    assert record.array().shape[1] == 1 + len(S3) + 3

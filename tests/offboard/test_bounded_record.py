"""Bounded memory of the offboard's per-cycle records: the flight record keeps only the
samples the metrics need, and its metrics equal those of the whole trajectory; the solve-time
and timing reservoirs are exact up to their capacity and bounded after it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_loop import run_closed_loop

from offboard.flight_record import FINAL_SPAN_S, FlightRecord
from offboard.sample_reservoir import SampleReservoir
from offboard.summary import build_summary, solver_stats
from offboard.timing import LoopTimer
from slung_load_model import compute_metrics, default_params, load_scenario
from slung_load_model.scenario import MetricWindow


def _record(t: np.ndarray, states: np.ndarray, theta: np.ndarray, x_ref: np.ndarray,
            window: MetricWindow) -> FlightRecord:  # fmt: skip
    record = FlightRecord(window=window)
    for k in range(t.size):
        record.add(float(t[k]), states[k], float(theta[k]), 49.05, float(x_ref[k]))
    return record


@pytest.mark.parametrize(("scenario", "controller"), [("damping", "lqr"), ("step", "lqr")])
def test_the_kept_samples_give_the_metrics_of_the_whole_flight(
    scenario: str, controller: str
) -> None:
    sc = load_scenario(scenario)
    run = run_closed_loop(default_params(), sc, controller, duration_s=40.0)
    t, xs = run.t_s[:-1], run.states[:-1]  # one command per sample, as the offboard records
    theta, xr = run.theta_cmd_rad[: t.size], run.x_ref_m[: t.size]
    record = _record(t, xs, theta, xr, sc.metric_window)
    kept = record.trajectory()
    assert record.samples == t.size and kept.shape[0] < t.size  # something was forgotten
    full = compute_metrics(t, xs, theta, xr, sc.metric_window).as_dict()
    bounded = compute_metrics(kept[:, 0], kept[:, 1:7], kept[:, 7], kept[:, 9],
                              sc.metric_window).as_dict()  # fmt: skip
    assert bounded == full  # exactly: the same samples enter every sum and maximum


def test_a_long_flight_keeps_a_bounded_number_of_rows() -> None:
    rate_hz, window = 50.0, MetricWindow(0.0, 10.0)
    record = FlightRecord(window=window)
    rng = np.random.default_rng(7)
    kept_counts = []
    for k in range(int(3600 * rate_hz)):  # an hour at 50 Hz
        t = k / rate_hz
        x = np.zeros(6)
        x[0] = rng.normal(0.0, 0.1)
        x[4] = math.radians(6.0 if k % 997 == 0 else 1.0)  # now and then above 5 deg
        record.add(t, x, 0.0, 49.05, 0.0)
        if k % 10000 == 0:
            kept_counts.append(record.kept_samples)
    bound = (window.end_s - window.start_s + FINAL_SPAN_S) * rate_hz + 8
    assert record.samples == 3600 * 50
    assert max(kept_counts + [record.kept_samples]) <= bound


def test_the_reservoir_is_exact_up_to_its_capacity_then_bounded() -> None:
    values = np.random.default_rng(3).exponential(1e-3, 5000)
    exact = SampleReservoir(capacity=5000)
    small = SampleReservoir(capacity=1000)
    for v in values:
        exact.append(v)
        small.append(v)
    assert exact.exact and not small.exact
    assert exact.percentile(99) == float(np.percentile(values, 99))
    assert exact.percentile(50) == float(np.median(values))
    assert small.count == 5000 and small.values().size == 1000 and small.nbytes() == 8000
    # count, max, mean, std stay exact after sampling began
    assert small.max == values.max() and small.percentile(100) == values.max()
    assert small.mean == pytest.approx(values.mean(), rel=1e-12)
    assert small.std == pytest.approx(values.std(), rel=1e-9)
    # the sampled median is a sample of 1000 of an exponential: within 5 standard errors
    # (the median's standard error is 1 / (2 f(m) sqrt(n)), f(m) = 1 / (2 * scale) here)
    scale = 1e-3
    se = scale / math.sqrt(1000)
    assert abs(small.percentile(50) - scale * math.log(2)) < 5 * se  # type: ignore[operator]


def test_solver_stats_from_a_reservoir_equal_those_from_the_list() -> None:
    times = list(np.random.default_rng(5).uniform(1e-3, 4e-3, 3000)) + [math.nan]
    reservoir = SampleReservoir()
    for v in times:
        reservoir.append(v)
    assert solver_stats(reservoir, 2) == solver_stats(times, 2)


def test_loop_timing_from_reservoirs_equals_the_list_figures() -> None:
    timer = LoopTimer(period_s=0.02)
    rng = np.random.default_rng(11)
    sent = 0.0
    lat, iv = [], []
    for k in range(2000):
        step = 0.02 + rng.normal(0.0, 0.001)
        latency = abs(rng.normal(0.002, 0.0005))
        sent += step
        timer.record(sent - latency, sent)
        lat.append(latency)
        if k:
            iv.append(step)
    assert timer.latency_ms(99) == pytest.approx(float(np.percentile(np.asarray(lat) * 1e3, 99)))
    std, worst = timer.jitter_ms()
    dev = (np.asarray(iv) - 0.02) * 1e3
    assert std == pytest.approx(float(np.std(dev)), rel=1e-9)
    assert worst == pytest.approx(float(np.max(np.abs(dev))), rel=1e-9)


def test_the_summary_from_the_bounded_record_equals_the_full_one() -> None:
    sc = load_scenario("damping")
    run = run_closed_loop(default_params(), sc, "lqr", duration_s=30.0)
    t, xs = run.t_s[:-1], run.states[:-1]
    theta, xr = run.theta_cmd_rad[: t.size], run.x_ref_m[: t.size]
    record = _record(t, xs, theta, xr, sc.metric_window)
    for v in run.solve_times_s:
        record.solve_times.append(v)
    kept = record.trajectory()
    full = build_summary("damping", "lqr", 30.0, t, xs, theta, xr, run.solve_times_s, 0, None,
                         window=sc.metric_window)  # fmt: skip
    bounded = build_summary("damping", "lqr", 30.0, kept[:, 0], kept[:, 1:7], kept[:, 7],
                            kept[:, 9], record.solve_times, 0, None,
                            window=sc.metric_window)  # fmt: skip
    assert bounded == full

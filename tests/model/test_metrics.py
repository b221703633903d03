"""Metrics that mean what they say: settle from the event, wrapped angles, maxima, windows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.summary import build_summary, format_summary
from slung_load_model import compute_metrics
from slung_load_model.metrics import wrap_deg
from slung_load_model.scenario import MetricWindow

DT_S = 0.01


def trajectory(phi_deg: np.ndarray, t_end_s: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, t_end_s + DT_S / 2, DT_S)
    states = np.zeros((t.size, 6))
    states[:, 4] = np.radians(phi_deg(t) if callable(phi_deg) else phi_deg)
    return t, states


def test_settle_counts_from_the_window_start() -> None:
    # swinging 10 deg until t = 3 s, hanging after; the event (step) at 1 s
    t, xs = trajectory(lambda t: np.where(t < 3.0 - 1e-9, 10.0, 0.0))
    zeros = np.zeros(t.size)
    from_step = compute_metrics(t, xs, zeros, zeros, MetricWindow(1.0, 6.0))
    from_zero = compute_metrics(t, xs, zeros, zeros, MetricWindow(0.0, 6.0))
    assert from_step.settle_5deg_s == pytest.approx(2.0)
    assert from_zero.settle_5deg_s == pytest.approx(3.0)
    assert (from_step.window_start_s, from_step.window_end_s) == (1.0, 6.0)


def test_settle_zero_or_never() -> None:
    t, xs = trajectory(lambda t: np.where(t < 0.5, 10.0, 1.0))
    zeros = np.zeros(t.size)
    # above the threshold only before the event: settled from the event on
    assert compute_metrics(t, xs, zeros, zeros, MetricWindow(1.0, 6.0)).settle_5deg_s == 0.0
    t, xs = trajectory(lambda t: 10.0 * np.cos(2.5 * t))
    assert compute_metrics(t, xs, zeros, zeros, MetricWindow(0.0, 6.0)).settle_5deg_s is None


def test_angles_are_wrapped_before_final_values_maxima_and_settle() -> None:
    # the load loops over the top once (0 -> 360 deg by t = 4 s) and then hangs
    t, xs = trajectory(lambda t: np.clip(90.0 * t, 0.0, 360.0))
    zeros = np.zeros(t.size)
    m = compute_metrics(t, xs, zeros, zeros, MetricWindow(0.0, 6.0))
    assert m.final_abs_phi_deg == pytest.approx(0.0, abs=1e-9)
    assert m.max_abs_phi_deg == pytest.approx(180.0, abs=1.0)
    # last above 5 deg at 355 deg (t = 3.944 s)
    assert m.settle_5deg_s == pytest.approx(355.0 / 90.0, abs=2 * DT_S)
    # the RMS keeps the raw angle (the paper's figure)
    assert m.rms_phi_dev_deg > 180.0
    assert wrap_deg([190.0, -190.0, 360.0, 5.0]).tolist() == pytest.approx([-170, 170, 0, 5])


def test_maxima_and_finals() -> None:
    t, xs = trajectory(np.zeros(1001))
    xs[:, 0] = np.where(t > 9.0, 0.25, 0.0)
    xs[500, 0] = -3.0
    theta = np.radians(np.where(np.abs(t - 2.0) < DT_S / 2, -30.0, 1.0))
    m = compute_metrics(t, xs, theta, np.zeros(t.size), MetricWindow(0.0, 6.0))
    assert m.max_abs_x_m == pytest.approx(3.0)
    assert m.final_abs_x_m == pytest.approx(0.25)
    assert m.max_abs_theta_deg == pytest.approx(30.0)


def test_summary_states_the_windows() -> None:
    t, xs = trajectory(lambda t: 10.0 * np.exp(-t))
    s = build_summary("step", "nmpc", 10.0, t, xs, np.zeros(t.size), np.zeros(t.size), [], 0,
                      None, MetricWindow(1.0, 6.0))  # fmt: skip
    text = format_summary(s)
    assert "over 1.0-6.0 s: RMS x" in text
    assert "after t = 1.0 s" in text and "whole run: max |x|" in text and "last 2 s" in text
    # 10 exp(-t) deg drops under 5 deg at ln 2 = 0.69 s, before the event at 1 s
    assert math.log(2.0) < 1.0 and s.metrics.settle_5deg_s == 0.0
    # from t = 0 it is ln 2, to the sample
    m = compute_metrics(t, xs, np.zeros(t.size), np.zeros(t.size), MetricWindow(0.0, 6.0))
    assert m.settle_5deg_s == pytest.approx(math.log(2.0), abs=DT_S)

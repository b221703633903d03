"""The run summary's 3-D fields (issue 11): `build_summary3` reports what `build_summary` does
for a flight in the plane, round-trips through JSON, and older files without the 3-D keys
still read."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.summary import RunSummary, build_summary, build_summary3
from slung_load_model import default_params
from slung_load_model.layout import S
from slung_load_model.layout3d import planar_to_exact
from slung_load_model.scenario import MetricWindow


def _planar_flight() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A made-up planar trajectory (a decaying swing while the vehicle wanders)."""
    t = np.arange(0.0, 8.0, 0.02)
    xs = np.zeros((t.size, 6))
    xs[:, S.X] = 0.3 * np.sin(0.9 * t)
    xs[:, S.Z] = 0.05 * np.cos(t)
    xs[:, S.PHI] = math.radians(60.0) * np.exp(-0.5 * t) * np.cos(2.86 * t)
    xs[:, S.OMEGA] = np.gradient(xs[:, S.PHI], t)
    return t, xs, 0.1 * np.sin(t)


def test_summaries_carry_the_3d_fields_and_read_older_files() -> None:
    t, xs, theta = _planar_flight()
    window = MetricWindow(0.0, 6.0)
    s2 = build_summary("p", "nmpc", 8.0, t, xs, theta, np.zeros(t.size), [1e-3], 0, None, window)
    xs3 = np.array([planar_to_exact(x) for x in xs])
    s3 = build_summary3(
        "p", "nmpc3d", 8.0, t, xs3, theta, np.zeros((t.size, 3)), [1e-3], 0, None, window
    )
    for key, a in s2.to_dict()["metrics"].items():
        b = s3.to_dict()["metrics"][key]
        assert (a is None and b is None) or b == pytest.approx(a, rel=1e-12, abs=1e-12), key
    assert RunSummary.from_json(s3.to_json()) == s3
    old = s3.to_dict()
    for key in ("rms_xy_m", "max_swing_deg", "swing_settle_s"):
        del old["metrics"][key]
    read = RunSummary.from_dict(old)
    assert read.metrics.rms_xy_m is None and read.metrics.rms_x_m == s3.metrics.rms_x_m
    old["metrics"]["rms_xyz_m"] = 1.0
    with pytest.raises(ValueError, match="keys"):
        RunSummary.from_dict(old)


def test_an_empty_3d_summary_has_null_metrics() -> None:
    s = build_summary3("p", "nmpc3d", 0.0, [], np.zeros((0, 12)), [], np.zeros((0, 3)), [], 0,
                       None)  # fmt: skip
    assert s.metrics.rms_xy_m is None and s.metrics.max_swing_deg is None
    assert default_params().physics.cable_length_m == 1.5  # Table I: disturbance3's default

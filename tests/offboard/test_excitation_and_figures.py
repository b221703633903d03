"""The swing mission's excitation and the mission figures (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.excitation import PitchDoublets
from offboard.mission_figures import SwingAtTakeover, step_overshoot_m
from slung_load_model import Params


def test_doublets_end_at_rest_where_they_started(params: Params) -> None:
    """+A a quarter period, -A a half, +A a quarter: the horizontal acceleration g tan(theta)
    integrates to zero velocity and zero displacement per cycle."""
    ex = PitchDoublets.for_params(params)
    p = params.physics
    ratio = p.vehicle_mass_kg / (p.vehicle_mass_kg + p.load_mass_kg)
    assert ex.period_s == pytest.approx(2 * math.pi * math.sqrt(p.cable_length_m * ratio / 9.81))
    dt = 1e-4
    t = np.arange(0.0, ex.duration_s, dt) + dt / 2
    a = np.array([p.gravity_m_s2 * math.tan(ex.theta_at(ti)) for ti in t])
    v = np.cumsum(a) * dt
    x = np.cumsum(v) * dt
    assert abs(v[-1]) < 1e-3 and abs(x[-1]) < 1e-3
    assert max(abs(ex.theta_at(ti)) for ti in t) == pytest.approx(ex.amplitude_rad)
    assert ex.theta_at(ex.duration_s + 0.1) == 0.0
    cmd = ex.command_at(0.1, 49.05)
    assert cmd.thrust_n * math.cos(cmd.theta_rad) == pytest.approx(49.05)


def test_overshoot_past_the_final_reference() -> None:
    t = np.linspace(0, 10, 101)
    ref = np.where(t >= 1.0, 2.0, 0.0)
    x = np.clip(t - 1.0, 0, None) * 1.0
    x = np.where(x > 2.3, 4.6 - x, x)  # up to 2.3 m, back down
    assert step_overshoot_m(t, x, ref) == pytest.approx(0.3, abs=0.01)
    assert step_overshoot_m(t, np.minimum(x, 2.0), ref) == 0.0
    assert step_overshoot_m(t, x, np.zeros_like(t)) is None


def test_swing_at_takeover_is_the_last_half_period() -> None:
    s = SwingAtTakeover(takeover_s=5.0, period_s=2.0)
    for ti in np.arange(0.0, 6.0, 0.01):
        s.observe(float(ti), math.radians(60.0) if ti < 3.9 else math.radians(35.0))
    assert s.deg == pytest.approx(35.0)

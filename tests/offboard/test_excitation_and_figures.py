"""The swing mission's excitation (planar and 3-D) and the mission figures (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.app import Options, build_excitation
from offboard.controller_api import Command3d, ControlOutput3d, Reference, Reference3d
from offboard.errors import ConfigurationError
from offboard.excitation import (
    ExcitedController3d,
    PitchDoublets,
    TiltDoublets3d,
    swing_of_prediction_state_rad,
)
from offboard.mission import Mission
from offboard.mission_figures import SwingAtTakeover, step_overshoot3_m, step_overshoot_m
from slung_load_model import FloatArray, Params
from slung_load_model.frames import frd_to_model3
from slung_load_model.layout3d import P3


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


def test_tilt_doublets_tilt_the_thrust_toward_the_bearing_and_hold_the_height(
    params: Params,
) -> None:
    """At bearing 45 deg the commanded attitude tilts the thrust toward North-East (model
    x > 0, y < 0: y is West) with equal parts; its vertical part is the hover thrust; the
    pattern in time is the planar doublets' (so it ends at rest too)."""
    ex = TiltDoublets3d.for_params(params, bearing_deg=45.0)
    hover_n = params.physics.hover_thrust_n
    cmd = ex.command3_at(0.1, hover_n)  # the first quarter: +A
    assert cmd.roll_rad == pytest.approx(cmd.theta_rad) and cmd.theta_rad > 0.0
    # the thrust direction of that attitude: body up (FRD -z) in the model frame
    thrust_model = np.array(frd_to_model3((0.0, 0.0, -1.0), cmd.roll_rad, cmd.theta_rad))
    assert thrust_model[0] > 0.0 and thrust_model[1] < 0.0
    assert thrust_model[0] == pytest.approx(-thrust_model[1], rel=0.01)
    assert cmd.thrust_n * thrust_model[2] == pytest.approx(hover_n)
    tilt = math.acos(thrust_model[2])
    assert tilt < ex.pattern.amplitude_rad * 1.01  # a tilt of about A, split between axes
    planar = ex.pattern
    for ti in np.linspace(0.0, ex.duration_s + 0.5, 200):
        c = ex.command3_at(float(ti), hover_n)
        a = planar.theta_at(float(ti))
        assert c.theta_rad == pytest.approx(a * math.cos(math.radians(45.0)))
    north = TiltDoublets3d.for_params(params, bearing_deg=0.0).command3_at(0.1, hover_n)
    assert north.roll_rad == 0.0 and north.theta_rad == pytest.approx(planar.amplitude_rad)


class _Recording3d:
    """A 3-D controller that answers with one known command and counts its calls."""

    name = "recording"

    def __init__(self) -> None:
        self.calls = 0

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference3d,
        attitude: tuple[float, float] | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput3d:
        from offboard.controller_api import SolveStatus, direct_diagnostics

        self.calls += 1
        return ControlOutput3d(
            Command3d(0.01, 0.02, 50.0), direct_diagnostics(SolveStatus.OK, 0, "")
        )

    def reset(self) -> None:
        self.calls = 0


def test_excited_controller3d_excites_then_hands_over_and_measures_the_swing(
    params: Params,
) -> None:
    ex = TiltDoublets3d.for_params(params)
    inner = _Recording3d()
    ctl = ExcitedController3d(inner, ex, params, takeover_s=ex.duration_s, yaw_rad=0.3)
    ref = Reference3d.hover_at(params)
    x = np.zeros(10)
    x[P3.PHI_X], x[P3.PHI_Y] = math.radians(20.0), math.radians(-20.0)
    before = ctl.step(0.1, x, ref)
    assert inner.calls == 0 and before.command.yaw_rad == 0.3
    assert before.command.roll_rad == pytest.approx(ex.command3_at(0.1, 1.0).roll_rad)
    ctl.step(ex.duration_s - 0.01, x, ref)
    after = ctl.step(ex.duration_s, x, ref)
    assert inner.calls == 1 and after.command.thrust_n == 50.0
    # the swing at takeover is the magnitude of the two angles: acos(cos 20 cos 20)
    expected = math.degrees(math.acos(math.cos(math.radians(20.0)) ** 2))
    assert ctl.swing.deg == pytest.approx(expected)
    assert math.degrees(swing_of_prediction_state_rad(x)) == pytest.approx(expected)


def test_3d_overshoot_is_per_axis() -> None:
    """A 2 m North + 2 m East step (model y = -2): the vehicle runs 0.2 m past North while it
    lags East. Along the diagonal it has not overshot; per axis it has, by 0.2 m."""
    t = np.linspace(0.0, 10.0, 1001)
    ref = np.zeros((t.size, 3))
    ref[t >= 1.0] = [2.0, -2.0, 0.0]
    p = np.zeros((t.size, 3))
    p[:, 0] = 2.0 * np.clip((t - 1.0) / 2.0, 0.0, 1.0)  # North reached at 3 s
    bump = (t >= 3.0) & (t <= 5.0)
    p[bump, 0] += 0.2 * np.sin(np.pi * (t[bump] - 3.0) / 2.0)  # 0.2 m past North at t = 4 s
    p[:, 1] = -2.0 * np.clip((t - 1.0) / 6.0, 0.0, 1.0)  # East lags: reached at 7 s
    along = (p[t >= 1.0, :2] - [2.0, -2.0]) @ (np.array([1.0, -1.0]) / math.sqrt(2.0))
    assert float(np.max(along)) <= 1e-12  # not past the waypoint along the diagonal
    assert step_overshoot3_m(t, p, ref) == pytest.approx(0.2, abs=1e-4)
    assert step_overshoot3_m(t, p, np.zeros_like(ref)) is None
    p_no = p.copy()
    p_no[bump, 0] = 2.0
    assert step_overshoot3_m(t, p_no, ref) == 0.0


def test_the_excitation_fits_the_flight(params: Params) -> None:
    """`--excite`: planar pitch doublets for a planar controller; for a 3-D controller, or
    the baseline on a 3-D mission, the 3-D form (pitch doublets as a tilt toward North,
    tilt doublets toward North-East)."""
    planar = Mission.from_scenario("hover", params)
    three_d = Mission.from_scenario("step_3d", params)
    ex = build_excitation(Options(controller="nmpc", excite="pitch-doublets"), planar, params)
    assert isinstance(ex, PitchDoublets)
    ex3 = build_excitation(Options(controller="nmpc3d", excite="tilt-doublets"), planar, params)
    assert isinstance(ex3, TiltDoublets3d) and ex3.bearing_deg == 45.0
    north = build_excitation(Options(controller="mpc3d", excite="pitch-doublets"), planar, params)
    assert isinstance(north, TiltDoublets3d) and north.bearing_deg == 0.0
    base = Options(controller="autopilot", excite="tilt-doublets")
    assert isinstance(build_excitation(base, three_d, params), TiltDoublets3d)
    with pytest.raises(ConfigurationError, match="3-D controller"):
        build_excitation(base, planar, params)


def test_the_excitation_holds_its_height(params: Params) -> None:
    """The doublets' thrust gains a height hold: below the height of the excitation's first
    step (or sinking) it adds thrust, above it takes some away, at most 10 % of the hover."""
    from offboard.controllers import make_controller
    from offboard.excitation import ExcitedController

    ex = PitchDoublets.for_params(params)
    hover_n = params.physics.hover_thrust_n
    mass_kg = params.physics.vehicle_mass_kg + params.physics.load_mass_kg
    ctl = ExcitedController(make_controller("lqr", params), ex, params, ex.duration_s)
    ref = Reference.hover_at(params)
    x = np.zeros(6)
    level = ctl.step(0.1, x, ref).command
    assert level.thrust_n * math.cos(level.theta_rad) == pytest.approx(hover_n)
    x[1], x[3] = -0.2, -0.1  # 0.2 m low and sinking at 0.1 m/s
    low = ctl.step(0.2, x, ref).command
    expected = mass_kg * (1.5**2 * 0.2 + 2 * 1.5 * 0.1)
    assert low.thrust_n * math.cos(low.theta_rad) == pytest.approx(hover_n + expected)
    x[1], x[3] = 5.0, 0.0  # far above: the correction is limited
    high = ctl.step(0.3, x, ref).command
    assert high.thrust_n * math.cos(high.theta_rad) == pytest.approx(0.9 * hover_n)

"""Plant physics: the exact model, the pitch rigid body, rotors, mixer and the inner PID."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from plant_sim.errors import PhysicsError
from plant_sim.physics import PlantPhysics
from slung_load_model import ModelKind, Params, build_model, load_scenario, rk4_step


def _pitch_loop_matrices(params: Params, *, on_measurement: bool) -> tuple[np.ndarray, ...]:
    """Linear closed pitch loop at loaded hover, states [theta, theta_rate, integral, filter].

    theta_ddot = -G u_theta with G = 4 d b w_T / J_yy (mixer: front +u, rear -u);
    u_theta = Kp e + Ki int(e) + Kd N (y_d - x_f), x_f' = N (y_d - x_f), y_d = -theta
    (derivative on the measurement) or e (on the error).
    """
    af, il = params.airframe, params.inner_loop
    b = af.rotor_thrust_coeff_n_s2
    w_t = math.sqrt(params.physics.hover_thrust_n / (4 * b))
    g = 4 * af.arm_length_m * b * w_t / af.inertia_yy_kg_m2
    n, kp, ki, kd = il.filter_n_per_s, il.kp, il.ki, il.kd
    a = np.zeros((4, 4))
    bm = np.zeros(4)
    a[0, 1] = 1.0
    a[1] = [g * kp + g * kd * n, 0.0, -g * ki, g * kd * n]
    bm[1] = -g * kp
    a[2, 0], bm[2] = -1.0, 1.0
    a[3] = [-n, 0.0, 0.0, -n]
    if not on_measurement:
        bm[1] -= g * kd * n
        bm[3] = n
    return a, bm.reshape(4, 1), np.array([[1.0, 0, 0, 0]]), np.zeros((1, 1))


def _step_metrics(t: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(overshoot %, 10-90 % rise time s, 2 % settling time s) of a unit step response."""
    overshoot = (y.max() - 1.0) * 100.0
    rise = t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)]
    outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
    settle = t[outside[-1] + 1] if len(outside) else 0.0
    return float(overshoot), float(rise), float(settle)


def _plant_step_response(params: Params, step_rad: float, duration_s: float) -> np.ndarray:
    plant = PlantPhysics(params, load_scenario("hover"), truth_rate_hz=1000.0)
    plant.advance(duration_s, step_rad, params.physics.hover_thrust_n)
    theta = np.array([0.0] + [s.theta_rad for s in plant.drain_samples()])
    return theta / step_rad


def test_linear_analysis_reproduces_the_notes_figures(params: Params) -> None:
    t = np.arange(0.0, 20.0, 1e-3)
    _, y, _ = signal.lsim(_pitch_loop_matrices(params, on_measurement=True), np.ones_like(t), t)
    overshoot, rise, settle = _step_metrics(t, y)
    # docs/model.md §2: overshoot 1.5 %, rise 0.21 s, settling 0.35 s (derivative on measurement)
    assert overshoot == pytest.approx(1.5, abs=0.1)
    assert rise == pytest.approx(0.21, abs=0.01)
    assert settle == pytest.approx(0.35, abs=0.01)
    _, y_err, _ = signal.lsim(
        _pitch_loop_matrices(params, on_measurement=False), np.ones_like(t), t
    )
    assert _step_metrics(t, y_err)[0] == pytest.approx(38.0, abs=1.0)  # the paper's version


def test_small_pitch_step_matches_the_linear_closed_loop(params: Params) -> None:
    duration = 3.0
    y_plant = _plant_step_response(params, math.radians(0.5), duration)
    t = np.arange(len(y_plant)) * 1e-3
    _, y_lin, _ = signal.lsim(_pitch_loop_matrices(params, on_measurement=True), np.ones_like(t), t)
    # Below rotor saturation the plant's pitch loop is linear: only RK4 error remains.
    assert np.max(np.abs(y_plant - y_lin)) < 1e-4
    overshoot, rise, settle = _step_metrics(t, y_plant)
    lin = _step_metrics(t, y_lin)
    assert overshoot == pytest.approx(lin[0], abs=0.05)
    assert rise == pytest.approx(lin[1], abs=2e-3)
    assert settle == pytest.approx(lin[2], abs=2e-3)
    assert 1.3 < overshoot < 1.7 and 0.19 < rise < 0.23 and 0.33 < settle < 0.37


def test_derivative_on_error_variant_overshoots_like_the_paper(params: Params) -> None:
    p = params.replace(inner_loop={"derivative_on_measurement": False})
    y = _plant_step_response(p, math.radians(0.05), 1.0)  # the D kick saturates above ~0.08 deg
    t = np.arange(len(y)) * 1e-3
    _, y_lin, _ = signal.lsim(_pitch_loop_matrices(p, on_measurement=False), np.ones_like(t), t)
    assert np.max(np.abs(y - y_lin)) < 1e-3
    assert _step_metrics(t, y)[0] == pytest.approx(38.0, abs=1.5)


def test_large_pitch_step_saturates_rotors_but_settles(params: Params) -> None:
    step = math.radians(30.0)
    plant = PlantPhysics(params, load_scenario("hover"), truth_rate_hz=100.0)
    plant.advance(3.0, step, params.physics.hover_thrust_n)
    samples = plant.drain_samples()
    speeds = np.array([s.rotor_speeds_rad_s for s in samples])
    af = params.airframe
    assert speeds.max() == pytest.approx(af.rotor_speed_max_rad_s)  # the P kick saturates
    assert speeds.min() >= af.rotor_speed_min_rad_s
    assert abs(samples[-1].theta_rad - step) < 0.02 * step


def test_hover_is_an_equilibrium(params: Params) -> None:
    plant = PlantPhysics(params, load_scenario("hover"))
    plant.advance(5.0, 0.0, params.physics.hover_thrust_n)
    truth = plant.truth()
    assert truth.t_s == pytest.approx(5.0)
    assert np.max(np.abs(truth.state)) < 1e-9
    assert truth.thrust_n == pytest.approx(params.physics.hover_thrust_n)
    assert truth.tension_n == pytest.approx(params.physics.load_mass_kg * 9.81)
    w_hover = math.sqrt(
        params.physics.hover_thrust_n / (4 * params.airframe.rotor_thrust_coeff_n_s2)
    )
    assert truth.rotor_speeds_rad_s == pytest.approx((w_hover,) * 4)
    assert w_hover == pytest.approx(962.6, abs=0.1)  # docs/model.md §2


def test_level_flight_is_the_exact_model_integrated(params: Params) -> None:
    """theta_cmd = 0 keeps the body level (pitch is decoupled from the load), so the plant must
    reproduce the shared exact model integrated with the same RK4 at 1 kHz."""
    scenario = load_scenario("damping")
    plant = PlantPhysics(params, scenario)
    plant.advance(3.0, 0.0, params.physics.hover_thrust_n)
    f = rk4_step(build_model(ModelKind.EXACT, params.physics).f, 1e-3)
    x = scenario.initial_state.copy()
    u = np.array([0.0, params.physics.hover_thrust_n])
    for _ in range(3000):
        x = np.asarray(f(x, u, np.zeros(3))).reshape(-1)
    assert plant.truth().theta_rad == 0.0
    np.testing.assert_allclose(plant.truth().state, x, atol=1e-10)


def test_swing_period_at_75_deg_matches_the_model(params: Params) -> None:
    p = params.replace(physics={"swing_damping_per_s": 0.0})
    plant = PlantPhysics(p, load_scenario("damping"), truth_rate_hz=1000.0)
    plant.advance(8.0, 0.0, p.physics.hover_thrust_n)
    s = plant.drain_samples()
    t = np.array([x.t_s for x in s])
    omega = np.array([x.omega_rad_s for x in s])
    # downward zero crossings of omega = the load at its positive extreme, interpolated
    idx = np.nonzero((omega[:-1] > 0) & (omega[1:] <= 0))[0]
    tc = t[idx] + (t[idx + 1] - t[idx]) * omega[idx] / (omega[idx] - omega[idx + 1])
    period = float(np.mean(np.diff(tc)))
    assert period == pytest.approx(2.459, rel=0.002)  # docs/model.md §1


def test_disturbance_comes_from_the_scenario(params: Params) -> None:
    scenario = load_scenario("disturbance")
    plant = PlantPhysics(params, scenario, truth_rate_hz=50.0)
    plant.advance(2.5, 0.0, params.physics.hover_thrust_n)
    for s in plant.drain_samples():
        np.testing.assert_allclose(s.disturbance, scenario.disturbance.at(s.t_s))
    assert plant.truth().state[0] < -0.5  # the -3.5 N wind pushes the body toward -x


def test_stepping_is_deterministic_and_independent_of_chunking(params: Params) -> None:
    scenario = load_scenario("disturbance")
    a, b = PlantPhysics(params, scenario), PlantPhysics(params, scenario)
    for k in range(60):
        cmd = (0.1 * math.sin(k / 7), 50.0 + 0.05 * k)
        a.advance(0.02, *cmd)
        b.advance_steps(7, *cmd)
        b.advance_steps(13, *cmd)
    assert a.steps == b.steps == 1200
    assert np.array_equal(a.truth().state, b.truth().state)


def test_advance_keeps_the_average_rate_for_uneven_periods(params: Params) -> None:
    plant = PlantPhysics(params, load_scenario("hover"))
    for _ in range(30):
        plant.advance(1.0 / 30.0, 0.0, params.physics.hover_thrust_n)
    assert plant.steps == 1000
    with pytest.raises(PhysicsError, match="non-finite command"):
        plant.advance(0.02, float("nan"), 49.0)


def test_rotor_limits_cover_the_thrust_range_and_clamp(params: Params) -> None:
    af, ph = params.airframe, params.physics
    b = af.rotor_thrust_coeff_n_s2
    assert 4 * b * af.rotor_speed_min_rad_s**2 <= params.thrust_min_n
    assert 4 * b * af.rotor_speed_max_rad_s**2 >= params.thrust_max_n
    plant = PlantPhysics(params, load_scenario("hover"))
    plant.advance(0.1, 0.0, 10 * ph.hover_thrust_n)
    truth = plant.truth()
    assert truth.rotor_speeds_rad_s == pytest.approx((af.rotor_speed_max_rad_s,) * 4)
    assert truth.thrust_n == pytest.approx(4 * b * af.rotor_speed_max_rad_s**2)
    assert truth.vz_m_s > 0


def test_nose_down_accelerates_toward_plus_x(params: Params) -> None:
    plant = PlantPhysics(params, load_scenario("hover"))
    plant.advance(1.0, math.radians(10), params.physics.hover_thrust_n)
    truth = plant.truth()
    assert truth.theta_rad > 0 and truth.vx_m_s > 0.5
    w, _, y, _ = truth.attitude_q_wxyz
    assert w > 0 and y < 0  # FRD pitch negative = nose down

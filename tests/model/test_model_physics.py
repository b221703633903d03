"""Physics pinned by conservation laws and known frequencies (docs/model.md §1).

Tolerances come from the integrator (RK4 at 1 ms: local error ~h^5, so drifts of 1e-9 of m g l
over 10 s) and from the physics (small-angle vs. finite-amplitude corrections), never from a
printed value. Each check would fail with any of the sign errors of the printed paper model.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from slung_load_model import (
    ModelKind,
    Params,
    S,
    build_model,
    hover_input,
    linearise,
    rk4_step,
    state,
)

DT = 1e-3


def simulate(
    params: Params, kind: ModelKind, x0: np.ndarray, u: np.ndarray, t_end: float, dt: float = DT
) -> tuple[np.ndarray, np.ndarray]:
    model = build_model(kind, params.physics)
    n = round(t_end / dt)
    step = rk4_step(model.f, dt).mapaccum(n)
    xs = np.asarray(step(x0, np.tile(u, (n, 1)).T, np.zeros((3, n))), dtype=float).T
    t = np.arange(n + 1) * dt
    return t, np.vstack([x0, xs])


def energy_and_momentum(params: Params, xs: np.ndarray, thrust_n: float) -> tuple[np.ndarray, ...]:
    p = params.physics
    M, m, l, g = p.vehicle_mass_kg, p.load_mass_kg, p.cable_length_m, p.gravity_m_s2
    _, z, vx, vz, phi, om = xs.T
    vlx = vx + l * om * np.cos(phi)
    vlz = vz + l * om * np.sin(phi)
    zl = z - l * np.cos(phi)
    ke = 0.5 * M * (vx**2 + vz**2) + 0.5 * m * (vlx**2 + vlz**2)
    pe = M * g * z + m * g * zl
    return ke + pe - thrust_n * z, M * vx + m * vlx


def undamped(params: Params) -> Params:
    return params.replace(physics={"swing_damping_per_s": 0.0})


def zero_crossings(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    i = np.nonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)[0]
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def swing_period(params: Params, phi0_deg: float, t_end: float = 12.0) -> float:
    x0 = state(phi_rad=math.radians(phi0_deg))
    t, xs = simulate(params, ModelKind.EXACT, x0, hover_input(params.physics), t_end)
    zc = zero_crossings(t, xs[:, S.PHI])
    return 2.0 * float(np.mean(np.diff(zc)))


def test_energy_and_horizontal_momentum_are_conserved(params: Params) -> None:
    p = undamped(params)
    u = hover_input(p.physics)
    _, xs = simulate(p, ModelKind.EXACT, state(phi_rad=math.radians(75)), u, 10.0)
    e, px = energy_and_momentum(p, xs, u[1])
    scale_e = p.physics.load_mass_kg * p.physics.gravity_m_s2 * p.physics.cable_length_m
    assert np.max(np.abs(e - e[0])) / scale_e < 1e-7
    scale_p = p.physics.load_mass_kg * p.physics.cable_length_m * 3.0  # m * l * typical omega
    assert np.max(np.abs(px - px[0])) / scale_p < 1e-9
    # the body heaves (thrust does work): the -T z term is what makes E conserved
    assert np.ptp(xs[:, S.Z]) > 0.05


@pytest.mark.parametrize("kind", list(ModelKind))
def test_hover_is_an_equilibrium(params: Params, kind: ModelKind) -> None:
    model = build_model(kind, params.physics)
    xdot = model.xdot(state(x_m=3.0, z_m=-2.0), hover_input(params.physics))
    assert np.max(np.abs(xdot)) < 1e-12


def test_hover_thrust_is_vehicle_plus_load_weight(params: Params) -> None:
    p = params.physics
    assert p.hover_thrust_n == pytest.approx((p.vehicle_mass_kg + p.load_mass_kg) * 9.81)
    model = build_model(ModelKind.EXACT, p)
    # at (M - m) g, the value the printed paper model hovers at, the vehicle must sink
    u = np.array([0.0, (p.vehicle_mass_kg - p.load_mass_kg) * p.gravity_m_s2])
    assert model.xdot(state(), u)[S.VZ] < -1.0
    # the cable pulls the body down by m g at hover
    assert model.tension_n(state(), hover_input(p)) == pytest.approx(p.load_mass_kg * 9.81)


def test_small_angle_swing_frequency(params: Params) -> None:
    p = undamped(params).physics
    expected = math.sqrt(p.gravity_m_s2 / p.cable_length_m * p.total_mass_kg / p.vehicle_mass_kg)
    period = swing_period(undamped(params), 1.0)
    # finite amplitude lengthens the period by ~phi0^2/16 = 2e-5 at 1 deg: well inside 0.1 %
    assert 2 * math.pi / period == pytest.approx(expected, rel=1e-3)
    fixed_pivot = math.sqrt(p.gravity_m_s2 / p.cable_length_m)
    assert abs(2 * math.pi / period - fixed_pivot) / fixed_pivot > 0.05


def test_period_at_75_degrees(params: Params) -> None:
    assert swing_period(undamped(params), 75.0) == pytest.approx(2.459, rel=5e-3)


def test_swing_envelope_decays_at_half_alpha(params: Params) -> None:
    alpha = params.physics.swing_damping_per_s
    t, xs = simulate(
        params, ModelKind.EXACT, state(phi_rad=math.radians(2.0)), hover_input(params.physics), 20.0
    )
    phi = xs[:, S.PHI]
    peaks = np.nonzero((phi[1:-1] > phi[:-2]) & (phi[1:-1] >= phi[2:]))[0] + 1
    slope = np.polyfit(t[peaks], np.log(phi[peaks]), 1)[0]
    # omega' = ... - alpha omega: the envelope of a lightly damped oscillator decays at alpha/2
    assert slope == pytest.approx(-alpha / 2, rel=0.02)


@pytest.mark.parametrize("kind", list(ModelKind))
def test_linearisation_matches_finite_differences(params: Params, kind: ModelKind) -> None:
    model = build_model(kind, params.physics)
    x0 = state(x_m=0.3, z_m=0.1, vx_m_s=0.5, vz_m_s=-0.2, phi_rad=0.4, omega_rad_s=-0.3)
    u0 = np.array([0.1, 45.0])
    lin = linearise(model, x0, u0)
    h = 1e-6
    for j in range(6):
        dx = np.zeros(6)
        dx[j] = h
        fd = (model.xdot(x0 + dx, u0) - model.xdot(x0 - dx, u0)) / (2 * h)
        np.testing.assert_allclose(lin.a[:, j], fd, rtol=1e-6, atol=1e-7)
    for j in range(2):
        du = np.zeros(2)
        du[j] = h
        fd = (model.xdot(x0, u0 + du) - model.xdot(x0, u0 - du)) / (2 * h)
        np.testing.assert_allclose(lin.b[:, j], fd, rtol=1e-6, atol=1e-7)


def _swing_eigenfrequency(params: Params, kind: ModelKind) -> float:
    lin = linearise(build_model(kind, params.physics), state(), hover_input(params.physics))
    return float(np.max(np.abs(np.linalg.eigvals(lin.a).imag)))


def test_simplified_model_swings_like_the_exact_one_at_hover(params: Params) -> None:
    p = undamped(params)
    exact = _swing_eigenfrequency(p, ModelKind.EXACT)
    assert _swing_eigenfrequency(p, ModelKind.SIMPLIFIED) == pytest.approx(exact, rel=1e-9)
    phys = p.physics
    assert exact == pytest.approx(
        math.sqrt(
            phys.gravity_m_s2 / phys.cable_length_m * phys.total_mass_kg / phys.vehicle_mass_kg
        ),
        rel=1e-9,
    )


def test_signs_of_the_input_channels(params: Params) -> None:
    """theta > 0 accelerates toward +x and swings the load back (toward -x); more thrust climbs."""
    for kind in ModelKind:
        model = build_model(kind, params.physics)
        u = hover_input(params.physics) + np.array([0.1, 0.0])
        xdot = model.xdot(state(), u)
        assert xdot[S.VX] > 0.5
        if kind is not ModelKind.NO_LOAD:
            assert xdot[S.OMEGA] < 0.0
        assert model.xdot(state(), hover_input(params.physics) + [0.0, 5.0])[S.VZ] > 0.5
    # a load displaced toward +x pulls the body toward +x
    exact = build_model(ModelKind.EXACT, params.physics)
    assert exact.xdot(state(phi_rad=0.3), hover_input(params.physics))[S.VX] > 0.1


def test_model_functions_are_differentiable(params: Params) -> None:
    model = build_model(ModelKind.SIMPLIFIED, params.physics)
    x, u, d = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("d", 3)
    hess = ca.hessian(ca.sumsqr(model.f(x, u, d)), ca.vertcat(x, u))[0]
    assert hess.shape == (8, 8)

"""The 3-D model pinned by physics (docs/model.md §5).

Tolerances: RK4 at 1 ms has a local error ~h^5, so over 10 s conserved quantities drift by
~1e-10 of their scale and two integrations of the same flow in different coordinates agree to
~1e-9; the fixed-pivot comparison differs by O(m / M) by construction; finite-amplitude
corrections bound the small-angle checks.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from slung_load_model import ModelKind, Params, build_model, rk4_step
from slung_load_model.dynamics3d import (
    build_model3d,
    hover_input3,
    project_exact_state,
)
from slung_load_model.layout import S, state
from slung_load_model.layout3d import (
    ND3,
    NU3,
    P3,
    S3,
    angles_to_exact,
    cable_from_swing,
    exact_to_angles,
    planar_to_angles,
    planar_to_exact,
    state3,
    swing_magnitude_rad,
)

DT = 1e-3


def integrate(
    f: ca.Function, x0: np.ndarray, u: np.ndarray, d: np.ndarray, t_end: float
) -> np.ndarray:
    """RK4 at DT with u (n, nu) and d (n, nd) per step (or one row held); returns (n+1, nx)."""
    n = round(t_end / DT)
    us = np.broadcast_to(u, (n, u.shape[-1])).T
    ds = np.broadcast_to(d, (n, d.shape[-1])).T
    xs = np.asarray(rk4_step(f, DT).mapaccum(n)(x0, us, ds), dtype=float).T
    return np.vstack([x0, xs])


def undamped(params: Params) -> Params:
    return params.replace(physics={"swing_damping_per_s": 0.0})


def load_state(params: Params, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    l = params.physics.cable_length_m
    r_l = xs[:, S3.X : S3.Z + 1] + l * xs[:, S3.QX : S3.QZ + 1]
    v_l = xs[:, S3.VX : S3.VZ + 1] + l * xs[:, S3.QDX : S3.QDZ + 1]
    return r_l, v_l


def swinging_state(
    params: Params, magnitude_deg: float, azimuth_deg: float, spin: float
) -> np.ndarray:
    """A swing of `magnitude` toward `azimuth` with a sideways cable rate `spin` [1/s], and
    the vehicle moving so that the total momentum is zero."""
    p = params.physics
    q = cable_from_swing(math.radians(magnitude_deg), math.radians(azimuth_deg))
    qd = spin * np.cross([0.0, 0.0, 1.0], q)
    v = -p.load_mass_kg * p.cable_length_m * qd / p.total_mass_kg
    return state3(v_m_s=tuple(v), q=q, qdot_1_s=qd)


# -- restricted to the plane, the 3-D model is the planar one ----------------------------------
def _planar_inputs(n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * DT
    theta = 0.3 * np.sin(1.3 * t) + 0.1 * np.sign(np.sin(0.7 * t))
    thrust = 49.05 + 6.0 * np.sin(2.1 * t)
    dist = np.column_stack([1.5 * np.cos(0.9 * t), -0.8 + 0 * t, 0.4 * np.sin(1.7 * t)])
    return np.column_stack([theta, thrust]), dist


def test_the_exact_3d_model_in_the_plane_is_the_planar_exact_model(params: Params) -> None:
    n = 5000
    u2, d2 = _planar_inputs(n)
    planar = build_model(ModelKind.EXACT, params.physics)
    model3 = build_model3d(ModelKind.EXACT, params.physics)
    # the planar torque T_phi is a load force T_phi / l along e_t = (-q_z, 0, q_x)
    x, u, d = ca.SX.sym("x", 12), ca.SX.sym("u", 2), ca.SX.sym("d", 3)
    l = params.physics.cable_length_m
    e_t = ca.vertcat(-x[S3.QZ], 0, x[S3.QX])
    d3 = ca.vertcat(d[0], 0, d[1], d[2] / l * e_t)
    f3 = ca.Function("f3_plane", [x, u, d], [model3.f(x, ca.vertcat(0, u[0], u[1]), d3)])
    x0 = state(
        x_m=0.3, z_m=-0.2, vx_m_s=0.5, vz_m_s=-0.1, phi_rad=math.radians(60), omega_rad_s=0.4
    )
    xs2 = integrate(planar.f, x0, u2, d2, n * DT)
    xs3 = integrate(f3, planar_to_exact(x0), u2, d2, n * DT)
    mapped = np.array([planar_to_exact(row) for row in xs2])
    assert np.max(np.abs(xs3 - mapped)) < 1e-8
    assert np.max(np.abs(xs3[:, [S3.Y, S3.VY, S3.QY, S3.QDY]])) == 0.0


@pytest.mark.parametrize("kind", [ModelKind.SIMPLIFIED, ModelKind.NO_LOAD])
def test_the_3d_prediction_models_in_the_plane_are_the_planar_ones(
    params: Params, kind: ModelKind
) -> None:
    n = 5000
    u2, d2 = _planar_inputs(n)
    planar = build_model(kind, params.physics)
    model3 = build_model3d(kind, params.physics)
    x, u, d = ca.SX.sym("x", 10), ca.SX.sym("u", 2), ca.SX.sym("d", 3)
    l = params.physics.cable_length_m
    phi = x[P3.PHI_X]
    d3 = ca.vertcat(d[0], 0, d[1], d[2] / l * ca.vertcat(ca.cos(phi), 0, ca.sin(phi)))
    f3 = ca.Function("f3_plane", [x, u, d], [model3.f(x, ca.vertcat(0, u[0], u[1]), d3)])
    x0 = state(x_m=0.3, vx_m_s=0.5, phi_rad=math.radians(50), omega_rad_s=-0.3)
    xs2 = integrate(planar.f, x0, u2, d2, n * DT)
    xs3 = integrate(f3, planar_to_angles(x0), u2, d2, n * DT)
    mapped = np.array([planar_to_angles(row) for row in xs2])
    assert np.max(np.abs(xs3 - mapped)) < 1e-10


# -- conservation ------------------------------------------------------------------------------
def test_energy_and_momentum_are_conserved_in_an_elliptical_3d_swing(params: Params) -> None:
    """No damping, hover thrust (vertical): the total momentum is conserved in every axis
    (the net external force is zero), and so is E = KE + PE - T z (the thrust does work)."""
    p = undamped(params)
    pp = p.physics
    model = build_model3d(ModelKind.EXACT, pp)
    x0 = swinging_state(p, 60.0, 45.0, spin=1.2)
    xs = integrate(model.f, x0, hover_input3(pp), np.zeros(ND3), 10.0)
    r_l, v_l = load_state(p, xs)
    v = xs[:, S3.VX : S3.VZ + 1]
    momentum = pp.vehicle_mass_kg * v + pp.load_mass_kg * v_l
    ke = 0.5 * pp.vehicle_mass_kg * np.sum(v**2, 1) + 0.5 * pp.load_mass_kg * np.sum(v_l**2, 1)
    pe = pp.gravity_m_s2 * (pp.vehicle_mass_kg * xs[:, S3.Z] + pp.load_mass_kg * r_l[:, 2])
    e = ke + pe - pp.hover_thrust_n * xs[:, S3.Z]
    scale_e = pp.load_mass_kg * pp.gravity_m_s2 * pp.cable_length_m
    assert np.max(np.abs(e - e[0])) / scale_e < 1e-7
    scale_p = pp.load_mass_kg * pp.cable_length_m * 3.0
    assert np.max(np.abs(momentum - momentum[0])) / scale_p < 1e-9
    # the swing really is three-dimensional and elliptical: the load leaves the plane
    assert np.ptp(xs[:, S3.QY]) > 0.5
    # and the cable constraint holds to the integrator's accuracy
    assert np.max(np.abs(np.linalg.norm(xs[:, S3.QX : S3.QZ + 1], axis=1) - 1.0)) < 1e-9
    qdot_q = np.sum(xs[:, S3.QX : S3.QZ + 1] * xs[:, S3.QDX : S3.QDZ + 1], axis=1)
    assert np.max(np.abs(qdot_q)) < 1e-9


# -- the conical swing -------------------------------------------------------------------------
@pytest.mark.parametrize("cone_deg", [10.0, 45.0, 70.0])
def test_a_conical_swing_keeps_its_angle_and_has_the_analytic_period(
    params: Params, cone_deg: float
) -> None:
    """With zero total momentum under hover thrust the centre of mass stays put, and the
    cable vector l q moves as a spherical pendulum under the effective gravity T / M =
    g (M + m) / M (gravity cancels in the relative motion; the thrust accelerates only the
    vehicle). A conical swing of cone angle beta then turns at Omega^2 = g_eff / (l cos beta)."""
    p = undamped(params)
    pp = p.physics
    g_eff = pp.hover_thrust_n / pp.vehicle_mass_kg
    beta = math.radians(cone_deg)
    omega = math.sqrt(g_eff / (pp.cable_length_m * math.cos(beta)))
    period = 2 * math.pi / omega
    model = build_model3d(ModelKind.EXACT, pp)
    x0 = swinging_state(p, cone_deg, 0.0, spin=omega)
    xs = integrate(model.f, x0, hover_input3(pp), np.zeros(ND3), round(2 * period / DT) * DT)
    cone = np.array([swing_magnitude_rad(row[S3.QX : S3.QZ + 1]) for row in xs])
    assert np.max(np.abs(cone - beta)) < 1e-8
    # the azimuth turns uniformly: after exactly one period q is back where it started
    k = period / DT
    i0 = math.floor(k)
    q_at = xs[i0, S3.QX : S3.QZ + 1] + (k - i0) * (
        xs[i0 + 1, S3.QX : S3.QZ + 1] - xs[i0, S3.QX : S3.QZ + 1]
    )
    assert np.linalg.norm(q_at - x0[S3.QX : S3.QZ + 1]) < 1e-5  # linear interpolation at 1 ms


# -- small swings: the planar frequency in every azimuth ---------------------------------------
def _zero_crossings(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    i = np.nonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)[0]
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


@pytest.mark.parametrize("azimuth_deg", [0.0, 30.0, 45.0, 90.0, 135.0, 250.0])
def test_small_swings_have_the_planar_frequency_in_every_azimuth(
    params: Params, azimuth_deg: float
) -> None:
    p = undamped(params)
    pp = p.physics
    expected = math.sqrt(
        pp.gravity_m_s2 / pp.cable_length_m * pp.total_mass_kg / pp.vehicle_mass_kg
    )
    model = build_model3d(ModelKind.EXACT, pp)
    x0 = state3(q=cable_from_swing(math.radians(1.0), math.radians(azimuth_deg)))
    xs = integrate(model.f, x0, hover_input3(pp), np.zeros(ND3), 12.0)
    a = math.radians(azimuth_deg)
    along = xs[:, S3.QX] * math.cos(a) + xs[:, S3.QY] * math.sin(a)
    zc = _zero_crossings(np.arange(len(xs)) * DT, along)
    measured = math.pi / float(np.mean(np.diff(zc)))
    # the 1 deg amplitude lowers the frequency by ~2e-5 relative (docs/model.md §1.8)
    assert measured == pytest.approx(expected, rel=1e-3)


def _hover_jacobian(f: ca.Function, nx: int, u0: np.ndarray, nd: int) -> np.ndarray:
    x = ca.SX.sym("x", nx)
    jac = ca.Function("hover_jacobian", [x], [ca.jacobian(f(x, u0, np.zeros(nd)), x)])
    return np.asarray(jac(np.zeros(nx)), dtype=float)


def test_both_swing_angles_have_the_planar_hover_eigenvalue(params: Params) -> None:
    """Linearised at hover, the 3-D prediction model has the planar swing eigenvalues twice,
    one pair per swing angle (phi_x and phi_y are decoupled at hover)."""
    pp = params.physics
    planar = build_model(ModelKind.SIMPLIFIED, pp)
    model3 = build_model3d(ModelKind.SIMPLIFIED, pp)
    a2 = _hover_jacobian(planar.f, 6, np.array([0.0, pp.hover_thrust_n]), 3)
    a3 = _hover_jacobian(model3.f, 10, hover_input3(pp), ND3)

    def oscillatory(a: np.ndarray) -> list[complex]:
        eig = [complex(e) for e in np.linalg.eigvals(a) if abs(e.imag) > 1e-9]
        return sorted(eig, key=lambda e: (e.imag, e.real))

    osc2, osc3 = oscillatory(a2), oscillatory(a3)
    assert len(osc2) == 2
    np.testing.assert_allclose(osc3, sorted(osc2 * 2, key=lambda e: (e.imag, e.real)), atol=1e-9)


# -- the angle map and the fixed-pivot limit ---------------------------------------------------
def test_the_angle_map_round_trips_and_is_tangent(params: Params) -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        xa = rng.normal(size=10)
        xa[P3.PHI_X] = rng.uniform(-3.0, 3.0)
        xa[P3.PHI_Y] = rng.uniform(-1.4, 1.4)
        xe = angles_to_exact(xa)
        assert np.linalg.norm(xe[S3.QX : S3.QZ + 1]) == pytest.approx(1.0, abs=1e-14)
        assert float(xe[S3.QX : S3.QZ + 1] @ xe[S3.QDX : S3.QDZ + 1]) == pytest.approx(0, abs=1e-12)
        np.testing.assert_allclose(exact_to_angles(xe), xa, atol=1e-9)


def test_the_prediction_model_is_the_exact_spherical_pendulum_on_a_heavy_vehicle(
    params: Params,
) -> None:
    """With M >> m the pivot barely moves, and the two models describe the same spherical
    pendulum: the quasi-static tension is then exact up to O(m / M). An elliptical swing
    exercises the angle map's Coriolis and centripetal terms (jtimes of the Jacobian)."""
    heavy = undamped(params).replace(physics={"vehicle_mass_kg": 1000.0})
    pp = heavy.physics
    ratio = pp.load_mass_kg / pp.vehicle_mass_kg
    exact = build_model3d(ModelKind.EXACT, pp)
    simplified = build_model3d(ModelKind.SIMPLIFIED, pp)
    x0 = swinging_state(heavy, 40.0, 30.0, spin=1.5)
    xs_e = integrate(exact.f, x0, hover_input3(pp), np.zeros(ND3), 4.0)
    xs_a = integrate(simplified.f, exact_to_angles(x0), hover_input3(pp), np.zeros(ND3), 4.0)
    q_a = np.array([angles_to_exact(row)[S3.QX : S3.QZ + 1] for row in xs_a])
    q_e = xs_e[:, S3.QX : S3.QZ + 1]
    assert np.max(np.linalg.norm(q_a - q_e, axis=1)) < 20 * ratio
    assert np.ptp(q_e[:, 1]) > 0.5  # the swing is not planar


def test_projection_restores_the_cable_constraint() -> None:
    x = state3(q=(0.3, -0.2, -0.9), qdot_1_s=(0.1, 0.5, 0.2))
    x[S3.QX : S3.QZ + 1] *= 1.01
    x[S3.QDX : S3.QDZ + 1] += 0.05 * x[S3.QX : S3.QZ + 1]
    y = project_exact_state(x)
    assert np.linalg.norm(y[S3.QX : S3.QZ + 1]) == pytest.approx(1.0, abs=1e-15)
    assert float(y[S3.QX : S3.QZ + 1] @ y[S3.QDX : S3.QDZ + 1]) == pytest.approx(0.0, abs=1e-15)


def test_hover_is_an_equilibrium_in_3d(params: Params) -> None:
    pp = params.physics
    for kind, x in (
        (ModelKind.EXACT, state3()),
        (ModelKind.SIMPLIFIED, np.zeros(10)),
        (ModelKind.NO_LOAD, np.zeros(10)),
    ):
        model = build_model3d(kind, pp)
        np.testing.assert_allclose(model.xdot(x, hover_input3(pp)), 0.0, atol=1e-12)
        assert model.tension_n(x, hover_input3(pp)) == pytest.approx(
            pp.load_mass_kg * pp.gravity_m_s2
        )
    assert NU3 == 3 and S.PHI == 4  # layouts as documented


def test_a_steady_force_on_the_load_is_carried_by_the_cable(params: Params) -> None:
    """A steady force F on the load: the hanging line leans until it is parallel to the load's
    weight plus F, the tension is |F - m g e_z|, and the vehicle holds it with thrust
    (M + m) g e_z - F. This pins the force-on-the-load terms of the tension."""
    pp = params.physics
    exact = build_model3d(ModelKind.EXACT, pp)
    m, g = pp.load_mass_kg, pp.gravity_m_s2
    for f_load in ([0.0, 0.0, -4.0], [3.0, 0.0, 0.0], [1.0, -2.0, 0.5]):
        f = np.array(f_load)
        pull = f - np.array([0.0, 0.0, m * g])  # what the load needs from the cable, reversed
        q = pull / np.linalg.norm(pull)
        x = state3(q=q)
        thrust = np.array([0.0, 0.0, pp.hover_thrust_n]) - f
        d = np.concatenate([np.zeros(3), f])
        xdot = np.asarray(exact.f_force(x, thrust, d), dtype=float).ravel()
        np.testing.assert_allclose(xdot, 0.0, atol=1e-12)
        assert exact.tension_force is not None
        tension = float(exact.tension_force(x, thrust, d))
        assert tension == pytest.approx(float(np.linalg.norm(pull)), rel=1e-12)


def test_the_prediction_model_rests_where_the_exact_one_does_under_steady_forces(
    params: Params,
) -> None:
    """SIMPLIFIED under a steady force on the vehicle and on the load, the load hanging along
    F_L - m g e_z and the thrust vector (M + m) g e_z - F_vehicle - F_load: at rest, as the
    exact model (previous test), and its quasi-static tension is |F_L - m g e_z| (the load
    force's pull along the cable counts). What offset-free control needs of the prediction."""
    pp = params.physics
    simplified = build_model3d(ModelKind.SIMPLIFIED, pp)
    m, g = pp.load_mass_kg, pp.gravity_m_s2
    for f_vehicle, f_load in (
        ([0.0, 0.0, 0.0], [3.0, 0.0, 0.0]),
        ([-2.0, 2.0, 0.0], [1.0, -2.0, 0.5]),
    ):
        fv, fl = np.array(f_vehicle), np.array(f_load)
        pull = fl - np.array([0.0, 0.0, m * g])
        q = pull / np.linalg.norm(pull)
        phi_x, phi_y = math.atan2(q[0], -q[2]), math.asin(q[1])
        x = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, phi_x, phi_y, 0.0, 0.0])
        f_thrust = np.array([0.0, 0.0, pp.hover_thrust_n]) - fv - fl
        thrust = float(np.linalg.norm(f_thrust))
        u = np.array(
            [math.asin(-f_thrust[1] / thrust), math.atan2(f_thrust[0], f_thrust[2]), thrust]
        )
        d = np.concatenate([fv, fl])
        np.testing.assert_allclose(simplified.xdot(x, u, d), 0.0, atol=1e-12)
        assert simplified.tension_n(x, u, d) == pytest.approx(
            float(np.linalg.norm(pull)), rel=1e-12
        )

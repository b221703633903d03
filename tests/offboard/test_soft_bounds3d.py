"""The soft state bounds of the 3-D OCP (`ocp3d.py`, issue 13): in the x-z plane they are the
planar OCP's bounds (the same solution within the solver's tolerance), off the plane they
bound the norm of the horizontal error and of the swing (a polygon of `SOFT_BOUND_DIRECTIONS`
facet pairs), the position bound is never tighter than the error at the start of the plan,
and Table I's parameters (no soft limits) give the 3-D NLP without slacks or path rows and
nmpc3d's Table I optimal costs as before."""

from __future__ import annotations

import hashlib
import math

import casadi as ca
import controller_support  # noqa: F401  (the tests' solver cache)
import numpy as np
import pytest

from offboard.controller_api import Reference3d, SolveStatus
from offboard.controllers import Predictive3dController, make_controller3d
from offboard.controllers.ocp import build_ocp
from offboard.controllers.ocp3d import (
    SOFT_BOUND_DIRECTIONS,
    build_ocp3d,
    polygon_norm,
    soft_bound_normals,
)
from offboard.controllers.solvers import MU_INIT_WITH_PATH_BOUNDS, default_mu_init
from slung_load_model import (
    FloatArray,
    ModelKind,
    Params,
    default_params,
    hover_input,
    load_params,
    state,
)
from slung_load_model.dynamics3d import hover_input3
from slung_load_model.layout3d import NP3, P3, cable_from_swing, exact_to_angles, planar_to_exact

FATROP_TOL = 1e-6  # the solvers' tolerance (scaled KKT residual)
PLANAR_OF_P3 = [P3.X, P3.Z, P3.VX, P3.VZ, P3.PHI_X, P3.OMEGA_X]


@pytest.fixture(scope="module")
def tuned() -> Params:
    return load_params("tuned")


@pytest.fixture(scope="module")
def nmpc3d_tuned(tuned: Params) -> Predictive3dController:
    c = make_controller3d("nmpc3d", tuned)
    assert isinstance(c, Predictive3dController)
    return c


def test_table_i_gives_the_3d_nlp_without_slacks() -> None:
    for kind in (ModelKind.SIMPLIFIED, ModelKind.NO_LOAD):
        ocp = build_ocp3d(kind, default_params())
        n = ocp.horizon_steps
        assert ocp.n_soft == ocp.n_path == 0 and all(ocp.equality)
        assert ocp.n_w == n * (ocp.nx + 3) + ocp.nx == ocp.nlp["x"].numel()
        assert ocp.n_g == ocp.nx * (n + 1) == ocp.nlp["g"].numel()
        assert np.all(ocp.lbg == 0.0) and np.all(ocp.ubg == 0.0)


def test_the_tuned_3d_ocp_has_the_planar_layout_of_slacks(tuned: Params) -> None:
    ocp = build_ocp3d(ModelKind.SIMPLIFIED, tuned)
    n, rows = ocp.horizon_steps, 2 * SOFT_BOUND_DIRECTIONS
    assert ocp.n_soft == 2 and ocp.n_path == 2 * rows
    assert ocp.stage_size == ocp.nx + 3 + 2 and ocp.n_w == ocp.nlp["x"].numel()
    # per stage: nx gap-closing equalities, then the soft-bound rows (fatrop's stage layout)
    stage = [True] * ocp.nx + [False] * ocp.n_path
    assert ocp.equality == [True] * ocp.nx + stage * n
    assert default_mu_init(ocp) == MU_INIT_WITH_PATH_BOUNDS  # as the tuned planar OCP
    # slacks: >= 0 stage variables after the inputs; pack / unpack / split_g round trips
    lo = ocp.lbw[: n * ocp.stage_size].reshape(n, ocp.stage_size)
    assert np.all(lo[:, -2:] == 0.0)
    rng = np.random.default_rng(3)
    states, inputs = rng.standard_normal((n + 1, ocp.nx)), rng.standard_normal((n, 3))
    slacks = rng.standard_normal((n, 2))
    w = ocp.pack(states, inputs, slacks)
    got_states, got_inputs = ocp.unpack(w)
    np.testing.assert_array_equal(got_states, states)
    np.testing.assert_array_equal(got_inputs, inputs)
    np.testing.assert_array_equal(ocp.unpack_slacks(w), slacks)
    g = rng.standard_normal(ocp.n_g)
    np.testing.assert_array_equal(ocp.join_g(*ocp.split_g(g)), g)


def test_the_polygon_is_regular_and_starts_with_the_planar_facet() -> None:
    normals = soft_bound_normals()
    assert normals.shape == (SOFT_BOUND_DIRECTIONS, 2)
    np.testing.assert_array_equal(normals[0], [1.0, 0.0])
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=0, atol=1e-15)
    # a unit vector in any direction lies within 1 / cos(pi / 2n) of the polygon's facets
    # (the polygon's vertices, at half a facet step, are the farthest)
    n = SOFT_BOUND_DIRECTIONS
    inner = math.cos(math.pi / (2 * n))
    a = np.linspace(0.0, 2.0 * math.pi, 2001)
    reach = np.abs(np.column_stack([np.cos(a), np.sin(a)]) @ normals.T).max(axis=1)
    assert reach.min() >= inner - 1e-12
    # the polygon's norm (the position margin's): the same reach, the distance at most
    np.testing.assert_array_equal(polygon_norm(np.column_stack([np.cos(a), np.sin(a)])), reach)
    assert reach.max() <= 1.0 + 1e-15
    v = (np.arange(2 * n) + 0.5) * math.pi / n
    vertex = np.abs(np.column_stack([np.cos(v), np.sin(v)]) @ normals.T).max(axis=1)
    np.testing.assert_allclose(vertex, inner, rtol=0, atol=1e-12)


def _planar_cases() -> list[tuple[str, FloatArray, float]]:
    """(label, planar state, reference x): the bounds binding and not."""
    return [
        ("75 deg swing at the reference: both bounds bind", state(phi_rad=math.radians(75.0)), 0.0),
        ("held 0.7 m off, swinging outward", state(x_m=0.7, phi_rad=math.radians(30.0)), 0.0),
        ("a 2 m step: the bound at the start error", state(), 2.0),
    ]


IPOPT_TOL = 1e-10  # tight: the comparison is then at the solution, not at a solver's stop


def _ipopt_plans(
    params: Params, x2: FloatArray, x_ref: float, roll_free: bool
) -> tuple[tuple[FloatArray, FloatArray, FloatArray, float], ...]:
    """(states, inputs, slacks, cost) of the planar and of the 3-D OCP (SIMPLIFIED, the
    preset's attitude lag) for the planar state `x2` and a hover reference at x = x_ref, both
    solved by IPOPT from the hover guess; the 3-D roll held at 0 unless `roll_free`."""
    o2, o3 = build_ocp(ModelKind.SIMPLIFIED, params), build_ocp3d(ModelKind.SIMPLIFIED, params)
    assert o2.attitude_lag and o3.attitude_lag  # the tuned preset: [.., pitch] / [.., roll, pitch]
    xa2 = np.append(x2, 0.0)
    xa3 = np.append(exact_to_angles(planar_to_exact(x2)), [0.0, 0.0])
    u2, u3 = hover_input(params.physics), hover_input3(params.physics)
    n = o2.horizon_steps
    refs3 = np.zeros((n + 1, 6))
    refs3[:, 0] = x_ref
    lbw3, ubw3 = o3.lbw.copy(), o3.ubw.copy()
    if not roll_free:
        stage = np.arange(n) * o3.stage_size + o3.nx  # each stage's roll input
        lbw3[stage] = ubw3[stage] = 0.0
    out = []
    for ocp, xa, u, p, lbw, ubw in (
        (o2, xa2, u2, o2.parameters(xa2, state(x_m=x_ref), u2), o2.lbw, o2.ubw),
        (o3, xa3, u3, o3.parameters(xa3, refs3, u3), lbw3, ubw3),
    ):
        solver = ca.nlpsol("s", "ipopt", ocp.nlp, {"ipopt": {"print_level": 0, "sb": "yes",
                           "tol": IPOPT_TOL}, "print_time": False})  # fmt: skip
        guess = ocp.pack(np.tile(xa, (n + 1, 1)), np.tile(u, (n, 1)))
        r = solver(x0=guess, p=p, lbx=lbw, ubx=ubw, lbg=ocp.lbg, ubg=ocp.ubg)
        assert solver.stats()["success"], solver.stats()["return_status"]
        w = np.asarray(r["x"], dtype=float).ravel()
        states, inputs = ocp.unpack(w)
        out.append((states, inputs, ocp.unpack_slacks(w), float(r["f"])))
    return out[0], out[1]


@pytest.mark.parametrize("case", range(3))
def test_in_the_plane_the_3d_ocp_is_the_planar_ocp(case: int, tuned: Params) -> None:
    """The same state and reference in the plane y = 0, the 3-D roll held at 0 (the plane's
    input set): the 3-D OCP with its soft bounds has the planar OCP's solution, states, inputs,
    the bounds' slacks and the cost, within what IPOPT's tolerance allows (1e-10 on the scaled
    KKT residual, through the problem's conditioning)."""
    label, x2, x_ref = _planar_cases()[case]
    (s2, u2, sl2, f2), (s3, u3, sl3, f3) = _ipopt_plans(tuned, x2, x_ref, roll_free=False)
    assert np.abs(s3[:, [P3.Y, P3.VY, P3.PHI_Y, P3.OMEGA_Y]]).max() < 1e-9, label
    planar_of_3d = s3[:, [*PLANAR_OF_P3, NP3 + 1]]  # ..., the actual pitch
    tol = 1e4 * IPOPT_TOL  # 1e-6: the KKT residual's 1e-10 through a conditioning of <= 1e4
    np.testing.assert_allclose(planar_of_3d, s2, rtol=0, atol=tol, err_msg=label)
    np.testing.assert_allclose(u3[:, 1:], u2, rtol=0, atol=10 * tol, err_msg=label)  # [N]
    np.testing.assert_allclose(sl3, sl2, rtol=0, atol=tol, err_msg=label)
    assert f3 == pytest.approx(f2, rel=1e-8), label
    assert sl2.max() > 1e-3 or np.abs(s2[:-1, 0] - x_ref).max() == pytest.approx(
        max(tuned.limits.x_error_soft_limit_m, abs(x2[0] - x_ref)), abs=1e-4
    ), "a case in which no bound binds tests nothing"


def test_with_roll_free_the_3d_optimum_leaves_the_plane(tuned: Params) -> None:
    """What the 3-D vehicle can do and the planar one cannot: from the 75 deg swing, where the
    planar plan holds the pitch at its limit and the thrust at its floor, the 3-D plan that may
    roll is cheaper than the planar one and leaves the plane (a roll of +/- the tilt limit for
    a few nodes: the box |roll|, |theta| <= limit is a larger set of thrust directions than the
    plane's). The planar plan is a stationary point of the 3-D problem (above), not its
    minimum, so a solver in the loop leaves it (docs/three-d.md)."""
    x2 = state(phi_rad=math.radians(75.0))
    (_, u2, _, f2), (s3, u3, _, f3) = _ipopt_plans(tuned, x2, 0.0, roll_free=True)
    limit = tuned.limits.pitch_limit_rad
    assert np.abs(u2[:, 0]).max() == pytest.approx(limit, abs=1e-6)  # the planar pitch limit
    assert u2[:, 1].min() == pytest.approx(tuned.thrust_min_n, abs=1e-5)  # and thrust floor
    assert f3 < f2 * (1.0 - 1e-4)
    assert np.abs(u3[:, 0]).max() == pytest.approx(limit, abs=1e-6)
    assert np.abs(s3[:, P3.Y]).max() > 0.01


@pytest.mark.slow
def test_the_bounds_bind_off_the_plane(tuned: Params, nmpc3d_tuned: Predictive3dController) -> None:
    """A load released 60 deg toward the North-East, moving sideways, at the reference: the
    plan's horizontal error and swing stay within their bounds' polygons wherever their slack
    is zero, the position bound is active (the vehicle stops at it), and where the swing is
    above its bound the slack measures exactly the excess. Then the same swing with the
    vehicle held 1.0 m off the reference along 30 deg: the plan never goes farther than the
    error it starts with, in the polygon's own norm."""
    limits = tuned.limits
    b_x, b_phi = limits.x_error_soft_limit_m, limits.swing_soft_limit_rad
    corner = 1.0 / math.cos(math.pi / (2 * SOFT_BOUND_DIRECTIONS))  # the polygon's vertices
    normals = soft_bound_normals()
    q = cable_from_swing(math.radians(60.0), math.radians(45.0))
    rate = np.cross([0.0, 0.0, 1.0], q)
    rate *= 0.7 / np.linalg.norm(rate)
    for offset_m in (0.0, 1.0):
        p0 = offset_m * np.array([math.cos(math.radians(30.0)), math.sin(math.radians(30.0))])
        bound_m = max(b_x, float(polygon_norm(p0)))  # 1.0 m off: cos(7.5 deg) m
        exact = np.concatenate([[p0[0], p0[1], 0.0], np.zeros(3), q, rate])
        x3 = exact_to_angles(exact)
        nmpc3d_tuned.reset()
        out = nmpc3d_tuned.step(0.0, x3, Reference3d.hover_at(tuned))
        assert out.diagnostics.status is SolveStatus.OK, out.diagnostics.message
        ocp = nmpc3d_tuned.ocp
        plan = nmpc3d_tuned._plan
        assert plan is not None
        states, _ = ocp.unpack(plan.w)
        slacks = ocp.unpack_slacks(plan.w)
        e = states[:-1, [P3.X, P3.Y]]
        phi = states[:-1, [P3.PHI_X, P3.PHI_Y]]
        reach_e = np.abs(e @ normals.T).max(axis=1)
        reach_phi = np.abs(phi @ normals.T).max(axis=1)
        tol = 1e-4  # the barrier's margin at the solver's tolerance
        np.testing.assert_array_less(reach_e, bound_m + slacks[:, 0] + tol)
        np.testing.assert_array_less(reach_phi, b_phi + slacks[:, 1] + tol)
        # the L1 price is exact: no position slack is used, and the bound is reached
        assert slacks[:, 0].max() < tol, (offset_m, slacks[:, 0].max())
        assert reach_e.max() == pytest.approx(bound_m, abs=tol), offset_m
        assert np.linalg.norm(e, axis=1).max() <= bound_m * corner + tol
        # the swing starts at 60 deg, far above its bound: the slack is the excess
        over = reach_phi > b_phi + tol
        assert over[0]
        np.testing.assert_allclose(slacks[over, 1], reach_phi[over] - b_phi, rtol=0, atol=tol)
        assert np.isfinite(states).all() and states.shape[1] >= NP3


@pytest.mark.slow
@pytest.mark.parametrize("speed_m_s", [0.0, 0.5])
def test_from_beyond_the_bound_the_plan_goes_no_farther(
    speed_m_s: float, tuned: Params, nmpc3d_tuned: Predictive3dController
) -> None:
    """The vehicle 0.6 m off the reference (beyond the 0.48 m bound) along a vertex direction
    of the polygon, where the polygon's norm is cos(pi / 2n) of the distance, and the load
    30 deg out the same way, pulling it farther. The position bound's margin is the start's
    polygon norm, so the start lies on the polygon and no planned node lies beyond it by more
    than its slack. At rest the exact L1 price keeps the slack at zero and the plan goes
    exactly as far as the start, never farther (with the start's distance as the margin the
    polygon's vertex let it go to 0.6 / cos(pi / 2n) = 0.612 m, and in the closed loop each
    re-plan could do it again: damping_3d's 0.502 m). Moving outward at 0.5 m/s the vehicle
    cannot stop within the bound: the slack takes the excess and no more."""
    b_x = tuned.limits.x_error_soft_limit_m
    azimuth = math.pi / (2 * SOFT_BOUND_DIRECTIONS)  # halfway between two facets' normals
    out_dir = np.array([math.cos(azimuth), math.sin(azimuth)])
    start_m = 0.6
    p0 = start_m * out_dir
    b_eff = float(polygon_norm(p0))
    assert b_eff == pytest.approx(start_m * math.cos(azimuth), rel=1e-12) and b_eff > b_x
    q = cable_from_swing(math.radians(30.0), azimuth)
    v0 = speed_m_s * out_dir
    exact = np.concatenate([[p0[0], p0[1], 0.0], [v0[0], v0[1], 0.0], q, np.zeros(3)])
    nmpc3d_tuned.reset()
    out = nmpc3d_tuned.step(0.0, exact_to_angles(exact), Reference3d.hover_at(tuned))
    assert out.diagnostics.status is SolveStatus.OK, out.diagnostics.message
    plan = nmpc3d_tuned._plan
    assert plan is not None
    ocp = nmpc3d_tuned.ocp
    states, _ = ocp.unpack(plan.w)
    slack = ocp.unpack_slacks(plan.w)[:, 0]
    e = states[:-1, [P3.X, P3.Y]]  # the bounded nodes 0..N-1 (the reference: the origin)
    reach = polygon_norm(e)
    tol = 1e-4  # the barrier's margin at the solver's tolerance
    np.testing.assert_array_less(reach, b_eff + slack + tol)
    if speed_m_s == 0.0:
        assert slack.max() < tol
        assert reach[1:].max() == pytest.approx(b_eff, abs=tol)  # the plan goes to the bound
        assert np.linalg.norm(e, axis=1).max() <= start_m + tol  # and no farther than it is
    else:
        over = slack > tol
        assert over.any()  # the bound bends: the vehicle goes past the start
        np.testing.assert_allclose(slack[over], reach[over] - b_eff, rtol=0, atol=tol)


# The serialized 3-D NLPs of Table I (sha256, `_nlp_digest`), recorded on the OCP before the
# start's margin was the polygon's norm: without soft limits the problem is unchanged, bit
# for bit (no slack, no path row: the margin is built but in no expression of the NLP).
TABLE_I_NLP3D_SHA256 = {
    ModelKind.SIMPLIFIED: "32295edfb6b5393feae3b080724122020b994403f29d05d976bd1548fb962b95",
    ModelKind.NO_LOAD: "60176ece425d2ac04b93e63bbf0b31fb2f268e9b9a606b03fb952b31e5b829a6",
}


def _nlp_digest(nlp: dict[str, ca.SX]) -> str:
    f = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    return hashlib.sha256(f.serialize().encode()).hexdigest()


@pytest.mark.parametrize("kind", [ModelKind.SIMPLIFIED, ModelKind.NO_LOAD])
def test_table_i_3d_nlp_is_bit_identical(kind: ModelKind) -> None:
    assert _nlp_digest(build_ocp3d(kind, default_params()).nlp) == TABLE_I_NLP3D_SHA256[kind]


@pytest.mark.slow
def test_nmpc3d_table_i_costs_are_unchanged() -> None:
    """nmpc3d's Table I optimal costs from three cold problems, as the OCP gave them before the
    soft bounds existed (the same NLP: no slack, no path row), within the solver tolerance."""
    params = default_params()
    c = make_controller3d("nmpc3d", params)
    q = cable_from_swing(math.radians(60.0), math.radians(45.0))
    rate = np.cross([0.0, 0.0, 1.0], q)
    rate *= 1.0 / (np.linalg.norm(rate) * params.physics.cable_length_m)
    start = exact_to_angles(np.concatenate([np.zeros(6), q, rate]))
    problems = [
        (start, Reference3d.hover_at(params)),
        (np.zeros(NP3), Reference3d.hover_at(params, p_m=(2.0, -2.0, 0.5))),
        (exact_to_angles(planar_to_exact(state(phi_rad=math.radians(75.0)))),
         Reference3d.hover_at(params)),
    ]  # fmt: skip
    costs = []
    for x, ref in problems:
        c.reset()
        out = c.step(0.0, x, ref)
        assert out.diagnostics.status is SolveStatus.OK
        costs.append(out.diagnostics.cost)
    print("\nnmpc3d Table I cold costs:", [f"{v:.9g}" for v in costs])
    assert costs == pytest.approx(TABLE_I_COSTS, rel=10 * FATROP_TOL)


# printed by this test on the code before the soft bounds existed (the same numbers to the bit)
TABLE_I_COSTS = [32.95667115621337, 122.36922028969781, 46.645476285683316]

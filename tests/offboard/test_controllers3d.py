"""The 3-D controllers (nmpc3d, mpc3d, lqr3d): the contract, and closed loops in process on
the 3-D EXACT model (RK4 at 1 ms, each command held over 20 ms = 50 Hz; the controllers see
the prediction state `layout3d.exact_to_angles` of the plant's state)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from offboard.controller_api import (
    Command3d,
    Controller3d,
    ControlOutput3d,
    FallbackKind,
    Reference,
    Reference3d,
    SolveStatus,
)
from offboard.controllers import (
    CONTROLLER3D_NAMES,
    ControllerOptionError,
    make_controller,
    make_controller3d,
)
from offboard.controllers.disturbance3d import compensating_input3, hanging_angles3
from offboard.controllers.ocp3d import input_bounds3
from slung_load_model import (
    FloatArray,
    ModelKind,
    Params,
    build_model,
    compute_metrics,
    default_params,
    rk4_step,
    state,
)
from slung_load_model.dynamics3d import build_model3d, hover_input3, project_exact_state
from slung_load_model.layout3d import (
    NP3,
    P3,
    cable_from_swing,
    exact_to_angles,
    planar_to_exact,
    state3,
    swing_magnitude_rad,
)
from slung_load_model.metrics import settle_time_s
from slung_load_model.scenario import MetricWindow

pytestmark = pytest.mark.slow  # the first use compiles the 3-D solvers (then cached)

PLANT_STEP_S = 0.001
CONTROL_PERIOD_S = 0.02
SUBSTEPS = round(CONTROL_PERIOD_S / PLANT_STEP_S)


@pytest.fixture(scope="module")
def params() -> Params:
    return default_params()


_CONTROLLERS: dict[str, Controller3d] = {}


def controller3d(name: str, params: Params, **options: object) -> Controller3d:
    """One instance per configuration for the module (construction loads compiled code)."""
    key = name + repr(sorted(options.items()))
    if key not in _CONTROLLERS:
        _CONTROLLERS[key] = make_controller3d(name, params, **options)
    c = _CONTROLLERS[key]
    c.reset()
    return c


# --- the contract ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", CONTROLLER3D_NAMES)
def test_hover_at_hover_gives_the_hover_input(name: str, params: Params) -> None:
    c = controller3d(name, params)
    out = c.step(0.0, np.zeros(NP3), Reference3d.hover_at(params, yaw_rad=0.5))
    assert isinstance(out, ControlOutput3d) and isinstance(out.command, Command3d)
    assert out.diagnostics.status is SolveStatus.OK
    # at the optimum the plan stays at the reference: the input is the hover input to the
    # solver's tolerance (scaled by the thrust's size)
    np.testing.assert_allclose(
        out.command.as_array(),
        hover_input3(params.physics),
        atol=1e-4 * params.physics.hover_thrust_n,
    )
    assert out.command.yaw_rad == 0.5  # the held heading is carried through


def _bounded(out: ControlOutput3d, params: Params) -> bool:
    lo, hi = input_bounds3(params)
    u = out.command.as_array()
    return bool(np.all(np.isfinite(u)) and np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12))


@pytest.mark.parametrize("name", CONTROLLER3D_NAMES)
def test_never_raises_on_non_finite_input_and_counts_it(name: str, params: Params) -> None:
    c = controller3d(name, params)
    ref = Reference3d.hover_at(params)
    bad_x = np.full(NP3, math.nan)
    out = c.step(0.0, bad_x, ref)
    assert out.diagnostics.status is not SolveStatus.OK
    assert out.diagnostics.failures_total == 1
    assert _bounded(out, params)

    def nan_trajectory(t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.full((t.size, 3), math.nan), np.zeros((t.size, 3))

    out = c.step(0.02, np.zeros(NP3), Reference3d(nan_trajectory, hover_input3(params.physics)))
    assert out.diagnostics.status is not SolveStatus.OK and _bounded(out, params)
    out = c.step(math.nan, np.zeros(NP3), ref)
    assert out.diagnostics.status is not SolveStatus.OK and _bounded(out, params)
    out = c.step(0.04, np.zeros(3), ref)  # wrong shape
    assert out.diagnostics.status is not SolveStatus.OK and _bounded(out, params)
    assert out.diagnostics.failures_total == 4
    c.reset()
    out = c.step(0.0, np.zeros(NP3), ref)
    assert out.diagnostics.status is SolveStatus.OK and out.diagnostics.failures_total == 0


@pytest.mark.parametrize("name", CONTROLLER3D_NAMES)
def test_large_errors_give_bounded_inputs(name: str, params: Params) -> None:
    c = controller3d(name, params)
    ref = Reference3d.hover_at(params, p_m=(10.0, -10.0, 3.0))
    x = exact_to_angles(state3(q=cable_from_swing(math.radians(70.0), 2.0), qdot_1_s=(1, 1, 0)))
    for k in range(3):
        out = c.step(0.02 * k, x, ref)
        assert out.diagnostics.status is SolveStatus.OK and _bounded(out, params)


def test_nan_after_a_good_plan_falls_back_to_the_shifted_plan(params: Params) -> None:
    c = controller3d("nmpc3d", params)
    ref = Reference3d.hover_at(params, p_m=(1.0, 1.0, 0.0))
    good = c.step(0.0, np.zeros(NP3), ref)
    assert good.diagnostics.status is SolveStatus.OK
    out = c.step(0.02, np.full(NP3, math.nan), ref)
    assert out.diagnostics.fallback is FallbackKind.SHIFTED_PLAN and _bounded(out, params)


def test_unknown_names_and_options_are_refused(params: Params) -> None:
    with pytest.raises(ControllerOptionError):
        make_controller3d("nmpc", params)
    with pytest.raises(ControllerOptionError):
        make_controller3d("lqr3d", params, discrete=True)
    with pytest.raises(ControllerOptionError):
        make_controller3d("nmpc3d", params, solver="nope")


# --- closed loops on the 3-D EXACT model -------------------------------------------------------
@dataclass(frozen=True)
class Flight3d:
    t_s: FloatArray  # control instants
    x: FloatArray  # exact state (S3) at each control instant
    u: FloatArray  # the command sent then
    ref: FloatArray  # reference position and velocity at each instant (n, 6)
    solve_time_s: FloatArray
    failures: int


def fly3d(
    c: Controller3d,
    params: Params,
    x0: FloatArray,
    ref: Reference3d,
    duration_s: float,
    plant_d: FloatArray | None = None,
    told_d: FloatArray | None = None,
) -> Flight3d:
    """`plant_d`: a steady force (D3) on the plant; `told_d`: the disturbance the controller
    is given (None: none)."""
    step = rk4_step(build_model3d(ModelKind.EXACT, params.physics).f, PLANT_STEP_S)
    x = np.asarray(x0, dtype=float)
    d = np.zeros(6) if plant_d is None else np.asarray(plant_d, dtype=float)
    ts, xs, us, solves = [], [], [], []
    failures = 0
    for k in range(round(duration_s / CONTROL_PERIOD_S)):
        t = k * CONTROL_PERIOD_S
        out = c.step(t, exact_to_angles(x), ref, disturbance=told_d)
        failures += out.diagnostics.status is not SolveStatus.OK
        u = out.command.as_array()
        ts.append(t), xs.append(x), us.append(u), solves.append(out.diagnostics.solve_time_s)
        for _ in range(SUBSTEPS):
            x = np.asarray(step(x, u, d), dtype=float).ravel()
        x = project_exact_state(x)
    t_arr = np.array(ts)
    return Flight3d(t_arr, np.array(xs), np.array(us), ref.at(t_arr), np.array(solves), failures)


def swing_deg(f: Flight3d) -> FloatArray:
    return np.degrees([swing_magnitude_rad(x[6:9]) for x in f.x])


def test_in_the_x_z_plane_nmpc3d_flies_the_planar_nmpc(params: Params) -> None:
    """The damping scenario (75 deg, hold at the origin, metric window 0-6 s) flown by the
    planar nmpc on the planar EXACT model and by nmpc3d on the 3-D EXACT model from the same
    state in the plane y = 0: the 3-D flight stays in the plane and its metrics (computed by
    `compute_metrics` on the x-z projection) are the planar ones within 1 %."""
    duration_s, window = 6.0, MetricWindow(0.0, 6.0)
    x0 = state(phi_rad=math.radians(75.0))
    # planar
    planar = make_controller("nmpc", params)
    step2 = rk4_step(build_model(ModelKind.EXACT, params.physics).f, PLANT_STEP_S)
    x, xs2, th2 = x0.copy(), [], []
    ref2 = Reference.hover_at(params)
    for k in range(round(duration_s / CONTROL_PERIOD_S)):
        out = planar.step(k * CONTROL_PERIOD_S, x, ref2)
        u = out.command.as_array()
        xs2.append(x), th2.append(u[0])
        for _ in range(SUBSTEPS):
            x = np.asarray(step2(x, u, np.zeros(3)), dtype=float).ravel()
    # 3-D
    f3 = fly3d(
        controller3d("nmpc3d", params), params, planar_to_exact(x0), Reference3d.hover_at(params),
        duration_s,
    )  # fmt: skip
    assert f3.failures == 0
    assert np.max(np.abs(f3.x[:, 1])) < 1e-9 and np.max(np.abs(f3.u[:, 0])) < 1e-9
    p3 = np.array([exact_to_angles(x) for x in f3.x])
    planar_of_3d = p3[:, [P3.X, P3.Z, P3.VX, P3.VZ, P3.PHI_X, P3.OMEGA_X]]
    t = f3.t_s
    m2 = compute_metrics(t, np.array(xs2), np.array(th2), np.zeros(t.size), window)
    m3 = compute_metrics(t, planar_of_3d, f3.u[:, 1], np.zeros(t.size), window)
    print("\nplanar nmpc:", m2.as_dict(), "\nnmpc3d in the plane:", m3.as_dict())
    for key in ("rms_x_m", "rms_phi_dev_deg", "rms_theta_deg", "max_abs_phi_deg", "ce_deg_s"):
        a, b = getattr(m2, key), getattr(m3, key)
        assert b == pytest.approx(a, rel=0.01, abs=1e-6), key
    assert m2.settle_5deg_s is not None and m3.settle_5deg_s is not None
    assert m3.settle_5deg_s == pytest.approx(m2.settle_5deg_s, rel=0.01, abs=CONTROL_PERIOD_S)


def damping_3d_start() -> FloatArray:
    """60 deg from hanging toward azimuth 45 deg (North-West), the load moving sideways
    (across that plane) at 1 m/s: an elliptical, not planar, swing."""
    q = cable_from_swing(math.radians(60.0), math.radians(45.0))
    across = np.array([-math.sin(math.radians(45.0)), math.cos(math.radians(45.0)), 0.0])
    return state3(q=q, qdot_1_s=across * (1.0 / default_params().physics.cable_length_m))


@pytest.mark.parametrize("name", ["nmpc3d", "mpc3d"])
def test_damping_3d_swing_is_damped(name: str, params: Params) -> None:
    f = fly3d(
        controller3d(name, params), params, damping_3d_start(), Reference3d.hover_at(params),
        15.0,
    )  # fmt: skip
    swing = swing_deg(f)
    settle = settle_time_s(f.t_s, swing, 0.0, 5.0)
    print(
        f"\n{name} damping_3d: swing under 5 deg for good after {settle} s; "
        f"failures {f.failures}; solve median {1e3 * np.median(f.solve_time_s):.2f} ms, "
        f"p99 {1e3 * np.percentile(f.solve_time_s, 99):.2f} ms"
    )
    if name == "nmpc3d":
        assert f.failures == 0
        assert settle is not None  # damped under 5 deg within the flight, and stays so
    assert np.max(np.abs(f.x[-1, :3])) < 1.0  # back near the held position


def lemniscate(
    half_width_m: float, period_s: float
) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
    """Gerono's lemniscate x = a sin(w t), y = (a / 2) sin(2 w t), at constant height."""
    w = 2.0 * math.pi / period_s

    def trajectory(t: FloatArray) -> tuple[FloatArray, FloatArray]:
        p = np.column_stack(
            [half_width_m * np.sin(w * t), 0.5 * half_width_m * np.sin(2 * w * t), 0 * t]
        )
        v = np.column_stack(
            [half_width_m * w * np.cos(w * t), half_width_m * w * np.cos(2 * w * t), 0 * t]
        )
        return p, v

    return trajectory


@pytest.mark.parametrize("name", ["nmpc3d", "mpc3d"])
def test_lemniscate_is_tracked(name: str, params: Params) -> None:
    period_s = 15.0
    ref = Reference3d(lemniscate(3.0, period_s), hover_input3(params.physics))
    f = fly3d(controller3d(name, params), params, state3(), ref, 2 * period_s)
    second = f.t_s >= period_s - 1e-9
    e_xy = np.linalg.norm(f.x[second, :2] - f.ref[second, :2], axis=1)
    rms_xy = float(np.sqrt(np.mean(e_xy**2)))
    max_swing = float(np.max(swing_deg(f)[second]))
    print(
        f"\n{name} lemniscate, second period: rms_xy {rms_xy:.3f} m, max swing {max_swing:.2f} deg"
    )
    assert f.failures == 0 or name == "mpc3d"
    # tracked, not chased: the error stays a small part of the 3 m half-width
    assert rms_xy < 0.3


@pytest.mark.parametrize("solver", ["riccati_ip", "fatrop"])
def test_nmpc3d_cost_equals_ipopts(solver: str, params: Params) -> None:
    """Cold solves of the same problems by each compiled solver and IPOPT: equal optimal costs
    within the solvers' tolerance (relative 1e-4: both stop at 1e-6 or tighter in the scaled
    KKT residual, the cost is flat at the optimum)."""
    fat = controller3d("nmpc3d", params, solver=solver)
    ipo = controller3d("nmpc3d", params, solver="ipopt", compiled=False)
    lem = Reference3d(lemniscate(3.0, 15.0), hover_input3(params.physics))
    problems = [
        (0.0, exact_to_angles(damping_3d_start()), Reference3d.hover_at(params)),
        (0.0, np.zeros(NP3), Reference3d.hover_at(params, p_m=(2.0, -2.0, 0.5))),
        (3.0, np.zeros(NP3), lem),
    ]
    for t, x, ref in problems:
        fat.reset(), ipo.reset()
        a, b = fat.step(t, x, ref), ipo.step(t, x, ref)
        assert a.diagnostics.status is SolveStatus.OK and b.diagnostics.status is SolveStatus.OK
        print(f"\ncost {solver} {a.diagnostics.cost:.8g} ipopt {b.diagnostics.cost:.8g}")
        assert a.diagnostics.cost == pytest.approx(b.diagnostics.cost, rel=1e-4)


# --- a known disturbance: offset-free control --------------------------------------------------
def wind_from_north_east(force_n: float) -> FloatArray:
    """A steady force on the vehicle blowing from the North-East (toward South-West: -x, +y in
    the NWU model frame), as D3."""
    return np.array([-force_n, force_n, 0.0, 0.0, 0.0, 0.0]) / math.sqrt(2.0)


def predicted_offset_m(c: Controller3d, params: Params, d: FloatArray) -> FloatArray:
    """The steady position error that the controller, NOT told of the force d (on the
    vehicle), predicts: the hover position e at which its command (the load hanging, the
    attitude already at the command) is the input that holds still against d. Newton on e
    with a finite-difference Jacobian; each command is a converged solve of the OCP, so the
    fixed point is the closed loop's to the solver's tolerance."""
    u_hold = compensating_input3(hover_input3(params.physics), d)
    ref = Reference3d.hover_at(params)

    def command(e: FloatArray) -> FloatArray:
        c.reset()
        x = np.concatenate([e, np.zeros(7)])
        u = c.step(0.0, x, ref, attitude=(u_hold[0], u_hold[1])).command.as_array()
        return u

    e = np.zeros(3)
    for _ in range(3):
        r = command(e) - u_hold
        jac = np.column_stack(
            [(command(e + 1e-3 * np.eye(3)[j]) - u_hold - r) / 1e-3 for j in range(3)]
        )
        e = e - np.linalg.solve(jac, r)
    return e


@pytest.mark.parametrize("name", ["nmpc3d", "mpc3d", "lqr3d"])
def test_a_known_steady_force_leaves_no_offset(name: str, params: Params) -> None:
    """3.5 N from the North-East on the vehicle, 25 s: told the true force, the controller
    holds the position (<= 0.02 m, the issue's figure for the offset-free NMPC); not told, it
    settles where it predicts it would (`predicted_offset_m`, the model's figure: within 5 %
    plus 5 mm of residual swing and transient)."""
    d = wind_from_north_east(3.5)
    c = controller3d(name, params)
    ref = Reference3d.hover_at(params)
    told = fly3d(c, params, state3(), ref, 25.0, plant_d=d, told_d=d)
    c.reset()
    blind = fly3d(c, params, state3(), ref, 25.0, plant_d=d)
    last = told.t_s >= 23.0 - 1e-9
    offset_told = np.linalg.norm(told.x[last, :3], axis=1).max()
    offset_blind = blind.x[last, :3].mean(axis=0)
    predicted = predicted_offset_m(c, params, d)
    print(
        f"\n{name}, 3.5 N from the North-East: told, offset {offset_told:.4f} m; not told, "
        f"{np.round(offset_blind, 4)} m (predicted {np.round(predicted, 4)} m)"
    )
    assert told.failures == 0 and blind.failures == 0
    assert offset_told <= 0.02
    # blown downwind (toward South-West), by what the model predicts
    downwind = d[:2] / np.linalg.norm(d[:2])
    assert float(offset_blind[:2] @ downwind) > 0.01
    np.testing.assert_allclose(
        offset_blind, predicted, rtol=0.05, atol=0.005 + 0.05 * np.linalg.norm(predicted)
    )


@pytest.mark.parametrize("name", ["nmpc3d", "mpc3d", "lqr3d"])
def test_a_known_force_on_vehicle_and_load_leaves_no_offset(name: str, params: Params) -> None:
    """Wind from the North-East on both bodies (2.5 N on the vehicle, 1 N on the load), told:
    the vehicle holds its position (<= 0.02 m) with the load hanging deflected for good."""
    d = np.concatenate([wind_from_north_east(2.5)[:3], wind_from_north_east(1.0)[:3]])
    f = fly3d(controller3d(name, params), params, state3(), Reference3d.hover_at(params), 25.0,
              plant_d=d, told_d=d)  # fmt: skip
    last = f.t_s >= 23.0 - 1e-9
    offset = float(np.linalg.norm(f.x[last, :3], axis=1).max())
    print(f"\n{name}, force on vehicle and load, told: offset {offset:.2e} m")
    assert f.failures == 0 and offset <= 0.02
    # the load at rest where its force puts it (the cable along F_L - m g e_z)
    g = params.physics.gravity_m_s2
    hanging = math.degrees(math.atan2(1.0, params.physics.load_mass_kg * g))
    assert swing_deg(f)[-1] == pytest.approx(hanging, abs=0.2)


def test_no_disturbance_and_zeros_give_the_same_command(params: Params) -> None:
    """disturbance=None, zeros, and a malformed vector (wrong size, NaN: treated as none) give
    the same command: the default leaves results unchanged."""
    c = controller3d("nmpc3d", params)
    x = exact_to_angles(damping_3d_start())
    ref = Reference3d.hover_at(params, p_m=(0.5, -0.5, 0.2))
    outs = []
    for d in (None, np.zeros(6), np.zeros(3), np.full(6, math.nan)):
        c.reset()
        outs.append(c.step(0.0, x, ref, disturbance=d).command.as_array())
    for u in outs[1:]:
        np.testing.assert_array_equal(u, outs[0])


def test_a_load_force_tilts_the_swing_reference(params: Params) -> None:
    """A steady force on the load, known: the controller holds the vehicle over the reference
    with the load hanging where that force puts it (the OCP's swing reference), the input
    balancing the total force."""
    d = np.array([0.0, 0.0, 0.0, 1.5, -1.0, 0.0])
    c = controller3d("nmpc3d", params)
    phis = hanging_angles3(d[3:], params.physics)
    x = np.concatenate([np.zeros(6), phis, np.zeros(2)])
    u_hold = compensating_input3(hover_input3(params.physics), d)
    attitude = (float(u_hold[0]), float(u_hold[1]))  # the attitude loop already there
    out = c.step(0.0, x, Reference3d.hover_at(params), attitude=attitude, disturbance=d)
    # at rest at the reference under the known force, the plan is to stay: the input that holds
    # still (to the solver's tolerance, scaled by the thrust)
    np.testing.assert_allclose(
        out.command.as_array(), u_hold, atol=1e-4 * params.physics.hover_thrust_n
    )


# The first state the 3-D estimator gave on damping_3d (a large oblique swing, phi_x 53 deg,
# phi_y -36 deg, heading frame, the reference at its start): cold, fatrop's first Newton
# step went into the swing angles' singularity (|phi_y| = 90 deg) and its restoration phase
# never returned. The |phi_y| bound on the planned nodes keeps the iterates off it.
OBLIQUE_SWING_START = np.array(
    [0, 0, 0, -0.021968020126223564, -0.016327768564224243, -0.009489004500210285,
     0.9170355799272826, -0.6263533929104347, 0, 0]
)  # fmt: skip


@pytest.mark.timeout(120, method="thread")  # without the bound: a C call that never returns
@pytest.mark.parametrize("solver", ["riccati_ip", "fatrop"])
def test_a_cold_solve_from_a_large_oblique_swing_returns_converged(
    solver: str, params: Params
) -> None:
    fat = controller3d("nmpc3d", params, solver=solver)
    ipo = controller3d("nmpc3d", params, solver="ipopt", compiled=False)
    att = (-0.0015502552190828944, -0.0017795185166529469)
    ref = Reference3d.hover_at(params)
    a = fat.step(0.0, OBLIQUE_SWING_START, ref, attitude=att)
    b = ipo.step(0.0, OBLIQUE_SWING_START, ref, attitude=att)
    assert a.diagnostics.status is SolveStatus.OK and b.diagnostics.status is SolveStatus.OK
    assert a.diagnostics.cost == pytest.approx(b.diagnostics.cost, rel=1e-4)

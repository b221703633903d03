"""NMPC / MPC / LQR behaviour: optimality against IPOPT, bounds, warm start, failure policy,
LQR gains against the Riccati equation, options, the compiled-code cache."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from controller_support import (
    SUPPORT_ENV,
    compiled_controller,
    uncompiled_controller,
)
from controller_support import tiny_sources as _tiny_sources

from offboard.controller_api import FallbackKind, Reference, SolveStatus
from offboard.controllers import (
    CACHE_ENV_VAR,
    DEFAULT_SOLVER,
    ControllerOptionError,
    LqrController,
    hover_lqr_gain,
    input_bounds,
    make_controller,
    solvers,
)
from offboard.controllers.compile_cache import cached_library, find_c_compiler
from offboard.controllers.solvers import BuiltSolver
from slung_load_model import (
    ModelKind,
    Params,
    build_model,
    hover_input,
    linearise,
    state,
)

SWING_75 = state(phi_rad=math.radians(75.0))


def with_r(params: Params, r_diag: tuple[float, float]) -> Params:
    m = params.mpc
    return params.replace(
        mpc={"r_diag": list(r_diag), "q_diag": list(m.q_diag), "p_diag": list(m.p_diag)}
    )


# --- LQR --------------------------------------------------------------------------------
def _hover_linearisation(params: Params) -> tuple[np.ndarray, np.ndarray]:
    lin = linearise(
        build_model(ModelKind.SIMPLIFIED, params.physics), state(), hover_input(params.physics)
    )
    return lin.a, lin.b


def test_lqr_gain_solves_the_continuous_riccati_equation(params: Params) -> None:
    a, b = _hover_linearisation(params)
    q, r = np.diag(params.mpc.q_diag), np.diag(params.mpc.r_diag)
    p = scipy.linalg.solve_continuous_are(a, b, q, r)
    expected = np.linalg.solve(r, b.T @ p)
    # Two backward-stable Schur solvers of the same well-conditioned ARE.
    np.testing.assert_allclose(
        hover_lqr_gain(params), expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max()
    )


def test_discrete_lqr_gain_solves_the_discrete_riccati_equation(params: Params) -> None:
    a, b = _hover_linearisation(params)
    ad_bd = scipy.linalg.expm(np.block([[a, b], [np.zeros((2, 8))]]) * params.mpc.step_s)
    ad, bd = ad_bd[:6, :6], ad_bd[:6, 6:]
    q, r = np.diag(params.mpc.q_diag), np.diag(params.mpc.r_diag)
    p = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    expected = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    np.testing.assert_allclose(
        hover_lqr_gain(params, discrete=True),
        expected,
        rtol=1e-7,
        atol=1e-9 * np.abs(expected).max(),
    )


def test_paper_gain_row_two_needs_a_tiny_thrust_weight(params: Params) -> None:
    """Table I's K row 2 (3.2e6 on z, 5000 on v_z) is the continuous LQR with R_T = 1e-12:
    z gain = sqrt(Q_z / R_T) exactly; v_z gain = sqrt(2 M sqrt(Q_z / R_T) + Q_vz / R_T) ~ 5030."""
    k = hover_lqr_gain(with_r(params, (1.0, 1e-12)))
    np.testing.assert_allclose(k[1, 1], math.sqrt(10.0 / 1e-12), rtol=1e-6)
    m = params.physics.vehicle_mass_kg
    np.testing.assert_allclose(
        k[1, 3], math.sqrt(2 * m * math.sqrt(1e13) + 1e-9 / 1e-12), rtol=1e-6
    )
    assert abs(k[0, 0] - math.sqrt(10.0)) < 1e-6  # row 1, x: sqrt(Q_x / R_theta)


def test_lqr_is_a_saturated_linear_law(params: Params) -> None:
    ctrl = LqrController(params)
    ref = Reference.hover_at(params)
    dx = state(x_m=0.01, phi_rad=0.01)
    np.testing.assert_allclose(
        ctrl.step(0.0, dx, ref).command.as_array(), ref.input - ctrl.gain @ dx, rtol=1e-12
    )
    u_max = input_bounds(params)[1]
    far = ctrl.step(0.0, state(x_m=-100.0, z_m=-100.0), ref).command.as_array()
    np.testing.assert_array_equal(far, u_max)


# --- NMPC optimality and constraints ------------------------------------------------------
@pytest.mark.slow
def test_nmpc_first_input_matches_ipopt(params: Params) -> None:
    nmpc = compiled_controller("nmpc")  # the default solver
    tol_ref = 1e-10
    ipopt = uncompiled_controller("nmpc", solver="ipopt", tol=tol_ref)
    ref = Reference.hover_at(params)
    # Fatrop's KKT tolerance is 1e-6 by default; the solution error is at most the KKT residual
    # over the smallest curvature of the reduced problem, which is at least R_min = 0.1 in u.
    tol = 1e-6
    atol = 100 * tol / min(params.mpc.r_diag)
    for x in (
        SWING_75,
        state(x_m=1.0, z_m=-0.5, phi_rad=math.radians(45.0)),
        state(phi_rad=math.radians(-60.0)),
    ):
        nmpc.reset()
        ipopt.reset()
        a, b = nmpc.step(0.0, x, ref), ipopt.step(0.0, x, ref)
        assert a.diagnostics.status is SolveStatus.OK and b.diagnostics.status is SolveStatus.OK
        np.testing.assert_allclose(a.command.as_array(), b.command.as_array(), atol=atol)
        assert a.diagnostics.cost == pytest.approx(b.diagnostics.cost, rel=atol)


@pytest.mark.slow
def test_predicted_inputs_within_bounds_and_states_follow_the_model(params: Params) -> None:
    nmpc = compiled_controller("nmpc")
    u_min, u_max = input_bounds(params)
    ref = Reference.hover_at(params)
    saw_active_bound = False
    rk4_tolerance = _rk4_tolerance(params)
    for x in (SWING_75, state(phi_rad=math.radians(-60.0)), state(x_m=-10.0)):
        nmpc.reset()
        d = nmpc.step(0.0, x, ref).diagnostics
        assert d.predicted_states is not None and d.predicted_inputs is not None
        slack = 1e-6 * np.maximum(1.0, np.abs(u_max))  # the solver's tolerance, scaled
        assert np.all(d.predicted_inputs >= u_min - slack)
        assert np.all(d.predicted_inputs <= u_max + slack)
        saw_active_bound |= bool(np.any(np.isclose(d.predicted_inputs, u_max, atol=1e-4)))
        np.testing.assert_allclose(d.predicted_states[0], x, atol=1e-6)
        assert nmpc._plan is not None
        states, inputs = nmpc.ocp.unpack(nmpc._plan.w)  # full OCP state (with the pitch lag)
        np.testing.assert_allclose(states[:, :6], d.predicted_states)
        for k in range(params.mpc.horizon_steps):
            # The solver satisfied its own constraints (the shooting step it was given) ...
            nxt = np.asarray(nmpc.ocp.step(states[k], inputs[k], np.zeros(3)))
            np.testing.assert_allclose(states[k + 1], nxt.ravel(), atol=1e-5)
            # ... and that step is the model: an independent integration of the same inputs.
            error = np.abs(states[k + 1] - _integrate_planned_step(params, states[k], inputs[k]))
            assert np.all(error <= rk4_tolerance), (k, error, rk4_tolerance)
    assert saw_active_bound, "test states should drive an input onto its bound"


def _integrate_planned_step(params: Params, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One OCP step of [x, theta] by scipy (DOP853, tolerances near round-off), not by the
    OCP's own RK4: the simplified model's f driven by the actual pitch, which relaxes toward
    the held command with the lag tau (theta_dot = (cmd - theta) / tau, solved exactly)."""
    f = build_model(ModelKind.SIMPLIFIED, params.physics).f
    tau, dt = params.mpc.attitude_lag_s, params.mpc.step_s
    cmd, thrust, theta0 = float(u[0]), float(u[1]), float(x0[6])

    def theta(t: float) -> float:
        return cmd + (theta0 - cmd) * math.exp(-t / tau)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return np.asarray(f(x, [theta(t), thrust], np.zeros(3)), dtype=float).ravel()

    sol = scipy.integrate.solve_ivp(rhs, (0.0, dt), x0[:6], method="DOP853", rtol=1e-12,
                                    atol=1e-12)  # fmt: skip
    assert sol.success, sol.message
    return np.append(sol.y[:, -1], theta(dt))


def _rk4_tolerance(params: Params) -> np.ndarray:
    """How far RK4 with the OCP's sub-step h may be from the exact step, per state.

    The error is dominated by the pitch lag's forcing, theta(t) - cmd ~ e^(-t/tau) with
    tau (0.1 s) shorter than h (1/6 s): for a term depending on t alone RK4 is Simpson's rule,
    whose error over one sub-step is h^5 / 2880 * max|d^4/dt^4| = h^5 / (2880 tau^4) times the
    forcing's amplitude. That amplitude in the accelerations is at most (T_max / M) * the
    largest pitch change (2 * pitch limit); the second sub-step adds e^(-h / tau) of the first.
    Positions integrate the velocity error over (tau + h); the swing divides by the cable
    length. A factor 3 covers the higher-order terms and the pendulum's own (much smaller)
    (h omega)^5 / 120 error. The lag state itself is integrated exactly."""
    mpc, phys = params.mpc, params.physics
    h, tau = mpc.step_s / mpc.rk4_substeps, mpc.attitude_lag_s
    forcing = params.thrust_max_n / phys.vehicle_mass_kg * 2 * params.limits.pitch_limit_rad
    velocity = 3 * (1 + math.exp(-h / tau)) * h**5 / (2880 * tau**4) * forcing  # ~0.04 m/s
    position, length = velocity * (tau + h), phys.cable_length_m
    return np.array([position, position, velocity, velocity, position / length,
                     velocity / length, 1e-9])  # fmt: skip


def test_mpc_uses_the_load_blind_model(params: Params) -> None:
    mpc = uncompiled_controller("mpc")
    d = mpc.step(0.0, SWING_75, Reference.hover_at(params)).diagnostics
    assert d.predicted_states is not None
    # No swing coupling: the predicted swing decays only through the damping alpha.
    omega = d.predicted_states[:, 5]
    np.testing.assert_allclose(omega, 0.0, atol=1e-9)


# --- warm start and RTI -------------------------------------------------------------------
def test_warm_start_is_the_previous_plan_shifted(params: Params) -> None:
    ctrl = uncompiled_controller("nmpc", solver="sqp_qrqp")
    ref = Reference.hover_at(params)
    out = ctrl.step(0.0, SWING_75, ref)
    d = out.diagnostics
    assert d.predicted_states is not None and d.predicted_inputs is not None
    assert ctrl._plan is not None
    plan_states, plan_inputs = ctrl.ocp.unpack(ctrl._plan.w)
    w0, _, _ = ctrl._initial_guess(params.mpc.step_s, plan_states[1], ref.input)
    states, inputs = ctrl.ocp.unpack(w0)
    np.testing.assert_allclose(states[:-1], plan_states[1:], atol=1e-12)
    np.testing.assert_allclose(states[-1], plan_states[-1], atol=1e-12)
    np.testing.assert_allclose(inputs[:-1], plan_inputs[1:], atol=1e-12)
    # Re-solving at the same time and state starts at the optimum: no SQP iteration needed.
    again = ctrl.step(0.0, SWING_75, ref).diagnostics
    assert again.status is SolveStatus.OK and again.iterations == 0


def test_rti_takes_one_sqp_step_per_call(params: Params) -> None:
    ctrl = uncompiled_controller("nmpc", solver="sqp_qrqp", rti=True)
    ref = Reference.hover_at(params)
    for i in range(3):
        d = ctrl.step(0.02 * i, SWING_75, ref).diagnostics
        assert d.status is SolveStatus.OK and d.iterations <= 1


@pytest.mark.parametrize("solver", ["sqp_qpoases", "ipopt", "fatrop", "sqp_qrqp"])
def test_every_solver_solves_uncompiled(solver: str, params: Params) -> None:
    ctrl = uncompiled_controller("nmpc", solver=solver)
    d = ctrl.step(0.0, state(phi_rad=0.3), Reference.hover_at(params)).diagnostics
    assert d.status is SolveStatus.OK, d.message
    assert d.solve_time_s > 0.0 and d.iterations > 0


# --- failure policy -----------------------------------------------------------------------
class _Raising:
    def __call__(self, **_: Any) -> dict[str, Any]:
        raise RuntimeError("injected solver failure")

    def stats(self) -> dict[str, Any]:
        return {}


class _NanSolution:
    def __init__(self, n_w: int, n_g: int) -> None:
        self.n_w, self.n_g = n_w, n_g

    def __call__(self, **_: Any) -> dict[str, Any]:
        return {
            "x": np.full(self.n_w, np.nan),
            "lam_x": np.zeros(self.n_w),
            "lam_g": np.zeros(self.n_g),
            "f": np.nan,
        }

    def stats(self) -> dict[str, Any]:
        return {"success": True, "iter_count": 3, "t_wall_total": 1e-4}


def _bounded(params: Params, u: np.ndarray) -> bool:
    u_min, u_max = input_bounds(params)
    return bool(np.all(np.isfinite(u)) and np.all(u >= u_min) and np.all(u <= u_max))


def test_non_convergence_falls_back_to_lqr_without_a_plan(params: Params) -> None:
    ctrl = uncompiled_controller("nmpc", solver="sqp_qrqp", max_iter=0)
    ref = Reference.hover_at(params)
    out = ctrl.step(0.0, SWING_75, ref)
    assert out.diagnostics.status is SolveStatus.NOT_CONVERGED
    assert out.diagnostics.fallback is FallbackKind.LQR
    np.testing.assert_allclose(
        out.command.as_array(), LqrController(params).input_for(SWING_75, ref)
    )
    assert _bounded(params, out.command.as_array())
    assert ctrl.step(0.02, SWING_75, ref).diagnostics.failures_total == 2


def test_solver_exception_falls_back_to_the_shifted_plan(params: Params) -> None:
    ctrl = uncompiled_controller("nmpc", solver="sqp_qrqp")
    ref = Reference.hover_at(params)
    good = ctrl.step(0.0, SWING_75, ref).diagnostics
    assert good.predicted_inputs is not None
    ctrl._built = BuiltSolver(_Raising(), None, False)  # type: ignore[arg-type]
    dt = params.mpc.step_s
    out = ctrl.step(2.5 * dt, SWING_75, ref)
    assert out.diagnostics.status is SolveStatus.SOLVER_ERROR
    assert out.diagnostics.fallback is FallbackKind.SHIFTED_PLAN
    assert "injected" in out.diagnostics.message
    np.testing.assert_allclose(out.command.as_array(), good.predicted_inputs[2])
    # Past the plan's horizon only the LQR is left.
    late = ctrl.step(params.mpc.horizon_s + 0.1, SWING_75, ref)
    assert late.diagnostics.fallback is FallbackKind.LQR
    assert _bounded(params, late.command.as_array())
    assert late.diagnostics.failures_total == 2


def test_nan_solution_is_rejected(params: Params) -> None:
    ctrl = uncompiled_controller("nmpc", solver="sqp_qrqp")
    ctrl._built = BuiltSolver(_NanSolution(ctrl.ocp.n_w, ctrl.ocp.n_g), None, False)  # type: ignore[arg-type]
    out = ctrl.step(0.0, SWING_75, Reference.hover_at(params))
    assert out.diagnostics.status is SolveStatus.NAN
    assert _bounded(params, out.command.as_array())


# --- options ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "options", "match"),
    [
        ("nmpc", {"solvr": "ipopt"}, "unknown option"),
        ("nmpc", {"solver": "acados"}, "unknown solver"),
        ("nmpc", {"solver": "fatrop", "rti": True}, "rti=True needs an SQP solver"),
        ("nmpc", {"max_iter": True}, "must be int"),
        ("nmpc", {"rti": 1}, "must be bool"),
        ("lqr", {"solver": "ipopt"}, "unknown option"),
        ("pid", {}, "unknown controller"),
    ],
)
def test_bad_options_are_rejected(
    name: str, options: dict[str, Any], match: str, params: Params
) -> None:
    with pytest.raises(ControllerOptionError, match=match):
        make_controller(name, params, **options)


def test_default_options_select_the_default_solver(params: Params) -> None:
    assert compiled_controller("nmpc").spec.name == DEFAULT_SOLVER == "riccati_ip"
    # the default exists only compiled: uncompiled, fatrop solves the same OCP
    assert uncompiled_controller("nmpc").spec.name == "fatrop"


# --- compiled-code cache ------------------------------------------------------------------
needs_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")


@needs_cc
def test_cache_compiles_once_and_reuses(tmp_path: Path) -> None:
    cc = find_c_compiler()
    assert cc is not None
    lib, built = cached_library(b"tiny-v1", _tiny_sources, tmp_path, cc)
    assert built and lib.exists()
    again, built_again = cached_library(b"tiny-v1", _tiny_sources, tmp_path, cc)
    assert again == lib and not built_again
    other, _ = cached_library(b"tiny-v2", _tiny_sources, tmp_path, cc)
    assert other != lib
    assert float(ca.external("tiny", str(lib))(0.5)) == pytest.approx(2 * math.sin(0.5))
    assert not list(tmp_path.glob(".build-*"))


_BUILDER = """
from pathlib import Path
from controller_support import tiny_sources as _tiny_sources
from offboard.controllers.compile_cache import cached_library, find_c_compiler
lib, built = cached_library(b"race", _tiny_sources, Path({cache!r}), find_c_compiler())
print(lib, built)
"""


@pytest.mark.slow
@needs_cc
def test_two_processes_building_at_once_share_one_library(tmp_path: Path) -> None:
    code = _BUILDER.format(cache=str(tmp_path))
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=SUPPORT_ENV
        )
        for _ in range(2)
    ]
    outs = [p.communicate()[0].split() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs[0][0] == outs[1][0]
    assert sorted(o[1] for o in outs) == ["False", "True"]  # one built, one waited and reused
    assert len(list(tmp_path.glob("*.so"))) == 1
    assert not list(tmp_path.glob(".build-*"))


def test_no_compiler_warns_once_and_runs_uncompiled(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, params: Params
) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(solvers, "_uncompiled_warning_given", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = make_controller("mpc", params, cache_dir=str(tmp_path))
        second = make_controller("nmpc", params, solver="sqp_qrqp", cache_dir=str(tmp_path))
    relevant = [w for w in caught if "C compiler" in str(w.message)]
    assert len(relevant) == 1 and issubclass(relevant[0].category, RuntimeWarning)
    for ctrl in (first, second):
        assert getattr(ctrl, "compiled_library", "x") is None
        assert (
            ctrl.step(0.0, state(phi_rad=0.2), Reference.hover_at(params)).diagnostics.status
            is SolveStatus.OK
        )
    assert not list(tmp_path.iterdir())


def test_import_compiles_nothing_and_pulls_no_io_packages(tmp_path: Path) -> None:
    code = (
        "import sys; import offboard.controllers; "
        "bad = [m for m in ('plant_sim', 'mavlink_bridge') if m in sys.modules]; "
        "print(bad)"
    )
    env = {**os.environ, CACHE_ENV_VAR: str(tmp_path / "cache")}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]"
    assert not (tmp_path / "cache").exists()


# --- the attitude-lag prediction (beyond the paper) ---------------------------------------
def test_prediction_models_the_pitch_loop_as_a_first_order_lag(params: Params) -> None:
    tau = params.mpc.attitude_lag_s
    assert tau > 0
    ctrl = uncompiled_controller("nmpc", solver="sqp_qrqp")
    assert ctrl.ocp.nx == 7
    ctrl.step(0.0, SWING_75, Reference.hover_at(params), theta_rad=0.2)
    assert ctrl._plan is not None
    states, inputs = ctrl.ocp.unpack(ctrl._plan.w)
    assert states[0, 6] == pytest.approx(0.2, abs=1e-6)  # starts at the measured pitch
    # pitch relaxes toward the held command with time constant tau (RK4 tolerance)
    decay = math.exp(-params.mpc.step_s / tau)
    expected = inputs[0, 0] + (states[0, 6] - inputs[0, 0]) * decay
    assert states[1, 6] == pytest.approx(expected, abs=1e-3)


def test_without_a_measurement_the_pitch_is_estimated_from_the_commands(params: Params) -> None:
    ctrl = uncompiled_controller("nmpc", solver="sqp_qrqp")
    ref = Reference.hover_at(params)
    first = ctrl.step(0.0, SWING_75, ref).command
    ctrl.step(0.5, SWING_75, ref)
    assert ctrl._plan is not None
    theta0 = ctrl.ocp.unpack(ctrl._plan.w)[0][0, 6]
    tau = params.mpc.attitude_lag_s
    assert theta0 == pytest.approx(first.theta_rad * (1 - math.exp(-0.5 / tau)), abs=1e-9)


def test_paper_model_has_no_lag_state(params: Params) -> None:
    paper = params.replace(mpc={"attitude_lag_s": 0.0})
    assert uncompiled_controller("nmpc", paper, solver="sqp_qrqp").ocp.nx == 6

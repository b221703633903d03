"""The OCP's features beyond the paper: soft state bounds, the non-uniform grid, the presets.

Each feature is checked where it acts: a soft bound on a problem where it binds (the plan
without it goes past the bound), the grid's shooting steps against an independent
integration of the model, and the tuned configuration's optimum against IPOPT's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
from controller_support import compiled_controller, uncompiled_controller

from offboard.controller_api import Reference, SolveStatus
from offboard.controllers import PredictiveController
from offboard.controllers.ocp import interval_substeps
from slung_load_model import (
    ConfigError,
    ModelKind,
    Params,
    S,
    build_model,
    load_params,
    state,
)

SWING_75 = state(phi_rad=math.radians(75.0))
# Tolerances of the solves below: IPOPT at 1e-10 is the reference; the plan's constraints
# hold to the solver's own feasibility tolerance.
IPOPT_TOL = 1e-10
FEASIBILITY = 1e-6


def _solve(ctrl: PredictiveController, x: np.ndarray, ref: Reference) -> np.ndarray:
    ctrl.reset()
    out = ctrl.step(0.0, x, ref)
    assert out.diagnostics.status is SolveStatus.OK, out.diagnostics.message
    assert ctrl._plan is not None
    return ctrl._plan.w


# --- the Table I configuration is the paper's problem -----------------------------------------
def test_paper_configuration_has_a_uniform_grid_and_no_slacks(params: Params) -> None:
    ctrl = uncompiled_controller("nmpc", params, solver="ipopt")
    ocp = ctrl.ocp
    assert ocp.n_soft == 0 and ocp.n_path == 0
    np.testing.assert_allclose(ocp.steps_s, [1.0 / 3.0] * 15, rtol=1e-15)
    assert ocp.n_g == 16 * ocp.nx and all(ocp.equality)


def test_presets_load_and_differ(params: Params) -> None:
    assert load_params("paper") == params
    tuned = load_params("tuned")
    assert tuned != params
    # The tuned configuration keeps the paper's vehicle, load and input bounds.
    assert tuned.physics == params.physics
    assert tuned.limits.pitch_limit_rad == params.limits.pitch_limit_rad
    assert tuned.limits.thrust_margin_fraction == params.limits.thrust_margin_fraction


def test_fine_steps_beyond_the_horizon_are_a_config_error(params: Params) -> None:
    with pytest.raises(ConfigError, match="fine_steps"):
        params.replace(mpc={"fine_steps": 16})
    with pytest.raises(ConfigError, match="swing_soft_limit_rad"):
        params.replace(limits={"swing_soft_limit_rad": 2.0})


# --- soft bounds ------------------------------------------------------------------------------
def _x_bounded(params: Params, bound_m: float) -> Params:
    return params.replace(limits={"x_error_soft_limit_m": bound_m})


def test_soft_x_bound_holds_within_its_slack_where_it_binds(params: Params) -> None:
    bound = 0.3
    ref = Reference.hover_at(params)
    free = uncompiled_controller("nmpc", params, solver="ipopt", tol=IPOPT_TOL)
    free_states, _ = free.ocp.unpack(_solve(free, SWING_75, ref))
    assert np.max(np.abs(free_states[:, S.X])) > bound + 0.1  # without it, the plan goes past

    ctrl = uncompiled_controller("nmpc", _x_bounded(params, bound), solver="ipopt", tol=IPOPT_TOL)
    w = _solve(ctrl, SWING_75, ref)
    states, _ = ctrl.ocp.unpack(w)
    slacks = ctrl.ocp.unpack_slacks(w)
    assert slacks.shape == (15, 1) and np.all(slacks >= -FEASIBILITY)
    error = np.abs(states[:-1, S.X] - ref.state[S.X])
    assert np.all(error <= bound + slacks[:, 0] + FEASIBILITY)
    # The L1 price (1000 per m) is above the bound's multiplier: the bound is exact here.
    assert np.max(slacks) <= 1e-6
    assert np.max(error) == pytest.approx(bound, abs=1e-6)  # and it is active


def test_soft_x_bound_is_never_tighter_than_the_error_now(params: Params) -> None:
    """A step (an error beyond the bound at once) is not rushed by the bound: it holds at the
    current error, with no slack, and the plan never goes farther than that."""
    bound = 0.2
    ref = Reference.hover_at(params, x_m=1.0)
    ctrl = uncompiled_controller("nmpc", _x_bounded(params, bound), solver="ipopt", tol=IPOPT_TOL)
    w = _solve(ctrl, state(), ref)
    states, _ = ctrl.ocp.unpack(w)
    slacks = ctrl.ocp.unpack_slacks(w)
    assert np.max(slacks) <= 1e-6
    assert np.all(np.abs(states[:-1, S.X] - 1.0) <= 1.0 + FEASIBILITY)


def test_soft_bound_gives_way_when_it_cannot_hold(params: Params) -> None:
    """A state that starts outside its bound stays feasible: the slack takes the excess."""
    bound = math.radians(20.0)
    ref = Reference.hover_at(params)
    bounded = params.replace(limits={"swing_soft_limit_rad": bound})
    ctrl = uncompiled_controller("nmpc", bounded, solver="ipopt", tol=IPOPT_TOL)
    w = _solve(ctrl, SWING_75, ref)
    slacks = ctrl.ocp.unpack_slacks(w)
    assert slacks[0, 0] == pytest.approx(math.radians(75.0) - bound, abs=FEASIBILITY)


def test_soft_swing_bound_holds_within_its_slack_on_a_large_step(params: Params) -> None:
    bound = math.radians(20.0)
    far = Reference.hover_at(params, x_m=10.0)
    free = uncompiled_controller("nmpc", params, solver="ipopt", tol=IPOPT_TOL)
    free_states, _ = free.ocp.unpack(_solve(free, state(), far))
    free_swing = np.max(np.abs(free_states[:, S.PHI]))
    assert free_swing > bound + math.radians(30.0)  # without it, the plan swings to ~78 deg

    # At the default price (1000 per rad) a 10 m error's multipliers are larger than the
    # price: the bound bends (the slack takes part of the swing) but always holds within it.
    # Above the multipliers (1e4) the penalty is exact: no slack, the bound active.
    for price, exact in ((1000.0, False), (1e4, True)):
        bounded = params.replace(
            limits={"swing_soft_limit_rad": bound}, mpc={"swing_slack_l1_per_rad": price}
        )
        ctrl = uncompiled_controller("nmpc", bounded, solver="ipopt", tol=IPOPT_TOL)
        w = _solve(ctrl, state(), far)
        states, _ = ctrl.ocp.unpack(w)
        slacks = ctrl.ocp.unpack_slacks(w)
        swing = np.abs(states[:-1, S.PHI])
        assert np.all(slacks >= -FEASIBILITY)
        assert np.all(swing <= bound + slacks[:, 0] + FEASIBILITY)
        assert np.max(swing) < free_swing - math.radians(30.0)
        if exact:
            assert np.max(slacks) <= 1e-6
            assert np.max(swing) == pytest.approx(bound, abs=1e-6)
        else:
            assert np.max(slacks) > 1e-3


# --- the non-uniform grid ---------------------------------------------------------------------
def _fine_grid(params: Params) -> Params:
    return params.replace(mpc={"fine_steps": 6, "fine_step_s": 0.05})


def test_non_uniform_grid_layout(params: Params) -> None:
    fine = _fine_grid(params)
    ctrl = uncompiled_controller("nmpc", fine, solver="ipopt")
    ocp = ctrl.ocp
    np.testing.assert_allclose(ocp.steps_s[:6], 0.05)
    np.testing.assert_allclose(ocp.steps_s[6:], 1.0 / 3.0)
    assert ocp.horizon_s == pytest.approx(6 * 0.05 + 9 / 3.0)
    assert fine.mpc.horizon_s == pytest.approx(ocp.horizon_s)
    assert [interval_substeps(dt, 1 / 3, 2) for dt in (0.05, 1 / 3, 0.2)] == [1, 2, 2]


def test_non_uniform_grid_integrates_the_model_to_rk4_tolerance(params: Params) -> None:
    fine = _fine_grid(params)
    ctrl = uncompiled_controller("nmpc", fine, solver="ipopt", tol=IPOPT_TOL)
    ref = Reference.hover_at(params)
    for x in (SWING_75, state(x_m=1.0, z_m=-0.5, phi_rad=math.radians(45.0))):
        w = _solve(ctrl, x, ref)
        states, inputs = ctrl.ocp.unpack(w)
        tolerance = _rk4_tolerance(fine)
        for k, dt in enumerate(ctrl.ocp.steps_s):
            nxt = np.asarray(ctrl.ocp.step_functions[k](states[k], inputs[k], np.zeros(3)))
            np.testing.assert_allclose(states[k + 1], nxt.ravel(), atol=1e-7)  # its own step
            error = np.abs(states[k + 1] - _integrate(fine, states[k], inputs[k], dt))
            assert np.all(error <= tolerance), (k, dt, error, tolerance)


def test_warm_start_on_a_non_uniform_grid_samples_the_plan_at_the_new_nodes(
    params: Params,
) -> None:
    fine = _fine_grid(params)
    ctrl = uncompiled_controller("nmpc", fine, solver="ipopt", tol=IPOPT_TOL)
    ref = Reference.hover_at(params)
    w = _solve(ctrl, SWING_75, ref)
    old_states, old_inputs = ctrl.ocp.unpack(w)
    elapsed = 0.1  # two fine steps
    w0, _, _ = ctrl._initial_guess(elapsed, old_states[2], ref.input)
    states, inputs = ctrl.ocp.unpack(w0)
    times = ctrl.ocp.node_times_s
    for j in range(ctrl.ocp.nx):
        expected = np.interp(times + elapsed, times, old_states[:, j])
        np.testing.assert_allclose(states[1:, j], expected[1:], atol=1e-12)
    np.testing.assert_allclose(inputs[0], old_inputs[2], atol=1e-12)
    np.testing.assert_allclose(inputs[-1], old_inputs[-1], atol=1e-12)


def _integrate(params: Params, x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One interval of [x, theta] by scipy (DOP853, near round-off), not by the OCP's RK4."""
    f = build_model(ModelKind.SIMPLIFIED, params.physics).f
    tau = params.mpc.attitude_lag_s
    cmd, thrust, theta0 = float(u[0]), float(u[1]), float(x0[6])

    def theta(t: float) -> float:
        return cmd + (theta0 - cmd) * math.exp(-t / tau)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return np.asarray(f(x, [theta(t), thrust], np.zeros(3)), dtype=float).ravel()

    sol = scipy.integrate.solve_ivp(rhs, (0.0, dt), x0[:6], method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success, sol.message
    return np.append(sol.y[:, -1], theta(dt))


def _rk4_tolerance(params: Params) -> np.ndarray:
    """RK4's error bound per state for the longest sub-step of the grid (the regular step's:
    a short interval's sub-steps are never longer), as derived in test_controllers.py: the
    pitch lag's forcing e^(-t/tau) integrated by Simpson's rule, h^5 / (2880 tau^4) times its
    amplitude (T_max / M) * 2 * pitch limit, a factor 3 for higher-order terms."""
    mpc, phys = params.mpc, params.physics
    h = max(dt / interval_substeps(dt, mpc.step_s, mpc.rk4_substeps) for dt in mpc.steps_s)
    tau = mpc.attitude_lag_s
    forcing = params.thrust_max_n / phys.vehicle_mass_kg * 2 * params.limits.pitch_limit_rad
    velocity = 3 * (1 + math.exp(-h / tau)) * h**5 / (2880 * tau**4) * forcing
    position, length = velocity * (tau + h), phys.cable_length_m
    return np.array([position, position, velocity, velocity, position / length,
                     velocity / length, 1e-9])  # fmt: skip


# --- the time-weighted swing cost ----------------------------------------------------------------
def test_swing_weight_grows_along_the_horizon(params: Params) -> None:
    """The OCP's cost at its solution is the documented sum with phi and omega weights
    multiplied by 1 + c t_k (computed here by hand from the plan)."""
    growth = 3.0
    grown = params.replace(mpc={"swing_weight_growth_per_s": growth})
    ctrl = uncompiled_controller("nmpc", grown, solver="ipopt", tol=IPOPT_TOL)
    ref = Reference.hover_at(params)
    out = ctrl.step(0.0, SWING_75, ref)
    assert out.diagnostics.status is SolveStatus.OK
    assert ctrl._plan is not None
    states, inputs = ctrl.ocp.unpack(ctrl._plan.w)
    times = ctrl.ocp.node_times_s
    cost = 0.0
    for k in range(ctrl.ocp.horizon_steps + 1):
        diag = np.array(grown.mpc.q_diag if k < ctrl.ocp.horizon_steps else grown.mpc.p_diag)
        diag[[S.PHI, S.OMEGA]] *= 1.0 + growth * times[k]
        ex = states[k, :6] - ref.state
        cost += 0.5 * float(ex @ (diag * ex))
        if k < ctrl.ocp.horizon_steps:
            eu = inputs[k] - ref.input
            cost += 0.5 * float(eu @ (np.array(grown.mpc.r_diag) * eu))
    assert out.diagnostics.cost == pytest.approx(cost, rel=1e-12)
    # ... and it changes the plan: the swing is damped sooner than without the growth.
    flat = uncompiled_controller("nmpc", params, solver="ipopt", tol=IPOPT_TOL)
    flat_states, _ = flat.ocp.unpack(_solve(flat, SWING_75, ref))
    late = times >= 2.0
    assert np.max(np.abs(states[late, S.PHI])) < np.max(np.abs(flat_states[late, S.PHI]))


# --- the tuned configuration against IPOPT ------------------------------------------------------
@pytest.mark.slow
def test_tuned_configuration_cost_equals_ipopts() -> None:
    tuned = load_params("tuned")
    fast = compiled_controller("nmpc", "tuned")  # the default solver, compiled
    ipopt = uncompiled_controller("nmpc", tuned, solver="ipopt", tol=IPOPT_TOL)
    ref = Reference.hover_at(tuned)
    # fatrop's KKT tolerance 1e-6; the solution error is at most the residual over the
    # smallest curvature of the reduced problem, R_min in u (as in test_controllers.py).
    atol = 100 * 1e-6 / min(tuned.mpc.r_diag)
    for x in (SWING_75, state(x_m=1.0, z_m=-0.5, phi_rad=math.radians(45.0)), state(x_m=-3.0)):
        fast.reset()
        ipopt.reset()
        a, b = fast.step(0.0, x, ref), ipopt.step(0.0, x, ref)
        assert a.diagnostics.status is SolveStatus.OK and b.diagnostics.status is SolveStatus.OK
        np.testing.assert_allclose(a.command.as_array(), b.command.as_array(), atol=atol)
        assert a.diagnostics.cost == pytest.approx(b.diagnostics.cost, rel=atol)

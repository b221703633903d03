"""The NMPC / MPC failure policy of docs/controllers.md ("Failure policy"), one rule per test.

`step()` never raises. A non-finite time, state or reference (NAN), an exception (SOLVER_ERROR),
non-convergence (NOT_CONVERGED) or a non-finite solution (NAN) each return a finite command
within the input bounds and count the failure. The command is, in this order:
1. the last good plan's input for the current time while the plan covers it (SHIFTED_PLAN);
2. else the saturated hover LQR if state and reference are finite (LQR);
3. else level hover thrust (HOVER).
A failed solve never replaces the plan; `reset()` forgets the plan, the counter and the pitch
estimate. Controllers read no clock: solve time is the solver's own statistic.

The controllers run uncompiled (CasADi's SX virtual machine, ~10 ms a solve), so these tests
are fast and never touch the compiled-code cache. Faults are injected by replacing the solver
with a stand-in that raises or returns a given solution.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np
import pytest
from controller_support import uncompiled_controller

from offboard.controller_api import ControlOutput, FallbackKind, Reference, SolveStatus
from offboard.controllers import LqrController, PredictiveController, input_bounds
from offboard.controllers.ocp import Ocp
from offboard.controllers.predictive import _Plan
from offboard.controllers.solvers import BuiltSolver
from slung_load_model import FloatArray, Params, hover_input, state

SWING_75 = state(phi_rad=math.radians(75.0))
# The convergence tolerance of sqp_qrqp (tol_pr, tol_du) and fatrop (solvers.py): a converged
# plan satisfies its constraints, the input bounds among them, to within this (scaled by the
# size of the bound).
SOLVER_TOL = 1e-6


def nmpc(params: Params | None = None, **options: object) -> PredictiveController:
    return uncompiled_controller("nmpc", params, solver="sqp_qrqp", **options)


def bound_slack(params: Params) -> FloatArray:
    return SOLVER_TOL * np.maximum(1.0, np.abs(input_bounds(params)[1]))


def lqr_input(params: Params, x: FloatArray, ref: Reference) -> FloatArray:
    return LqrController(params).input_for(x, ref)


def assert_exactly_within_bounds(params: Params, out: ControlOutput) -> None:
    u_min, u_max = input_bounds(params)
    u = out.command.as_array()
    assert np.all(np.isfinite(u)), u
    assert np.all(u >= u_min) and np.all(u <= u_max), (u, u_min, u_max)


# --- solver stand-ins -------------------------------------------------------------------
class Raising:
    """A solver that raises on every call."""

    def __init__(self, message: str = "injected solver failure") -> None:
        self.message = message
        self.calls = 0

    def __call__(self, **_: Any) -> dict[str, Any]:
        self.calls += 1
        raise RuntimeError(self.message)

    def stats(self) -> dict[str, Any]:
        return {}


class Replay:
    """A solver that returns `solution` and reports `stats`, whatever it is asked."""

    def __init__(self, solution: dict[str, Any], stats: dict[str, Any]) -> None:
        self.solution, self._stats = solution, stats

    def __call__(self, **_: Any) -> dict[str, Any]:
        return self.solution

    def stats(self) -> dict[str, Any]:
        return dict(self._stats)


def install(ctrl: PredictiveController, solver: object) -> None:
    ctrl._built = BuiltSolver(solver, None, False)  # type: ignore[arg-type]


def solved_plan(ctrl: PredictiveController, t_s: float, x: FloatArray, ref: Reference) -> _Plan:
    out = ctrl.step(t_s, x, ref)
    assert out.diagnostics.status is SolveStatus.OK, out.diagnostics.message
    assert ctrl._plan is not None
    return ctrl._plan


def solution_of(plan: _Plan, w: FloatArray | None = None, cost: float = 1.0) -> dict[str, Any]:
    return {
        "x": plan.w if w is None else w,
        "lam_x": plan.lam_w,
        "lam_g": plan.lam_g,
        "f": cost,
    }


def planned_pitch_at_start(ctrl: PredictiveController) -> float:
    """The OCP's initial actual pitch (the lag state) of the current plan."""
    assert ctrl._plan is not None
    return float(ctrl.ocp.unpack(ctrl._plan.w)[0][0, -1])


# --- rule: non-finite inputs are failures and never reach the solver ----------------------
@pytest.mark.parametrize("where", ["time", "state", "reference_state", "reference_input"])
def test_non_finite_inputs_are_failures_that_never_reach_the_solver(
    where: str, params: Params
) -> None:
    """Non-finite time/state/reference: NAN, counted, nothing solved (no solve time, no
    iterations). With only the time non-finite, state and reference are finite: the LQR
    (rule 2); with a non-finite state or reference only hover is left (rule 3)."""
    ctrl = nmpc()
    probe = Raising()
    install(ctrl, probe)
    t, x, ref = 0.0, SWING_75, Reference.hover_at(params)
    if where == "time":
        t = math.nan
    elif where == "state":
        x = state(phi_rad=math.nan)
    elif where == "reference_state":
        ref = Reference(state=state(x_m=math.nan), input=ref.input)
    else:
        ref = Reference(state=ref.state, input=np.array([0.0, math.nan]))
    out = ctrl.step(t, x, ref)
    d = out.diagnostics
    assert probe.calls == 0
    assert d.status is SolveStatus.NAN
    assert d.message == "non-finite time, state or reference"  # the cause, in the flight log
    assert d.solve_time_s == 0.0 and d.iterations == 0
    assert d.failures_total == 1
    assert_exactly_within_bounds(params, out)
    if where == "time":
        assert d.fallback is FallbackKind.LQR
        np.testing.assert_array_equal(out.command.as_array(), lqr_input(params, x, ref))
    else:
        assert d.fallback is FallbackKind.HOVER
        np.testing.assert_array_equal(out.command.as_array(), hover_input(params.physics))


def test_a_time_that_is_not_a_number_is_a_failure_not_an_exception(params: Params) -> None:
    """step() never raises, even for a time that is no number at all (None, a string): a
    counted failure; the time is unusable like a non-finite one, so with a finite state and
    reference the LQR (rule 2)."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    for i, (t, exception) in enumerate([(None, "TypeError: "), ("soon", "ValueError: ")], 1):
        out = ctrl.step(t, SWING_75, ref)  # type: ignore[arg-type]
        d = out.diagnostics
        assert d.status is SolveStatus.SOLVER_ERROR and d.message.startswith(exception)
        assert d.fallback is FallbackKind.LQR
        assert d.failures_total == i
        np.testing.assert_array_equal(out.command.as_array(), lqr_input(params, SWING_75, ref))
    assert ctrl.step(0.0, SWING_75, ref).diagnostics.status is SolveStatus.OK


# --- rule 1: the shifted plan, for as long as it covers the time -------------------------
def test_solver_exception_uses_the_plan_input_for_the_time_elapsed(params: Params) -> None:
    """A solver exception (SOLVER_ERROR, message naming the exception) uses the input the last
    good plan has for the time elapsed since it was computed, from any start time, while the
    plan covers it: [t_plan, t_plan + horizon). No solve, so no solve time or iterations; the
    failed solves leave the plan as it was. Outside the plan, the LQR; and the solver, working
    again, starts afresh instead of from the expired plan."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    t0, dt, n = 100.0, params.mpc.step_s, params.mpc.horizon_steps
    plan = solved_plan(ctrl, t0, SWING_75, ref)
    _, planned = ctrl.ocp.unpack(plan.w)
    u_min, u_max = input_bounds(params)
    working = ctrl._built
    install(ctrl, Raising())
    for i, elapsed in enumerate((0.0, 2.5 * dt, (n - 0.5) * dt), start=1):
        out = ctrl.step(t0 + elapsed, SWING_75, ref)
        d = out.diagnostics
        assert d.status is SolveStatus.SOLVER_ERROR
        assert d.message == "RuntimeError: injected solver failure"
        assert d.solve_time_s == 0.0 and d.iterations == 0
        assert d.fallback is FallbackKind.SHIFTED_PLAN and d.failures_total == i
        expected = np.clip(planned[int(elapsed / dt)], u_min, u_max)
        np.testing.assert_array_equal(out.command.as_array(), expected)
        assert ctrl._plan is plan
    # At exactly the horizon the plan has no input left; before it was computed none yet.
    for i, t in enumerate((t0 + params.mpc.horizon_s, t0 - 0.5 * dt), start=4):
        out = ctrl.step(t, SWING_75, ref)
        assert out.diagnostics.fallback is FallbackKind.LQR and out.diagnostics.failures_total == i
        np.testing.assert_array_equal(out.command.as_array(), lqr_input(params, SWING_75, ref))
    ctrl._built = working
    again = ctrl.step(t0 + params.mpc.horizon_s, SWING_75, ref, theta_rad=0.0).diagnostics
    assert again.status is SolveStatus.OK, again.message


def test_an_exception_outside_the_solver_follows_the_same_policy(
    monkeypatch: pytest.MonkeyPatch, params: Params
) -> None:
    """An exception anywhere in the step (here: building the warm start) is a SOLVER_ERROR
    naming it, with nothing solved; without a plan, state and reference are finite: the LQR."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)

    def broken(*_: object) -> None:
        raise RuntimeError("injected warm-start failure")

    monkeypatch.setattr(ctrl, "_initial_guess", broken)
    out = ctrl.step(0.0, SWING_75, ref)
    d = out.diagnostics
    assert d.status is SolveStatus.SOLVER_ERROR
    assert d.message == "RuntimeError: injected warm-start failure"
    assert d.solve_time_s == 0.0 and d.iterations == 0 and d.failures_total == 1
    assert d.fallback is FallbackKind.LQR
    np.testing.assert_array_equal(out.command.as_array(), lqr_input(params, SWING_75, ref))


# --- rule: converged means the solver said so ------------------------------------------
def test_a_solve_is_converged_only_if_the_solver_reports_success(params: Params) -> None:
    """A finite solution without the solver's success flag is NOT_CONVERGED: the old plan's
    input for the time (rule 1), the plan kept; the solver's statistics are still reported
    (its own solve time and iterations, its status as the message)."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    dt = params.mpc.step_s
    plan = solved_plan(ctrl, 0.0, SWING_75, ref)
    status = "Maximum_Iterations_Exceeded"
    stats = {"iter_count": 7, "t_wall_total": 0.003, "return_status": status}
    install(ctrl, Replay(solution_of(plan), stats))
    out = ctrl.step(1.5 * dt, SWING_75, ref)
    d = out.diagnostics
    assert d.status is SolveStatus.NOT_CONVERGED and d.message == status
    assert d.iterations == 7 and d.solve_time_s == 0.003 and d.failures_total == 1
    assert d.fallback is FallbackKind.SHIFTED_PLAN
    u_min, u_max = input_bounds(params)
    expected = np.clip(ctrl.ocp.unpack(plan.w)[1][1], u_min, u_max)
    np.testing.assert_array_equal(out.command.as_array(), expected)
    assert ctrl._plan is plan


@pytest.mark.parametrize("where", ["one_planned_state", "cost"])
def test_a_non_finite_solution_is_rejected(where: str, params: Params) -> None:
    """A solution with a single non-finite number in the plan or the cost is NAN, even if the
    solver reports success; without a plan, state and reference finite: the LQR."""
    source = nmpc()
    ref = Reference.hover_at(params)
    plan = solved_plan(source, 0.0, SWING_75, ref)
    w = plan.w.copy()
    cost = 1.0
    if where == "cost":
        cost = math.nan
    else:
        w[-1] = math.nan  # the last predicted state's last component
    ctrl = nmpc()
    stats = {"success": True, "iter_count": 3, "t_wall_total": 1e-4}
    install(ctrl, Replay(solution_of(plan, w, cost), stats))
    out = ctrl.step(0.0, SWING_75, ref)
    d = out.diagnostics
    assert d.status is SolveStatus.NAN and d.message.startswith("non-finite solution")
    assert d.iterations == 3 and d.solve_time_s == 1e-4 and d.failures_total == 1
    assert d.fallback is FallbackKind.LQR
    np.testing.assert_array_equal(out.command.as_array(), lqr_input(params, SWING_75, ref))
    assert ctrl._plan is None


# --- rule: commands within the bounds, even when the solver's plan is not quite ------------
def test_commands_from_a_plan_at_the_tolerance_edge_are_clipped_to_the_bounds(
    params: Params,
) -> None:
    """A converged plan satisfies the input bounds only to within the solver's tolerance
    (interior-point solvers end just outside active bounds). The command, the plan's first input,
    and later shifted-plan fallbacks from that plan are clipped: exactly within the bounds."""
    source = nmpc()
    ref = Reference.hover_at(params)
    plan = solved_plan(source, 0.0, SWING_75, ref)
    u_min, u_max = input_bounds(params)
    over = 0.5 * bound_slack(params)
    states, inputs = source.ocp.unpack(plan.w)
    inputs[0] = [u_max[0] + over[0], u_min[1] - over[1]]  # above the pitch, below the thrust
    inputs[1] = [u_min[0] - over[0], u_max[1] + over[1]]  # the other way round
    ctrl = nmpc()
    install(ctrl, Replay(solution_of(plan, source.ocp.pack(states, inputs)), {"success": True}))
    out = ctrl.step(0.0, SWING_75, ref)
    assert out.diagnostics.status is SolveStatus.OK
    np.testing.assert_array_equal(out.command.as_array(), [u_max[0], u_min[1]])
    install(ctrl, Raising())
    late = ctrl.step(1.5 * params.mpc.step_s, SWING_75, ref)
    assert late.diagnostics.fallback is FallbackKind.SHIFTED_PLAN
    np.testing.assert_array_equal(late.command.as_array(), [u_min[0], u_max[1]])


@pytest.mark.parametrize("x_m", [-10.0, 10.0])
def test_the_solver_is_given_the_input_bounds(x_m: float, params: Params) -> None:
    """A 10 m offset drives the pitch onto one of its bounds (one each way): every planned
    input respects the bounds within the solver's tolerance, and the command is the first."""
    ctrl = nmpc()
    out = ctrl.step(0.0, state(x_m=x_m), Reference.hover_at(params))
    d = out.diagnostics
    assert d.status is SolveStatus.OK and d.predicted_inputs is not None
    u_min, u_max = input_bounds(params)
    slack = bound_slack(params)
    assert np.all(d.predicted_inputs >= u_min - slack)
    assert np.all(d.predicted_inputs <= u_max + slack)
    bound = u_min[0] if x_m > 0 else u_max[0]
    assert np.any(np.abs(d.predicted_inputs[:, 0] - bound) <= slack[0])
    expected = np.clip(d.predicted_inputs[0], u_min, u_max)
    np.testing.assert_array_equal(out.command.as_array(), expected)


def test_the_hover_fallback_is_saturated_to_the_thrust_limit(params: Params) -> None:
    """Level hover thrust (rule 3) within the bounds: a vehicle whose thrust limit
    (1 + margin) M g is below the hover thrust (M + m) g of vehicle and load gets its limit."""
    weak = params.replace(limits={"thrust_margin_fraction": 0.2})
    assert weak.thrust_max_n < weak.physics.hover_thrust_n
    ctrl = nmpc(weak)
    out = ctrl.step(0.0, state(phi_rad=math.nan), Reference.hover_at(weak))
    assert out.diagnostics.fallback is FallbackKind.HOVER
    np.testing.assert_array_equal(out.command.as_array(), [0.0, weak.thrust_max_n])


def test_the_first_guess_lies_within_the_input_bounds(params: Params) -> None:
    """The solver starts from inputs within the bounds it enforces whatever the reference
    input: the reference saturated (here a hover thrust above the vehicle's limit, and a
    reference below both lower bounds), and it still converges to a plan within them."""
    weak = params.replace(limits={"thrust_margin_fraction": 0.2})
    ctrl = nmpc(weak)
    u_min, u_max = input_bounds(weak)
    low = np.array([u_min[0] - 0.1, 0.5 * u_min[1]])
    for u_ref in (hover_input(weak.physics), low):
        xo = np.append(SWING_75, 0.0)
        w0, _, _ = ctrl._initial_guess(0.0, xo, u_ref)
        inputs = ctrl.ocp.unpack(w0)[1]
        np.testing.assert_array_equal(
            inputs, np.tile(np.clip(u_ref, u_min, u_max), (len(inputs), 1))
        )
    out = ctrl.step(0.0, SWING_75, Reference.hover_at(weak))
    d = out.diagnostics
    assert d.status is SolveStatus.OK and d.predicted_inputs is not None
    assert np.all(d.predicted_inputs <= u_max + bound_slack(weak))


# --- the counter and the diagnostics of a good step ----------------------------------------
def test_a_good_step_reports_the_solver_statistics_and_the_failures_so_far(
    params: Params,
) -> None:
    """After a failure, a converged step still reports the failures counted so far, the cost
    of its plan (the OCP's objective there) and the solver's own time, iterations and status."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    assert ctrl.step(0.0, state(phi_rad=math.nan), ref).diagnostics.failures_total == 1
    out = ctrl.step(0.02, SWING_75, ref)
    d = out.diagnostics
    assert d.status is SolveStatus.OK and d.fallback is FallbackKind.NONE
    assert d.failures_total == 1
    stats = ctrl._last_solver.stats()  # a cold start (no plan after the failure)
    assert ctrl._last_solver is ctrl._built.for_start(warm=False)
    assert d.message == stats["return_status"] == "Solve_Succeeded"
    assert d.solve_time_s == stats["t_wall_total"] > 0.0
    assert d.iterations == stats["iter_count"] > 0
    assert ctrl._plan is not None
    objective = ca.Function("J", [ctrl.ocp.nlp["x"], ctrl.ocp.nlp["p"]], [ctrl.ocp.nlp["f"]])
    # x0: the state and a level pitch (the only command before was the level hover fallback)
    p = Ocp.parameters(np.append(SWING_75, 0.0), ref.state, ref.input)
    # the same expression at the same point: equal up to round-off
    assert d.cost == pytest.approx(float(objective(ctrl._plan.w, p)), rel=1e-12)


def test_statistics_the_solver_does_not_report_are_zero_or_empty(params: Params) -> None:
    """The controller reads no clock: a solver reporting no time, iteration count or status
    gives 0 s, 0 iterations and an empty message."""
    source = nmpc()
    ref = Reference.hover_at(params)
    plan = solved_plan(source, 0.0, SWING_75, ref)
    ctrl = nmpc()
    install(ctrl, Replay(solution_of(plan), {"success": True}))
    d = ctrl.step(0.0, SWING_75, ref).diagnostics
    assert d.status is SolveStatus.OK
    assert d.solve_time_s == 0.0 and d.iterations == 0 and d.message == ""


# --- the warm start after a failure -------------------------------------------------------
def test_after_a_failure_the_warm_start_is_the_last_good_plan_shifted(params: Params) -> None:
    """A failed solve leaves the plan, so the next call warm-starts from the last good one,
    shifted by the time since it was computed: states sampled at the new nodes' times (held
    at the end), inputs as applied, multipliers by the whole steps elapsed (held at the end)."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    n, nx, dt, t0 = params.mpc.horizon_steps, ctrl.ocp.nx, params.mpc.step_s, 50.0
    # a plan of distinct numbers, so that every index is visible
    plan = _Plan(
        t0,
        np.arange(ctrl.ocp.n_w, dtype=float),
        1000.0 + np.arange(ctrl.ocp.n_w, dtype=float),
        5000.0 + np.arange(ctrl.ocp.n_g, dtype=float),
    )
    ctrl._plan = plan
    install(ctrl, Raising())
    ctrl.step(t0 + dt, SWING_75, ref)
    assert ctrl._plan is plan
    xo = np.append(SWING_75, 0.0)
    w0, lam_w0, lam_g0 = ctrl._initial_guess(t0 + 2.25 * dt, xo, ref.input)
    old_states, old_inputs = ctrl.ocp.unpack(plan.w)
    old_lam_states, old_lam_inputs = ctrl.ocp.unpack(plan.lam_w)
    old_lam_g = plan.lam_g.reshape(n + 1, nx)
    states, inputs = ctrl.ocp.unpack(w0)
    lam_states, lam_inputs = ctrl.ocp.unpack(lam_w0)
    lam_g = lam_g0.reshape(n + 1, nx)
    np.testing.assert_array_equal(states[0], xo)
    for k in range(1, n + 1):
        tau = min(k + 2.25, float(n))
        lo = min(int(tau), n - 1)
        expected = old_states[lo] + (tau - lo) * (old_states[lo + 1] - old_states[lo])
        np.testing.assert_allclose(states[k], expected, rtol=1e-12)
    for k in range(n):
        np.testing.assert_array_equal(inputs[k], old_inputs[min(k + 2, n - 1)])
        np.testing.assert_array_equal(lam_inputs[k], old_lam_inputs[min(k + 2, n - 1)])
    for k in range(n + 1):
        np.testing.assert_array_equal(lam_states[k], old_lam_states[min(k + 2, n)])
        np.testing.assert_array_equal(lam_g[k], old_lam_g[min(k + 2, n)])


# --- reset ---------------------------------------------------------------------------------
def test_reset_forgets_the_plan_the_counter_and_the_pitch_estimate(params: Params) -> None:
    """reset() (a new flight): the next failure is the first, no old plan is flown (the LQR,
    not the shifted plan) and the pitch estimate is level again, as at the start."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    solved_plan(ctrl, 0.0, SWING_75, ref)
    ctrl.step(0.02, state(phi_rad=math.nan), ref)
    assert ctrl._pitch_now(0.04, None) != 0.0
    ctrl.reset()
    assert ctrl._pitch_now(0.04, None) == 0.0
    install(ctrl, Raising())
    out = ctrl.step(0.04, SWING_75, ref)
    d = out.diagnostics
    assert d.status is SolveStatus.SOLVER_ERROR
    assert d.message == "RuntimeError: injected solver failure"
    assert d.fallback is FallbackKind.LQR and d.failures_total == 1
    np.testing.assert_array_equal(out.command.as_array(), lqr_input(params, SWING_75, ref))


# --- the pitch estimate (attitude-lag model) across failures --------------------------------
def _expected_pitch(cmd: float, dt_s: float, params: Params) -> float:
    """The lag from level toward `cmd` after dt_s: cmd (1 - e^(-dt/tau))."""
    return cmd * (1.0 - math.exp(-dt_s / params.mpc.attitude_lag_s))


def test_the_pitch_estimate_depends_on_the_time_since_the_command(params: Params) -> None:
    """Without a measurement the pitch is propagated through the lag from the last command,
    over the time since it was sent (any start time): the OCP starts from that pitch."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    cmd = ctrl.step(10.0, SWING_75, ref).command.theta_rad
    assert abs(cmd) > 0.1  # a pitch command the estimate can follow
    assert ctrl.step(10.1, SWING_75, ref).diagnostics.status is SolveStatus.OK
    assert planned_pitch_at_start(ctrl) == pytest.approx(
        _expected_pitch(cmd, 0.1, params), abs=SOLVER_TOL
    )


def test_a_step_at_a_non_finite_time_leaves_the_pitch_estimate_alone(params: Params) -> None:
    """A command sent at a non-finite time cannot be placed in time: the estimate keeps
    propagating from the last command with a time."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    cmd = ctrl.step(10.0, SWING_75, ref).command.theta_rad
    assert abs(cmd) > 0.1
    assert ctrl.step(math.nan, SWING_75, ref).diagnostics.status is SolveStatus.NAN
    assert ctrl.step(10.1, SWING_75, ref).diagnostics.status is SolveStatus.OK
    assert planned_pitch_at_start(ctrl) == pytest.approx(
        _expected_pitch(cmd, 0.1, params), abs=SOLVER_TOL
    )


def test_an_unreadable_pitch_is_a_failure_and_the_estimate_stays_attainable(
    params: Params,
) -> None:
    """A measured pitch that is no number is a counted failure (the shifted plan). The estimate
    only relaxes from level (the start) or a measurement toward the commands, all within the
    pitch limits, so it never leaves them."""
    ctrl = nmpc()
    ref = Reference.hover_at(params)
    solved_plan(ctrl, 10.0, SWING_75, ref)
    out = ctrl.step(10.02, SWING_75, ref, theta_rad="level")  # type: ignore[arg-type]
    assert out.diagnostics.status is SolveStatus.SOLVER_ERROR
    assert out.diagnostics.fallback is FallbackKind.SHIFTED_PLAN
    assert out.diagnostics.failures_total == 1
    limit = params.limits.pitch_limit_rad
    for t in (10.02, 10.04, 11.0):
        assert -limit <= ctrl._pitch_now(t, None) <= limit


# --- states and references of any shape holding the right numbers ---------------------------
def test_state_and_reference_may_be_columns(
    monkeypatch: pytest.MonkeyPatch, params: Params
) -> None:
    """A state is any array of the 6 numbers, e.g. a CasADi DM column (6, 1); so are the
    reference's state and input: the paper's model (no lag state) gives the same command for
    columns as for flat arrays, and so do the LQR fallbacks, after a non-finite time and after
    an exception anywhere in the step."""
    paper = params.replace(mpc={"attitude_lag_s": 0.0})
    ctrl = nmpc(paper)
    ref = Reference.hover_at(paper)
    column_ref = Reference(state=ref.state.reshape(-1, 1), input=ref.input.reshape(-1, 1))
    column_x = SWING_75.reshape(-1, 1)
    flat = ctrl.step(0.0, SWING_75, ref)
    ctrl.reset()
    column = ctrl.step(0.0, column_x, column_ref)
    assert column.diagnostics.status is SolveStatus.OK, column.diagnostics.message
    np.testing.assert_allclose(column.command.as_array(), flat.command.as_array(), rtol=1e-12)
    ctrl.reset()

    def broken(*_: object) -> None:
        raise RuntimeError("injected warm-start failure")

    monkeypatch.setattr(ctrl, "_initial_guess", broken)
    for t in (math.nan, 0.0):
        out = ctrl.step(t, column_x, ref)
        assert out.diagnostics.fallback is FallbackKind.LQR
        np.testing.assert_array_equal(out.command.as_array(), lqr_input(paper, SWING_75, ref))


def test_the_paper_model_predicts_from_the_measured_state(params: Params) -> None:
    """With attitude_lag_s = 0 (the paper's model) the OCP has the 6 states only and starts at
    the measurement."""
    paper = params.replace(mpc={"attitude_lag_s": 0.0})
    ctrl = nmpc(paper)
    d = ctrl.step(0.0, SWING_75, Reference.hover_at(paper)).diagnostics
    assert d.status is SolveStatus.OK, d.message
    assert d.predicted_states is not None
    np.testing.assert_allclose(d.predicted_states[0], SWING_75, atol=SOLVER_TOL)

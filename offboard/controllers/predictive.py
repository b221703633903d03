"""The NMPC (load model) and the load-blind MPC: one class, two prediction models.

Each step solves the OCP of `ocp.py` warm-started from the previous plan shifted by the time
elapsed since it was computed. The step never raises: on a non-finite input, an exception in
the solver, non-convergence or a non-finite solution it returns the previous plan's input for
the current time if the plan still covers it, else the saturated hover LQR (else hover), and
counts the failure.

With the `adapt_cable` option the controller also estimates the cable length from the states
it is given (`adaptation.CableLengthEstimator`, before each solve) and passes the estimate to
the OCP as a parameter (`build_ocp(..., cable_parameter=True)`): the prediction's pendulum and
the soft x bound follow the estimate. The controller starts from the nominal length.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from slung_load_model import NX, FloatArray, ModelKind, Params, hover_input
from slung_load_model.layout import ND

from ..controller_api import (
    Command,
    ControlOutput,
    Diagnostics,
    FallbackKind,
    Reference,
    SolveStatus,
)
from .adaptation import CableLengthEstimator
from .lqr import LqrController
from .ocp import Ocp, build_ocp
from .options import ControllerOptionError, PredictiveOptions
from .plan_policy import (
    Failed,
    failure_diagnostics,
    plan_elapsed_s,
    shifted_plan_input,
    solve_nlp,
)
from .plan_policy import Plan as _Plan  # the name the failure-policy tests use
from .solvers import BuiltSolver, SolverCall, SolverSpec, build_solver, solver_spec
from .warm_start import shift_plan


def _finite_disturbance(d: FloatArray | None) -> FloatArray | None:
    """The disturbance as [Fx, Fz, T_phi], or None (no disturbance) if absent or not finite:
    an estimator that has lost its way must not take the controller with it."""
    if d is None:
        return None
    dv = np.asarray(d, dtype=float).reshape(-1)
    if dv.size != ND or not np.all(np.isfinite(dv)):
        return None
    return dv


class PredictiveController:
    def __init__(
        self, name: str, params: Params, model: ModelKind, options: PredictiveOptions
    ) -> None:
        self.name = name
        self.params = params
        self.model = model
        self.options = options
        if options.adapt_cable and model is not ModelKind.SIMPLIFIED:
            raise ControllerOptionError(
                f"adapt_cable needs the load model (nmpc); {name!r} predicts without a cable"
            )
        self.cable_estimator: CableLengthEstimator | None = (
            CableLengthEstimator(params.physics) if options.adapt_cable else None
        )
        self.ocp: Ocp = build_ocp(model, params, cable_parameter=options.adapt_cable)
        self.spec: SolverSpec = solver_spec(options, self.ocp)
        self._built: BuiltSolver = build_solver(self.ocp, self.spec, options)
        self._last_solver: SolverCall | None = None  # the solver of the last solve
        self._lqr = LqrController(params)
        self._hover = np.clip(hover_input(params.physics), self.ocp.u_min, self.ocp.u_max)
        self._plan: _Plan | None = None
        self._failures = 0
        # (t_s, theta_cmd) of the last command and the pitch estimated then, for the
        # attitude-lag model when no measured pitch is given
        self._last_cmd: tuple[float, float, float] | None = None

    @property
    def compiled_library(self) -> Path | None:
        """The compiled NLP library in use (None on the uncompiled path)."""
        return self._built.library

    @property
    def cable_length_m(self) -> float:
        """The cable length the prediction uses: the online estimate with `adapt_cable`,
        else the nominal one."""
        if self.cable_estimator is not None:
            return self.cable_estimator.estimate_m
        return self.params.physics.cable_length_m

    def reset(self) -> None:
        self._plan = None
        self._failures = 0
        self._last_cmd = None
        if self.cable_estimator is not None:
            self.cable_estimator.reset()

    # --- the control step -------------------------------------------------------------
    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference,
        theta_rad: float | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput:
        """`disturbance`: [Fx, Fz, T_phi] held over the prediction (an estimator's force and
        hover thrust: offset-free control); None (or non-finite) predicts none, as the paper."""
        t = math.nan  # a time that is not a number at all counts as a non-finite one
        theta_now = 0.0
        try:
            t = float(t_s)
            theta_now = self._pitch_now(t, theta_rad)
            xv = np.asarray(x, dtype=float).reshape(NX)
            out = self._solve_step(t, xv, ref, theta_now, _finite_disturbance(disturbance))
        except Exception as exc:  # the last line of defence: a control step never raises
            out = self._fallback(
                t, x, ref, SolveStatus.SOLVER_ERROR, 0.0, 0, f"{type(exc).__name__}: {exc}"
            )
        if self.ocp.attitude_lag and math.isfinite(t) and math.isfinite(theta_now):
            self._last_cmd = (t, out.command.theta_rad, theta_now)
        return out

    # --- the attitude-lag state (only with [mpc] attitude_lag_s > 0) -----------------------
    def _pitch_now(self, t_s: float, theta_rad: float | None) -> float:
        """The actual pitch: measured if given and finite, else propagated through the lag
        model from the commands this controller sent (level at the start)."""
        if theta_rad is not None and math.isfinite(theta_rad):
            return float(theta_rad)
        if self._last_cmd is None:
            return 0.0
        t0, cmd, theta0 = self._last_cmd
        dt = max(0.0, t_s - t0) if math.isfinite(t_s) else 0.0
        return cmd + (theta0 - cmd) * math.exp(-dt / self.params.mpc.attitude_lag_s)

    def _solve_step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference,
        theta_now: float,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput:
        x_ref = np.asarray(ref.state, dtype=float).reshape(NX)
        u_ref = np.asarray(ref.input, dtype=float).reshape(2)
        if not (
            math.isfinite(t_s)
            and np.all(np.isfinite(x))
            and np.all(np.isfinite(x_ref))
            and np.all(np.isfinite(u_ref))
        ):
            return self._fallback(
                t_s, x, ref, SolveStatus.NAN, 0.0, 0, "non-finite time, state or reference"
            )
        xo = np.append(x, theta_now) if self.ocp.attitude_lag else x
        w0, lam_w0, lam_g0 = self._initial_guess(t_s, xo, u_ref)
        cable_m = None
        if self.cable_estimator is not None:
            cable_m = self.cable_estimator.update(t_s, x)
        # from a plan (warm) or from hover (cold): fatrop starts its barrier differently
        self._last_solver = self._built.for_start(self._elapsed_s(t_s) is not None)
        result = solve_nlp(
            self._last_solver,
            self.spec.rti,
            x0=w0,
            p=Ocp.parameters(xo, x_ref, u_ref, disturbance, cable_m),
            lbx=self.ocp.lbw,
            ubx=self.ocp.ubw,
            lbg=self.ocp.lbg,
            ubg=self.ocp.ubg,
            lam_x0=lam_w0,
            lam_g0=lam_g0,
        )
        if isinstance(result, Failed):
            return self._fallback(
                t_s, x, ref, result.status, result.solve_time_s, result.iterations, result.message
            )
        self._plan = _Plan(t_s, result.w, result.lam_w, result.lam_g)
        states, inputs = self.ocp.unpack(result.w)
        u = np.clip(inputs[0], self.ocp.u_min, self.ocp.u_max)
        diag = Diagnostics(
            status=SolveStatus.OK,
            solve_time_s=result.solve_time_s,
            iterations=result.iterations,
            failures_total=self._failures,
            cost=result.cost,
            predicted_states=states[:, :NX],
            predicted_inputs=inputs,
            message=result.status_text,
        )
        return ControlOutput(Command(float(u[0]), float(u[1])), diag)

    # --- warm start ---------------------------------------------------------------------
    def _elapsed_s(self, t_s: float) -> float | None:
        """Time since the last good plan, or None when that plan does not apply."""
        return plan_elapsed_s(self._plan, t_s, self.ocp.horizon_s)

    def _initial_guess(
        self, t_s: float, x: FloatArray, u_ref: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        ocp = self.ocp
        n = ocp.horizon_steps
        elapsed = self._elapsed_s(t_s)
        if elapsed is None or self._plan is None:
            states = np.tile(x, (n + 1, 1))
            inputs = np.tile(np.clip(u_ref, ocp.u_min, ocp.u_max), (n, 1))
            return ocp.pack(states, inputs), np.zeros(ocp.n_w), np.zeros(ocp.n_g)
        old_states, old_inputs = ocp.unpack(self._plan.w)
        old_slacks = ocp.unpack_slacks(self._plan.w)
        shift = shift_plan(old_states, ocp.node_times_s, elapsed, x)
        states, keep_s, keep_u = shift.states, shift.keep_node, shift.keep_interval
        inputs, slacks = old_inputs[shift.interval], old_slacks[shift.interval]  # as applied
        lam_states, lam_inputs = ocp.unpack(self._plan.lam_w)
        lam_slacks = ocp.unpack_slacks(self._plan.lam_w)
        lam_defining, lam_path = ocp.split_g(self._plan.lam_g)
        lam_w = ocp.pack(lam_states[keep_s], lam_inputs[keep_u], lam_slacks[keep_u])
        lam_g = ocp.join_g(lam_defining[keep_s], lam_path[keep_u])
        return ocp.pack(states, inputs, slacks), lam_w, lam_g

    # --- failure policy -----------------------------------------------------------------
    def _fallback(
        self,
        t_s: float,
        x: object,
        ref: Reference,
        status: SolveStatus,
        solve_time_s: float,
        iterations: int,
        message: str,
    ) -> ControlOutput:
        self._failures += 1
        u, kind = self._safe_input(t_s, x, ref)
        diag = failure_diagnostics(status, solve_time_s, iterations, kind, self._failures, message)
        return ControlOutput(Command(float(u[0]), float(u[1])), diag)

    def _safe_input(self, t_s: float, x: object, ref: Reference) -> tuple[FloatArray, FallbackKind]:
        try:
            u = shifted_plan_input(self.ocp, self._plan, self._elapsed_s(float(t_s)))
            if u is not None:
                return u, FallbackKind.SHIFTED_PLAN
            xv = np.asarray(x, dtype=float).reshape(NX)
            if (
                np.all(np.isfinite(xv))
                and np.all(np.isfinite(ref.state))
                and np.all(np.isfinite(ref.input))
            ):
                return self._lqr.input_for(xv, ref), FallbackKind.LQR
        except Exception:  # a malformed input leaves only the hover command
            pass
        return self._hover.copy(), FallbackKind.HOVER

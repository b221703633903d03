"""The 3-D NMPC (`nmpc3d`, SIMPLIFIED prediction) and load-blind MPC (`mpc3d`, NO_LOAD).

The same policy as the planar `PredictiveController`: each step solves the OCP of `ocp3d.py`
warm-started from the previous plan shifted by the time elapsed since it was computed, with
the reference sampled at the absolute times of the nodes. The step never raises: on a
non-finite input, an exception in the solver, non-convergence or a non-finite solution it
returns the previous plan's input for the current time if the plan still covers it, else the
saturated 3-D hover LQR (else hover), and counts the failure.

A known disturbance (`step(..., disturbance=d)`, D3) enters the prediction, the swing
reference and the input reference (`disturbance3d`): a steady force the controller is told
of leaves no steady offset.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from slung_load_model import FloatArray, ModelKind, Params
from slung_load_model.dynamics3d import hover_input3
from slung_load_model.layout3d import NP3

from ..controller_api import (
    Command3d,
    ControlOutput3d,
    Diagnostics,
    FallbackKind,
    Reference3d,
    SolveStatus,
)
from .disturbance3d import compensating_input3, finite_disturbance3
from .lqr3d import Lqr3dController
from .ocp3d import Ocp3d, build_ocp3d
from .options import PredictiveOptions
from .plan_policy import (
    Failed,
    Plan,
    failure_diagnostics,
    plan_elapsed_s,
    shifted_plan_input,
    solve_nlp,
)
from .solvers import BuiltSolver, SolverCall, SolverSpec, build_solver, solver_spec
from .warm_start import shift_plan


class Predictive3dController:
    def __init__(
        self, name: str, params: Params, model: ModelKind, options: PredictiveOptions
    ) -> None:
        self.name = name
        self.params = params
        self.model = model
        self.options = options
        self.ocp: Ocp3d = build_ocp3d(model, params)
        self.spec: SolverSpec = solver_spec(options, self.ocp)
        # fatrop (also riccati_ip's rescue) gets the stage-wise derivatives (the same numbers,
        # several times faster)
        uses_fatrop = self.spec.plugin in ("fatrop", "riccati_ip")
        derivatives = self.ocp.derivatives() if uses_fatrop else None
        self._built: BuiltSolver = build_solver(self.ocp, self.spec, options, derivatives)
        self._last_solver: SolverCall | None = None  # the solver of the last solve
        self._lqr = Lqr3dController(params)
        self._hover = np.clip(hover_input3(params.physics), self.ocp.u_min, self.ocp.u_max)
        self._plan: Plan | None = None
        self._failures = 0
        # (t_s, [roll_cmd, theta_cmd], [roll, theta] estimated then) for the attitude lag
        self._last_cmd: tuple[float, FloatArray, FloatArray] | None = None

    @property
    def compiled_library(self) -> Path | None:
        return self._built.library

    def reset(self) -> None:
        self._plan = None
        self._failures = 0
        self._last_cmd = None

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference3d,
        attitude: tuple[float, float] | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput3d:
        t = math.nan
        att_now = np.zeros(2)
        yaw = 0.0
        d = finite_disturbance3(disturbance)
        try:
            yaw = float(ref.yaw_rad) if math.isfinite(ref.yaw_rad) else 0.0
            t = float(t_s)
            att_now = self._attitude_now(t, attitude)
            xv = np.asarray(x, dtype=float).reshape(NP3)
            out = self._solve_step(t, xv, ref, att_now, d)
        except Exception as exc:  # the last line of defence: a control step never raises
            out = self._fallback(
                t, x, ref, d, SolveStatus.SOLVER_ERROR, 0.0, 0, f"{type(exc).__name__}: {exc}"
            )
        c = out.command
        if self.ocp.attitude_lag and math.isfinite(t) and np.all(np.isfinite(att_now)):
            self._last_cmd = (t, np.array([c.roll_rad, c.theta_rad]), att_now)
        return ControlOutput3d(
            Command3d(c.roll_rad, c.theta_rad, c.thrust_n, yaw), out.diagnostics, out.extra
        )

    def _attitude_now(self, t_s: float, attitude: tuple[float, float] | None) -> FloatArray:
        """[roll, theta]: measured if given and finite, else propagated through the lag model
        from the commands this controller sent (level at the start)."""
        if attitude is not None:
            a = np.asarray(attitude, dtype=float).reshape(2)
            if np.all(np.isfinite(a)):
                return a
        if self._last_cmd is None:
            return np.zeros(2)
        t0, cmd, a0 = self._last_cmd
        dt = max(0.0, t_s - t0) if math.isfinite(t_s) else 0.0
        return cmd + (a0 - cmd) * math.exp(-dt / self.params.mpc.attitude_lag_s)

    def _solve_step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference3d,
        att_now: FloatArray,
        d: FloatArray | None,
    ) -> ControlOutput3d:
        ocp = self.ocp
        refs = ref.at(t_s + ocp.node_times_s) if math.isfinite(t_s) else np.full((1, 6), np.nan)
        u_ref = np.asarray(ref.input, dtype=float).reshape(3)
        if not (
            math.isfinite(t_s)
            and np.all(np.isfinite(x))
            and np.all(np.isfinite(refs))
            and np.all(np.isfinite(u_ref))
        ):
            return self._fallback(
                t_s, x, ref, d, SolveStatus.NAN, 0.0, 0, "non-finite time, state or reference"
            )
        if d is not None:
            u_ref = compensating_input3(u_ref, d)  # hold still against the known force
        xo = np.concatenate([x, att_now]) if ocp.attitude_lag else x
        w0, lam_w0, lam_g0 = self._initial_guess(t_s, xo, u_ref)
        # from a plan (warm) or from hover (cold): fatrop starts its barrier differently
        self._last_solver = self._built.for_start(self._elapsed_s(t_s) is not None)
        result = solve_nlp(
            self._last_solver,
            self.spec.rti,
            x0=w0,
            p=ocp.parameters(xo, refs, u_ref, d),
            lbx=ocp.lbw,
            ubx=ocp.ubw,
            lbg=ocp.lbg,
            ubg=ocp.ubg,
            lam_x0=lam_w0,
            lam_g0=lam_g0,
        )
        if isinstance(result, Failed):
            return self._fallback(
                t_s, x, ref, d, result.status, result.solve_time_s, result.iterations,
                result.message,
            )  # fmt: skip
        self._plan = Plan(t_s, result.w, result.lam_w, result.lam_g)
        states, inputs = ocp.unpack(result.w)
        u = np.clip(inputs[0], ocp.u_min, ocp.u_max)
        diag = Diagnostics(
            status=SolveStatus.OK,
            solve_time_s=result.solve_time_s,
            iterations=result.iterations,
            failures_total=self._failures,
            cost=result.cost,
            predicted_states=states[:, :NP3],
            predicted_inputs=inputs,
            message=result.status_text,
        )
        return ControlOutput3d(Command3d(float(u[0]), float(u[1]), float(u[2])), diag)

    # --- warm start ---------------------------------------------------------------------
    def _elapsed_s(self, t_s: float) -> float | None:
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
        ref: Reference3d,
        d: FloatArray | None,
        status: SolveStatus,
        solve_time_s: float,
        iterations: int,
        message: str,
    ) -> ControlOutput3d:
        self._failures += 1
        u, kind = self._safe_input(t_s, x, ref, d)
        diag = failure_diagnostics(status, solve_time_s, iterations, kind, self._failures, message)
        return ControlOutput3d(Command3d(float(u[0]), float(u[1]), float(u[2])), diag)

    def _safe_input(
        self, t_s: float, x: object, ref: Reference3d, d: FloatArray | None
    ) -> tuple[FloatArray, FallbackKind]:
        try:
            u = shifted_plan_input(self.ocp, self._plan, self._elapsed_s(float(t_s)))
            if u is not None:
                return u, FallbackKind.SHIFTED_PLAN
            out = self._lqr.step(float(t_s), np.asarray(x, dtype=float), ref, disturbance=d)
            if out.diagnostics.status is SolveStatus.OK:
                return out.command.as_array(), FallbackKind.LQR
        except Exception:  # a malformed input leaves only the hover command
            pass
        return self._hover.copy(), FallbackKind.HOVER

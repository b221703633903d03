"""The 3-D hover LQR: python-control `lqr` on the 3-D SIMPLIFIED model linearised at hover,
with the planar Q and R spread over the axes (`ocp3d.weights3`), saturated to the 3-D input
bounds. Also the last-but-one fallback of the 3-D predictive controllers.

A known disturbance (`step(..., disturbance=d)`) is fed forward: the set-point input becomes
the one whose thrust balances the force (`disturbance3d.compensating_input3`) and the swing
set-point the direction the load hangs in under its force, so a steady force known to the
controller leaves no steady offset (the gain stays the hover one)."""

from __future__ import annotations

import math

import casadi as ca
import control
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params
from slung_load_model.dynamics3d import build_model3d, hover_input3
from slung_load_model.layout3d import ND3, NP3

from ..controller_api import (
    Command3d,
    ControlOutput3d,
    Reference3d,
    SolveStatus,
    direct_diagnostics,
)
from .disturbance3d import compensating_input3, finite_disturbance3, hanging_angles3
from .ocp3d import input_bounds3, input_weights3, weights3


def hover_lqr_gain3(params: Params) -> FloatArray:
    """K (3 x 10) of u = u* - K (x - x*) on the 3-D SIMPLIFIED model linearised at hover."""
    model = build_model3d(ModelKind.SIMPLIFIED, params.physics)
    x, u = ca.SX.sym("x", NP3), ca.SX.sym("u", 3)
    xdot = model.f(x, u, ca.DM.zeros(ND3))
    jac = ca.Function("hover_jacobians", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    a, b = jac(np.zeros(NP3), hover_input3(params.physics))
    q = np.diag(weights3(params.mpc.q_diag))
    r = np.diag(input_weights3(params.mpc.r_diag))
    k, _, _ = control.lqr(np.asarray(a), np.asarray(b), q, r)
    return np.asarray(k, dtype=float)


def reference_state3(
    ref: Reference3d, t_s: float, swing_rad: FloatArray | None = None
) -> FloatArray:
    """The 10-state set-point at time t: the reference's position and velocity, the load
    hanging (straight down, or at `swing_rad` = (phi_x, phi_y) under a steady load force)."""
    swing = np.zeros(2) if swing_rad is None else np.asarray(swing_rad, dtype=float)
    return np.concatenate([ref.at(np.array([t_s]))[0], swing, np.zeros(2)])


class Lqr3dController:
    """Saturated 3-D hover LQR on the reference's position and velocity at the current time.
    Stateless between calls; `reset()` only clears the failure counter."""

    name = "lqr3d"

    def __init__(self, params: Params) -> None:
        self.gain = hover_lqr_gain3(params)
        self.physics = params.physics
        self.u_min, self.u_max = input_bounds3(params)
        self._hover = np.clip(hover_input3(params.physics), self.u_min, self.u_max)
        self._failures = 0

    def input_for(
        self, t_s: float, x: FloatArray, ref: Reference3d, disturbance: FloatArray | None = None
    ) -> FloatArray:
        """Saturated u* - K (x - x*(t)); hover if that is not finite. With a (finite)
        disturbance, u* and the swing of x* are those that hold still against it."""
        u_ref, swing = np.asarray(ref.input, dtype=float), None
        if disturbance is not None:
            u_ref = compensating_input3(u_ref, disturbance)
            swing = hanging_angles3(disturbance[3:], self.physics)
        x_ref = reference_state3(ref, t_s, swing)
        u = u_ref - self.gain @ (np.asarray(x, float) - x_ref)
        if not np.all(np.isfinite(u)):
            u = self._hover
        return np.clip(u, self.u_min, self.u_max)

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference3d,
        attitude: tuple[float, float] | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput3d:
        """`attitude` is not used: the hover LQR treats the attitude as instantaneous.
        `disturbance` (D3) is fed forward (module docstring)."""
        yaw = 0.0
        try:
            yaw = float(ref.yaw_rad) if math.isfinite(ref.yaw_rad) else 0.0
            xv = np.asarray(x, dtype=float).reshape(NP3)
            t = float(t_s)
            x_ref = reference_state3(ref, t) if math.isfinite(t) else np.full(NP3, math.nan)
            finite = bool(
                np.all(np.isfinite(xv))
                and np.all(np.isfinite(x_ref))
                and np.all(np.isfinite(ref.input))
            )
            d = finite_disturbance3(disturbance)
            u = self.input_for(t, xv, ref, d) if finite else self._hover.copy()
            status = SolveStatus.OK if finite else SolveStatus.NAN
            message = "" if finite else "non-finite time, state or reference: hover command"
        except Exception as exc:  # never raise from a control step
            u = self._hover.copy()
            status, message = SolveStatus.SOLVER_ERROR, f"{type(exc).__name__}: {exc}"
        if status is not SolveStatus.OK:
            self._failures += 1
        diag = direct_diagnostics(status, self._failures, message)
        return ControlOutput3d(Command3d(float(u[0]), float(u[1]), float(u[2]), yaw), diag)

    def reset(self) -> None:
        self._failures = 0

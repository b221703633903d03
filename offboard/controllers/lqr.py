"""The hover LQR: python-control `lqr` on the linearisation of the load model at hover,
with Table I's Q and R, saturated to the input bounds (paper Section V)."""

from __future__ import annotations

import control
import numpy as np
from scipy.linalg import expm

from slung_load_model import (
    NU,
    NX,
    FloatArray,
    ModelKind,
    Params,
    build_model,
    hover_input,
    linearise,
    state,
)

from ..controller_api import (
    Command,
    ControlOutput,
    Reference,
    SolveStatus,
    direct_diagnostics,
)
from .options import LqrOptions


def input_bounds(params: Params) -> tuple[FloatArray, FloatArray]:
    """(u_min, u_max): theta within +/- the pitch limit, T within (1 -/+ margin) M g."""
    lim = params.limits.pitch_limit_rad
    return np.array([-lim, params.thrust_min_n]), np.array([lim, params.thrust_max_n])


def hover_lqr_gain(params: Params, discrete: bool = False) -> FloatArray:
    """K (2 x 6) of u = u* - K (x - x*) on the SIMPLIFIED model linearised at hover.

    Continuous-time by default (the paper's); `discrete=True` samples the linearisation with a
    zero-order hold at the MPC step and solves the discrete Riccati equation instead.
    """
    lin = linearise(
        build_model(ModelKind.SIMPLIFIED, params.physics), state(), hover_input(params.physics)
    )
    q = np.diag(params.mpc.q_diag)
    r = np.diag(params.mpc.r_diag)
    if not discrete:
        k, _, _ = control.lqr(lin.a, lin.b, q, r)
        return np.asarray(k, dtype=float)
    # ZOH discretisation via the block-matrix exponential.
    block = np.zeros((NX + NU, NX + NU))
    block[:NX, :NX], block[:NX, NX:] = lin.a, lin.b
    phi = expm(block * params.mpc.step_s)
    k, _, _ = control.dlqr(phi[:NX, :NX], phi[:NX, NX:], q, r)
    return np.asarray(k, dtype=float)


class LqrController:
    """Saturated hover LQR. Stateless between calls, so `reset()` only clears the counter."""

    name = "lqr"

    def __init__(self, params: Params, options: LqrOptions | None = None) -> None:
        self.options = options or LqrOptions()
        self.gain = hover_lqr_gain(params, self.options.discrete)
        self.u_min, self.u_max = input_bounds(params)
        self._hover = hover_input(params.physics)
        self._failures = 0

    def input_for(self, x: FloatArray, ref: Reference) -> FloatArray:
        """Saturated u* - K (x - x*); hover if that is not finite."""
        u = np.asarray(ref.input, dtype=float) - self.gain @ (
            np.asarray(x, dtype=float) - np.asarray(ref.state, dtype=float)
        )
        if not np.all(np.isfinite(u)):
            u = self._hover
        return np.clip(u, self.u_min, self.u_max)

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference,
        theta_rad: float | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput:
        """`theta_rad` is not used: the hover LQR treats pitch as instantaneous; nor is
        `disturbance` (the hover LQR has no disturbance model)."""
        try:
            xv = np.asarray(x, dtype=float).reshape(NX)
            finite = bool(
                np.all(np.isfinite(xv))
                and np.all(np.isfinite(ref.state))
                and np.all(np.isfinite(ref.input))
            )
            u = self.input_for(xv, ref) if finite else np.clip(self._hover, self.u_min, self.u_max)
            status = SolveStatus.OK if finite else SolveStatus.NAN
            message = "" if finite else "non-finite state or reference: hover command"
        except Exception as exc:  # never raise from a control step
            u = np.clip(self._hover, self.u_min, self.u_max)
            status, message = SolveStatus.SOLVER_ERROR, f"{type(exc).__name__}: {exc}"
        if status is not SolveStatus.OK:
            self._failures += 1
        diag = direct_diagnostics(status, self._failures, message)
        return ControlOutput(Command(float(u[0]), float(u[1])), diag)

    def reset(self) -> None:
        self._failures = 0

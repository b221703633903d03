"""Predict the measured state forward with the model and the commands in effect (pure).

Used twice by the offboard loop: the link guard's one-cycle prediction error (what the model
says the next bundle should show, against what it shows) and the known-delay compensation
(the state at the moment the next command will reach the vehicle).

The model is the controllers' exact planar model (`slung_load_model.build_model`); the pitch
follows its command with the first-order lag of `[mpc] attitude_lag_s` (the X-4 inner loop,
tau ~0.1 s; 0 = instantly), starting from the measured pitch. Integration: classic RK4 with
steps of at most `max_step_s`, the pitch held at its exact value at each step's midpoint;
one step is one call of a CasADi function (x, u, h) -> x_next (~80 us with the Python around
it: 600 ms of horizon in 20 ms steps cost ~2.5 ms; error vs 1 ms steps ~1e-4).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, build_model

from .controller_api import Command

MAX_STEP_S = 0.02  # RK4 on a ~2 s pendulum and a 0.1 s lag: far inside its accuracy


@dataclass(frozen=True)
class Segment:
    """A command in effect from `start_s` (time since the measured state) on."""

    start_s: float
    command: Command


class StatePredictor:
    def __init__(self, params: Params, *, max_step_s: float = MAX_STEP_S) -> None:
        self.model = build_model(ModelKind.EXACT, params.physics)
        self.attitude_lag_s = params.mpc.attitude_lag_s
        self.max_step_s = max_step_s
        f = self.model.f
        xs, us, hs = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("h")
        d = ca.DM.zeros(3)
        k1 = f(xs, us, d)
        k2 = f(xs + hs / 2 * k1, us, d)
        k3 = f(xs + hs / 2 * k2, us, d)
        k4 = f(xs + hs * k3, us, d)
        step = xs + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._step = ca.Function("predict_rk4", [xs, us, hs], [step])

    def _pitch_after(self, theta0_rad: float, cmd_rad: float, t_s: float) -> float:
        if self.attitude_lag_s <= 0.0:
            return cmd_rad
        return cmd_rad + (theta0_rad - cmd_rad) * math.exp(-t_s / self.attitude_lag_s)

    def predict(
        self,
        x: FloatArray,
        theta_rad: float,
        segments: Sequence[Segment],
        horizon_s: float,
    ) -> tuple[FloatArray, float]:
        """(state, pitch) `horizon_s` after the measured `x` / `theta_rad`.

        `segments` (start times ascending; the first at or before 0) say which command is in
        effect when; a horizon of 0 or less returns the measurement unchanged.
        """
        theta = float(theta_rad)
        if horizon_s <= 0.0 or not segments:
            return np.asarray(x, dtype=float).copy(), theta
        xk = ca.DM(np.asarray(x, dtype=float))
        t = 0.0
        for i, seg in enumerate(segments):
            end = segments[i + 1].start_s if i + 1 < len(segments) else horizon_s
            end = min(end, horizon_s)
            if end <= t:
                continue
            cmd = seg.command
            while t < end - 1e-12:
                h = min(self.max_step_s, end - t)
                theta_mid = self._pitch_after(theta, cmd.theta_rad, h / 2)
                xk = self._step(xk, ca.DM([theta_mid, cmd.thrust_n]), h)
                theta = self._pitch_after(theta, cmd.theta_rad, h)
                t += h
            if t >= horizon_s - 1e-12:
                break
        return np.asarray(xk, dtype=float).reshape(6), theta

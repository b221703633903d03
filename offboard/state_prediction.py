"""Predict the measured state forward with the model and the commands in effect (pure).

Used twice by the offboard loop: the link guard's one-cycle prediction error (what the model
says the next bundle should show, against what it shows) and the known-delay compensation
(the state at the moment the next command will reach the vehicle).

The model is the controllers' exact planar model (`slung_load_model.build_model`); the pitch
follows its command with the first-order lag of `[mpc] attitude_lag_s` (the X-4 inner loop,
tau ~0.1 s; 0 = instantly), starting from the measured pitch. Integration: classic RK4 with
steps of at most `max_step_s`, the pitch taken at each step's midpoint (exact for the lag).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, build_model

from .controller_api import Command

MAX_STEP_S = 0.01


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
        self._d = np.zeros(3)

    def _xdot(self, x: FloatArray, theta_rad: float, thrust_n: float) -> FloatArray:
        return self.model.xdot(x, np.array([theta_rad, thrust_n]), self._d)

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
        x = np.asarray(x, dtype=float).copy()
        theta = float(theta_rad)
        if horizon_s <= 0.0 or not segments:
            return x, theta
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
                k1 = self._xdot(x, theta_mid, cmd.thrust_n)
                k2 = self._xdot(x + h / 2 * k1, theta_mid, cmd.thrust_n)
                k3 = self._xdot(x + h / 2 * k2, theta_mid, cmd.thrust_n)
                k4 = self._xdot(x + h * k3, theta_mid, cmd.thrust_n)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                theta = self._pitch_after(theta, cmd.theta_rad, h)
                t += h
            if t >= horizon_s - 1e-12:
                break
        return x, theta

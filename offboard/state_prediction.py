"""Predict the measured state forward with the model and the commands in effect (pure).

Used twice by the offboard loop (planar: `StatePredictor`; 3-D: `StatePredictor3d`): the
link guard's one-cycle prediction error (what the model says the next bundle should show,
against what it shows) and the known-delay compensation (the state at the moment the next
command will reach the vehicle).

The model is the controllers' exact planar model (`slung_load_model.build_model`); the pitch
follows its command with the first-order lag of `[mpc] attitude_lag_s` (the X-4 inner loop,
tau ~0.1 s; 0 = instantly), starting from the measured pitch. Integration: classic RK4 with
steps of at most `max_step_s`, the pitch held at its exact value at each step's midpoint;
one step is one call of a CasADi function (x, u, h) -> x_next (~80 us with the Python around
it: 600 ms of horizon in 20 ms steps cost ~2.5 ms; error vs 1 ms steps ~1e-4).

In 3-D the model is the exact 3-D model (`slung_load_model.dynamics3d.build_model3d(EXACT)`:
the cable direction as a unit vector with its rate, `layout3d.S3`, singular nowhere), in the
heading frame (where the 3-D controllers' roll and pitch commands act, yaw 0), roll and pitch
each following its command with the same lag, the state put back on the cable constraint
after the horizon (`project_exact_state`). Restricted to the x-z plane it is the planar
prediction. The load-rate measure of the delay guard is |q_dot error| [rad/s] (the cable
direction's rate: in the plane, |omega error|).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, build_model
from slung_load_model.dynamics3d import build_model3d, project_exact_state
from slung_load_model.layout import S
from slung_load_model.layout3d import NU3, NX3, S3

from .controller_api import Command, Command3d

MAX_STEP_S = 0.02  # RK4 on a ~2 s pendulum and a 0.1 s lag: far inside its accuracy


@dataclass(frozen=True)
class Segment:
    """A command in effect from `start_s` (time since the measured state) on."""

    start_s: float
    command: Command | Command3d  # the planar predictor reads its pitch and thrust only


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
        return _lagged(self.attitude_lag_s, theta0_rad, cmd_rad, t_s)

    def load_rate_error(self, x_measured: FloatArray, x_predicted: FloatArray) -> float:
        """The delay guard's measure: the load's angular rate error [rad/s]."""
        return abs(float(x_measured[S.OMEGA] - x_predicted[S.OMEGA]))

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


def _lagged(lag_s: float, start_rad: float, cmd_rad: float, t_s: float) -> float:
    """An angle `t_s` after `start_rad` following `cmd_rad` with a first-order lag."""
    if lag_s <= 0.0:
        return cmd_rad
    return cmd_rad + (start_rad - cmd_rad) * math.exp(-t_s / lag_s)


Attitude = tuple[float, float]  # (roll, theta) [rad], the 3-D controllers' convention


class StatePredictor3d:
    """The 3-D twin of `StatePredictor`: exact heading-frame states (`S3`), commands
    `Command3d` (roll, theta, thrust), attitude (roll, theta); see the module docstring."""

    def __init__(self, params: Params, *, max_step_s: float = MAX_STEP_S) -> None:
        self.model = build_model3d(ModelKind.EXACT, params.physics)
        self.attitude_lag_s = params.mpc.attitude_lag_s
        self.max_step_s = max_step_s
        f = self.model.f
        xs, us, hs = ca.SX.sym("x", NX3), ca.SX.sym("u", NU3), ca.SX.sym("h")
        d = ca.DM.zeros(int(f.size1_in(2)))
        k1 = f(xs, us, d)
        k2 = f(xs + hs / 2 * k1, us, d)
        k3 = f(xs + hs / 2 * k2, us, d)
        k4 = f(xs + hs * k3, us, d)
        step = xs + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._step = ca.Function("predict3_rk4", [xs, us, hs], [step])

    def predict(
        self,
        x_s3: FloatArray,
        attitude: Attitude,
        segments: Sequence[Segment],
        horizon_s: float,
    ) -> tuple[FloatArray, Attitude]:
        """(state, (roll, theta)) `horizon_s` after the measured heading-frame `x_s3` and
        attitude; `segments` as `StatePredictor.predict`'s, with 3-D commands."""
        roll, theta = float(attitude[0]), float(attitude[1])
        if horizon_s <= 0.0 or not segments:
            return np.asarray(x_s3, dtype=float).copy(), (roll, theta)
        xk = ca.DM(np.asarray(x_s3, dtype=float))
        lag = self.attitude_lag_s
        t = 0.0
        for i, seg in enumerate(segments):
            end = segments[i + 1].start_s if i + 1 < len(segments) else horizon_s
            end = min(end, horizon_s)
            if end <= t:
                continue
            cmd = seg.command
            roll_cmd = cmd.roll_rad if isinstance(cmd, Command3d) else 0.0
            while t < end - 1e-12:
                h = min(self.max_step_s, end - t)
                u = ca.DM([_lagged(lag, roll, roll_cmd, h / 2),
                           _lagged(lag, theta, cmd.theta_rad, h / 2), cmd.thrust_n])  # fmt: skip
                xk = self._step(xk, u, h)
                roll = _lagged(lag, roll, roll_cmd, h)
                theta = _lagged(lag, theta, cmd.theta_rad, h)
                t += h
            if t >= horizon_s - 1e-12:
                break
        return project_exact_state(np.asarray(xk, dtype=float).reshape(NX3)), (roll, theta)

    def load_rate_error(self, x_measured: FloatArray, x_predicted: FloatArray) -> float:
        """The delay guard's measure: |q_dot measured - q_dot predicted| [rad/s]."""
        rate = slice(S3.QDX, S3.QDZ + 1)
        return float(np.linalg.norm(np.asarray(x_measured)[rate] - np.asarray(x_predicted)[rate]))

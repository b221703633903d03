"""What the planar and the 3-D EKF share: the update's bookkeeping around one EKF cycle.

A subclass gives the model (`_functions`), how telemetry becomes the measurement vector and
the inputs, how the filter starts, and how its state reads as an `Estimate`. This class
handles time (a gap or a backward step restarts the filter), missing or non-finite parts
(masked out), the thrust's uncertainty while the attitude loop works hard, a slack line
(`slack.LineWatch`: the model's `taut` input, the swing re-acquired from the cable's pull),
divergence (a restart) and the promise never to raise.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import replace

import numpy as np

from slung_load_model import FloatArray, Params

from .contract import CommandInput, Estimate, Measurement, finite_float
from .ekf_core import BufferedStep, EkfFunctions
from .slack import (
    LineWatch,
    SlackTuning,
    Vec3,
    cable_pull_n,
    pull_sigma_n,
    taut_tension_n,
)
from .tuning import EkfTuning

MAX_PULL_N = 1e6  # a cable pull beyond this (diverging inputs) is not judged by the slack watch


class EkfEstimator(ABC):
    """An `Estimator` around one EKF cycle (`ekf_core`); see the module docstring."""

    name = "ekf"
    # indices a subclass sets: velocity states and acceleration measurements, axis by axis
    velocity_states: tuple[int, ...] = ()
    accel_measurements: tuple[int, ...] = ()
    angle_states: tuple[int, ...] = ()  # wrapped to (-pi, pi] after each update
    swing_rate_states: tuple[int, ...] = ()  # their process noise grows while the line is slack
    hover_state: int = 0  # the hover thrust's index
    measurement_names: tuple[str, ...] = ()

    def __init__(
        self, params: Params, tuning: EkfTuning | None = None, slack: SlackTuning | None = None
    ) -> None:
        self.params = params
        self.tuning = tuning or EkfTuning()
        self.slack_tuning = slack or SlackTuning()
        self.hover0_n = params.physics.hover_thrust_n
        self.fn = self._functions()
        self._step = BufferedStep(self.fn.step)
        self._q, self._r = self._base_noise()
        self._q_list, self._r_list = self._q.tolist(), self._r.tolist()
        self._accel_index = np.array(self.accel_measurements, dtype=np.intp)
        self.line = LineWatch(params.physics, self.slack_tuning)
        self.reset()

    # --- what a subclass gives -----------------------------------------------------------
    @abstractmethod
    def _functions(self) -> EkfFunctions: ...

    @abstractmethod
    def _base_noise(self) -> tuple[FloatArray, FloatArray]:
        """(process spectral densities per state, measurement variances)."""

    @abstractmethod
    def _measurement_vector(self, meas: Measurement) -> tuple[FloatArray, FloatArray]:
        """(z, mask): z zero where the mask is 0 (missing or non-finite)."""

    @abstractmethod
    def _inputs(
        self, attitude: tuple[float, float, float], thrust_n: float, taut: bool = True
    ) -> FloatArray:
        """The model's input: attitude, commanded thrust and the line's state (1 taut)."""

    @abstractmethod
    def _thrust_direction3(self, attitude: tuple[float, float, float]) -> Vec3:
        """The thrust's unit direction, model frame."""

    @abstractmethod
    def _line_parts(
        self, x: FloatArray, z: FloatArray, mask: FloatArray
    ) -> tuple[Vec3, Vec3, Vec3, Vec3, float] | None:
        """For the slack test (3-vectors, model frame): (measured acceleration, the bias, the
        wind force, the cable direction q, |q_dot|^2) of the state `x` and this sample, or
        None without an accelerometer reading."""

    @abstractmethod
    def _reacquire(
        self, x: FloatArray, p: FloatArray, q: FloatArray, angle_sigma_rad: float
    ) -> None:
        """The line is taut again along `q` (unit, known to `angle_sigma_rad`): restart the
        swing from it, at rest with a wide rate (in place)."""

    @abstractmethod
    def _thrust_direction(self, attitude: tuple[float, float, float]) -> FloatArray:
        """The thrust's unit direction over the velocity axes."""

    @abstractmethod
    def _initial(
        self, z: FloatArray, mask: FloatArray, attitude: tuple[float, float, float], thrust: float
    ) -> tuple[FloatArray, FloatArray] | None:
        """(state, one-sigma) to start from, or None while that is not possible."""

    @abstractmethod
    def _unwrap_measurement(self, z: FloatArray, mask: FloatArray, x: FloatArray) -> None:
        """Bring measured angles to the estimate's turn (in place)."""

    @abstractmethod
    def _record(
        self,
        t: float,
        x: FloatArray,
        sigma: FloatArray,
        updates: int,
        innovations: dict[str, float],
    ) -> Estimate:
        """The estimate of the state `x` (the filter's own: copy what is kept) with one-sigma
        `sigma` (made for this record: it may keep views of it)."""

    @abstractmethod
    def _invalid_record(self, t: float) -> Estimate:
        """The estimate before any valid one (NaN state, no disturbance)."""

    # --- the update -----------------------------------------------------------------------
    def reset(self) -> None:
        self._x: FloatArray | None = None
        self._p: FloatArray | None = None
        self._t_s: float | None = None
        self._attitude = (0.0, 0.0, 0.0)
        self._updates = 0
        self._last: Estimate | None = None
        self.line.reset()

    def update(
        self, t_s: float, measurement: Measurement, command: CommandInput | None
    ) -> Estimate:
        try:
            return self._update(t_s, measurement, command)
        except Exception as exc:  # an estimator never raises: restart on the next sample
            self.reset()
            return self._invalid(math.nan, f"{type(exc).__name__}: {exc}")

    def _attitude_now(
        self, meas: Measurement, command: CommandInput | None
    ) -> tuple[float, float, float]:
        """(roll, theta, yaw): measured where given, else the last one measured (before any,
        the command's; yaw: 0)."""
        last = self._attitude
        r, t, y = meas.roll_rad, meas.theta_rad, meas.yaw_rad
        if (  # the usual case: three finite floats measured
            type(r) is float
            and type(t) is float
            and type(y) is float
            and math.isfinite(r)
            and math.isfinite(t)
            and math.isfinite(y)
        ):
            return (r, t, y)
        commanded = (None, None) if command is None else (command.roll_rad, command.theta_rad)

        def pick(measured: object, last: float, cmd: object) -> float:
            v = finite_float(measured)
            if v is not None:
                return v
            c = finite_float(cmd)
            return c if (self._updates == 0 and c is not None) else last

        return (
            pick(meas.roll_rad, last[0], commanded[0]),
            pick(meas.theta_rad, last[1], commanded[1]),
            pick(meas.yaw_rad, last[2], None),
        )

    def _update(self, t_s: float, meas: Measurement, command: CommandInput | None) -> Estimate:
        t = finite_float(t_s)
        if t is None:
            return self._invalid(math.nan, "non-finite time: update skipped")
        thrust = self.hover0_n
        if command is not None:
            tc = finite_float(command.thrust_n)
            if tc is not None and abs(tc) < 1e6:
                thrust = tc
        attitude = self._attitude_now(meas, command)
        z, mask = self._measurement_vector(meas)
        if self._x is None or self._p is None or self._t_s is None:
            return self._initialise(t, z, mask, attitude, thrust)
        dt = t - self._t_s
        if dt < 0.0 or dt > self.tuning.restart_after_s:
            self.reset()
            return self._initialise(t, z, mask, attitude, thrust)
        self._unwrap_measurement(z, mask, self._x)
        last = self._attitude
        flown = (
            0.5 * (last[0] + attitude[0]),
            0.5 * (last[1] + attitude[1]),
            0.5 * (last[2] + attitude[2]),
        )
        error = self._attitude_error(attitude, command)
        self._watch_line(z, mask, attitude, thrust, error)
        taut = self.line.taut
        q, r = self._noise(attitude, error, dt)
        x_new, p_new, innov = self._step(
            self._x,
            self._p,
            dt,
            self._inputs(flown, thrust, taut),
            self._inputs(attitude, thrust, taut),
            z,
            mask,
            q,
            r,
        )
        if not (np.isfinite(x_new).all() and np.isfinite(p_new).all()):
            self.reset()
            return self._invalid(t, "the filter diverged: restarting on the next sample")
        for i in self.angle_states:
            x_new[i] = math.remainder(float(x_new[i]), 2.0 * math.pi)
        self._x, self._p, self._t_s, self._attitude = x_new, p_new, t, attitude
        self._updates += 1
        return self._publish(t, innov, mask)

    @staticmethod
    def _attitude_error(
        attitude: tuple[float, float, float], command: CommandInput | None
    ) -> float:
        """|attitude setpoint - attitude| [rad] (0 without a command)."""
        if command is not None:
            cr, ct = finite_float(command.roll_rad), finite_float(command.theta_rad)
            if cr is not None and ct is not None:
                return math.hypot(cr - attitude[0], ct - attitude[1])
        return 0.0

    def _watch_line(
        self,
        z: FloatArray,
        mask: FloatArray,
        attitude: tuple[float, float, float],
        thrust_n: float,
        attitude_error_rad: float,
    ) -> None:
        """Taut or slack this sample (`slack.LineWatch`, from the prior estimate and this
        sample's acceleration); the swing restarts from the pull when the line is taut again,
        and an undecided sample's acceleration is masked out (in place)."""
        assert self._x is not None and self._p is not None
        parts = self._line_parts(self._x, z, mask)
        if parts is None:
            return
        accel, bias, force, q_est, qdot_sq = parts
        physics = self.params.physics
        hover = max(float(self._x[self.hover_state]), 0.2 * self.hover0_n)
        made = thrust_n * self.hover0_n / hover
        d = self._thrust_direction3(attitude)
        thrust_force = (made * d[0], made * d[1], made * d[2])
        pull = cable_pull_n(physics, accel, bias, thrust_force, force)
        size = math.sqrt(pull[0] * pull[0] + pull[1] * pull[1] + pull[2] * pull[2])
        if not size < MAX_PULL_N:  # diverging inputs, not a flight: no judgement
            return
        predicted = taut_tension_n(physics, q_est, qdot_sq, thrust_force, force)
        sigma = pull_sigma_n(
            physics, self.tuning.accel_sigma_m_s2, attitude_error_rad, self.slack_tuning
        )
        if self.line.observe(size, predicted, sigma) == "taut":
            angle_sigma = max(self.slack_tuning.reacquired_angle_sigma_rad, sigma / size)
            direction = np.array(pull) / size
            self._reacquire(self._x, self._p, direction, angle_sigma)
        if self.line.pending:  # neither model explains this sample: not fused (`slack`)
            mask[self._accel_index] = 0.0

    def _noise(
        self,
        attitude: tuple[float, float, float],
        error: float,
        dt: float,
    ) -> tuple[FloatArray, FloatArray]:
        """This cycle's noise: the thrust's uncertainty (larger while the attitude loop
        chases a far setpoint, `error` [rad]) added along the thrust to velocities and
        accelerations; while the line is slack, the swing rate's large process noise."""
        tu = self.tuning
        sigma_a = (tu.thrust_sigma_n + tu.thrust_sigma_per_rad_n * error) / (
            self.params.physics.vehicle_mass_kg
        )
        variance = sigma_a**2
        # float by float (a few 2- and 3-vectors: numpy's per-call cost would be most of it)
        q, r = self._q_list.copy(), self._r_list.copy()
        for i, j, d in zip(
            self.velocity_states,
            self.accel_measurements,
            self._thrust_direction(attitude).tolist(),
            strict=True,
        ):
            along = variance * (d * d)
            q[i] += along * dt
            r[j] += along
        if not self.line.taut:
            rate = self.slack_tuning.swing_process_rad_s2**2
            for i in self.swing_rate_states:
                q[i] = rate
        return np.array(q), np.array(r)

    def _initialise(
        self,
        t: float,
        z: FloatArray,
        mask: FloatArray,
        attitude: tuple[float, float, float],
        thrust: float,
    ) -> Estimate:
        start = self._initial(z, mask, attitude, thrust)
        if start is None:
            return self._invalid(t, "waiting for position and velocity")
        x, sigma = start
        self._x, self._p = x, np.diag(sigma**2)
        self._t_s, self._attitude = t, attitude
        self._updates = 1
        return self._publish(t, np.full(z.size, math.nan), mask)

    def _publish(self, t: float, innov: FloatArray, mask: FloatArray) -> Estimate:
        assert self._x is not None and self._p is not None
        sigma = np.sqrt(np.maximum(self._p.diagonal(), 0.0))
        est = self._record(t, self._x, sigma, self._updates, self._innovations(innov, mask))
        if not self.line.taut:
            est = _with(est, line="slack")
        self._last = est
        return est

    def _innovations(self, innov: FloatArray, mask: FloatArray) -> dict[str, float]:
        names = self.measurement_names
        values, fused = innov.tolist(), mask.tolist()
        return {names[i]: values[i] for i in range(len(values)) if fused[i]}

    def _invalid(self, t: float, message: str) -> Estimate:
        base = self._last if self._last is not None else self._invalid_record(t)
        return _with(base, t_s=t, valid=False, updates=self._updates, message=message)


def _with(est: Estimate, **changes: object) -> Estimate:
    return replace(est, **changes)  # type: ignore[arg-type]

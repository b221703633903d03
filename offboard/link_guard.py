"""The end-to-end delay guard: is the link fast enough, does the vehicle follow the model? (pure)

Three measurements, each with a limit; one kept above its limit for `trip_after_s` of
autopilot time trips the guard, and the loop hands the vehicle back to hold (exit DEGRADED):

- **excess telemetry delay**: every bundle carries the autopilot's time (`time_boot_ms`);
  `received wall time - autopilot time` is the clock offset plus the one-way delay. Its
  running minimum over `offset_window_s` estimates the offset plus the smallest delay seen,
  so the difference is the *excess* delay: queueing, a link that slowed down, a stalled
  sender. A constant delay present from the start is invisible to it (no clock can tell a
  constant delay from an offset); the next two catch that. It needs an autopilot clock at
  wall-clock rate (measured over the first 3 s; off otherwise, e.g. `--speed 2`).
- **round trip**: the vehicle answers TIMESYNC requests (sent every `timesync_period_s`); the
  round trip is measured on our clock alone. It bounds the delay our setpoints add.
- **prediction error**: the model (the NMPC's own, with the pitch lag) predicts the next
  bundle from this one and the commands the controller expects to act (the one just sent,
  at once; with delay compensation, those still on their way, as the compensation assumes);
  the error is compared with the measured state.
  A slow link (the command arrives late), a vehicle that does not do what it is told, or a
  wrong model all show here. The measure is the load's angular rate error [rad/s], the
  quantity the damping depends on, smoothed over `error_smoothing_s` (exponential RMS).
  In 3-D (a `StatePredictor3d`: the exact 3-D model in the heading frame, roll and pitch
  lagged) the state is the heading-frame exact state and the measure the cable direction's
  rate error |q_dot - q_dot_predicted| [rad/s], which in the plane is the planar one.

`DelayEstimator` and `RunningMinimum` are small pieces of their own, tested alone.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from slung_load_model import FloatArray

from .controller_api import Command, Command3d
from .state_prediction import Attitude, Segment, StatePredictor, StatePredictor3d


@dataclass(frozen=True)
class GuardConfig:
    """Limits of the delay guard (see the module docstring; docs/faults.md has the measurements)."""

    enabled: bool = True
    max_excess_delay_s: float = 0.1
    max_round_trip_s: float | None = None  # None: ROUND_TRIP_LIMIT_S (compensated or not)
    max_prediction_error_rad_s: float = 0.06
    trip_after_s: float = 1.0  # autopilot seconds a limit must stay exceeded
    offset_window_s: float = 30.0
    timesync_period_s: float = 0.5
    error_smoothing_s: float = 0.5
    round_trip_samples: int = 5  # the median of the newest ones counts
    grace_s: float = 0.5  # no prediction-error judgement right after engagement


# The default round-trip limits [s] without and with the delay compensation: a little above
# the largest round trip with which the damping scenario still settled (docs/faults.md:
# 150 ms without, within 10 % of the clean time; 620 ms with, 3.8 s against 3.05 s; 400 ms
# without and 800 ms with lost the load), with room for a busy machine's own delays.
ROUND_TRIP_LIMIT_S = {False: 0.16, True: 0.7}


class RunningMinimum:
    """The minimum of the values of the last `window_s` (monotonic deque: O(1) amortised)."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self._q: deque[tuple[float, float]] = deque()

    def push(self, t_s: float, value: float) -> float:
        while self._q and self._q[-1][1] >= value:
            self._q.pop()
        self._q.append((t_s, value))
        while self._q[0][0] < t_s - self.window_s:
            self._q.popleft()
        return self._q[0][1]

    def __len__(self) -> int:
        return len(self._q)


class DelayEstimator:
    """Excess one-way delay of telemetry: (received - stamped) above its running minimum.

    Only for an autopilot clock that runs at wall-clock rate (a real autopilot; the plant
    simulator at speed 1): a clock running at another rate (a simulation speed, a slow test
    double) drifts against ours, and its drift would read as delay. The rate is measured over
    the first `calibration_s` of wall time; off by more than `rate_tolerance`, the estimator
    stays at 0 and says so (`clock_rate`, `active`); the round trip still guards the link.
    """

    def __init__(
        self, window_s: float = 30.0, calibration_s: float = 3.0, rate_tolerance: float = 0.02
    ) -> None:
        self._min = RunningMinimum(window_s)
        self.calibration_s = calibration_s
        self.rate_tolerance = rate_tolerance
        self._first: tuple[float, float] | None = None
        self.clock_rate: float | None = None  # autopilot seconds per wall second, once known
        self.excess_s = 0.0
        self.max_excess_s = 0.0

    @property
    def active(self) -> bool:
        rate = self.clock_rate
        return rate is not None and abs(rate - 1.0) <= self.rate_tolerance

    def observe(self, autopilot_s: float, received_wall_s: float) -> float:
        if self._first is None:
            self._first = (autopilot_s, received_wall_s)
        if self.clock_rate is None:
            span = received_wall_s - self._first[1]
            if span >= self.calibration_s:
                self.clock_rate = (autopilot_s - self._first[0]) / span
        offset = received_wall_s - autopilot_s
        self.excess_s = offset - self._min.push(received_wall_s, offset)
        if not self.active:
            self.excess_s = 0.0
        self.max_excess_s = max(self.max_excess_s, self.excess_s)
        return self.excess_s


class _Persistence:
    """How long (autopilot time) a condition has held without a break."""

    def __init__(self) -> None:
        self.since_s: float | None = None

    def update(self, t_s: float, exceeded: bool) -> float:
        if not exceeded:
            self.since_s = None
            return 0.0
        if self.since_s is None:
            self.since_s = t_s
        return t_s - self.since_s


@dataclass(frozen=True)
class GuardStats:
    max_excess_delay_s: float
    round_trip_s: float | None  # the newest median
    max_round_trip_s: float | None
    max_prediction_error_rad_s: float
    tripped: str  # "" if not


class LinkGuard:
    """Feed it every fresh cycle (`on_cycle`); it returns why to stop, or ""."""

    def __init__(
        self,
        config: GuardConfig,
        predictor: StatePredictor | StatePredictor3d,
        *,
        compensated: bool = False,
    ) -> None:
        self.config = config
        self.max_round_trip_s = (
            config.max_round_trip_s
            if config.max_round_trip_s is not None
            else ROUND_TRIP_LIMIT_S[compensated]
        )
        self.predictor = predictor
        self.delay = DelayEstimator(config.offset_window_s)
        self._rtts: deque[float] = deque(maxlen=config.round_trip_samples)
        self.round_trip_s: float | None = None
        self.worst_round_trip_s: float | None = None
        self._pending: tuple[float, FloatArray, float | Attitude, tuple[Segment, ...]] | None = None
        self._error_ms = 0.0  # exponentially smoothed squared error
        self.prediction_error_rad_s = 0.0
        self.max_prediction_error_rad_s = 0.0
        self._t0_s: float | None = None
        self._held = {k: _Persistence() for k in ("delay", "rtt", "model")}
        self.tripped = ""

    def add_round_trips(self, round_trips_s: Iterable[float]) -> None:
        for rtt in round_trips_s:
            self._rtts.append(rtt)
        if self._rtts:
            self.round_trip_s = statistics.median(self._rtts)
            self.worst_round_trip_s = max(self.worst_round_trip_s or 0.0, self.round_trip_s)

    def on_cycle(
        self,
        t_s: float,
        received_wall_s: float,
        x: FloatArray,
        theta_rad: float | Attitude,
        sent: Command | Command3d,
        period_s: float,
        acting: Sequence[Segment] | None = None,
    ) -> str:
        """One fresh bundle (autopilot time `t_s`, state `x`) and the command sent for it.

        In 3-D (a `StatePredictor3d`): `x` the heading-frame exact state, `theta_rad` the
        measured (roll, theta), `sent` a `Command3d`.

        `acting`: the commands the controller expects to act from this bundle's stamp on
        (with delay compensation: those still on their way); default the one sent, at once.
        """
        cfg = self.config
        if self._t0_s is None:
            self._t0_s = t_s
        excess = self.delay.observe(t_s, received_wall_s)
        self._judge_prediction(t_s, x, period_s)
        segments = tuple(acting) if acting else (Segment(0.0, sent),)
        self._pending = (t_s, np.array(x, dtype=float), theta_rad, segments)
        if not cfg.enabled or self.tripped:
            return self.tripped
        checks = (
            ("delay", excess, cfg.max_excess_delay_s,
             f"telemetry arrives {excess * 1e3:.0f} ms later than its best (limit "
             f"{cfg.max_excess_delay_s * 1e3:.0f} ms)"),
            ("rtt", self.round_trip_s or 0.0, self.max_round_trip_s,
             f"the round trip to the vehicle is {(self.round_trip_s or 0.0) * 1e3:.0f} ms "
             f"(limit {self.max_round_trip_s * 1e3:.0f} ms)"),
            ("model", self.prediction_error_rad_s, cfg.max_prediction_error_rad_s,
             f"the vehicle does not follow the model: load rate prediction error "
             f"{self.prediction_error_rad_s:.2f} rad/s (limit "
             f"{cfg.max_prediction_error_rad_s:.2f} rad/s)"),
        )  # fmt: skip
        for key, value, limit, why in checks:
            held = self._held[key].update(t_s, value > limit)
            if value > limit and held >= cfg.trip_after_s - 1e-9:
                self.tripped = f"link degraded: {why} for {held:.1f} s"
                return self.tripped
        return ""

    def _judge_prediction(self, t_s: float, x: FloatArray, period_s: float) -> None:
        if self._pending is None:
            return
        t_prev, x_prev, theta_prev, segments = self._pending
        dt = t_s - t_prev
        if not 0.0 < dt <= 3.0 * period_s or not np.all(np.isfinite(x)):
            return  # a gap: no judgement across it
        if isinstance(self.predictor, StatePredictor3d):
            attitude = theta_prev if isinstance(theta_prev, tuple) else (0.0, theta_prev)
            x_pred, _ = self.predictor.predict(x_prev, attitude, segments, dt)
        else:
            pitch = theta_prev[1] if isinstance(theta_prev, tuple) else theta_prev
            x_pred, _ = self.predictor.predict(x_prev, pitch, segments, dt)
        err = self.predictor.load_rate_error(x, x_pred)
        if not math.isfinite(err):
            return
        a = min(1.0, dt / self.config.error_smoothing_s)
        self._error_ms += a * (err * err - self._error_ms)
        if self._t0_s is not None and t_s - self._t0_s < self.config.grace_s:
            return
        self.prediction_error_rad_s = math.sqrt(self._error_ms)
        self.max_prediction_error_rad_s = max(
            self.max_prediction_error_rad_s, self.prediction_error_rad_s
        )

    def stats(self) -> GuardStats:
        return GuardStats(
            max_excess_delay_s=self.delay.max_excess_s,
            round_trip_s=self.round_trip_s,
            max_round_trip_s=self.worst_round_trip_s,
            max_prediction_error_rad_s=self.max_prediction_error_rad_s,
            tripped=self.tripped,
        )

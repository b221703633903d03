"""Known-delay compensation: hand the controller the state the vehicle will be in when the
command it computes reaches it, instead of the state it was in when it was measured (pure).

A bundle stamped t_k reaches us after the downlink delay; the command we compute for it
reaches the vehicle after our compute time and the uplink delay. So the command acts from
t_k + L + c on, where L = downlink + uplink is the link's round trip and c the time from the
bundle's arrival to the send. Until then the vehicle flies the commands already sent: the
one sent at wall time w acts from vehicle time (w - received) + L after t_k. The compensator
keeps those commands (bounded), and predicts the measured state over L + c with the model
(`StatePredictor`) and them.

In 3-D (`DelayCompensator3d`) the same with the 3-D prediction (`StatePredictor3d`): the
heading-frame exact state and the (roll, theta) attitude predicted over L + c with the 3-D
commands already sent; the controller is given the predicted state's swing angles.

Modes (`--delay-compensation`): `off`; `auto`, L = the measured TIMESYNC round trip (median)
and c = the time already spent plus the median solve time; or a fixed end-to-end latency in
ms (L + c given), e.g. a link measured by other means.
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass

from slung_load_model import FloatArray

from .controller_api import Command, Command3d
from .state_prediction import Attitude, Segment, StatePredictor, StatePredictor3d

HISTORY = 64  # commands kept: far more than any latency the guard lets through covers


@dataclass(frozen=True)
class CompensationMode:
    """off, auto, or a fixed end-to-end latency."""

    auto: bool = False
    fixed_s: float | None = None

    @property
    def off(self) -> bool:
        return not self.auto and self.fixed_s is None

    @staticmethod
    def parse(text: str) -> CompensationMode:
        """`auto`, `off` or a latency in ms (ValueError with a one-line reason otherwise)."""
        t = text.strip().lower()
        if t == "auto":
            return CompensationMode(auto=True)
        if t == "off":
            return CompensationMode()
        try:
            ms = float(t.removesuffix("ms"))
        except ValueError:
            raise ValueError(f"expected auto, off or a latency in ms, got {text!r}") from None
        if not 0.0 <= ms <= 2000.0:
            raise ValueError(f"a latency of {ms:g} ms is outside 0..2000 ms")
        return CompensationMode(fixed_s=ms / 1e3)

    def describe(self) -> str:
        if self.auto:
            return "auto (measured round trip + compute time)"
        if self.fixed_s is not None:
            return f"{self.fixed_s * 1e3:g} ms"
        return "off"


class DelayCompensator:
    """The planar compensation (`compensate`); `predictor` None only for the 3-D subclass,
    which predicts with its own (`DelayCompensator3d.compensate3`)."""

    def __init__(self, mode: CompensationMode, predictor: StatePredictor | None) -> None:
        self.mode = mode
        self.predictor = predictor
        self._sent: deque[tuple[float, Command | Command3d]] = deque(maxlen=HISTORY)
        self._solve_s: deque[float] = deque(maxlen=25)
        self.last_horizon_s = 0.0
        self.last_link_s = 0.0  # the link's part of the newest horizon (L)
        self.max_horizon_s = 0.0
        self.compensated = 0

    def note_sent(self, wall_s: float, command: Command | Command3d) -> None:
        self._sent.append((wall_s, command))

    def note_solve(self, solve_s: float) -> None:
        self._solve_s.append(solve_s)

    def horizon_s(self, received_s: float, now_s: float, round_trip_s: float | None) -> float:
        """L + c (see the module docstring); 0 when off or nothing is measured yet."""
        if self.mode.fixed_s is not None:
            return self.mode.fixed_s
        if not self.mode.auto or round_trip_s is None:
            return 0.0
        solve = statistics.median(self._solve_s) if self._solve_s else 0.0
        return round_trip_s + max(0.0, now_s - received_s) + solve

    def compensate(
        self,
        x: FloatArray,
        theta_rad: float,
        received_s: float,
        now_s: float,
        round_trip_s: float | None,
    ) -> tuple[FloatArray, float]:
        """(state, pitch) the next command will meet (the measurement itself when off)."""
        if self.predictor is None:
            raise TypeError("a 3-D compensator: use compensate3")
        plan = self._plan(received_s, now_s, round_trip_s)
        if plan is None:
            return x, theta_rad
        segments, horizon = plan
        return self.predictor.predict(x, theta_rad, segments, horizon)

    def _plan(
        self, received_s: float, now_s: float, round_trip_s: float | None
    ) -> tuple[list[Segment], float] | None:
        """(the commands acting, the horizon) for this cycle, None when not compensating."""
        horizon = self.horizon_s(received_s, now_s, round_trip_s)
        self.last_horizon_s = horizon
        if horizon <= 0.0 or not self._sent:
            return None
        link_s = horizon - max(0.0, now_s - received_s)  # L: the part the link adds
        self.last_link_s = link_s
        self.compensated += 1
        self.max_horizon_s = max(self.max_horizon_s, horizon)
        return self.segments(received_s, link_s, horizon), horizon

    def segments(self, received_s: float, link_s: float, until_s: float) -> list[Segment]:
        """The commands acting on the vehicle from the measured bundle's time on (0 = the
        stamp of the bundle received at wall time `received_s`), up to `until_s`."""
        segments: list[Segment] = []
        for wall_s, cmd in self._sent:
            start = wall_s - received_s + link_s  # when this command reaches the vehicle
            if start <= 0.0:
                segments = [Segment(0.0, cmd)]  # the newest one in effect at the stamp
            elif start < until_s:
                segments.append(Segment(start, cmd))
        if not segments and self._sent:  # every known command acts later: the oldest is best
            segments = [Segment(0.0, self._sent[0][1])]
        return segments


class DelayCompensator3d(DelayCompensator):
    """`DelayCompensator` for a 3-D controller (see the module docstring)."""

    def __init__(self, mode: CompensationMode, predictor: StatePredictor3d) -> None:
        super().__init__(mode, None)
        self.predictor3 = predictor

    def compensate3(
        self,
        x_s3: FloatArray,
        attitude: Attitude,
        received_s: float,
        now_s: float,
        round_trip_s: float | None,
    ) -> tuple[FloatArray, Attitude]:
        """(heading-frame exact state, (roll, theta)) the next command will meet (the
        measurement itself when off)."""
        plan = self._plan(received_s, now_s, round_trip_s)
        if plan is None:
            return x_s3, attitude
        segments, horizon = plan
        return self.predictor3.predict(x_s3, attitude, segments, horizon)

"""Loop timing: telemetry-to-setpoint latency, period jitter and overruns (wall clock).

Per-cycle figures go to `SampleReservoir`s: bounded memory in a long flight, exact
percentiles for up to 65 536 cycles (21.8 min at 50 Hz), estimates after that; the jitter's
standard deviation and maximum stay exact."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .sample_reservoir import SampleReservoir
from .summary import LoopStats


@dataclass
class LoopTimer:
    """Collects one sample per control cycle.

    latency: wall time from receiving the telemetry a cycle acts on to sending its setpoint.
    period: wall time between consecutive setpoints (its deviation from the nominal period
    is the jitter; meaningless in lockstep, where the plant sets the pace).
    overrun: a cycle whose latency exceeded the nominal period (the loop could not keep up).
    Cycles that only re-send the held command because no new telemetry came (`fresh=False`)
    count toward the period but not the latency; they are counted as `resends`.
    """

    period_s: float
    latencies: SampleReservoir = field(default_factory=SampleReservoir)
    intervals: SampleReservoir = field(default_factory=SampleReservoir)
    overruns: int = 0
    skipped_bundles: int = 0
    resends: int = 0
    _last_send_s: float = math.nan

    def record(self, received_s: float, sent_s: float, *, fresh: bool = True) -> float:
        """Record one cycle; returns its latency (telemetry age at send for a re-send)."""
        latency = sent_s - received_s
        if math.isfinite(self._last_send_s):
            self.intervals.append(sent_s - self._last_send_s)
        self._last_send_s = sent_s
        if not fresh:
            self.resends += 1
            return latency
        self.latencies.append(latency)
        if latency > self.period_s:
            self.overruns += 1
        return latency

    @property
    def latencies_s(self) -> list[float]:
        """The kept latencies (every one while `latencies.exact`)."""
        return [float(v) for v in self.latencies.values()]

    @property
    def intervals_s(self) -> list[float]:
        return [float(v) for v in self.intervals.values()]

    def latency_ms(self, q: float) -> float | None:
        if not self.latencies.count:
            return None
        if q >= 100.0:
            return self.latencies.max * 1e3
        return float(np.percentile(self.latencies.values() * 1e3, q))

    def jitter_ms(self) -> tuple[float | None, float | None]:
        """(std, max abs) of the period's deviation from nominal, in ms (exact, streaming)."""
        iv = self.intervals
        if not iv.count or iv.std is None:
            return None, None
        worst = max(abs(iv.max - self.period_s), abs(iv.min - self.period_s))
        return iv.std * 1e3, worst * 1e3

    def stats(self) -> LoopStats:
        return LoopStats(latency_p99_ms=self.latency_ms(99), overruns=self.overruns)

    def describe(self, lockstep: bool) -> str:
        def f(v: float | None) -> str:
            return "n/a" if v is None else f"{v:.2f}"

        std, worst = self.jitter_ms()
        pace = " (lockstep: the plant sets the pace)" if lockstep else ""
        return (
            f"loop: {self.latencies.count} cycles, latency median {f(self.latency_ms(50))} ms "
            f"p99 {f(self.latency_ms(99))} ms max {f(self.latency_ms(100))} ms; period jitter "
            f"std {f(std)} ms max {f(worst)} ms{pace}; {self.overruns} overruns, "
            f"{self.skipped_bundles} superseded telemetry bundles, {self.resends} re-sends "
            "without new telemetry"
        )

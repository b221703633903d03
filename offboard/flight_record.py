"""`FlightRecord`: what the run summary is computed from, in memory bounded by the mission.

The summary's metrics (`slung_load_model.compute_metrics`) need all samples only inside the
metric window (RMS, control effort); outside it they need just a few: the first sample, the
samples with the largest |x - x_ref|, |phi| and |theta_cmd|, the last sample with |phi| above
the settling threshold and the one after it (phi wrapped, as the metrics wrap it), and the
samples of the final span. The record keeps exactly those
(each sample once), so the metrics of the kept samples equal those of the whole flight, while
memory is bounded by (window length + final span) x loop rate samples: for the damping
scenario (window 0..10 s, 50 Hz) at most ~600 rows of 10 floats (~48 kB), however long the
flight. Solve times go to a `SampleReservoir` (exact for up to 65 536 solves).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from slung_load_model import FloatArray
from slung_load_model.layout import S

# compute_metrics' own defaults (what the summary asks for) and its angle wrapping
from slung_load_model.metrics import FINAL_SPAN_S, SETTLE_THRESHOLD_DEG, wrap_deg
from slung_load_model.scenario import MetricWindow

from .sample_reservoir import SampleReservoir

DEFAULT_WINDOW = MetricWindow(0.0, 6.0)
_ROW = 10  # t, state (6), theta_cmd, thrust_cmd, x_ref


def _in_window(t_s: float, window: MetricWindow) -> bool:
    return window.start_s - 1e-9 <= t_s <= window.end_s + 1e-9  # as compute_metrics


@dataclass
class FlightRecord:
    """The samples the summary is computed from (one per cycle that had a usable state),
    bounded: see the module docstring. `add()` per sample; `trajectory()` for the metrics."""

    window: MetricWindow = DEFAULT_WINDOW
    solve_times: SampleReservoir = field(default_factory=SampleReservoir)  # [s]
    failures: int = 0
    hold_cycles: int = 0
    thrust_clamped: int = 0
    samples: int = 0  # every sample added (the kept ones are fewer in a long flight)
    _kept: dict[int, FloatArray] = field(default_factory=dict)  # sample number -> row
    _tail: deque[int] = field(default_factory=deque)  # sample numbers of the final span
    _first: int | None = None
    _maxima: dict[str, tuple[float, int]] = field(default_factory=dict)  # name -> (value, n)
    _last_above: int | None = None
    _after_above: int | None = None
    _rows: dict[int, FloatArray] = field(default_factory=dict)  # final span + special samples

    def add(
        self, t_s: float, x: FloatArray, theta_cmd_rad: float, thrust_cmd_n: float,
        x_ref_m: float,
    ) -> None:  # fmt: skip
        n = self.samples
        self.samples += 1
        row = np.empty(_ROW, dtype=float)
        row[0], row[1:7], row[7], row[8], row[9] = t_s, x, theta_cmd_rad, thrust_cmd_n, x_ref_m
        self._rows[n] = row  # in the final span until it is older than FINAL_SPAN_S
        self._tail.append(n)
        if _in_window(t_s, self.window):
            self._kept[n] = row
        if self._first is None:
            self._first = n
        self._track_max("x", abs(float(x[S.X]) - x_ref_m), n)
        phi_deg = abs(float(wrap_deg(math.degrees(float(x[S.PHI])))))
        self._track_max("phi", phi_deg, n)
        self._track_max("theta", abs(math.degrees(theta_cmd_rad)), n)
        if self._last_above is not None and self._after_above is None:
            self._after_above = n
        if phi_deg >= SETTLE_THRESHOLD_DEG:
            old_above, old_after = self._last_above, self._after_above
            self._last_above, self._after_above = n, None
            for k in (old_above, old_after):
                if k is not None:
                    self._release(k)
        while self._tail and self._rows[self._tail[0]][0] < t_s - FINAL_SPAN_S - 1e-9:
            self._release(self._tail.popleft())

    def _track_max(self, name: str, value: float, n: int) -> None:
        old = self._maxima.get(name)
        if old is None or value > old[0]:
            self._maxima[name] = (value, n)
            if old is not None:
                self._release(old[1])

    def _needed(self, k: int) -> bool:
        """Sample k is still needed: in the final span or one of the special samples."""
        if self._tail and k >= self._tail[0]:
            return True
        if any(k == n for _, n in self._maxima.values()):
            return True
        return k in (self._first, self._last_above, self._after_above)

    def _release(self, k: int) -> None:
        if not self._needed(k):
            self._rows.pop(k, None)

    def trajectory(self) -> FloatArray:
        """The kept samples, in order: (n, 10) rows of t, state (6), theta_cmd, thrust_cmd,
        x_ref. Their metrics equal the whole flight's."""
        rows = {**self._rows, **self._kept}
        if not rows:
            return np.empty((0, _ROW), dtype=float)
        return np.array([rows[k] for k in sorted(rows)], dtype=float)

    @property
    def kept_samples(self) -> int:
        return len(self._rows.keys() | self._kept.keys())

    @property
    def solve_times_s(self) -> list[float]:
        """The kept solve times (every one for up to 65 536 solves)."""
        return self.solve_times.values().tolist()

    @property
    def t_s(self) -> list[float]:
        """Times of the kept samples (all samples of a flight within the metric window)."""
        return self.trajectory()[:, 0].tolist()

    def state_array(self) -> FloatArray:
        return self.trajectory()[:, 1:7].reshape(-1, 6)

    @property
    def theta_cmd_rad(self) -> list[float]:
        return self.trajectory()[:, 7].tolist()

    @property
    def thrust_cmd_n(self) -> list[float]:
        return self.trajectory()[:, 8].tolist()

    @property
    def x_ref_m(self) -> list[float]:
        return self.trajectory()[:, 9].tolist()

"""`FlightRecord3d`: what a 3-D flight's summary is computed from, in memory bounded by the
mission (the 3-D twin of `flight_record.FlightRecord`).

The 3-D metrics (`slung_load_model.compute_metrics3`) need every sample only inside the metric
window (`rms_xy_m`, `max_swing_deg` and the planar projection's RMS and control effort);
outside it they need just a few: the first sample, the samples with the largest |x - x_ref|
(the planar projection's), |phi_x| (wrapped) and |theta_cmd|, for each of the two settle times
(the planar projection's phi_x and the 3-D swing magnitude) the last sample at or above the
threshold and the one after it, and the samples of the final span. The record keeps exactly
those (each once), so the metrics of the kept rows equal those of the whole flight, while
memory is bounded by (window length + final span) x loop rate rows of 16 floats: for
damping_3d (window 0..10 s, 50 Hz) at most ~610 rows (~78 kB), however long the flight.

The reference is the mission's at each sample's time (`reference3`, the same function the
summary evaluates on the kept rows' times), so the record needs no reference column.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from slung_load_model import FloatArray
from slung_load_model.layout3d import P3, S3, exact_to_angles, swing_magnitude_rad
from slung_load_model.metrics import FINAL_SPAN_S, SETTLE_THRESHOLD_DEG, wrap_deg
from slung_load_model.scenario import MetricWindow

from .controller_api import Command3d

ROW3 = 1 + 12 + 3  # t, the exact state (S3), the roll / theta / thrust commands
ReferenceFn = Callable[[FloatArray], tuple[FloatArray, FloatArray]]


def _in_window(t_s: float, window: MetricWindow) -> bool:
    return window.start_s - 1e-9 <= t_s <= window.end_s + 1e-9  # as compute_metrics


def _hover_origin(times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
    n = np.asarray(times_s, dtype=float).reshape(-1).size
    return np.zeros((n, 3)), np.zeros((n, 3))


@dataclass
class _SettleTracker:
    """The last sample at or above the settle threshold and the one after it."""

    last_above: int | None = None
    after_above: int | None = None


@dataclass
class FlightRecord3d:
    """Usable samples of a 3-D flight (t, exact state in the model frame, mission-anchored,
    the command), bounded: see the module docstring. `add()` per sample; `array()` for the
    metrics (the kept rows, in order)."""

    window: MetricWindow
    reference3: ReferenceFn = _hover_origin  # positions (n, 3), velocities (n, 3) at times
    samples: int = 0  # every sample added (the kept ones are fewer in a long flight)
    _rows: dict[int, FloatArray] = field(default_factory=dict)  # the final span + specials
    _kept: dict[int, FloatArray] = field(default_factory=dict)  # the metric window
    _tail: deque[int] = field(default_factory=deque)
    _first: int | None = None
    _maxima: dict[str, tuple[float, int]] = field(default_factory=dict)
    _settle: dict[str, _SettleTracker] = field(default_factory=dict)

    def add(self, t_s: float, x_s3: FloatArray, cmd: Command3d) -> None:
        n = self.samples
        self.samples += 1
        row = np.empty(ROW3, dtype=float)
        row[0], row[1:13] = t_s, x_s3
        row[13:16] = cmd.roll_rad, cmd.theta_rad, cmd.thrust_n
        self._rows[n] = row
        self._tail.append(n)
        if _in_window(t_s, self.window):
            self._kept[n] = row
        if self._first is None:
            self._first = n
        p_ref, _ = self.reference3(np.array([t_s]))
        angles = exact_to_angles(row[1:13])
        self._track_max("x", abs(float(angles[P3.X]) - float(p_ref[0][0])), n)
        phi_deg = abs(float(wrap_deg(math.degrees(float(angles[P3.PHI_X])))))
        self._track_max("phi", phi_deg, n)
        self._track_max("theta", abs(math.degrees(cmd.theta_rad)), n)
        swing = math.degrees(swing_magnitude_rad(row[1 + S3.QX : 1 + S3.QZ + 1]))
        self._track_settle("phi", phi_deg, n)
        self._track_settle("swing", abs(float(wrap_deg(swing))), n)
        while self._tail and self._rows[self._tail[0]][0] < t_s - FINAL_SPAN_S - 1e-9:
            self._release(self._tail.popleft())

    def _track_max(self, name: str, value: float, n: int) -> None:
        old = self._maxima.get(name)
        if old is None or value > old[0]:
            self._maxima[name] = (value, n)
            if old is not None:
                self._release(old[1])

    def _track_settle(self, name: str, value_deg: float, n: int) -> None:
        tr = self._settle.setdefault(name, _SettleTracker())
        if tr.last_above is not None and tr.after_above is None:
            tr.after_above = n
        if value_deg >= SETTLE_THRESHOLD_DEG:
            old = (tr.last_above, tr.after_above)
            tr.last_above, tr.after_above = n, None
            for k in old:
                if k is not None:
                    self._release(k)

    def _needed(self, k: int) -> bool:
        """Sample k is still needed: in the final span or one of the special samples."""
        if self._tail and k >= self._tail[0]:
            return True
        if any(k == n for _, n in self._maxima.values()):
            return True
        if any(k in (tr.last_above, tr.after_above) for tr in self._settle.values()):
            return True
        return k == self._first

    def _release(self, k: int) -> None:
        if not self._needed(k):
            self._rows.pop(k, None)

    def array(self) -> FloatArray:
        """The kept rows, in order: (n, 16) rows of t, the exact state (12), roll, theta,
        thrust commands. Their metrics equal the whole flight's."""
        rows = {**self._rows, **self._kept}
        if not rows:
            return np.empty((0, ROW3), dtype=float)
        return np.array([rows[k] for k in sorted(rows)], dtype=float).reshape(-1, ROW3)

    @property
    def kept_samples(self) -> int:
        return len(self._rows.keys() | self._kept.keys())

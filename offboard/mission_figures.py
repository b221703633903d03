"""Figures of a whole mission that the paper's metrics do not give (for `tools/mission.py`).

- `step_overshoot_m`: how far the vehicle went past the final reference, in the direction of
  the step (0 if it never did); the metrics' max |x error| is the step itself.
  `step_overshoot3_m` is the same in 3-D, axis by axis: the largest overshoot in any axis
  the step moved along (a 2 m North + 2 m East step: past North or past East).
- `swing_before_takeover_deg`: the largest swing over the last half pendulum period before
  the controller took over (its amplitude then; the `swing` mission's excitation must leave
  >= 30 deg).

Pure functions of the recorded trajectory (t, x, phi, x_ref).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike


def step_overshoot_m(t_s: ArrayLike, x_m: ArrayLike, x_ref_m: ArrayLike) -> float | None:
    """Overshoot past the final reference after it was reached (None: no step, no samples)."""
    t, x, ref = (np.asarray(a, dtype=float) for a in (t_s, x_m, x_ref_m))
    if t.size == 0:
        return None
    final, first = float(ref[-1]), float(ref[0])
    if final == first:
        return None
    direction = math.copysign(1.0, final - first)
    after = ref == final
    return max(0.0, float(np.max(direction * (x[after] - final))))


def step_overshoot3_m(t_s: ArrayLike, p_m: ArrayLike, p_ref_m: ArrayLike) -> float | None:
    """`step_overshoot_m` of 3-D positions (n, 3) against 3-D references (n, 3): in each axis
    the step moved along (North, West, up), how far the vehicle went past the final
    reference once it was in force; the largest of them (None: no step, no samples). Per
    axis, not along the step's diagonal: a vehicle that runs past North while it lags in
    East has overshot, even if its projection on the diagonal has not."""
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(p_m, dtype=float).reshape(-1, 3)
    ref = np.asarray(p_ref_m, dtype=float).reshape(-1, 3)
    if t.size == 0:
        return None
    per_axis = [
        step_overshoot_m(t, p[:, axis], ref[:, axis])
        for axis in range(3)
        if ref[-1, axis] != ref[0, axis]
    ]
    values = [v for v in per_axis if v is not None]
    return max(values) if values else None


def swing_before_takeover_deg(
    t_s: ArrayLike, phi_rad: ArrayLike, takeover_s: float, period_s: float
) -> float | None:
    t, phi = np.asarray(t_s, dtype=float), np.asarray(phi_rad, dtype=float)
    sel = (t >= takeover_s - 0.5 * period_s) & (t <= takeover_s)
    if not np.any(sel):
        return None
    return float(np.degrees(np.max(np.abs(phi[sel]))))


class SwingAtTakeover:
    """`swing_before_takeover_deg` live, from the states the excitation sees (the flight
    record keeps only the metric window, which starts at the takeover)."""

    def __init__(self, takeover_s: float, period_s: float) -> None:
        self.takeover_s = takeover_s
        self.period_s = period_s
        self.max_abs_phi_rad: float | None = None

    def observe(self, t_s: float, phi_rad: float) -> None:
        if self.takeover_s - 0.5 * self.period_s <= t_s <= self.takeover_s and math.isfinite(
            phi_rad
        ):
            self.max_abs_phi_rad = max(self.max_abs_phi_rad or 0.0, abs(phi_rad))

    @property
    def deg(self) -> float | None:
        return None if self.max_abs_phi_rad is None else math.degrees(self.max_abs_phi_rad)

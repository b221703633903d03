"""Figures of a whole mission that the paper's metrics do not give (for `tools/mission.py`).

- `step_overshoot_m`: how far the vehicle went past the final reference, in the direction of
  the step (0 if it never did); the metrics' max |x error| is the step itself.
- `swing_before_takeover_deg`: the largest swing over the last pendulum period before the
  controller took over (the `swing` mission's excitation must leave >= 30 deg).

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


def swing_before_takeover_deg(
    t_s: ArrayLike, phi_rad: ArrayLike, takeover_s: float, period_s: float
) -> float | None:
    t, phi = np.asarray(t_s, dtype=float), np.asarray(phi_rad, dtype=float)
    sel = (t >= takeover_s - period_s) & (t <= takeover_s)
    if not np.any(sel):
        return None
    return float(np.degrees(np.max(np.abs(phi[sel]))))

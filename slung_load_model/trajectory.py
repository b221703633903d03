"""Analytic reference trajectories of the 3-D scenarios (a scenario file's `[trajectory]`).

A trajectory gives the position (n, 3) [m] and velocity (n, 3) [m/s] in the 3-D model frame
(x North, y West, z up; `layout3d`) at scenario times (0 = start of offboard control), the
form of `offboard.controller_api.TrajectoryFn`. The velocity is the exact time derivative of
the position, so a controller tracking both is consistent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .layout import FloatArray

TRAJECTORY_KINDS = ("lemniscate",)


@dataclass(frozen=True)
class Lemniscate:
    """Gerono's lemniscate (a figure eight) at constant height, one lap per period:

        s(t) = (a sin(w t), (a / 2) sin(2 w t), 0),   w = 2 pi / period

    in a frame whose first axis (the long one, half-width a) points along `axis_rad` (model
    frame: from North toward West), centred on `centre_m`. At t = 0 it is at the centre,
    moving along (a w, a w) in that frame: the centre is the crossing of the eight."""

    half_width_m: float
    period_s: float
    centre_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_rad: float = 0.0

    @property
    def omega_rad_s(self) -> float:
        return 2.0 * math.pi / self.period_s

    def __call__(self, times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        t = np.asarray(times_s, dtype=float).reshape(-1)
        a, w = self.half_width_m, self.omega_rad_s
        along, across = a * np.sin(w * t), 0.5 * a * np.sin(2.0 * w * t)
        v_along, v_across = a * w * np.cos(w * t), a * w * np.cos(2.0 * w * t)
        c, s = math.cos(self.axis_rad), math.sin(self.axis_rad)
        centre = np.asarray(self.centre_m, dtype=float)
        p = np.column_stack(
            [centre[0] + c * along - s * across, centre[1] + s * along + c * across,
             np.full(t.size, centre[2])]
        )  # fmt: skip
        v = np.column_stack([c * v_along - s * v_across, s * v_along + c * v_across, 0.0 * t])
        return p, v

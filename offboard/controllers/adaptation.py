"""Online cable-length estimate: recursive least squares on the swing equation.

The load hangs from the vehicle on a rigid cable, so whatever the masses, the swing obeys the
kinematics of a pendulum on an accelerating pivot (docs/model.md §1; the EXACT and the
SIMPLIFIED model share it):

    l (omega_dot + alpha omega) = -(g + a_z) sin(phi) - a_x cos(phi)

with (a_x, a_z) the vehicle's acceleration and alpha the swing damping. It is linear in
theta = 1 / l:

    y = omega_dot + alpha omega = theta h,     h = -((g + a_z) sin(phi) + a_x cos(phi))

Each sample of the state (x, z, vx, vz, phi, omega), as the controller receives it, gives
omega_dot, a_x and a_z by central differences over the previous and the next sample (the
estimate lags one sample), and the regression is updated by scalar recursive least squares
with a forgetting factor. A sample updates it only when the swing excites it
(|h| >= `min_regressor_m_s2`, i.e. the load a few degrees off the vertical): at rest the
estimate holds. The estimate is clipped to [`min_fraction`, `max_fraction`] x the nominal.
Pure: no clock, no I/O; `reset()` goes back to the nominal length.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from slung_load_model import FloatArray, S
from slung_load_model.params import Physics


@dataclass(frozen=True)
class CableEstimatorSettings:
    """forgetting: RLS forgetting factor per update (1 = none; 0.998 forgets over ~500
    updates, 10 s of swing at 50 Hz). prior_samples: the nominal length counts as this many
    samples of regressor `min_regressor_m_s2` (small: the first swing decides).
    min_regressor_m_s2: |h| below which a sample is not used (g sin 3 deg ~ 0.51 m/s^2).
    max_gap_s: samples further apart than this (a pause, a restart) are not differenced."""

    forgetting: float = 0.998
    prior_samples: float = 1.0
    min_regressor_m_s2: float = 0.5
    min_fraction: float = 0.5
    max_fraction: float = 2.0
    max_gap_s: float = 0.1


@dataclass(frozen=True)
class _Sample:
    t_s: float
    vx_m_s: float
    vz_m_s: float
    phi_rad: float
    omega_rad_s: float


class CableLengthEstimator:
    """RLS on theta = 1 / l from successive states; `update(t, x)` returns the estimate [m]."""

    def __init__(self, physics: Physics, settings: CableEstimatorSettings | None = None) -> None:
        self.nominal_m = physics.cable_length_m
        self.gravity_m_s2 = physics.gravity_m_s2
        self.damping_per_s = physics.swing_damping_per_s
        self.settings = settings or CableEstimatorSettings()
        self._window: deque[_Sample] = deque(maxlen=3)
        self.reset()

    def reset(self) -> None:
        self._window.clear()
        self._theta = 1.0 / self.nominal_m
        h0 = self.settings.min_regressor_m_s2
        self._p = 1.0 / (self.settings.prior_samples * h0 * h0)  # the prior's variance
        self.updates = 0

    @property
    def estimate_m(self) -> float:
        lo = self.settings.min_fraction * self.nominal_m
        hi = self.settings.max_fraction * self.nominal_m
        return float(min(max(1.0 / self._theta, lo), hi)) if self._theta > 0 else hi

    def update(self, t_s: float, x: FloatArray) -> float:
        """Take the state at t_s; return the current estimate (the nominal until the swing
        has excited the regression). Non-finite samples are ignored."""
        xv = np.asarray(x, dtype=float).reshape(-1)
        sample = _Sample(
            float(t_s), float(xv[S.VX]), float(xv[S.VZ]), float(xv[S.PHI]), float(xv[S.OMEGA])
        )
        if not all(math.isfinite(v) for v in (sample.t_s, sample.vx_m_s, sample.vz_m_s,
                                               sample.phi_rad, sample.omega_rad_s)):  # fmt: skip
            return self.estimate_m
        if self._window and not 0.0 < sample.t_s - self._window[-1].t_s <= self.settings.max_gap_s:
            self._window.clear()  # out of order, or a gap: start the differences again
        self._window.append(sample)
        if len(self._window) == 3:
            self._learn(*self._window)
        return self.estimate_m

    def _learn(self, before: _Sample, mid: _Sample, after: _Sample) -> None:
        dt = after.t_s - before.t_s
        ax = (after.vx_m_s - before.vx_m_s) / dt
        az = (after.vz_m_s - before.vz_m_s) / dt
        omega_dot = (after.omega_rad_s - before.omega_rad_s) / dt
        h = -((self.gravity_m_s2 + az) * math.sin(mid.phi_rad) + ax * math.cos(mid.phi_rad))
        if abs(h) < self.settings.min_regressor_m_s2:
            return
        y = omega_dot + self.damping_per_s * mid.omega_rad_s
        lam = self.settings.forgetting
        gain = self._p * h / (lam + h * self._p * h)
        self._theta += gain * (y - h * self._theta)
        self._p = (self._p - gain * h * self._p) / lam
        self.updates += 1

"""ArduCopter's throttle: what the motors make of it, and the hover throttle it learns.

- The motors: thrust is proportional to throttle (0..1), with the true hover throttle of the
  loaded vehicle `hover_throttle` (a property of the airframe; ArduCopter SITL with a 0.5 kg
  payload hovered at 0.424): T = throttle x (M + m) g / hover_throttle. So the vehicle alone
  (the line slack) hovers at hover_throttle x M / (M + m).
- Angle boost (ATC_ANGLE_BOOST, on by default): with GUID_OPTIONS bit 3 the thrust field is
  a throttle, and ArduCopter divides it by the cosine of the tilt (at most 1 / 0.1) so that
  the vertical thrust does not drop in a lean; a client must not divide by it again.
- MOT_THST_HOVER is ArduCopter's estimate of the hover throttle, learned in flight
  (MOT_HOVER_LEARN 2: learn and keep) by a first-order filter with a 10 s time constant on
  the throttle applied, only while armed, airborne, not in a manual-throttle mode, nearly
  level (roll and pitch within 5 deg) and nearly still vertically (|vz| < 0.6 m/s). It
  starts at its default 0.35 (near the vehicle's hover without the payload), so with the
  payload it lags the true value for tens of seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .params import ParamSpec, ParamStore

DEFAULT_HOVER_THROTTLE = 0.424  # ArduCopter SITL with its 0.5 kg payload (measured)
HOVER_LEARN_TC_S = 10.0
HOVER_LEARN_MAX_TILT_RAD = math.radians(5.0)
HOVER_LEARN_MAX_VZ_M_S = 0.6
MIN_BOOST_COS = 0.1
HOVER_LIMITS = (0.125, 0.6875)  # MOT_THST_HOVER's range

SPECS = (
    ParamSpec("MOT_HOVER_LEARN", 2, 0, 2, integer=True,
              description="learn the hover throttle: 0 no, 1 learn, 2 learn and keep"),
    ParamSpec("ATC_ANGLE_BOOST", 1, 0, 1, integer=True,
              description="divide the throttle by the tilt's cosine (thrust-is-thrust too)"),
)  # fmt: skip


@dataclass(frozen=True)
class ThrottleMap:
    """Throttle <-> thrust of the motors (see the module docstring)."""

    newton_per_throttle: float

    @classmethod
    def from_hover(cls, hover_thrust_n: float, hover_throttle: float) -> ThrottleMap:
        return cls(hover_thrust_n / hover_throttle)

    def thrust_n(self, throttle: float, tilt_rad: float, boost: bool) -> float:
        """The thrust the motors make of `throttle`, with ArduCopter's angle boost."""
        out = min(max(throttle, 0.0), 1.0)
        if boost:
            out = min(1.0, out / max(math.cos(tilt_rad), MIN_BOOST_COS))
        return out * self.newton_per_throttle

    def throttle_of(self, thrust_n: float) -> float:
        """The motor throttle that makes `thrust_n` (after the boost)."""
        return thrust_n / self.newton_per_throttle


class HoverLearner:
    """MOT_THST_HOVER, learned as ArduCopter learns it (see the module docstring)."""

    def __init__(self, store: ParamStore) -> None:
        self.store = store
        self._last_s: float | None = None

    def update(
        self,
        now_s: float,
        motor_throttle: float,
        tilt_rad: float,
        vz_m_s: float,
        learning: bool,
    ) -> None:
        """`learning`: armed, airborne and not in a manual-throttle mode."""
        last, self._last_s = self._last_s, now_s
        if last is None or not learning or self.store.get("MOT_HOVER_LEARN") < 1:
            return
        dt = now_s - last
        if dt <= 0 or abs(tilt_rad) > HOVER_LEARN_MAX_TILT_RAD:
            return
        if abs(vz_m_s) > HOVER_LEARN_MAX_VZ_M_S:
            return
        hover = self.store.get("MOT_THST_HOVER")
        hover += dt / (dt + HOVER_LEARN_TC_S) * (motor_throttle - hover)
        lo, hi = HOVER_LIMITS
        self.store.set("MOT_THST_HOVER", min(max(hover, lo), hi))

"""The hover throttle as the vehicle really needs it, measured in flight.

The autopilot's hover-throttle parameter (ArduCopter MOT_THST_HOVER, PX4 MPC_THR_HOVER) is a
learned or configured value; with a payload it lags the real one (ArduCopter SITL with 0.5 kg:
0.39 read, 0.424 flown). So it is not trusted: while the vehicle hovers under its own
position control after the take-off, the throttle it reports applying (ATTITUDE_TARGET
`thrust`, else VFR_HUD `throttle`) is averaged over the samples taken at a steady hover
(vertical speed and tilt small), and that mean is the hover throttle the thrust scale maps
(M + m) g to. Too few steady samples (a vehicle that reports no applied throttle): the
parameter, said so.

"Steady" is not "unaccelerated": right after the take-off the vehicle still settles its climb
(ArduCopter's flavour: from 3.10 m, +0.08 m/s, down to 3.05 m, -0.04 m/s over the 2.3 s
window), and a vehicle slowing a climb flies below its hover throttle. Averaged as it was,
that read 0.421 for a true 0.424 (-0.7 %: 0.35 N too little thrust, which sank the open-loop
excitation of the `swing` mission by 1.3 m). So the mean is corrected by the mean vertical
acceleration a over the samples (the slope of their vertical speed against time):
hover = mean throttle x g / (g + a), the thrust that made (M + m)(g + a) scaled to g.

Pure: samples in, a `HoverCalibration` out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STEADY_SPEED_M_S = 0.15  # |vertical speed| below this counts as a steady hover
GRAVITY_M_S2 = 9.81  # the model's (slung_load_model params.toml)
MAX_CORRECTION = 0.05  # an acceleration correction larger than this is not a hover: not applied
STEADY_TILT_RAD = math.radians(5.0)
MIN_SAMPLES = 10
THROTTLE_RANGE = (0.05, 0.95)  # a mean outside this is not a hover


@dataclass(frozen=True)
class HoverCalibration:
    """The hover throttle flown (or the parameter's, when nothing could be measured)."""

    hover_throttle: float
    source: str  # "measured" or the parameter's name / "--hover-thrust"
    samples: int  # steady samples averaged (0 when not measured)
    spread: float  # their standard deviation (0 when not measured)
    parameter_name: str
    parameter_value: float | None
    reported_by: str  # the message the throttle came from ("" when not measured)
    accel_m_s2: float = 0.0  # the mean vertical acceleration corrected for (0: none)

    @property
    def measured(self) -> bool:
        return self.source == "measured"

    def describe(self) -> str:
        param = "unreadable" if self.parameter_value is None else f"{self.parameter_value:.3f}"
        if not self.measured:
            return (
                f"hover throttle {self.hover_throttle:.3f} from {self.source} (not measured: "
                f"{self.samples} steady samples of the applied throttle; {self.parameter_name} "
                f"{param})"
            )
        diff = (
            ""
            if self.parameter_value is None
            else f", {100 * (self.hover_throttle / self.parameter_value - 1):+.1f} % vs it"
        )
        accel = (
            f", corrected for a mean vertical acceleration of {self.accel_m_s2:+.3f} m/s^2"
            if self.accel_m_s2
            else ""
        )
        return (
            f"hover throttle {self.hover_throttle:.3f} measured in flight ({self.samples} "
            f"steady samples of {self.reported_by}, spread {self.spread:.3f}{accel}); "
            f"{self.parameter_name} reads {param}{diff}"
        )

    def to_dict(self) -> dict[str, object]:
        return {
            "hover_throttle": self.hover_throttle,
            "source": self.source,
            "samples": self.samples,
            "spread": self.spread,
            "parameter_name": self.parameter_name,
            "parameter_value": self.parameter_value,
            "reported_by": self.reported_by,
            "accel_m_s2": self.accel_m_s2,
        }


class HoverThrottleMeter:
    """Collects the applied throttle at steady hover; `result()` the calibration."""

    def __init__(self, gravity_m_s2: float = GRAVITY_M_S2) -> None:
        self.gravity_m_s2 = gravity_m_s2
        self.values: list[float] = []
        self.times_s: list[float] = []
        self.speeds_m_s: list[float] = []
        self.rejected = 0
        self.reported_by = ""

    def add(
        self,
        throttle: float,
        vz_m_s: float,
        tilt_rad: float,
        reported_by: str,
        t_s: float | None = None,
    ) -> bool:
        """One applied-throttle sample with the vertical speed (z up) and tilt of its moment
        and, for the acceleration correction, its time (None: no correction); True if it
        counted as a steady hover."""
        steady = (
            math.isfinite(throttle)
            and abs(vz_m_s) < STEADY_SPEED_M_S
            and abs(tilt_rad) < STEADY_TILT_RAD
        )
        if not steady:
            self.rejected += 1
            return False
        self.values.append(throttle)
        if t_s is not None and math.isfinite(t_s):
            self.times_s.append(t_s)
            self.speeds_m_s.append(vz_m_s)
        self.reported_by = reported_by
        return True

    def mean_accel_m_s2(self) -> float:
        """The samples' mean vertical acceleration: the least-squares slope of their vertical
        speed against time (0 without timed samples spanning at least 0.5 s)."""
        if len(self.times_s) < MIN_SAMPLES or len(self.times_s) != len(self.values):
            return 0.0
        t = np.asarray(self.times_s)
        if t.max() - t.min() < 0.5:
            return 0.0
        slope = float(np.polyfit(t - t.mean(), np.asarray(self.speeds_m_s), 1)[0])
        return slope if math.isfinite(slope) else 0.0

    def result(
        self,
        parameter_name: str,
        parameter_value: float | None,
        *,
        override: float | None = None,
    ) -> HoverCalibration | None:
        """The measured calibration; else `override` (--hover-thrust), else the parameter's;
        None if there is nothing at all."""
        n = len(self.values)
        if override is not None:
            return HoverCalibration(
                override,
                "--hover-thrust",
                n,
                0.0,
                parameter_name,
                parameter_value,
                self.reported_by,
            )
        if n >= MIN_SAMPLES:
            mean = float(np.mean(self.values))
            accel = self.mean_accel_m_s2()
            factor = self.gravity_m_s2 / (self.gravity_m_s2 + accel)
            if abs(factor - 1.0) > MAX_CORRECTION:
                accel, factor = 0.0, 1.0
            if THROTTLE_RANGE[0] < mean < THROTTLE_RANGE[1]:
                return HoverCalibration(
                    mean * factor,
                    "measured",
                    n,
                    float(np.std(self.values)),
                    parameter_name,
                    parameter_value,
                    self.reported_by,
                    accel,
                )
        if parameter_value is None:
            return None
        return HoverCalibration(
            parameter_value, parameter_name, n, 0.0, parameter_name, parameter_value, ""
        )

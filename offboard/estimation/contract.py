"""The contract every state estimator honours (docs/estimation.md).

An estimator is pure, like a controller: `update(t_s, measurement, command)` takes what any
autopilot sends (attitude, local position and velocity, acceleration where the autopilot
streams it) and the command the offboard process has been flying since the previous update,
and returns an `Estimate` of the model state (the load's direction and rate included), the
hover thrust and the external force on the vehicle. It holds no sockets, clocks or loggers;
`update()` never raises: a NaN, a missing part or a time that goes backwards is skipped or
restarts the filter, and the estimate says so (`Estimate.valid`, `Estimate.message`).

Frames: the model frame of `slung_load_model.layout3d` (x North, y West, z up; planar
estimators read the plane y = 0), attitude as (roll, theta) in the heading frame
(`slung_load_model.layout3d`: theta + = nose down). A measurement part that is missing is
None; a part with a non-finite entry counts as missing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from slung_load_model import FloatArray


@dataclass(frozen=True)
class Measurement:
    """One telemetry sample, model frame (x North, y West, z up), SI units.

    - `roll_rad`, `theta_rad`, `yaw_rad`: the autopilot's attitude estimate (theta: + = nose
      down; yaw: the model's, from North toward West; the planar filter ignores roll and yaw).
    - `p_m`, `v_m_s`: local position and velocity (3 each; planar: y = 0).
    - `accel_m_s2`: the vehicle's acceleration (gravity removed), e.g. HIGHRES_IMU's specific
      force turned into the model frame with the attitude plus gravity
      (`specific_force_frd_to_accel`); None where the autopilot streams no IMU (the filter
      then runs on position and velocity alone, `Estimator` says how it copes).
    - `load_q`: the cable direction (unit, vehicle to load) from a load sensor, or None.
    - `load_p_m`: the payload's own position (ArduPilot's payload system, a LOAD message), or
      None; fused as a cable direction when present.
    """

    roll_rad: float | None = 0.0
    theta_rad: float | None = 0.0
    yaw_rad: float | None = 0.0  # model yaw, from North toward West
    p_m: FloatArray | None = None
    v_m_s: FloatArray | None = None
    accel_m_s2: FloatArray | None = None
    load_q: FloatArray | None = None
    load_p_m: FloatArray | None = None


@dataclass(frozen=True)
class CommandInput:
    """The command flown since the previous update: attitude setpoint and collective thrust
    [N] as the controller meant it (before the autopilot's hover-throttle scaling)."""

    roll_rad: float
    theta_rad: float
    thrust_n: float


@dataclass(frozen=True)
class Estimate:
    """What an estimator believes at `t_s`.

    `x` is the controller's state: planar `S` (6: x, z, vx, vz, phi, omega) or 3-D `P3` (10),
    `x_sigma` its one-sigma uncertainty. `hover_thrust_n` is the thrust, in the controller's
    command units, that holds vehicle and load still (so it tracks the mass: a payload picked
    up or dropped, a wrong hover throttle); `force_n` the horizontal external force on the
    vehicle (planar: (Fx,), 3-D: (Fx, Fy)) [N]. A vertical external force cannot be told
    from a weight change and is part of the hover thrust. `accel_bias_m_s2`: the estimated
    accelerometer bias (model frame). `disturbance` is what the controllers' prediction
    takes (`slung_load_model.layout.D` or `layout3d.D3`): the force and the hover thrust's
    shortfall, each shrunk by its significance (`disturbance_gate`). `line`: "taut", or
    "slack" while the filter sees the cable pull nothing (`offboard.estimation.slack`).
    `innovations` names the measurements this update fused.
    """

    t_s: float
    x: FloatArray
    x_sigma: FloatArray
    hover_thrust_n: float
    hover_thrust_sigma_n: float
    force_n: FloatArray
    force_sigma_n: FloatArray
    accel_bias_m_s2: FloatArray
    disturbance: FloatArray
    valid: bool
    updates: int = 0
    message: str = ""
    innovations: dict[str, float] = field(default_factory=dict)
    line: str = "taut"


@runtime_checkable
class Estimator(Protocol):
    """`update(t_s, measurement, command) -> Estimate`; `reset()`. See the module docstring.

    `command` is the command flown since the previous update (None before the first one:
    level, hover thrust is assumed).
    """

    name: str

    def update(
        self, t_s: float, measurement: Measurement, command: CommandInput | None
    ) -> Estimate: ...

    def reset(self) -> None:
        """Forget everything (a new flight)."""
        ...


def finite_vector(v: object, n: int) -> FloatArray | None:
    """`v` as a float vector of length n, or None if absent, malformed or not finite."""
    if v is None:
        return None
    if type(v) is np.ndarray and v.shape == (n,) and v.dtype == np.float64:
        # the usual case, without the conversions (math on a short list beats numpy's call)
        return v if all(map(math.isfinite, v.tolist())) else None
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if a.size != n or not np.isfinite(a).all():
        return None
    return a


def finite_list(v: object, n: int) -> list[float] | None:
    """`finite_vector(v, n)` as a list of floats (the estimators' per-cycle fast path)."""
    if type(v) is np.ndarray and v.shape == (n,) and v.dtype == np.float64:
        values: list[float] = v.tolist()
        return values if all(map(math.isfinite, values)) else None
    a = finite_vector(v, n)
    return None if a is None else a.tolist()


def finite_float(v: object) -> float | None:
    """`v` as a finite float, or None."""
    if v is None:
        return None
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None

"""The autopilot's parameter store (what PARAM_* requests read and write, named as PX4 and
ArduPilot name them).

Each parameter has a type (integer or real), a range and a description; a set outside the
range, of an unknown name or of a read-only parameter is refused and the current value kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavlink_bridge.modes import Flavour

from .errors import PlantConfigError


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    lo: float
    hi: float
    integer: bool = False
    read_only: bool = False
    description: str = ""


_COMMON = (
    ParamSpec("SIM_LOCKSTEP", 0, 0, 1, integer=True, read_only=True,
              description="1 when the simulator runs in lockstep (--lockstep)"),
    ParamSpec("SIM_STEP_HZ", 50, 1, 1000, integer=True,
              description="lockstep: physics advance per answered state bundle = 1 / SIM_STEP_HZ"),
    ParamSpec("SIM_SPEED", 1.0, 0.01, 1000.0, read_only=True,
              description="real-time speed factor (--speed)"),
)  # fmt: skip

_PX4 = (
    ParamSpec("MPC_THR_HOVER", 0.5, 0.1, 0.8, description="normalised thrust that hovers"),
    ParamSpec("COM_OF_LOSS_T", 1.0, 0.0, 60.0, description="offboard setpoint loss timeout [s]"),
    ParamSpec("COM_OBL_RC_ACT", 0, 0, 5, integer=True,
              description="mode after offboard loss: 0 Position, 1 Altitude, 2 Manual, "
              "3 Return, 4 Land, 5 Hold"),
    ParamSpec("COM_DISARM_PRFLT", 10.0, -1.0, 20.0,
              description="disarm this long after arming without a take-off [s] (<= 0: never)"),
    ParamSpec("COM_DISARM_LAND", 2.0, -1.0, 20.0,
              description="disarm this long after landing [s] (<= 0: never)"),
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0,
              description="take-off height above home when none is given [m]"),
    ParamSpec("MPC_TKO_SPEED", 1.5, 1.0, 5.0, description="take-off climb rate [m/s]"),
    ParamSpec("MPC_LAND_SPEED", 0.7, 0.6, 3.0, description="landing descent rate [m/s]"),
)  # fmt: skip

_ARDUPILOT = (
    ParamSpec("MOT_THST_HOVER", 0.35, 0.125, 0.6875, description="normalised thrust that hovers"),
    ParamSpec("GUID_OPTIONS", 0, 0, 255, integer=True,
              description="bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust, else a climb rate"),
    ParamSpec("GUID_TIMEOUT", 3.0, 0.1, 5.0,
              description="guided attitude target timeout [s]: then level, zero climb rate"),
    ParamSpec("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0, description="climb rate at thrust 1 [cm/s]"),
    ParamSpec("WPNAV_SPEED_DN", 150.0, 10.0, 500.0, description="descent rate at thrust 0 [cm/s]"),
)  # fmt: skip

NAME_MAX_CHARS = 16


class ParamError(PlantConfigError):
    """A parameter set was refused (the message says why)."""


class ParamStore:
    """Name -> value with a stable index order (as PARAM_REQUEST_LIST enumerates)."""

    def __init__(self, flavour: Flavour, extra: tuple[ParamSpec, ...] = ()) -> None:
        """The flavour's parameters, then `extra` (e.g. the ArduCopter SITL ones)."""
        specs = _COMMON + (_PX4 if flavour is Flavour.PX4 else _ARDUPILOT) + extra
        self.specs: dict[str, ParamSpec] = {s.name: s for s in specs}
        self._values: dict[str, float] = {s.name: float(s.default) for s in specs}
        self._order = [s.name for s in specs]

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._order)

    def names(self) -> list[str]:
        return list(self._order)

    def index_of(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def get(self, name: str) -> float:
        return self._values[name]

    def is_integer(self, name: str) -> bool:
        return self.specs[name].integer

    def set(self, name: str, value: float, *, force: bool = False) -> float:
        """Set and return the stored value; raise ParamError (value unchanged) if refused.
        `force` also sets read-only parameters (the process's own command-line options)."""
        spec = self.specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        if spec.read_only and not force:
            raise ParamError(f"{name} is read-only")
        if not math.isfinite(value):
            raise ParamError(f"{name}: value {value} is not finite")
        if spec.integer:
            if value != round(value):
                raise ParamError(f"{name} is an integer; {value} is not")
            value = float(round(value))
        if not spec.lo <= value <= spec.hi:
            raise ParamError(f"{name} = {value:g} out of range [{spec.lo:g}, {spec.hi:g}]")
        self._values[name] = value
        return value

"""Autopilot flavours and flight modes: the one table of their wire numbers and names.

Both sides use it: the plant's vehicle codec turns a flavour-neutral `FlightMode` into the
HEARTBEAT custom_mode of PX4 or ArduCopter and back; the offboard's vehicle client names the
mode a heartbeat shows and builds the DO_SET_MODE it sends.

- PX4: custom_mode = (sub_mode << 24) | (main_mode << 16) (`px4_custom_mode.h`); DO_SET_MODE
  param2 = main, param3 = sub. A bare AUTO (sub 0) is PX4's Hold, AUTO.LOITER.
- ArduCopter: custom_mode = the mode number (`ArduCopter/mode.h`); DO_SET_MODE param2 = it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum


class Flavour(StrEnum):
    """Which autopilot is on the other end (or which one the plant imitates)."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class FlightMode(StrEnum):
    """Flavour-neutral flight modes: what the vehicle does, not how its autopilot numbers it.

    OFFBOARD is external attitude + thrust control: PX4 OFFBOARD, ArduCopter GUIDED_NOGPS.
    """

    MANUAL = "manual"
    STABILIZED = "stabilized"
    ACRO = "acro"
    ALTITUDE_HOLD = "altitude_hold"  # PX4 ALTCTL, ArduCopter ALT_HOLD
    POSITION = "position"  # PX4 POSCTL, ArduCopter POSHOLD
    LOITER = "loiter"  # PX4 AUTO.LOITER (Hold), ArduCopter LOITER
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF (ArduCopter takes off in GUIDED)
    RETURN = "return"  # PX4 AUTO.RTL, ArduCopter RTL
    LAND = "land"  # PX4 AUTO.LAND, ArduCopter LAND
    GUIDED = "guided"  # ArduCopter GUIDED (position targets)
    OFFBOARD = "offboard"


@dataclass(frozen=True)
class WireMode:
    """One row of the table: a mode as one autopilot puts it on the wire."""

    flavour: Flavour
    main: int  # PX4 main mode; ArduCopter mode number
    sub: int  # PX4 AUTO sub mode, else 0
    name: str  # the autopilot's own name
    mode: FlightMode | None  # its flavour-neutral meaning; None: a mode this project never flies

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT custom_mode."""
        if self.flavour is Flavour.PX4:
            return (self.sub << 24) | (self.main << 16)
        return self.main

    @property
    def command_params(self) -> tuple[float, float]:
        """DO_SET_MODE (param2, param3)."""
        return float(self.main), float(self.sub)


PX4_MAIN_AUTO = 4
PX4_AUTO_LOITER = 3
_P, _A = Flavour.PX4, Flavour.ARDUPILOT
MODE_TABLE: tuple[WireMode, ...] = (
    WireMode(_P, 1, 0, "MANUAL", FlightMode.MANUAL),
    WireMode(_P, 2, 0, "ALTCTL", FlightMode.ALTITUDE_HOLD),
    WireMode(_P, 3, 0, "POSCTL", FlightMode.POSITION),
    WireMode(_P, 4, 1, "AUTO.READY", None),
    WireMode(_P, 4, 2, "AUTO.TAKEOFF", FlightMode.TAKEOFF),
    WireMode(_P, 4, 3, "AUTO.LOITER", FlightMode.LOITER),
    WireMode(_P, 4, 4, "AUTO.MISSION", None),
    WireMode(_P, 4, 5, "AUTO.RTL", FlightMode.RETURN),
    WireMode(_P, 4, 6, "AUTO.LAND", FlightMode.LAND),
    WireMode(_P, 5, 0, "ACRO", FlightMode.ACRO),
    WireMode(_P, 6, 0, "OFFBOARD", FlightMode.OFFBOARD),
    WireMode(_P, 7, 0, "STABILIZED", FlightMode.STABILIZED),
    WireMode(_A, 0, 0, "STABILIZE", FlightMode.STABILIZED),
    WireMode(_A, 1, 0, "ACRO", FlightMode.ACRO),
    WireMode(_A, 2, 0, "ALT_HOLD", FlightMode.ALTITUDE_HOLD),
    WireMode(_A, 3, 0, "AUTO", None),
    WireMode(_A, 4, 0, "GUIDED", FlightMode.GUIDED),
    WireMode(_A, 5, 0, "LOITER", FlightMode.LOITER),
    WireMode(_A, 6, 0, "RTL", FlightMode.RETURN),
    WireMode(_A, 7, 0, "CIRCLE", None),
    WireMode(_A, 9, 0, "LAND", FlightMode.LAND),
    WireMode(_A, 16, 0, "POSHOLD", FlightMode.POSITION),
    WireMode(_A, 17, 0, "BRAKE", None),
    WireMode(_A, 20, 0, "GUIDED_NOGPS", FlightMode.OFFBOARD),
)
_BY_MODE = {(r.flavour, r.mode): r for r in MODE_TABLE if r.mode is not None}
_BY_WIRE = {(r.flavour, r.main, r.sub): r for r in MODE_TABLE}

# Where the offboard process hands the vehicle back, in order of preference.
HOLD_MODES: dict[Flavour, tuple[FlightMode, ...]] = {
    Flavour.PX4: (FlightMode.LOITER, FlightMode.POSITION),
    Flavour.ARDUPILOT: (FlightMode.LOITER, FlightMode.ALTITUDE_HOLD),
}


def wire_mode(flavour: Flavour, mode: FlightMode) -> WireMode:
    """The table row of a mode; KeyError if this flavour has no such mode."""
    return _BY_MODE[(flavour, mode)]


def has_mode(flavour: Flavour, mode: FlightMode) -> bool:
    return (flavour, mode) in _BY_MODE


def mode_label(flavour: Flavour, mode: FlightMode) -> str:
    """The autopilot's own name of a mode (for messages)."""
    return wire_mode(flavour, mode).name


def _split(flavour: Flavour, custom_mode: int) -> tuple[int, int]:
    if flavour is Flavour.PX4:
        return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return custom_mode, 0


def lookup_custom_mode(flavour: Flavour, custom_mode: int) -> WireMode | None:
    """The table row a HEARTBEAT custom_mode (or SET_MODE) names, None if unknown."""
    main, sub = _split(flavour, custom_mode)
    return _lookup(flavour, main, sub)


def _lookup(flavour: Flavour, main: int, sub: int) -> WireMode | None:
    if flavour is Flavour.PX4:
        if main == PX4_MAIN_AUTO and sub == 0:
            sub = PX4_AUTO_LOITER  # PX4 treats a bare AUTO as its Hold
        if main != PX4_MAIN_AUTO:
            sub = 0
    return _BY_WIRE.get((flavour, main, sub))


def describe_custom_mode(flavour: Flavour, custom_mode: int) -> str:
    """The autopilot's name of the mode a heartbeat shows, also for modes not in the table."""
    row = lookup_custom_mode(flavour, custom_mode)
    if row is not None:
        return row.name
    main, sub = _split(flavour, custom_mode)
    if flavour is Flavour.PX4:
        return f"MAIN{main}" + (f".SUB{sub}" if sub else "")
    return f"MODE{main}"


def mode_from_custom_mode(flavour: Flavour, custom_mode: int) -> FlightMode | None:
    row = lookup_custom_mode(flavour, custom_mode)
    return None if row is None else row.mode


def _as_int(value: float) -> int | None:
    if not math.isfinite(value) or value != round(value) or not 0 <= value < 2**32:
        return None
    return int(value)


def mode_from_command(flavour: Flavour, main_or_number: float, sub: float) -> FlightMode | None:
    """The mode a DO_SET_MODE asks for (param2, param3; NaN sub = 0), None if unknown."""
    first = _as_int(main_or_number)
    second = 0 if math.isnan(sub) or flavour is not Flavour.PX4 else _as_int(sub)
    if first is None or second is None:
        return None
    row = _lookup(flavour, first, second)
    return None if row is None else row.mode


def describe_request(flavour: Flavour, main_or_number: float, sub: float) -> str:
    if flavour is Flavour.PX4:
        return f"main {main_or_number:g} sub {sub:g}"
    return f"mode {main_or_number:g}"

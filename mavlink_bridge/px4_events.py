"""PX4's events protocol: the `EVENT` message (id 410) and the events this project reads.

PX4 reports why it did something (a failsafe, a refused arming) as an *event*: a 32-bit id, a
log level and up to 40 bytes of packed little-endian arguments, described by metadata the
ground station downloads. The STATUSTEXT copy often says only "Failsafe activated", so the
event is where the reason is.

- id = (1 << 24) | (FNV-1a-32(name) & 0xFFFFFF): the top byte is the "px4" namespace, the rest
  a hash of the event's name (PX4 `events.h`, `Tools/px4events/srcparser.py`);
- log_levels: internal level in the high nibble, external in the low (Emergency 0 .. Debug 7);
- `{N}` in a message is the N-th argument (1-based); health and arming-check events carry two
  leading arguments (a uint32 mode bitmask, a uint8 health component index) before their own.

`KNOWN` holds the events that matter to an offboard controller, with their argument layout,
so both the plant (which sends them) and the offboard (which prints them) use one table.
An event not in the table is reported by its id.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from .modes import Flavour, FlightMode, describe_custom_mode, wire_mode

PX4_NAMESPACE = 1


def fnv1a_32(text: str) -> int:
    h = 0x811C9DC5
    for byte in text.encode():
        h = ((h ^ byte) * 0x01000193) & 0xFFFFFFFF
    return h


def event_id(name: str) -> int:
    """The id PX4 gives the event `name`."""
    return (PX4_NAMESPACE << 24) | (fnv1a_32(name) & 0xFFFFFF)


# failsafe_action_t (PX4 src/lib/events/enums.json)
FAILSAFE_ACTIONS = {
    0: "none",
    1: "warning",
    2: "Position mode",
    3: "Altitude mode",
    4: "Stabilized mode",
    5: "Hold",
    6: "Return",
    7: "Land",
    8: "Descend",
    9: "Disarm",
    10: "Terminate",
}
FAILSAFE_ACTION_POSITION = 2
# arm_disarm_reason_t
ARM_REASONS = {
    0: "transition to standby",
    1: "RC stick",
    2: "RC switch",
    3: "internal command",
    4: "external command",
    5: "mission start",
    6: "landing",
    7: "auto preflight disarming",
    8: "kill switch",
    9: "lockdown",
    10: "failure detector",
    11: "shutdown",
    12: "unit test",
    13: "RC button",
    14: "failsafe",
}
ARM_REASON_EXTERNAL = 4
ARM_REASON_LANDING = 6
ARM_REASON_PREFLIGHT = 7


@dataclass(frozen=True)
class EventSpec:
    name: str
    message: str  # with {N} placeholders, 1-based
    args: str  # struct format of the arguments, little-endian, no padding ("" = none)
    kinds: tuple[str, ...] = ()  # how to print each argument: mode, action, reason, int

    @property
    def id(self) -> int:
        return event_id(self.name)


_CHECK = ("int", "int")  # the two arguments every health / arming-check event starts with
KNOWN: tuple[EventSpec, ...] = (
    EventSpec(
        "commander_failsafe_enter_generic",
        "Failsafe activated: switching to {2}",
        "<IB",
        ("mode", "action"),
    ),
    EventSpec(
        "commander_failsafe_enter",
        "{3}: switching to {2}",
        "<IBB",
        ("mode", "action", "int"),
    ),
    EventSpec(
        "commander_failsafe_enter_generic_hold",
        "Failsafe activated: switching to {2} in {3} seconds",
        "<IBH",
        ("mode", "action", "int"),
    ),
    EventSpec("commander_armed_by", "Armed by {1}", "<B", ("reason",)),
    EventSpec("commander_disarmed_by", "Disarmed by {1}", "<B", ("reason",)),
    EventSpec(
        "commander_arm_denied_resolve_failures",
        "Arming denied: Resolve system health failures first",
        "",
    ),
    EventSpec("commander_disarm_denied_not_landed", "Disarming denied: not landed", ""),
    EventSpec("commander_takeoff_detected", "Takeoff detected", ""),
    EventSpec("commander_landing_detected", "Landing detected", ""),
    EventSpec(
        "commander_modeswitch_not_avail",
        "Switching to mode '{2}' is currently not possible",
        "<IB",
        ("mode", "int"),
    ),
    EventSpec("check_modes_offboard_signal", "No offboard signal", "<IB", _CHECK),
)
_BY_ID = {spec.id: spec for spec in KNOWN}
_BY_NAME = {spec.name: spec for spec in KNOWN}

LOG_CRITICAL, LOG_ERROR, LOG_WARNING, LOG_NOTICE, LOG_INFO = 2, 3, 4, 5, 6


@dataclass(frozen=True)
class Event:
    """One received (or to be sent) event."""

    id: int
    sequence: int
    log_levels: int
    arguments: bytes

    @property
    def external_level(self) -> int:
        return self.log_levels & 0x0F

    @property
    def name(self) -> str | None:
        spec = _BY_ID.get(self.id)
        return None if spec is None else spec.name

    def text(self, flavour: Flavour = Flavour.PX4) -> str:
        """The event in plain words (PX4's own message where the event is known)."""
        spec = _BY_ID.get(self.id)
        if spec is None:
            return f"event 0x{self.id:08X} (not in this tool's table; see the autopilot log)"
        values: tuple[int, ...] = ()
        if spec.args:
            size = struct.calcsize(spec.args)
            values = struct.unpack(spec.args, bytes(self.arguments[:size]).ljust(size, b"\0"))
        words = [_word(kind, v, flavour) for kind, v in zip(spec.kinds, values, strict=False)]
        text = spec.message
        for i, word in enumerate(words, start=1):
            text = text.replace(f"{{{i}}}", word)
        return text


def _word(kind: str, value: int, flavour: Flavour) -> str:
    if kind == "mode":
        return describe_custom_mode(flavour, value)
    if kind == "action":
        return FAILSAFE_ACTIONS.get(value, f"action {value}")
    if kind == "reason":
        return ARM_REASONS.get(value, f"reason {value}")
    return str(value)


def make_event(
    name: str, *values: int | FlightMode, sequence: int = 0, level: int = LOG_INFO
) -> Event:
    """An event of the table by name, with its arguments packed (for the plant to send).
    A mode argument may be given as a `FlightMode` (it goes on the wire as PX4's custom mode)."""
    spec = _BY_NAME[name]
    ints = [
        wire_mode(Flavour.PX4, v).custom_mode if isinstance(v, FlightMode) else v for v in values
    ]
    packed = struct.pack(spec.args, *ints) if spec.args else b""
    return Event(id=spec.id, sequence=sequence, log_levels=(level << 4) | level, arguments=packed)

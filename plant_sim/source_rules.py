"""Who may steer the vehicle: its engaged controller and the systems the user allows.

Until the first engagement the plant is open, as PX4 is: any source may stream setpoints,
set parameters, arm, take off and switch to OFFBOARD. The source whose switch engaged the
vehicle becomes its controller (link, address, system and component); from then on setpoints
and mode / arm / take-off / land / parameter / stream-rate commands are taken only from the
controller and from the systems named with `--allow-sysid` (a ground station). Anything else
is refused and announced (rate-limited). Reading (parameters, one message on request, echo
probes) stays open to everyone. See docs/security.md.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

ANNOUNCE_EVERY_S = 5.0  # a source already announced is announced again at most this often
ANNOUNCE_ANY_EVERY_S = 0.5  # and no two announcements closer than this, whatever the source
MAX_STRANGERS_LISTED = 16


@dataclass(frozen=True)
class Source:
    """Where a message came from: the link index, the sender's address, its ids."""

    link: int
    address: tuple[str, int] | None  # None on links without addresses (serial)
    system: int
    component: int

    def describe(self) -> str:
        where = "" if self.address is None else f" at {self.address[0]}:{self.address[1]}"
        return f"system {self.system}/{self.component}{where}"

    def same_sender(self, other: Source) -> bool:
        return (self.link, self.address, self.system, self.component) == (
            other.link,
            other.address,
            other.system,
            other.component,
        )


class SourceRules:
    """See module docstring."""

    def __init__(self, allowed_systems: tuple[int, ...] = ()) -> None:
        self.allowed_systems = frozenset(allowed_systems)
        self.controller: Source | None = None
        self.refused: Counter[str] = Counter()  # by kind of message
        self.strangers: list[str] = []  # the first few refused sources, described
        self._announced_s: dict[Source, float] = {}
        self._last_announcement_s = -float("inf")

    def engaged_by(self, source: Source | None) -> bool:
        """The first engagement names the controller; True if this one did."""
        if self.controller is not None or source is None:
            return False
        self.controller = source
        return True

    def allows(self, source: Source | None) -> bool:
        if self.controller is None or source is None:
            return True
        return source.system in self.allowed_systems or source.same_sender(self.controller)

    def refuse(self, source: Source, kind: str, now_s: float) -> bool:
        """Count a refused message; True if it should be announced now (rate-limited)."""
        self.refused[kind] += 1
        described = source.describe()
        if described not in self.strangers and len(self.strangers) < MAX_STRANGERS_LISTED:
            self.strangers.append(described)
        last = self._announced_s.get(source)
        if last is not None and now_s - last < ANNOUNCE_EVERY_S:
            return False
        if now_s - self._last_announcement_s < ANNOUNCE_ANY_EVERY_S:
            return False  # a flood of invented senders: the summary has the count
        if last is None and len(self._announced_s) >= 4 * MAX_STRANGERS_LISTED:
            return False
        self._announced_s[source] = now_s
        self._last_announcement_s = now_s
        return True

    @property
    def refused_total(self) -> int:
        return sum(self.refused.values())

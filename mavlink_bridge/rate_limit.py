"""`RateLimitedSay`: say a warning at once, then at most once per interval per kind.

A warning that can fire every control cycle ("no telemetry for 0.52 s", a rejected setpoint,
a log that cannot be written) would otherwise print tens of lines a second. The first
occurrence of a kind is said at once; repeats within `every_s` are counted, not said; the
next one after the interval is said with the count of the repeats it stands for. The kind
is the text with its numbers replaced (`kind_of`), unless the caller names one. Used by the
offboard loop, the plant and the flight-log writer (one helper, one behaviour).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass

DEFAULT_EVERY_S = 5.0
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def kind_of(text: str) -> str:
    """The text with every number replaced by '#': 'no telemetry for 0.52 s' and
    'no telemetry for 0.71 s' are the same kind of warning."""
    return _NUMBER.sub("#", text)


@dataclass
class _Kind:
    last_said_s: float
    suppressed: int = 0
    total: int = 1


class RateLimitedSay:
    """Wraps a `say(text)` so that each kind of warning is said at most once per `every_s`
    seconds of `clock_s` (monotonic wall time by default)."""

    def __init__(
        self,
        say: Callable[[str], None],
        every_s: float = DEFAULT_EVERY_S,
        clock_s: Callable[[], float] = time.monotonic,
    ) -> None:
        if not every_s > 0:
            raise ValueError(f"every_s must be > 0, got {every_s}")
        self._say = say
        self.every_s = every_s
        self._clock_s = clock_s
        self._kinds: dict[str, _Kind] = {}

    def __call__(self, text: str, kind: str | None = None) -> bool:
        """Say `text` unless its kind was said less than `every_s` ago; True if said."""
        key = kind_of(text) if kind is None else kind
        now = self._clock_s()
        known = self._kinds.get(key)
        if known is None:
            self._kinds[key] = _Kind(last_said_s=now)
            self._say(text)
            return True
        known.total += 1
        if now - known.last_said_s < self.every_s:
            known.suppressed += 1
            return False
        if known.suppressed:
            text = (
                f"{text} [repeated {known.suppressed} more times in the last "
                f"{now - known.last_said_s:.0f} s]"
            )
        known.last_said_s, known.suppressed = now, 0
        self._say(text)
        return True

    def hold(self, kind: str) -> None:
        """Count `kind` as said now (its first line comes only after `every_s`): for a
        reminder that follows a line said under another kind."""
        self._kinds[kind] = _Kind(last_said_s=self._clock_s(), total=0)

    def count(self, text_or_kind: str) -> int:
        """How many times a kind was asked to be said (said or not)."""
        known = self._kinds.get(text_or_kind) or self._kinds.get(kind_of(text_or_kind))
        return 0 if known is None else known.total

    def suppressed_total(self) -> int:
        """Repeats held back and not yet reported by a later line."""
        return sum(k.suppressed for k in self._kinds.values())

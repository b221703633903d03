"""The plant's clocks: the boot clock every stamp uses, and how sim time follows wall time.

- Before engagement the boot clock is wall time since start (physics paused).
- After engagement boot_s = boot_at_engagement_s + sim_time_s, whatever drives sim time:
  in real time, sim time follows wall time x speed from an anchor; in lockstep it advances
  only by answered steps (the caller advances the physics; this class just does arithmetic).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from .errors import PlantConfigError


class PlantClock:
    def __init__(self, speed: float = 1.0, wall_s: Callable[[], float] = time.monotonic) -> None:
        if not speed > 0:
            raise PlantConfigError(f"speed factor must be > 0, got {speed}")
        self.speed = speed
        self._wall_s = wall_s
        self._wall0_s = wall_s()
        self.boot_at_engagement_s: float | None = None
        self._anchor_wall_s = 0.0
        self._anchor_sim_s = 0.0

    def wall_s(self) -> float:
        """Wall time since start [s] (monotonic)."""
        return self._wall_s() - self._wall0_s

    @property
    def started(self) -> bool:
        return self.boot_at_engagement_s is not None

    def start(self) -> None:
        """Scenario t = 0 is now (the first engagement), on a whole millisecond so that the
        stamps of later steps are exact multiples of the step (lockstep determinism)."""
        self.boot_at_engagement_s = math.ceil(self.wall_s() * 1000.0) / 1000.0
        self.anchor(0.0)

    def anchor(self, sim_s: float) -> None:
        """From now on, real-time sim time runs from `sim_s` at wall x speed."""
        self._anchor_wall_s = self.wall_s()
        self._anchor_sim_s = sim_s

    def realtime_target_s(self) -> float:
        """Sim time that real time (x speed) has reached."""
        return self._anchor_sim_s + (self.wall_s() - self._anchor_wall_s) * self.speed

    def wall_until_sim_s(self, sim_s: float) -> float:
        """Wall seconds until real time reaches sim time `sim_s` (<= 0 if passed)."""
        return (sim_s - self.realtime_target_s()) / self.speed

    def boot_s(self, sim_s: float) -> float:
        """The boot clock: wall time before engagement, engagement + sim time after."""
        if self.boot_at_engagement_s is None:
            return self.wall_s()
        return self.boot_at_engagement_s + sim_s

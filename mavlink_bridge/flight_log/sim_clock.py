"""The simulation clock of a flight log: the vehicle's boot clock, read from its telemetry.

Live logs stamp every message with wall-clock time (when it was received or sent). A lockstep
run flies 30 s of simulated flight in about 12 s of wall time, so a log replayed on its log
times plays the flight 2.5 times too fast. The vehicle's boot clock (`time_boot_ms` of its
ATTITUDE stream) is the simulation clock: the plant stamps every message with it (boot =
wall time before engagement, boot at engagement + sim time after), and a real autopilot's boot
clock is its own time. `SimClock` maps a wall log time onto that clock by interpolating between
the (wall, boot) pairs of the vehicle's ATTITUDE messages (slope 1 outside them), so any
message of the log gets a simulation time, also those that carry no stamp of their own.

Simulation log times are `epoch_ns + boot_ns`, with epoch_ns = wall - boot at the first
stamped message: a real-time log keeps (nearly) its wall times, a lockstep log is stretched
to the flight's own pace.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .reader import FlightLog
from .topics import decoded_topic

# Streams a vehicle stamps with its boot clock, most frequent first.
_STAMPED_STREAMS = ("ATTITUDE", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION")
_STAMP_FIELD = "time_boot_ms"


@dataclass(frozen=True)
class SimClock:
    """Wall log time -> simulation (vehicle boot) log time. Knots: increasing wall times
    [ns, relative to wall0_ns] and non-decreasing boot times [ns]."""

    wall0_ns: int
    wall_rel_ns: np.ndarray
    boot_ns: np.ndarray
    epoch_ns: int
    source: str

    def boot_ns_at(self, wall_ns: int) -> int:
        """The vehicle's boot time [ns] at wall log time `wall_ns`."""
        w = float(wall_ns - self.wall0_ns)
        first_w, last_w = float(self.wall_rel_ns[0]), float(self.wall_rel_ns[-1])
        if w <= first_w:
            return int(self.boot_ns[0]) + round(w - first_w)
        if w >= last_w:
            return int(self.boot_ns[-1]) + round(w - last_w)
        return round(float(np.interp(w, self.wall_rel_ns, self.boot_ns)))

    def to_sim_ns(self, wall_ns: int) -> int:
        """The simulation log time of a message logged at wall time `wall_ns`."""
        return self.epoch_ns + self.boot_ns_at(wall_ns)

    def boot_to_log_ns(self, boot_s: float) -> int:
        """The simulation log time of a record stamped with the boot clock [s]."""
        return self.epoch_ns + round(boot_s * 1e9)

    def speedup(self) -> float:
        """Simulated seconds per wall second over the whole log (1 in real time)."""
        wall = float(self.wall_rel_ns[-1] - self.wall_rel_ns[0])
        boot = float(self.boot_ns[-1] - self.boot_ns[0])
        return boot / wall if wall > 0 else 1.0


def _knots(log: FlightLog, topic: str) -> tuple[list[int], list[int]]:
    walls: list[int] = []
    boots: list[int] = []
    for message in log.messages([topic]):
        stamp = message.json().get(_STAMP_FIELD)
        if isinstance(stamp, int):
            walls.append(message.log_time_ns)
            boots.append(stamp * 1_000_000)
    return walls, boots


def _stamped_topic(log: FlightLog) -> str | None:
    for stream in _STAMPED_STREAMS:
        candidates = [decoded_topic(d, stream) for d in ("rx", "tx")]
        counts = [(log.counts.get(t, 0), t) for t in candidates]
        best = max(counts)
        if best[0] >= 2:
            return best[1]
    return None


def sim_clock(log: FlightLog) -> SimClock | None:
    """The log's simulation clock, or None if no vehicle telemetry with a boot stamp is in it."""
    topic = _stamped_topic(log)
    if topic is None:
        return None
    walls, boots = _knots(log, topic)
    if len(walls) < 2:
        return None
    order = np.argsort(np.asarray(walls, dtype=np.int64), kind="stable")
    wall = np.asarray(walls, dtype=np.int64)[order]
    boot = np.maximum.accumulate(np.asarray(boots, dtype=np.int64)[order])  # never backwards
    keep = np.append(wall[1:] != wall[:-1], True)  # one knot per wall time: the latest stamp
    wall, boot = wall[keep], boot[keep]
    wall0 = int(wall[0])
    return SimClock(
        wall0_ns=wall0,
        wall_rel_ns=(wall - wall0).astype(np.float64),
        boot_ns=boot.astype(np.float64),
        epoch_ns=wall0 - int(boot[0]),
        source=f"{topic} {_STAMP_FIELD}",
    )

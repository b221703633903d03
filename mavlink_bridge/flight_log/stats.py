"""Cost and volume figures of a flight-log writer."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

COST_SAMPLES_KEPT = 65536


class CostRing:
    """The last `COST_SAMPLES_KEPT` costs [ns] in one preallocated int64 array (512 kB): a
    flight log of any length costs the same memory (a deque of Python ints took 4.5 times as
    much and kept growing for the first 65 536 calls)."""

    def __init__(self, capacity: int = COST_SAMPLES_KEPT) -> None:
        self._values = np.zeros(capacity, dtype=np.int64)
        self._count = 0

    def append(self, cost_ns: int) -> None:
        self._values[self._count % self._values.size] = cost_ns
        self._count += 1

    def __len__(self) -> int:
        return min(self._count, self._values.size)

    def values(self) -> list[int]:
        """The kept costs (order is not kept once the ring wrapped: none of the figures
        depends on it)."""
        return self._values[: len(self)].tolist()


@dataclass(frozen=True)
class CostSummary:
    """Wall-clock cost of one writer call, over the last `samples` calls [microseconds]."""

    samples: int
    median_us: float
    p99_us: float
    max_us: float
    mean_us: float

    @staticmethod
    def of(samples_ns: list[int]) -> CostSummary:
        if not samples_ns:
            return CostSummary(0, 0.0, 0.0, 0.0, 0.0)
        ordered = sorted(samples_ns)
        n = len(ordered)
        return CostSummary(
            samples=n,
            median_us=ordered[n // 2] / 1e3,
            p99_us=ordered[min(n - 1, (99 * n) // 100)] / 1e3,
            max_us=ordered[-1] / 1e3,
            mean_us=sum(ordered) / n / 1e3,
        )


@dataclass(frozen=True)
class WriterStats:
    """A snapshot of `FlightLogWriter.stats`."""

    path: str
    rx_packets: int
    tx_packets: int
    bad_packets: int  # rx garbage / bad CRC kept on /mavlink/rx/bad
    raw_bytes: int  # bytes of every packet and bad-data chunk logged
    decoded_records: int
    undecoded_packets: int  # valid packets with no decoded channel (unknown message, parse error)
    app_records: int
    flushes: int
    dropped_after_close: int
    dropped_after_failure: int  # records not written because a write had failed (disk full)
    packet_cost: CostSummary  # per `packet()` call, decode + JSON + MCAP + lock
    write_cost: CostSummary  # per `write()` call
    flush_cost: CostSummary  # per timed flush (chunk compression + write)
    closed: bool

    @property
    def packets(self) -> int:
        return self.rx_packets + self.tx_packets + self.bad_packets

    def as_metadata(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for name, value in self.__dict__.items():
            if isinstance(value, CostSummary):
                for key, sub in value.__dict__.items():
                    out[f"{name}_{key}"] = f"{sub:.3f}" if isinstance(sub, float) else str(sub)
            else:
                out[name] = str(value)
        return out


@dataclass
class StatsCounters:
    """Mutable counters behind `WriterStats` (guarded by the writer's lock)."""

    rx_packets: int = 0
    tx_packets: int = 0
    bad_packets: int = 0
    raw_bytes: int = 0
    decoded_records: int = 0
    undecoded_packets: int = 0
    app_records: int = 0
    flushes: int = 0
    dropped_after_close: int = 0
    dropped_after_failure: int = 0
    packet_cost_ns: CostRing = field(default_factory=CostRing)
    write_cost_ns: CostRing = field(default_factory=CostRing)
    flush_cost_ns: CostRing = field(default_factory=CostRing)

    def snapshot(self, path: str, closed: bool) -> WriterStats:
        return WriterStats(
            path=path,
            rx_packets=self.rx_packets,
            tx_packets=self.tx_packets,
            bad_packets=self.bad_packets,
            raw_bytes=self.raw_bytes,
            decoded_records=self.decoded_records,
            undecoded_packets=self.undecoded_packets,
            app_records=self.app_records,
            flushes=self.flushes,
            dropped_after_close=self.dropped_after_close,
            dropped_after_failure=self.dropped_after_failure,
            packet_cost=CostSummary.of(self.packet_cost_ns.values()),
            write_cost=CostSummary.of(self.write_cost_ns.values()),
            flush_cost=CostSummary.of(self.flush_cost_ns.values()),
            closed=closed,
        )

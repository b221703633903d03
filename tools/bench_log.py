"""Flight-log writer cost: per-packet median / p99 [us] and throughput [msgs/s], for raw-only
and raw + decoded logging of realistic offboard MAVLink traffic (~300 packets/s of flight).

    .venv/bin/python tools/bench_log.py [--seconds 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from mavlink_bridge.flight_log import FlightLogWriter
from mavlink_bridge.flight_log.traffic import Packet, offboard_traffic


@dataclass(frozen=True)
class BenchResult:
    mode: str
    packets: int
    median_us: float
    p99_us: float
    max_us: float
    throughput_msgs_s: float  # packets / (time in packet() calls + close)
    file_bytes: int
    flight_rate_pkts_s: float

    @property
    def cpu_share_at_flight_rate(self) -> float:
        return self.flight_rate_pkts_s / self.throughput_msgs_s


def bench(mode: str, packets: list[Packet], directory: Path, flight_s: float) -> BenchResult:
    path = directory / f"bench_{mode}.mcap"
    costs: list[int] = []
    clock = time.perf_counter_ns
    log = FlightLogWriter(path, process="bench", link_name="bench", decode=(mode == "raw+decoded"))
    start = clock()
    for p in packets:
        t0 = clock()
        log.packet(p.direction, p.data, p.t_ns, p.msg)
        costs.append(clock() - t0)
    log.close()
    total_s = (clock() - start) / 1e9
    costs.sort()
    n = len(costs)
    return BenchResult(
        mode=mode,
        packets=n,
        median_us=costs[n // 2] / 1e3,
        p99_us=costs[(99 * n) // 100] / 1e3,
        max_us=costs[-1] / 1e3,
        throughput_msgs_s=n / total_s,
        file_bytes=path.stat().st_size,
        flight_rate_pkts_s=n / flight_s,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of flight traffic")
    parser.add_argument("--repeat", type=int, default=3, help="runs per mode (best is shown)")
    args = parser.parse_args(argv)
    packets = list(offboard_traffic(args.seconds))
    print(f"{len(packets)} packets = {args.seconds:.0f} s of offboard traffic")
    print(
        f"{'mode':<14}{'median us':>10}{'p99 us':>9}{'max us':>9}{'msgs/s':>10}"
        f"{'MB':>7}{'CPU at flight rate':>20}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("raw-only", "raw+decoded"):
            runs = [bench(mode, packets, Path(tmp), args.seconds) for _ in range(args.repeat)]
            best = max(runs, key=lambda r: r.throughput_msgs_s)
            spread = statistics.pstdev(r.median_us for r in runs)
            print(
                f"{mode:<14}{best.median_us:>10.1f}{best.p99_us:>9.1f}{best.max_us:>9.0f}"
                f"{best.throughput_msgs_s:>10.0f}{best.file_bytes / 1e6:>7.2f}"
                f"{100 * best.cpu_share_at_flight_rate:>18.2f} %"
                f"   (median spread {spread:.1f} us over {args.repeat} runs)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

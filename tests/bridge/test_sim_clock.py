"""`sim_clock`: the vehicle's boot clock read back from a log's ATTITUDE stamps."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.flight_log.sim_clock import sim_clock

W0 = 1_700_000_000_000_000_000
MS = 1_000_000


def _log(path: Path, pairs: list[tuple[int, int]], direction: str = "tx") -> Path:
    mav, parser = mavlink.MAVLink(None, srcSystem=1, srcComponent=1), mavlink.MAVLink(None)
    with FlightLogWriter(path, process="t", link_name="x") as log:
        for wall_ms, boot_ms in pairs:
            msg = mavlink.MAVLink_attitude_message(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            data = bytes(msg.pack(mav))
            log.packet(direction, data, W0 + wall_ms * MS, parser.decode(bytearray(data)))  # type: ignore[arg-type]
    return path


def test_lockstep_pauses_and_real_time_map_onto_the_boot_clock(tmp_path: Path) -> None:
    # real time for 1 s (boot = wall + 500 ms), then lockstep at 2.5x, then a 1 s wait
    pairs = [(0, 500), (1000, 1500), (1400, 2500), (1800, 3500), (2800, 3500), (3000, 4000)]
    clock = sim_clock(open_flight_log(_log(tmp_path / "a.mcap", pairs, "rx")))
    assert clock is not None and clock.source == "/mavlink/rx/ATTITUDE time_boot_ms"
    assert clock.epoch_ns == W0 - 500 * MS  # a real-time log keeps its wall times
    at = [clock.to_sim_ns(W0 + w * MS) - clock.epoch_ns for w in (-200, 500, 1200, 2300, 3500)]
    assert at == [300 * MS, 1000 * MS, 2000 * MS, 3500 * MS, 4500 * MS]  # slope 1 outside
    assert clock.boot_to_log_ns(2.5) == clock.to_sim_ns(W0 + 1400 * MS)
    assert clock.speedup() == pytest.approx(3500 / 3000)


def test_the_clock_never_runs_backwards_and_needs_stamps(tmp_path: Path) -> None:
    pairs = [(0, 1000), (100, 900), (200, 1200), (200, 1300)]  # a late packet, a repeated time
    clock = sim_clock(open_flight_log(_log(tmp_path / "b.mcap", pairs)))
    assert clock is not None
    times = [clock.to_sim_ns(W0 + w * MS) for w in range(0, 300, 10)]
    assert times == sorted(times)
    assert clock.to_sim_ns(W0 + 200 * MS) - clock.epoch_ns == 1300 * MS
    assert sim_clock(open_flight_log(_log(tmp_path / "c.mcap", [(0, 5)]))) is None

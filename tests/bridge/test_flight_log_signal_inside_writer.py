"""A signal that lands while the main thread is inside the flight-log writer.

The handler cannot take the writer's lock (this thread holds it), so the close is deferred to
the end of that write; then the log is finished and the signal does what it did before
(SIGINT: KeyboardInterrupt). Real signals sent to this process, no child needed.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

import pytest

from mavlink_bridge.flight_log import FlightLogWriter, install_shutdown_handlers, open_flight_log
from mavlink_bridge.flight_log.traffic import offboard_traffic


@pytest.mark.parametrize(
    ("signum", "expected"),
    [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, SystemExit)],
    ids=["SIGINT", "SIGTERM"],
)
def test_a_signal_inside_a_write_is_deferred_then_the_log_is_finished(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, signum: int, expected: type[BaseException]
) -> None:
    path = tmp_path / "signal.mcap"
    packets = list(offboard_traffic(1.0))
    writer = FlightLogWriter(path, process="test", link_name="x")
    restore = install_shutdown_handlers(writer)
    state: dict[str, Any] = {"writes": 0, "closed_inside": None}
    real_add = writer._mcap.add_message

    def add_message(**kwargs: Any) -> None:
        state["writes"] += 1
        if state["writes"] == 40:  # mid-flight, inside the locked section of `packet`
            os.kill(os.getpid(), signum)  # the handler runs here, holding nothing but our lock
            state["closed_inside"] = writer._closed  # the close must wait for the lock
        real_add(**kwargs)

    monkeypatch.setattr(writer._mcap, "add_message", add_message)
    sent = 0
    try:
        with pytest.raises(expected):
            for p in packets:
                writer.packet(p.direction, p.data, p.t_ns, p.msg)
                sent += 1
    finally:
        restore()
    assert state["closed_inside"] is False  # deferred: not closed inside the write
    assert writer._closed  # ... but closed at its end, before the signal's own action
    log = open_flight_log(path)
    assert not log.truncated, log.recovery_message
    raw = [m.data for m in log.messages(["/mavlink/rx/raw", "/mavlink/tx/raw"])]
    # every packet whose write began before the signal is in the log, the interrupted one too
    assert raw == [p.data for p in packets[: sent + 1]]
    assert log.metadata["writer_stats"]["closed"] == "True"

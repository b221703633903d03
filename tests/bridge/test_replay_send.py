"""`send` re-sends the logged raw packets to a listening loopback UDP socket."""

from __future__ import annotations

import socket
import statistics
import threading
import time
from pathlib import Path

import pytest

from mavlink_bridge.flight_log import FlightLogWriter
from mavlink_bridge.flight_log.traffic import Packet, offboard_traffic
from mavlink_bridge.replay.__main__ import EXIT_LINK, main

TIMING_TOLERANCE_S = 0.05
HICCUP_LIMIT_S = 0.25


class Receiver:
    """Collects datagrams (and their arrival times) on 127.0.0.1 until `expected` arrive."""

    def __init__(self, expected: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.expected = expected
        self.datagrams: list[tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set() and len(self.datagrams) < self.expected:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            self.datagrams.append((time.monotonic(), data))

    def wait(self, timeout_s: float) -> None:
        self._thread.join(timeout=timeout_s)
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()


def _log(path: Path, packets: list[Packet]) -> None:
    with FlightLogWriter(path, process="test", link_name="x") as log:
        for p in packets:
            log.packet(p.direction, p.data, p.t_ns, p.msg)


def test_speed_zero_reproduces_the_byte_stream_in_order(tmp_path: Path) -> None:
    packets = list(offboard_traffic(2.0))
    path = tmp_path / "send.mcap"
    _log(path, packets)
    rx = [p.data for p in packets if p.direction == "rx"]
    receiver = Receiver(len(rx))
    try:
        code = main(
            ["send", str(path), "--to", f"udpout:127.0.0.1:{receiver.port}", "--speed", "0"]
        )
    finally:
        receiver.wait(10.0)
    assert code == 0
    assert [d for _, d in receiver.datagrams] == rx
    assert b"".join(d for _, d in receiver.datagrams) == b"".join(rx)


def test_speed_one_keeps_the_original_timing(tmp_path: Path) -> None:
    # Irregular gaps (bursts and pauses) over 1.5 s, tx direction.
    packets = [p for p in offboard_traffic(1.5) if p.direction == "tx"]
    start = packets[0].t_ns
    shifted = [
        Packet(
            p.direction, p.data, start + int((p.t_ns - start) * (1.0 + 0.5 * (i % 3 == 0))), p.msg
        )
        for i, p in enumerate(packets)
    ]
    shifted.sort(key=lambda p: p.t_ns)
    path = tmp_path / "timed.mcap"
    _log(path, shifted)
    receiver = Receiver(len(shifted))
    try:
        code = main(
            ["send", str(path), "--to", f"udpout:127.0.0.1:{receiver.port}", "--direction", "tx"]
        )
    finally:
        receiver.wait(15.0)
    assert code == 0
    assert [d for _, d in receiver.datagrams] == [p.data for p in shifted]
    # arrival - logged offset is constant up to jitter; measured against its median so one
    # late first packet does not shift every other one
    offsets = [
        arrival - (packet.t_ns - shifted[0].t_ns) / 1e9
        for (arrival, _), packet in zip(receiver.datagrams, shifted, strict=True)
    ]
    middle = statistics.median(offsets)
    errors = sorted(abs(o - middle) for o in offsets)
    # The machine is shared (2 cores, solver builds): allow a rare scheduling hiccup, not drift.
    within = sum(e < TIMING_TOLERANCE_S for e in errors) / len(errors)
    assert within >= 0.95, f"only {100 * within:.0f} % within {TIMING_TOLERANCE_S * 1e3} ms"
    assert errors[-1] < HICCUP_LIMIT_S, f"worst timing error {1e3 * errors[-1]:.1f} ms"
    logged_span = (shifted[-1].t_ns - shifted[0].t_ns) / 1e9
    assert receiver.datagrams[-1][0] - receiver.datagrams[0][0] > logged_span - TIMING_TOLERANCE_S


def test_speed_scales_the_timing(tmp_path: Path) -> None:
    packets = [p for p in offboard_traffic(1.0) if p.direction == "tx"]
    path = tmp_path / "fast.mcap"
    _log(path, packets)
    receiver = Receiver(len(packets))
    try:
        args = ["send", str(path), "--to", f"udpout:127.0.0.1:{receiver.port}", "--direction", "tx"]
        assert main([*args, "--speed", "4"]) == 0
    finally:
        receiver.wait(10.0)
    span = receiver.datagrams[-1][0] - receiver.datagrams[0][0]
    logged = (packets[-1].t_ns - packets[0].t_ns) / 1e9
    assert span == pytest.approx(logged / 4, abs=TIMING_TOLERANCE_S)


def test_a_bad_url_is_a_link_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "x.mcap"
    _log(path, list(offboard_traffic(0.1)))
    assert main(["send", str(path), "--to", "udpout:127.0.0.1", "--speed", "0"]) == EXIT_LINK
    assert "cannot open MAVLink link" in capsys.readouterr().err

"""`send` re-sends the logged raw packets to a listening loopback UDP socket."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest

from mavlink_bridge.flight_log import FlightLogWriter
from mavlink_bridge.flight_log.traffic import Packet, offboard_traffic
from mavlink_bridge.replay.__main__ import EXIT_LINK, main

# Pacing on a shared 2-core machine (solver builds, other test processes): a sender can only
# be late, never early, and the receiver's thread stamps arrivals whenever it is scheduled, so
# millisecond spans are not testable there (a +/-50 ms band failed under load). What is:
# paced sending spreads the packets over (at least most of) the logged span, never faster, and
# the order of speeds holds: speed 0 (as fast as possible) < speed 4 < speed 1.
PACED_FRACTION = 0.8  # a paced span is at least this part of the logged one (late first stamp)
BURST_FRACTION = 0.5  # an unpaced span is under this part of the logged one


def span_s(receiver: Receiver) -> float:
    return receiver.datagrams[-1][0] - receiver.datagrams[0][0]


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
    # Unpaced: a burst, far shorter than the 2 s the packets span in the log.
    logged = (packets[-1].t_ns - packets[0].t_ns) / 1e9
    assert span_s(receiver) < BURST_FRACTION * logged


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
    # Paced: spread over the logged span (lower bound only: a loaded machine is late, not early),
    # also at the logged pauses: the first half of the log arrives over its first half.
    logged_span = (shifted[-1].t_ns - shifted[0].t_ns) / 1e9
    assert span_s(receiver) > PACED_FRACTION * logged_span
    half = len(shifted) // 2
    logged_half = (shifted[half].t_ns - shifted[0].t_ns) / 1e9
    assert receiver.datagrams[half][0] - receiver.datagrams[0][0] > PACED_FRACTION * logged_half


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
    logged = (packets[-1].t_ns - packets[0].t_ns) / 1e9
    # Paced at 4x: not faster than a quarter of the logged span, and well short of all of it
    # (the upper bound is loose: even a late sender at speed 4 beats speed 1 by far).
    assert PACED_FRACTION * logged / 4 < span_s(receiver) < PACED_FRACTION * logged


def test_a_bad_url_is_a_link_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "x.mcap"
    _log(path, list(offboard_traffic(0.1)))
    assert main(["send", str(path), "--to", "udpout:127.0.0.1", "--speed", "0"]) == EXIT_LINK
    assert "cannot open MAVLink link" in capsys.readouterr().err

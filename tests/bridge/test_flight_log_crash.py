"""Crash safety: SIGKILL loses at most ~1 s, SIGTERM/SIGINT finish the file, truncated files
are recovered chunk by chunk with a clear message."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.flight_log.traffic import offboard_traffic
from mavlink_bridge.replay.__main__ import main as replay_main

ROOT = Path(__file__).resolve().parents[2]
RAW_TOPICS = ["/mavlink/rx/raw", "/mavlink/tx/raw"]
MAX_LOSS_S = 1.5

# The child logs the deterministic traffic at about its real rate (~300 packets/s) with
# wall-clock log times, and appends "<packets written> <time_ns>" to a report file every ~20 ms.
CHILD = r"""
import os, sys, time
from mavlink_bridge.flight_log import FlightLogWriter, install_shutdown_handlers
from mavlink_bridge.flight_log.traffic import offboard_traffic

path, report, mode = sys.argv[1:4]
log = FlightLogWriter(path, process="crash-child", link_name="loopback")
if mode == "handlers":
    install_shutdown_handlers(log)
fd = os.open(report, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
written = 0
try:
    for packet in offboard_traffic(600.0):
        log.packet(packet.direction, packet.data, time.time_ns(), packet.msg)
        written += 1
        if written % 6 == 0:
            os.write(fd, f"{written} {time.time_ns()}\n".encode())
            time.sleep(0.02)
except KeyboardInterrupt:
    sys.exit(130)
"""


def _start_child(tmp_path: Path, mode: str) -> tuple[subprocess.Popen[bytes], Path, Path]:
    path, report = tmp_path / "child.mcap", tmp_path / "report.txt"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(report), mode],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    return child, path, report


def _reports(report: Path) -> list[tuple[int, int]]:
    if not report.exists():
        return []
    out = []
    for line in report.read_text().splitlines():
        parts = line.split()
        if len(parts) == 2:
            out.append((int(parts[0]), int(parts[1])))
    return out


def _run_for(child: subprocess.Popen[bytes], report: Path, seconds: float) -> None:
    """Wait until the child has reported `seconds` of logging (bounded by 60 s)."""
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
        rows = _reports(report)
        if rows and (rows[-1][1] - rows[0][1]) / 1e9 >= seconds:
            return
        time.sleep(0.05)
    raise AssertionError("child did not log long enough")


def _stop(child: subprocess.Popen[bytes]) -> None:
    if child.poll() is None:
        child.kill()
    child.wait(timeout=30)
    if child.stderr:
        child.stderr.close()


@pytest.mark.slow
def test_sigkill_loses_at_most_the_last_second_and_a_half(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    child, path, report = _start_child(tmp_path, "plain")
    try:
        _run_for(child, report, 3.5)
        t_kill = time.time_ns()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        _stop(child)
    rows = _reports(report)
    must_have = max(n for n, t in rows if t <= t_kill - MAX_LOSS_S * 1e9)
    log = open_flight_log(path)
    assert log.truncated
    assert "TRUNCATED" in log.recovery_message and "Recovered" in log.recovery_message
    recovered = [m.data for m in log.messages(RAW_TOPICS)]
    assert must_have <= len(recovered) <= rows[-1][0] + 6
    expected = [
        p.data for _, p in zip(range(len(recovered)), offboard_traffic(600.0), strict=False)
    ]
    assert recovered == expected  # an exact, in-order prefix of what the child wrote
    # `info` recovers the same
    capsys.readouterr()
    assert replay_main(["info", "--json", str(path)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["complete"] is False
    assert info["packets"]["rx"] + info["packets"]["tx"] == len(recovered)


@pytest.mark.parametrize(
    ("signum", "exit_codes"),
    [(signal.SIGTERM, {128 + signal.SIGTERM}), (signal.SIGINT, {130})],
    ids=["SIGTERM", "SIGINT"],
)
def test_sigterm_and_sigint_finish_the_file(
    tmp_path: Path, signum: signal.Signals, exit_codes: set[int]
) -> None:
    child, path, report = _start_child(tmp_path, "handlers")
    try:
        _run_for(child, report, 0.6)
        os.kill(child.pid, signum)
        code = child.wait(timeout=30)
        stderr = child.stderr.read().decode() if child.stderr else ""
    finally:
        _stop(child)
    assert code in exit_codes, stderr
    log = open_flight_log(path)
    assert not log.truncated, log.recovery_message
    assert log.counts["/mavlink/rx/raw"] + log.counts["/mavlink/tx/raw"] >= _reports(report)[-1][0]
    assert log.metadata["writer_stats"]["closed"] == "True"


def test_truncated_files_recover_every_complete_chunk(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    full = tmp_path / "full.mcap"
    packets = list(offboard_traffic(4.0))
    with FlightLogWriter(full, process="test", link_name="x") as writer:
        for i, p in enumerate(packets):
            writer.packet(p.direction, p.data, p.t_ns, p.msg)
            if i % 100 == 99:
                writer.flush()  # one chunk per 100 packets, as the timer would do
    data = full.read_bytes()
    previous = 0
    for share in (0.1, 0.35, 0.6, 0.85, 0.999):
        cut = tmp_path / f"cut_{share}.mcap"
        cut.write_bytes(data[: int(len(data) * share)])
        log = open_flight_log(cut)
        assert log.truncated
        recovered = [m.data for m in log.messages(RAW_TOPICS)]
        assert recovered == [p.data for p in packets[: len(recovered)]]
        assert len(recovered) >= previous
        previous = len(recovered)
        message = log.recovery_message
        assert str(cut) in message and "TRUNCATED" in message
        assert f"Recovered {log.message_count} messages" in message
        assert f"of {len(data[: int(len(data) * share)])} bytes" in message
        assert replay_main(["info", str(cut)]) == 0
        captured = capsys.readouterr()
        assert "warning:" in captured.err and "TRUNCATED" in captured.err
        assert f"rx {log.counts['/mavlink/rx/raw']}, tx" in captured.out
    assert previous >= len(packets) - 200  # all but the last chunk or two

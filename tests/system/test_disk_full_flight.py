"""A full disk in flight, for real: both processes fly a lockstep mission with a file size
limit (RLIMIT_FSIZE, so writes fail with EFBIG as a full disk fails with ENOSPC). The flight
goes on to its end and hands back; each process says at once that its log failed, exits FILE
saying where the log ends, and the log reads up to there."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fake_autopilot import free_udp_port
from processes import REPO, Proc, offboard_args, plant_args

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import open_flight_log

pytestmark = pytest.mark.slow
LIMIT_BYTES = 200 * 1024  # a few seconds of either log
LIMITED = [str(REPO / "tests" / "support" / "limit_file_size.py"), str(LIMIT_BYTES)]
SAID = re.compile(r"flight log (\S+): cannot write \((EFBIG)[^)]*\); the log is INCOMPLETE")


def test_a_full_disk_does_not_stop_the_flight(tmp_path: Path) -> None:
    port = free_udp_port()
    plant_log, offboard_log = tmp_path / "plant.mcap", tmp_path / "offboard.mcap"
    plant = Proc([*LIMITED, *plant_args(port, "hover", "--lockstep", "--log", str(plant_log))])
    offboard: Proc | None = None
    try:
        offboard = Proc([*LIMITED, *offboard_args(port, "lqr", "--scenario", "hover",
                                                  "--duration", "20", "--log",
                                                  str(offboard_log))])  # fmt: skip
        rc = offboard.wait(120.0)
    finally:
        if offboard is not None:
            offboard.stop()
        plant_rc = plant.stop()
    assert offboard is not None
    for proc, code, log_path in ((offboard, rc, offboard_log), (plant, plant_rc, plant_log)):
        assert "Traceback" not in proc.text, proc.text
        assert code == ExitCode.FILE, proc.text
        said = [line for line in proc.lines if SAID.search(line)]
        assert len(said) == 1, proc.text  # once, at the failure
        assert f"the flight log {log_path} is INCOMPLETE: writing failed at" in proc.text
        log = open_flight_log(log_path)
        assert log.truncated and log.message_count > 0
    # the flight itself went on to its end after the log failed
    assert "t= 20.00 s" in offboard.text and "handed back: AUTO.LOITER" in offboard.text
    said_at = next(k for k, line in enumerate(offboard.lines) if SAID.search(line))
    progress_after = [line for line in offboard.lines[said_at:] if line.startswith("t=")]
    assert progress_after, offboard.text
    ex = plant.exit_summary()
    assert ex["engagements"] == 1 and ex["failsafes"] == 0 and ex["lockstep_steps"] >= 20 * 50

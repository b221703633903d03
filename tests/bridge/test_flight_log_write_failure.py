"""Log write failures for real: a file size limit (RLIMIT_FSIZE: EFBIG), a full tmpfs
(ENOSPC, in a mount namespace of our own) and /dev/full. The writer says so at once on
stderr, the writing process goes on, and what was written stays readable up to the failure."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mavlink_bridge.errors import FlightLogError
from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log

ROOT = Path(__file__).resolve().parents[2]

# The child writes 20 000 records (~40 s of log time) at full speed, flushing every 100
# (as the timer would), then reports what the writer knows as one JSON line on stdout.
CHILD = r"""
import json, os, resource, sys, time
from mavlink_bridge.flight_log import FlightLogWriter

path, limit = sys.argv[1], int(sys.argv[2])
if limit:
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
log = FlightLogWriter(path, process="disk-full-child", link_name="none", chunk_size=8192)
log.register_channel("/test/records", "test.Record", {"type": "object"})
t0 = 1_700_000_000_000_000_000
for i in range(20000):
    log.write("/test/records", {"i": i, "noise": os.urandom(24).hex()}, t0 + i * 2_000_000)
    if i % 100 == 99:
        log.flush()
log.close()
f = log.failure
print(json.dumps({"error": f.error if f else "", "last_written_ns": f.last_written_ns if f else
                  None, "dropped": log.stats.dropped_after_failure, "t0": t0}))
"""


def _child(args: list[str], *, prefix: list[str] | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [*(prefix or []), sys.executable, "-c", CHILD, *args],
        env=env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip


def _check_failed_run(
    run: subprocess.CompletedProcess[str], path: Path, errno_name: str, said: Path | None = None
) -> None:
    assert run.returncode == 0, run.stderr  # the process went on and finished
    assert "Traceback" not in run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["error"].startswith(errno_name)
    lines = [line for line in run.stderr.splitlines() if "flight log" in line]
    # said at once, one line; the reminders are rate-limited (10 s) and this run is shorter
    assert len(lines) <= 2, run.stderr
    assert f"flight log {said or path}: cannot write ({errno_name}" in lines[0]
    assert "INCOMPLETE" in lines[0] and "it ends at the last record written" in lines[0]
    assert report["dropped"] > 0
    log = open_flight_log(path)
    assert log.truncated and not log.corrupted  # a file that ends early, nothing damaged
    assert "TRUNCATED" in log.recovery_message
    records = [m.json()["i"] for m in log.messages(["/test/records"])]
    assert records == list(range(len(records)))  # a readable prefix, in order
    assert report["last_written_ns"] is not None
    assert log.last_time_ns is not None and log.last_time_ns >= report["last_written_ns"]


def test_a_file_size_limit_is_said_at_once_and_the_process_goes_on(tmp_path: Path) -> None:
    path = tmp_path / "limited.mcap"
    run = _child([str(path), str(64 * 1024)])
    _check_failed_run(run, path, "EFBIG")
    assert path.stat().st_size <= 64 * 1024


def _can_mount_tmpfs() -> bool:
    if shutil.which("unshare") is None or shutil.which("mount") is None:
        return False
    probe = subprocess.run(["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=64k t /mnt"],
                           capture_output=True, timeout=20, check=False)  # fmt: skip
    return probe.returncode == 0


@pytest.mark.skipif(not _can_mount_tmpfs(), reason="no user + mount namespaces here")
def test_a_full_disk_is_said_at_once_and_the_process_goes_on(tmp_path: Path) -> None:
    """ENOSPC for real: a 192 kB tmpfs mounted over a directory in a namespace of our own; the
    child reads its log itself (the mount is gone when it exits) and copies it out."""
    mnt, out = tmp_path / "mnt", tmp_path / "full.mcap"
    mnt.mkdir()
    script = (
        f"mount -t tmpfs -o size=192k tmpfs {mnt} && "
        f'"$0" "$1" "$2" {mnt}/log.mcap 0 && cp {mnt}/log.mcap {out}'
    )
    run = _child([], prefix=["unshare", "-rm", "sh", "-c", script])
    # sh -c SCRIPT python -c CHILD: $0 = python, $1 = -c, $2 = CHILD
    _check_failed_run(run, out, "ENOSPC", said=mnt / "log.mcap")


def test_dev_full_is_an_error_before_anything_is_logged() -> None:
    with pytest.raises(FlightLogError, match="cannot write flight log /dev/full"):
        FlightLogWriter("/dev/full", process="test", link_name="none")


def test_a_directory_or_a_read_only_place_is_refused_at_once(tmp_path: Path) -> None:
    with pytest.raises(FlightLogError, match="cannot create flight log"):
        FlightLogWriter(tmp_path, process="test", link_name="none")

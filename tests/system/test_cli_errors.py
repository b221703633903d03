"""Every command line answers bad input with one clear line and its documented exit code
(docs/architecture.md, "Exit codes"), never a traceback: a port above 65535, a host that does
not resolve, a missing or unreadable file, a directory where a file is expected, an output
under a file, a read-only output directory. Run through `main(argv)` (the console scripts'
entry points) and, where the environment matters (read-only mounts), as processes."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from demo import main as demo_main
from memory_soak import main as soak_main
from paper_report import main as paper_main
from processes import REPO
from simulate import main as simulate_main

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.replay.__main__ import main as replay_main
from offboard.__main__ import main as offboard_main
from offboard.rerun.__main__ import main as rerun_main
from plant_sim.__main__ import main as plant_main

Main = Callable[[list[str]], int]
BAD_PORT = "udpout:127.0.0.1:70000"
BAD_HOST = "udpout:no-such-host.invalid:14540"


@pytest.fixture
def places(tmp_path: Path) -> dict[str, Path]:
    a_file = tmp_path / "a_file.txt"
    a_file.write_text("not a flight log\n")
    a_dir = tmp_path / "a_dir"
    a_dir.mkdir()
    return {"file": a_file, "dir": a_dir, "missing": tmp_path / "missing.mcap"}


def _run(main: Main, argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    out = capsys.readouterr()
    text = out.out + out.err
    assert "Traceback" not in text
    return code, text


OFFBOARD = ["--controller", "lqr"]
CASES: list[tuple[str, Main, Callable[[dict[str, Path]], list[str]], int, str]] = [
    ("offboard port", offboard_main, lambda p: [*OFFBOARD, "--connect", BAD_PORT],
     ExitCode.LINK, "the port 70000 is outside 0..65535"),
    ("offboard log is a dir", offboard_main, lambda p: [*OFFBOARD, "--log", str(p["dir"])],
     ExitCode.FILE, "is a directory; give a file name in it"),
    ("offboard summary under a file", offboard_main,
     lambda p: [*OFFBOARD, "--summary", str(p["file"] / "s.json")],
     ExitCode.FILE, "is a file, not a directory"),
    ("offboard params missing", offboard_main,
     lambda p: [*OFFBOARD, "--params", str(p["missing"])], ExitCode.CONFIG, "file not found"),
    ("offboard params is a dir", offboard_main,
     lambda p: [*OFFBOARD, "--params", str(p["dir"])], ExitCode.CONFIG, "a_dir"),
    ("plant port", plant_main, lambda p: ["--scenario", "hover", "--link", BAD_PORT],
     ExitCode.LINK, "the port 70000 is outside 0..65535"),
    ("plant host", plant_main, lambda p: ["--scenario", "hover", "--link", BAD_HOST],
     ExitCode.LINK, "cannot resolve the host 'no-such-host.invalid'"),
    ("plant log is a dir", plant_main,
     lambda p: ["--scenario", "hover", "--log", str(p["dir"])],
     ExitCode.FILE, "is a directory; give a file name in it"),
    ("plant log under a file", plant_main,
     lambda p: ["--scenario", "hover", "--log", str(p["file"] / "x.mcap")],
     ExitCode.FILE, "is a file, not a directory"),
    ("plant scenario missing", plant_main,
     lambda p: ["--scenario", str(p["missing"].with_suffix(".toml"))],
     ExitCode.CONFIG, "file not found"),
    ("replay info missing", replay_main, lambda p: ["info", str(p["missing"])],
     ExitCode.FILE, "No such file or directory"),
    ("replay info dir", replay_main, lambda p: ["info", str(p["dir"])],
     ExitCode.FILE, "Is a directory"),
    ("replay info not mcap", replay_main, lambda p: ["info", str(p["file"])],
     ExitCode.FILE, "is not a flight log (MCAP)"),
    ("replay send port", replay_main, lambda p: ["send", str(p["file"]), "--to", BAD_PORT],
     ExitCode.LINK, "the port 70000 is outside 0..65535"),
    ("rerun missing", rerun_main, lambda p: [str(p["missing"])],
     ExitCode.FILE, "No such file or directory"),
    ("rerun dir", rerun_main, lambda p: [str(p["dir"])], ExitCode.FILE, "Is a directory"),
    ("simulate summary under a file", simulate_main,
     lambda p: ["--scenario", "hover", "--controller", "lqr", "--summary",
                str(p["file"] / "s.json")], ExitCode.FILE, "is a file, not a directory"),
    ("demo out is a file", demo_main, lambda p: ["--out", str(p["file"])], ExitCode.FILE,
     "is a file, not a directory"),
    ("paper report out is a file", paper_main, lambda p: ["--out", str(p["file"])],
     ExitCode.FILE, "is a file, not a directory"),
    ("memory soak minutes", soak_main, lambda p: ["--minutes", "-1"], ExitCode.USAGE,
     "expected a positive number"),
]  # fmt: skip


@pytest.mark.parametrize(("main", "argv", "code", "says"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])  # fmt: skip
def test_bad_input_is_one_clear_line_and_its_code(
    main: Main,
    argv: Callable[[dict[str, Path]], list[str]],
    code: int,
    says: str,
    places: dict[str, Path],
    capsys: pytest.CaptureFixture[str],
) -> None:
    got, text = _run(main, argv(places), capsys)
    assert got == code, text
    assert says in text, text


def test_a_missing_output_directory_is_created_before_the_flight(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Created at the start (so a failure to create it is said before anything flies); here
    no vehicle answers, so the run ends LINK, but the directories are there."""
    log, summary = tmp_path / "new" / "logs" / "o.mcap", tmp_path / "other" / "s.json"
    argv = [*OFFBOARD, "--connect", "udpin:127.0.0.1:9", "--log", str(log),
            "--summary", str(summary)]  # fmt: skip
    from offboard.__main__ import parse_options
    from offboard.app import check_output_paths

    check_output_paths(parse_options(argv))
    assert log.parent.is_dir() and summary.parent.is_dir()
    assert not log.exists() and not summary.exists()
    capsys.readouterr()


def _read_only_mount_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o ro t /mnt"],
                           capture_output=True, timeout=20, check=False)  # fmt: skip
    return probe.returncode == 0


@pytest.mark.skipif(not _read_only_mount_works(), reason="no user + mount namespaces here")
@pytest.mark.parametrize("program", ["offboard", "plant_sim"])
def test_a_read_only_log_directory_is_refused_before_the_flight(
    tmp_path: Path, program: str
) -> None:
    """A read-only file system mounted over the log directory (in a namespace of our own:
    root ignores permission bits, not a read-only mount)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    args = ["--controller", "lqr"] if program == "offboard" else ["--scenario", "hover"]
    cmd = [sys.executable, "-m", program, *args, "--log", str(ro / "flight.mcap")]
    script = f'mount -t tmpfs -o ro tmpfs {ro} && exec "$@"'
    run = subprocess.run(["unshare", "-rm", "sh", "-c", script, "sh", *cmd], cwd=REPO,
                         env={**os.environ}, capture_output=True, text=True, timeout=120,
                         check=False)  # fmt: skip
    text = run.stdout + run.stderr
    assert run.returncode == ExitCode.FILE, text
    assert "Traceback" not in text
    assert f"--log {ro / 'flight.mcap'}: the directory {ro} is not writable" in text
    assert "building" not in text  # said before the controller was even built


def _divide(a: float, b: float) -> float:
    return a / b


def test_a_bug_is_one_line_naming_where_and_internal(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from mavlink_bridge.internal_error import TRACEBACK_ENV, internal_error

    monkeypatch.delenv(TRACEBACK_ENV, raising=False)
    try:
        _divide(1.0, 0.0)
    except ZeroDivisionError as exc:
        code = internal_error("slung-test", exc)
    err = capsys.readouterr().err
    assert code == ExitCode.INTERNAL == 70
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("slung-test: internal error: ZeroDivisionError: float division by zero")
    assert "at test_cli_errors.py:" in err and "(in _divide)" in err
    monkeypatch.setenv(TRACEBACK_ENV, "1")
    try:
        _divide(1.0, 0.0)
    except ZeroDivisionError as exc:
        internal_error("slung-test", exc)
    assert "Traceback" in capsys.readouterr().err  # asked for, for a bug report

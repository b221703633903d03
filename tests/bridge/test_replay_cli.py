"""The replay CLI: info, dump (json/csv, filters), plot, errors and exit codes."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.flight_log.traffic import TELEMETRY_HZ, Packet, flight_point, offboard_traffic
from mavlink_bridge.replay.__main__ import EXIT_FILE, EXIT_OK, EXIT_USAGE, main
from mavlink_bridge.replay.flight_series import extract_flight

ROOT = Path(__file__).resolve().parents[2]
DURATION_S = 4.0


@pytest.fixture(scope="module")
def packets() -> list[Packet]:
    return list(offboard_traffic(DURATION_S))


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory, packets: list[Packet]) -> Path:
    path = tmp_path_factory.mktemp("cli") / "flight.mcap"
    with FlightLogWriter(
        path,
        process="offboard",
        link_name="udpin:127.0.0.1:14540",
        metadata={"controller": "nmpc"},
        attachments={"params.toml": b"M_kg = 4.0\n"},
    ) as log:
        log.register_channel("/offboard/diagnostics", "offboard.Diagnostics", {"type": "object"})
        for p in packets:
            log.packet(p.direction, p.data, p.t_ns, p.msg)
        log.write("/offboard/diagnostics", {"solve_time_s": 0.001}, packets[-1].t_ns)
    return path


def _count(packets: list[Packet], direction: str, message_type: str) -> int:
    return sum(p.direction == direction and p.message_type == message_type for p in packets)


def test_info_prints_counts_per_type_and_direction(
    flight_log: Path, packets: list[Packet], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["info", str(flight_log)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "complete" in out and "TRUNCATED" not in out
    rx = sum(p.direction == "rx" for p in packets)
    assert f"packets:   rx {rx}, tx {len(packets) - rx}" in out
    for line in out.splitlines():
        if line.startswith("ATTITUDE "):
            assert line.split()[1:] == [str(_count(packets, "rx", "ATTITUDE")), "0"]
        if line.startswith("HEARTBEAT "):
            assert line.split()[1:] == ["4", "4"]
    assert "/offboard/diagnostics" in out and "params.toml (11 bytes)" in out
    assert "controller = nmpc" in out and "process:   offboard" in out
    duration = (packets[-1].t_ns - packets[0].t_ns) / 1e9
    assert f"duration:  {duration:.3f} s" in out


def test_info_json(
    flight_log: Path, packets: list[Packet], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["info", "--json", str(flight_log)]) == EXIT_OK
    info = json.loads(capsys.readouterr().out)
    assert info["complete"] is True
    expected = Counter((p.message_type, p.direction) for p in packets)
    got = Counter({(t, d): n for t, by in info["types"].items() for d, n in by.items() if n})
    assert got == expected


def test_dump_json_lines_filtered_by_type_direction_and_time(
    flight_log: Path, packets: list[Packet], capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["dump", str(flight_log), "--type", "attitude", "HEARTBEAT", "--direction", "rx"]
    assert main(args) == EXIT_OK
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert Counter(line["type"] for line in lines) == {
        "ATTITUDE": _count(packets, "rx", "ATTITUDE"),
        "HEARTBEAT": 4,
    }
    assert {line["direction"] for line in lines} == {"rx"}
    assert [line["t_s"] for line in lines] == sorted(line["t_s"] for line in lines)
    first = next(line for line in lines if line["type"] == "ATTITUDE")
    assert first["msg"]["header"]["src_system"] == 1 and "pitch" in first["msg"]
    assert main(["dump", str(flight_log), "--type", "ATTITUDE", "--start", "1", "--end", "2"]) == 0
    window = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(window) == TELEMETRY_HZ  # at k / 50 + 0.1 ms: 1.0001 s .. 1.9801 s
    assert all(1.0 <= line["t_s"] <= 2.0 for line in window)


def test_dump_csv_flattens_arrays(
    flight_log: Path, packets: list[Packet], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["dump", str(flight_log), "--type", "SET_ATTITUDE_TARGET", "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    sent = [p.msg for p in packets if p.message_type == "SET_ATTITUDE_TARGET"]
    assert len(rows) == len(sent)
    assert rows[0]["log_direction"] == "tx" and rows[0]["hdr_src_component"] == "191"
    for row, msg in zip(rows, sent, strict=True):
        assert [float(row[f"q[{i}]"]) for i in range(4)] == pytest.approx(list(msg.q), abs=1e-6)
        assert float(row["thrust"]) == pytest.approx(msg.thrust, abs=1e-6)
        assert int(row["type_mask"]) == msg.type_mask


def test_dump_csv_of_several_types_has_the_union_of_columns(
    flight_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(["dump", str(flight_log), "--type", "ATTITUDE", "DEBUG_VECT", "--format", "csv"]) == 0
    )
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert {"pitch", "name", "x"} <= set(rows[0])
    assert {r["log_type"] for r in rows} == {"ATTITUDE", "DEBUG_VECT"}
    assert all(r["pitch"] == "" for r in rows if r["log_type"] == "DEBUG_VECT")


def test_plot_writes_a_png_and_converts_frames(flight_log: Path, tmp_path: Path) -> None:
    output = tmp_path / "flight.png"
    assert main(["plot", str(flight_log), "-o", str(output)]) == EXIT_OK
    assert output.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and output.stat().st_size > 20_000
    flight = extract_flight(open_flight_log(flight_log))
    k = 120  # a sample 2.4 s in
    point = flight_point(k / TELEMETRY_HZ)
    assert flight.x_m.values[k] == pytest.approx(point.x_m, abs=1e-5)  # x = north
    assert flight.z_m.values[k] == pytest.approx(point.z_m, abs=1e-5)  # z = -down
    assert flight.theta_deg.values[k] == pytest.approx(math.degrees(point.theta_rad), abs=1e-4)
    assert flight.phi_deg.values[k] == pytest.approx(math.degrees(point.phi_rad), abs=1e-4)
    setpoint = math.degrees(point.theta_setpoint_rad)
    assert flight.theta_setpoint_deg.values[k] == pytest.approx(setpoint, abs=1e-4)
    assert flight.thrust_setpoint.values[k] == pytest.approx(point.thrust_setpoint, abs=1e-6)
    assert len(flight.x_setpoint_m) == 0  # no position setpoints in this log


def test_errors_name_the_file_and_exit_non_zero(
    flight_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "missing.mcap"
    assert main(["info", str(missing)]) == EXIT_FILE
    assert f"cannot open flight log {missing}" in capsys.readouterr().err
    assert main(["dump", str(flight_log), "--type", "NO_SUCH"]) == EXIT_FILE
    err = capsys.readouterr().err
    assert str(flight_log) in err and "NO_SUCH" in err and "ATTITUDE" in err
    empty = tmp_path / "empty.mcap"
    with FlightLogWriter(empty, process="t", link_name="x"):
        pass
    assert main(["plot", str(empty)]) == EXIT_FILE
    assert "nothing to plot" in capsys.readouterr().err
    assert main(["dump", str(flight_log), "--format", "xml"]) == EXIT_USAGE
    assert main(["send", str(flight_log), "--to", "udpout:127.0.0.1:9", "--speed", "-1"]) == 2
    assert main([]) == EXIT_USAGE


def test_the_module_runs_as_a_program(flight_log: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "mavlink_bridge.replay", "info", str(flight_log)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "SET_ATTITUDE_TARGET" in done.stdout

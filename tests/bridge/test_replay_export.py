"""`slung-replay dump` of every channel (application channels too, the CSV column clash fixed,
the simulation clock) and `slung-replay export --tlog`, read back by pymavlink's own tlog
reader and by its `mavlogdump.py`."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from mavlink_bridge.dialect import mavlink, mavutil
from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.flight_log.traffic import Packet, offboard_traffic
from mavlink_bridge.replay.__main__ import EXIT_FILE, EXIT_OK, main
from mavlink_bridge.replay.dump import LEADING_COLUMNS

DURATION_S = 3.0
SPEEDUP = 2.5  # the log's wall times run 2.5 x slower than the vehicle's boot clock: lockstep
START_NS = 1_700_000_000_000_000_000
APP = ("/sim/truth", "/offboard/diagnostics", "/offboard/events", "/offboard/summary")


def _lockstep(packets: list[Packet]) -> list[Packet]:
    return [
        Packet(p.direction, p.data, START_NS + round((p.t_ns - START_NS) / SPEEDUP), p.msg)
        for p in packets
    ]


def _records(t_ns: int, k: int) -> dict[str, dict[str, Any]]:
    return {
        "/sim/truth": {"t_s": k * 0.02, "boot_s": 1.0 + k * 0.02, "x_m": 0.1 * k, "mode": "X"},
        "/offboard/diagnostics": {
            "t_s": k * 0.02,
            "state": [0.0, 1.0, 0.0, 0.0, 0.5, 0.0],
            "predicted_states": [[float(k), 2.0], [3.0, 4.0]],
            "solved": True,
        },
    }


@pytest.fixture(scope="module")
def packets() -> list[Packet]:
    return _lockstep(list(offboard_traffic(DURATION_S, START_NS)))


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory, packets: list[Packet]) -> Path:
    path = tmp_path_factory.mktemp("export") / "run.mcap"
    with FlightLogWriter(path, process="offboard", link_name="udpin:127.0.0.1:14540") as log:
        for topic in APP:
            log.register_channel(topic, "t." + topic.rsplit("/", 1)[1], {"type": "object"})
        k = 0
        for p in packets:
            log.packet(p.direction, p.data, p.t_ns, p.msg)
            if p.message_type == "SET_ATTITUDE_TARGET":
                for topic, record in _records(p.t_ns, k).items():
                    log.write(topic, record, p.t_ns + 1)
                k += 1
        log.write("/offboard/events", {"source": "text", "severity": 6, "text": "Armed"}, p.t_ns)
        summary = {"metrics": {"rms_x_m": 0.1, "settle_5deg_s": None}, "controller": "nmpc"}
        log.write("/offboard/summary", summary, p.t_ns + 2)
    return path


def _dump(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    assert main(["dump", *args]) == EXIT_OK
    return capsys.readouterr().out


def test_dump_by_default_writes_every_json_channel(
    log_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = [json.loads(line) for line in _dump(capsys, str(log_path)).splitlines()]
    log = open_flight_log(log_path)
    expected = {t: n for t, n in log.counts.items() if not t.endswith(("/raw", "/bad"))}
    assert Counter(line["topic"] for line in lines) == expected
    assert set(APP) <= set(expected)
    truth = [line for line in lines if line["topic"] == "/sim/truth"]
    assert truth[3]["msg"] == {"t_s": 0.06, "boot_s": 1.06, "x_m": 0.30000000000000004, "mode": "X"}
    assert truth[3]["direction"] == "" and truth[3]["type"] == "/sim/truth"


def test_dump_topics_selects_application_channels(
    log_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _dump(capsys, str(log_path), "--topic", "/offboard/summary", "--type", "HEARTBEAT")
    lines = [json.loads(line) for line in out.splitlines()]
    assert Counter(line["topic"] for line in lines) == {
        "/offboard/summary": 1,
        "/mavlink/rx/HEARTBEAT": 3,
        "/mavlink/tx/HEARTBEAT": 3,
    }
    assert main(["dump", str(log_path), "--topic", "/no/such"]) == EXIT_FILE
    err = capsys.readouterr().err
    assert "/no/such" in err and "/sim/truth" in err


def test_csv_meta_columns_survive_fields_of_the_same_name(
    log_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _dump(capsys, str(log_path), "--type", "HEARTBEAT", "--topic", "/sim/truth",
                "--format", "csv")  # fmt: skip
    rows = list(csv.DictReader(io.StringIO(out)))
    beats = [r for r in rows if r["log_type"] == "HEARTBEAT"]
    assert len(beats) == 6
    by_direction = {r["log_direction"]: r for r in beats}
    assert by_direction["rx"]["type"] == str(mavlink.MAV_TYPE_QUADROTOR)  # HEARTBEAT.type
    assert by_direction["tx"]["type"] == str(mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
    assert by_direction["rx"]["hdr_src_component"] == "1"
    truth = [r for r in rows if r["log_topic"] == "/sim/truth"]
    assert truth[1]["t_s"] == "0.02" and float(truth[1]["log_t_s"]) > 0  # its own t_s kept
    assert truth[1]["log_type"] == "/sim/truth" and truth[1]["log_direction"] == ""


def test_csv_flattens_nested_application_records(
    log_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _dump(capsys, str(log_path), "--topic", "/offboard/diagnostics", "/offboard/summary",
                "--format", "csv")  # fmt: skip
    rows = list(csv.DictReader(io.StringIO(out)))
    diag = [r for r in rows if r["log_topic"] == "/offboard/diagnostics"]
    assert diag[7]["predicted_states[0][0]"] == "7.0" and diag[7]["state[4]"] == "0.5"
    (summary,) = [r for r in rows if r["log_topic"] == "/offboard/summary"]
    assert summary["metrics.rms_x_m"] == "0.1" and summary["metrics.settle_5deg_s"] == ""
    assert summary["controller"] == "nmpc" and summary["state[0]"] == ""


def test_no_mavlink_field_is_named_like_a_leading_column() -> None:
    fields = {f for cls in mavlink.mavlink_map.values() for f in cls.fieldnames}
    assert not fields & set(LEADING_COLUMNS)


def test_dump_on_the_simulation_clock(log_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def span(*args: str) -> float:
        out = _dump(capsys, str(log_path), "--type", "ATTITUDE", *args)
        times = [json.loads(line)["t_s"] for line in out.splitlines()]
        return times[-1] - times[0]

    last_attitude = DURATION_S - 1 / 50
    assert span() == pytest.approx(last_attitude / SPEEDUP, abs=1e-6)
    assert span("--clock", "sim") == pytest.approx(last_attitude, abs=1e-6)
    out = _dump(capsys, str(log_path), "--type", "ATTITUDE", "--clock", "sim", "--start", "1",
                "--end", "2")  # fmt: skip
    assert len(out.splitlines()) == 50  # 1 s of the flight at 50 Hz, not 2.5 s of it


def _read_tlog(path: Path) -> list[Any]:
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    messages = []
    while (m := conn.recv_match()) is not None:
        messages.append(m)
    conn.close()
    return messages


def test_export_tlog_reads_back_with_pymavlink(
    log_path: Path, packets: list[Packet], tmp_path: Path
) -> None:
    tlog = tmp_path / "run.tlog"
    assert main(["export", str(log_path), "--tlog", str(tlog)]) == EXIT_OK
    read = _read_tlog(tlog)
    assert Counter(m.get_type() for m in read) == Counter(p.message_type for p in packets)
    assert [bytes(m.get_msgbuf()) for m in read] == [p.data for p in packets]
    stamps = [m._timestamp for m in read]
    assert stamps == pytest.approx([(p.t_ns // 1000) / 1e6 for p in packets], abs=1e-6)
    rx_only = tmp_path / "rx.tlog"
    assert main(["export", str(log_path), "--tlog", str(rx_only), "--direction", "rx"]) == 0
    assert len(_read_tlog(rx_only)) == sum(p.direction == "rx" for p in packets)
    sim = tmp_path / "sim.tlog"
    assert main(["export", str(log_path), "--tlog", str(sim), "--clock", "sim"]) == 0
    sim_stamps = [m._timestamp for m in _read_tlog(sim)]
    assert sim_stamps[-1] - sim_stamps[0] == pytest.approx(DURATION_S, abs=0.05)


def test_mavlogdump_reads_the_exported_tlog(
    log_path: Path, packets: list[Packet], tmp_path: Path
) -> None:
    tlog = tmp_path / "run.tlog"
    assert main(["export", str(log_path), "--tlog", str(tlog)]) == EXIT_OK
    mavlogdump = Path(sys.executable).with_name("mavlogdump.py")
    done = subprocess.run(
        [sys.executable, str(mavlogdump), "--format", "json", "--dialect", "common", str(tlog)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    assert Counter(line["meta"]["type"] for line in lines) == Counter(
        p.message_type for p in packets
    )


def test_export_errors(log_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(log_path), "--tlog", str(tmp_path / "no" / "x.tlog")]) == EXIT_FILE
    assert "cannot write" in capsys.readouterr().err
    empty = tmp_path / "empty.mcap"
    with FlightLogWriter(empty, process="t", link_name="x"):
        pass
    assert main(["export", str(empty), "--tlog", str(tmp_path / "e.tlog")]) == EXIT_FILE
    assert main(["dump", str(empty), "--clock", "sim"]) == EXIT_FILE
    assert "no simulation clock" in capsys.readouterr().err


def test_send_paces_by_the_simulation_clock(
    log_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mavlink_bridge.flight_log.sim_clock import sim_clock
    from mavlink_bridge.replay.selection import TimeWindow
    from mavlink_bridge.replay.send import send

    log = open_flight_log(log_path)
    clock = sim_clock(log)
    assert clock is not None and clock.speedup() == pytest.approx(SPEEDUP, rel=1e-3)
    url = "udpout:127.0.0.1:9"  # discard: nobody listens, the pacing is what is measured
    wall = send(log, ["/mavlink/rx/raw"], url, 10.0, TimeWindow(None, None))
    sim = send(log, ["/mavlink/rx/raw"], url, 10.0, TimeWindow(None, None), retime=clock.to_sim_ns)
    assert wall.packets == sim.packets
    assert wall.elapsed_s == pytest.approx(DURATION_S / SPEEDUP / 10, abs=0.05)
    assert sim.elapsed_s == pytest.approx(DURATION_S / 10, abs=0.05)
    args = ["send", str(log_path), "--to", url, "--speed", "0", "--clock", "sim", "--end", "1"]
    assert main(args) == EXIT_OK
    # 1 s of the flight: 50 bundles of 4, and the heartbeat + SYS_STATUS at 0 s and at 1 s
    assert f"sent {4 * 50 + 2 * 2} packets" in capsys.readouterr().err


def test_export_parquet_holds_the_csv_dumps_table(
    log_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pq = pytest.importorskip("pyarrow.parquet")  # a test dependency; optional for users
    out = tmp_path / "run.parquet"
    assert main(["export", str(log_path), "--parquet", str(out)]) == EXIT_OK
    capsys.readouterr()
    assert main(["dump", str(log_path), "--format", "csv"]) == EXIT_OK
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    table = pq.read_table(out)
    assert table.num_rows == len(rows) > 0
    assert table.column_names == list(rows[0].keys())
    columns = table.to_pydict()
    assert Counter(columns["log_topic"]) == Counter(r["log_topic"] for r in rows)
    truth = [i for i, t in enumerate(columns["log_topic"]) if t == "/sim/truth"]
    assert [columns["x_m"][i] for i in truth] == [float(rows[i]["x_m"]) for i in truth]
    heartbeat = [i for i, t in enumerate(columns["log_type"]) if t == "HEARTBEAT"]
    # HEARTBEAT's own `type` keeps its column: the vehicle's quadrotor (2), the companion's 18
    kinds = {(columns["hdr_src_component"][i], columns["type"][i]) for i in heartbeat}
    assert kinds == {(1, 2), (191, 18)}

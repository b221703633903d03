"""FlightLogWriter + open_flight_log round trip on real pymavlink-encoded traffic."""

from __future__ import annotations

import json
import math
import threading
from collections import Counter
from pathlib import Path

import pytest

from mavlink_bridge.errors import FlightLogError
from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.flight_log.traffic import Packet, offboard_traffic

RAW_TOPICS = ["/mavlink/rx/raw", "/mavlink/tx/raw"]


def _write(path: Path, packets: list[Packet], **kwargs: object) -> FlightLogWriter:
    log = FlightLogWriter(path, process="test", link_name="udpin:127.0.0.1:14540", **kwargs)  # type: ignore[arg-type]
    for p in packets:
        log.packet(p.direction, p.data, p.t_ns, p.msg)
    log.close()
    return log


def _strict_json(data: bytes) -> object:
    def reject(constant: str) -> None:
        raise AssertionError(f"non-JSON constant {constant} in a record")

    return json.loads(data, parse_constant=reject)


@pytest.fixture(scope="module")
def traffic() -> list[Packet]:
    return list(offboard_traffic(3.0))


def test_round_trip_is_byte_identical_in_order_with_counts(
    tmp_path: Path, traffic: list[Packet]
) -> None:
    path = tmp_path / "run.mcap"
    _write(path, traffic)
    log = open_flight_log(path)
    assert not log.truncated
    assert "complete" in log.recovery_message
    read = list(log.messages(RAW_TOPICS))
    assert [m.data for m in read] == [p.data for p in traffic]
    assert [m.log_time_ns for m in read] == [p.t_ns for p in traffic]
    assert [m.topic for m in read] == [f"/mavlink/{p.direction}/raw" for p in traffic]
    expected = Counter(f"/mavlink/{p.direction}/{p.message_type}" for p in traffic)
    decoded = {t: n for t, n in log.counts.items() if not t.endswith("/raw")}
    assert decoded == dict(expected)
    assert log.counts["/mavlink/rx/raw"] == sum(p.direction == "rx" for p in traffic)
    for topic in RAW_TOPICS:
        sequences = [m.sequence for m in log.messages([topic])]
        assert sequences == list(range(len(sequences)))


def test_decoded_records_carry_fields_and_header(tmp_path: Path, traffic: list[Packet]) -> None:
    path = tmp_path / "run.mcap"
    _write(path, traffic)
    log = open_flight_log(path)
    sent = [p for p in traffic if p.message_type == "SET_ATTITUDE_TARGET"]
    records = [_strict_json(m.data) for m in log.messages(["/mavlink/tx/SET_ATTITUDE_TARGET"])]
    assert len(records) == len(sent)
    for packet, record in zip(sent, records, strict=True):
        assert isinstance(record, dict)
        assert record["header"] == {
            "msg_id": 82,
            "src_system": 1,
            "src_component": 191,
            "seq": packet.msg.get_seq(),
        }
        assert record["q"] == pytest.approx(list(packet.msg.q))
        assert record["thrust"] == pytest.approx(packet.msg.thrust)
    load = next(log.messages(["/mavlink/rx/DEBUG_VECT"])).json()
    assert load["name"] == "LOAD"
    channel = next(c for c in log.channels.values() if c.topic == "/mavlink/rx/ATTITUDE")
    assert channel.message_encoding == "json"
    assert channel.schema_name == "mavlink.common.ATTITUDE"
    assert channel.metadata["direction"] == "rx"
    raw = next(c for c in log.channels.values() if c.topic == "/mavlink/tx/raw")
    assert raw.metadata["link"] == "udpin:127.0.0.1:14540"
    assert raw.metadata["dialect"] == "common"
    assert raw.schema is None


def test_nan_and_infinity_are_written_as_null(tmp_path: Path) -> None:

    from mavlink_bridge.dialect import mavlink

    mav = mavlink.MAVLink(None, 1, 1)
    msg = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1.0, math.nan, math.nan, 0, 0, 0, 0)
    data = bytes(msg.pack(mav))
    path = tmp_path / "nan.mcap"
    with FlightLogWriter(path, process="test", link_name="x") as log:
        log.packet("tx", data, 1, msg)
        log.register_channel("/offboard/diag", "offboard.Diag", {"type": "object"})
        log.write("/offboard/diag", {"cost": math.inf, "xs": [1.0, math.nan], "ok": 1}, 2)
    read = open_flight_log(path)
    command = _strict_json(next(read.messages(["/mavlink/tx/COMMAND_LONG"])).data)
    assert isinstance(command, dict)
    assert command["param1"] == 1.0 and command["param2"] is None and command["param3"] is None
    diag = _strict_json(next(read.messages(["/offboard/diag"])).data)
    assert diag == {"cost": None, "xs": [1.0, None], "ok": 1}
    assert next(read.messages(["/mavlink/tx/raw"])).data == data  # the wire bytes keep NaN


def test_bad_data_is_counted_and_kept(tmp_path: Path, traffic: list[Packet]) -> None:
    path = tmp_path / "bad.mcap"
    garbage = b"\xfd\x09garbage\x00\x01"
    with FlightLogWriter(path, process="test", link_name="x") as log:
        log.packet("rx", traffic[0].data, 10, traffic[0].msg)
        log.packet("rx", garbage, 11, None)
        stats = log.stats
    assert stats.bad_packets == 1 and stats.rx_packets == 1
    read = open_flight_log(path)
    assert [m.data for m in read.messages(["/mavlink/rx/bad"])] == [garbage]
    assert [m.data for m in read.messages(["/mavlink/rx/raw"])] == [traffic[0].data]


def test_tx_without_message_is_decoded_from_its_bytes(
    tmp_path: Path, traffic: list[Packet]
) -> None:
    setpoint = next(p for p in traffic if p.message_type == "SET_ATTITUDE_TARGET")
    path = tmp_path / "raw_tx.mcap"
    with FlightLogWriter(path, process="replay", link_name="x") as log:
        log.packet("tx", setpoint.data, 1, None)  # what MavLink.send_raw passes
        log.packet("tx", b"\x00\x01\x02", 2, None)  # not a frame: raw only
        stats = log.stats
    assert stats.undecoded_packets == 1 and stats.decoded_records == 1
    read = open_flight_log(path)
    assert read.counts["/mavlink/tx/raw"] == 2
    record = next(read.messages(["/mavlink/tx/SET_ATTITUDE_TARGET"])).json()
    assert record["thrust"] == pytest.approx(setpoint.msg.thrust)


def test_raw_only_writer_has_no_decoded_channels(tmp_path: Path, traffic: list[Packet]) -> None:
    path = tmp_path / "raw_only.mcap"
    _write(path, traffic[:50], decode=False)
    read = open_flight_log(path)
    assert set(read.counts) <= set(RAW_TOPICS)
    assert sum(read.counts.values()) == 50


def test_metadata_and_attachments(tmp_path: Path) -> None:
    path = tmp_path / "meta.mcap"
    params = b"[physics]\nM_kg = 4.0\n"
    with FlightLogWriter(
        path,
        process="offboard",
        link_name="udpout:127.0.0.1:14580",
        metadata={"controller": "nmpc", "rate_hz": "50"},
        attachments={"params.toml": params},
    ):
        pass
    read = open_flight_log(path)
    run = read.metadata["run"]
    assert run["process"] == "offboard" and run["link"] == "udpout:127.0.0.1:14580"
    assert run["package_version"] and run["command_line"] and "git_revision" in run
    assert read.metadata["config"] == {"controller": "nmpc", "rate_hz": "50"}
    assert read.attachments == {"params.toml": params}
    assert read.metadata["writer_stats"]["closed"] == "True"


def test_concurrent_writers_lose_nothing(tmp_path: Path, traffic: list[Packet]) -> None:
    path = tmp_path / "threads.mcap"
    log = FlightLogWriter(path, process="test", link_name="x", flush_interval_s=0.01)
    log.register_channel("/app/tick", "app.Tick", {"type": "object"})
    chunks = [traffic[i::4] for i in range(4)]

    def work(index: int) -> None:
        for p in chunks[index]:
            log.packet(p.direction, p.data, p.t_ns, p.msg)
            log.write("/app/tick", {"thread": index}, p.t_ns)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    log.close()
    read = open_flight_log(path)
    assert Counter(m.data for m in read.messages(RAW_TOPICS)) == Counter(p.data for p in traffic)
    ticks = Counter(m.json()["thread"] for m in read.messages(["/app/tick"]))
    assert ticks == {i: len(chunks[i]) for i in range(4)}
    assert log.stats.packet_cost.samples == len(traffic)
    assert log.stats.flushes >= 1


def test_close_is_idempotent_and_later_packets_are_dropped(
    tmp_path: Path, traffic: list[Packet]
) -> None:
    path = tmp_path / "closed.mcap"
    log = FlightLogWriter(path, process="test", link_name="x")
    log.packet("rx", traffic[0].data, 1, traffic[0].msg)
    log.close()
    log.close()
    log.packet("rx", traffic[1].data, 2, traffic[1].msg)
    assert log.stats.dropped_after_close == 1 and log.closed
    assert open_flight_log(path).counts["/mavlink/rx/raw"] == 1


def test_errors_name_the_file_and_the_problem(tmp_path: Path) -> None:
    with pytest.raises(FlightLogError, match=r"cannot create flight log .*missing"):
        FlightLogWriter(tmp_path / "missing" / "x.mcap", process="t", link_name="x")
    with FlightLogWriter(tmp_path / "a.mcap", process="t", link_name="x") as log:
        with pytest.raises(FlightLogError, match="not registered"):
            log.write("/app/none", {}, 1)
        with pytest.raises(FlightLogError, match="reserved"):
            log.register_channel("/mavlink/rx/FOO", "x", {"type": "object"})
        log.register_channel("/app/a", "app.A", {"type": "object"})
        log.register_channel("/app/a", "app.A", {"type": "object"})  # same: no-op
        with pytest.raises(FlightLogError, match="another schema"):
            log.register_channel("/app/a", "app.A", {"type": "array"})
    with pytest.raises(FlightLogError, match=r"cannot open flight log .*nope\.mcap"):
        open_flight_log(tmp_path / "nope.mcap")
    text = tmp_path / "notes.txt"
    text.write_text("not mcap at all\n")
    with pytest.raises(FlightLogError, match=r"notes\.txt is not a flight log"):
        open_flight_log(text)

"""A damaged chunk costs only that chunk: the reader steps over it (by its own length, or with
the summary's chunk index when the length itself is damaged), reads on, and says CORRUPTED
(which chunk, its time range, how many messages), keeping TRUNCATED for a file that ends
early."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex, Message
from mcap.stream_reader import breakup_chunk

from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.flight_log.traffic import offboard_traffic
from mavlink_bridge.replay.__main__ import main as replay_main

RAW_TOPICS = ["/mavlink/rx/raw", "/mavlink/tx/raw"]


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[bytes]]:
    path = tmp_path_factory.mktemp("corrupt") / "clean.mcap"
    packets = list(offboard_traffic(30.0))
    with FlightLogWriter(path, process="test", link_name="x", chunk_size=64 * 1024) as log:
        for p in packets:
            log.packet(p.direction, p.data, p.t_ns, p.msg)
    return path, [p.data for p in packets]


def _chunks(path: Path) -> list[ChunkIndex]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def _damaged(path: Path, out: Path, where: Callable[[ChunkIndex], int], keep: float = 1.0) -> Path:
    data = bytearray(path.read_bytes())
    chunk = _chunks(path)[len(_chunks(path)) // 2]
    data[where(chunk)] ^= 0x10  # one flipped bit
    out.write_bytes(bytes(data[: int(len(data) * keep)]))
    return out


def _in_chunk(path: Path, chunk: ChunkIndex, topics: list[str] | None = None) -> int:
    """Messages in one chunk of the intact file (read with mcap's own records)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        f.seek(chunk.chunk_start_offset + 9)  # opcode + length
        records = breakup_chunk(Chunk.read(ReadDataStream(f)))
    wanted = {i for i, c in summary.channels.items() if topics is None or c.topic in topics}
    return sum(1 for r in records if isinstance(r, Message) and r.channel_id in wanted)


def _raw_in_chunk(path: Path, chunk: ChunkIndex) -> int:
    return _in_chunk(path, chunk, RAW_TOPICS)


@pytest.mark.parametrize(
    "where",
    [
        pytest.param(lambda c: c.chunk_start_offset + c.chunk_length // 2, id="data"),
        pytest.param(lambda c: c.chunk_start_offset + 3, id="length"),
        pytest.param(lambda c: c.chunk_start_offset, id="opcode"),
    ],
)
def test_one_flipped_byte_costs_one_chunk(
    clean_log: tuple[Path, list[bytes]], tmp_path: Path, where: Callable[[ChunkIndex], int]
) -> None:
    path, packets = clean_log
    clean = open_flight_log(path)
    chunk = _chunks(path)[len(_chunks(path)) // 2]
    bad = open_flight_log(_damaged(path, tmp_path / "bad.mcap", where))
    assert not bad.truncated and len(bad.corrupted) == 1
    lost = bad.corrupted[0]
    assert lost.number == len(_chunks(path)) // 2
    assert (lost.start_ns, lost.end_ns) == (chunk.message_start_time, chunk.message_end_time)
    assert lost.messages_lost == clean.message_count - bad.message_count
    assert bad.message_count >= clean.message_count - lost.messages_lost  # type: ignore[operator]
    # every other chunk is read, in order: the packets are the clean ones minus one chunk's
    recovered = [m.data for m in bad.messages(RAW_TOPICS)]
    in_chunk = _raw_in_chunk(path, chunk)
    assert len(recovered) == len(packets) - in_chunk
    assert recovered[-1] == packets[-1] and recovered[0] == packets[0]
    message = bad.recovery_message
    assert "CORRUPTED" in message and "TRUNCATED" not in message
    assert f"chunk {lost.number}" in message and f"{lost.messages_lost} messages lost" in message
    assert bad.metadata["writer_stats"]["closed"] == "True"  # the summary section was read too


def test_corrupted_and_truncated_are_told_apart(
    clean_log: tuple[Path, list[bytes]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = clean_log
    damaged = _damaged(path, tmp_path / "both.mcap",
                       lambda c: c.chunk_start_offset + c.chunk_length // 2, keep=0.9)  # fmt: skip
    log = open_flight_log(damaged)
    assert log.truncated and len(log.corrupted) == 1
    # no summary in a truncated file: the lost count comes from the chunk's message indexes
    assert log.corrupted[0].messages_lost is not None and log.corrupted[0].messages_lost > 0
    assert "CORRUPTED" in log.recovery_message and "TRUNCATED" in log.recovery_message
    assert replay_main(["info", str(damaged)]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "CORRUPTED" in err and "TRUNCATED" in err


def test_replay_info_says_corrupted_not_truncated(
    clean_log: tuple[Path, list[bytes]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, _ = clean_log
    damaged = _damaged(path, tmp_path / "flip.mcap",
                       lambda c: c.chunk_start_offset + c.chunk_length // 2)  # fmt: skip
    assert replay_main(["info", "--json", str(damaged)]) == 0
    captured = capsys.readouterr()
    assert "CORRUPTED" in captured.err and "TRUNCATED" not in captured.err
    assert '"complete": false' in captured.out and '"truncated": false' in captured.out
    assert '"messages_lost": ' in captured.out


@pytest.mark.parametrize("keep", [1.0, 0.97], ids=["complete", "truncated"])
def test_two_damaged_chunks_are_both_named(
    clean_log: tuple[Path, list[bytes]], tmp_path: Path, keep: float
) -> None:
    """With the index (complete file) or without it (truncated: numbered as met), each
    damaged chunk is named by its place and costs its own messages only."""
    path, _ = clean_log
    chunks = _chunks(path)
    data = bytearray(path.read_bytes())
    for k in (5, 20):
        data[chunks[k].chunk_start_offset + chunks[k].chunk_length // 2] ^= 0x01
    bad_path = tmp_path / "two.mcap"
    bad_path.write_bytes(bytes(data[: int(len(data) * keep)]))
    bad = open_flight_log(bad_path)
    assert [c.number for c in bad.corrupted] == [5, 20]
    assert bad.truncated == (keep < 1.0)
    raw = sum(_raw_in_chunk(path, chunks[k]) for k in (5, 20))
    clean_raw = sum(1 for _ in open_flight_log(path).messages(RAW_TOPICS))
    if keep == 1.0:
        assert sum(1 for _ in bad.messages(RAW_TOPICS)) == clean_raw - raw
    assert bad.messages_lost == sum(_in_chunk(path, chunks[k]) for k in (5, 20))

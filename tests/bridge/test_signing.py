"""MAVLink 2 signing on real loopback sockets: the key file, the CLI that makes one, what a
signed link accepts and refuses (unsigned, another key, a replay, also after a restart), and
the timestamp rules (wall clock, never backwards, persisted)."""

from __future__ import annotations

import itertools
import os
import socket
import struct
from collections.abc import Iterator
from pathlib import Path

import pytest
from fake_autopilot import free_udp_port

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.link import MavLink
from mavlink_bridge.signing import (
    SigningError,
    SigningSession,
    SigningState,
    is_signed_frame,
    load_key,
    timestamp_now,
    write_new_key,
)
from mavlink_bridge.signing_cli import main as signing_key_main

POLL_S = 0.3  # bounded waits for a datagram on loopback


def _heartbeat() -> object:
    return mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3)


def _frame_timestamp(raw: bytes) -> int:
    low, high = struct.unpack("<IH", raw[-12:-6])
    return int(low + (high << 32))


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "link.key"
    assert signing_key_main(["new", str(path)]) == ExitCode.OK
    return path


@pytest.fixture
def receiver(key_file: Path) -> Iterator[tuple[MavLink, int]]:
    port = free_udp_port()
    link = MavLink(
        f"udpin:127.0.0.1:{port}",
        source_system=1,
        source_component=191,
        signing=SigningSession(load_key(key_file), "offboard"),
    )
    yield link, port
    link.close()


def _sender(port: int, key_file: Path | None, role: str = "plant") -> MavLink:
    session = None if key_file is None else SigningSession(load_key(key_file), role)
    return MavLink(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, signing=session)


def _poll_all(link: MavLink, rounds: int = 3) -> list[object]:
    out: list[object] = []
    for _ in range(rounds):
        out += link.poll(POLL_S)
    return out


# -- the key file --------------------------------------------------------------------------------
def test_key_file_errors_say_what_is_wrong(tmp_path: Path) -> None:
    cases = {
        "missing": (None, "does not exist"),
        "short": ("abcd\n", "64 hex digits"),
        "not-hex": ("zz" * 32 + "\n", "not hexadecimal"),
        "zero": ("00" * 32 + "\n", "all-zero"),
        "binary": (None, "not hexadecimal"),
    }
    for name, (text, expected) in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
            path.chmod(0o600)
        if name == "binary":
            path.write_bytes(b"\xff" * 64)
            path.chmod(0o600)
        with pytest.raises(SigningError, match=expected):
            load_key(path)
    readable = write_new_key(tmp_path / "shared.key").path
    readable.chmod(0o640)
    with pytest.raises(SigningError, match=r"read by other users \(mode 640\).*chmod 600"):
        load_key(readable)
    with pytest.raises(SigningError, match="not a regular file"):
        load_key(tmp_path)


def test_signing_key_cli_creates_checks_and_refuses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "k"
    assert signing_key_main(["new", str(path)]) == ExitCode.OK
    assert os.stat(path).st_mode & 0o777 == 0o600
    text = path.read_text().strip()
    assert len(text) == 64 and bytes.fromhex(text) != bytes(32)
    assert signing_key_main(["new", str(path)]) == ExitCode.FILE  # never overwrites silently
    assert "pass --force" in capsys.readouterr().err
    assert path.read_text().strip() == text
    assert signing_key_main(["new", "--force", str(path)]) == ExitCode.OK
    assert path.read_text().strip() != text
    assert signing_key_main(["check", str(path)]) == ExitCode.OK
    out = capsys.readouterr().out
    assert load_key(path).fingerprint in out and path.read_text().strip() not in out
    path.chmod(0o644)
    assert signing_key_main(["check", str(path)]) == ExitCode.CONFIG
    assert "chmod 600" in capsys.readouterr().err
    assert signing_key_main(["new", str(tmp_path / "no" / "dir" / "k")]) == ExitCode.FILE
    assert signing_key_main([]) == ExitCode.USAGE
    assert signing_key_main(["--help"]) == ExitCode.OK


# -- what a signed link takes --------------------------------------------------------------------
def test_signed_frames_pass_unsigned_and_foreign_ones_are_refused_and_counted(
    key_file: Path, receiver: tuple[MavLink, int], tmp_path: Path
) -> None:
    link, port = receiver
    signed = _sender(port, key_file)
    unsigned = _sender(port, None)
    other_key = write_new_key(tmp_path / "other.key").path
    foreign = _sender(port, other_key)
    try:
        raw = signed.send(_heartbeat())
        assert is_signed_frame(raw) and len(raw) == 12 + 9 + 13  # header+CRC, payload, signature
        got = _poll_all(link)
        assert [m.get_type() for m in got] == ["HEARTBEAT"]  # type: ignore[attr-defined]
        for _ in range(3):
            assert not is_signed_frame(unsigned.send(_heartbeat()))
        for _ in range(2):
            foreign.send(_heartbeat())
        assert _poll_all(link) == []
        st = link.stats
        assert (st.rx_packets, st.rx_unsigned, st.rx_bad_signature, st.rx_replayed) == (1, 3, 2, 0)
        assert st.rx_bad == 0 and st.rx_refused == 5
        signed.send(_heartbeat())  # the real sender is still heard
        assert len(_poll_all(link)) == 1
    finally:
        for s in (signed, unsigned, foreign):
            s.close()


def test_a_replayed_frame_is_refused_also_after_the_receiver_restarts(
    key_file: Path, receiver: tuple[MavLink, int]
) -> None:
    link, port = receiver
    sender = _sender(port, key_file)
    replayer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        recorded = [sender.send(_heartbeat()) for _ in range(3)]
        assert len(_poll_all(link)) == 3
        for raw in recorded:  # the same bytes again, from another socket
            replayer.sendto(raw, ("127.0.0.1", port))
        assert _poll_all(link) == []
        assert link.stats.rx_replayed == 3 and link.stats.rx_packets == 3
        link.close()  # the accepted streams' timestamps are saved beside the key
        port2 = free_udp_port()
        restarted = MavLink(
            f"udpin:127.0.0.1:{port2}",
            source_system=1,
            source_component=191,
            signing=SigningSession(load_key(key_file), "offboard"),
        )
        try:
            for raw in recorded:
                replayer.sendto(raw, ("127.0.0.1", port2))
            assert _poll_all(restarted) == []
            assert restarted.stats.rx_replayed == 3
        finally:
            restarted.close()
    finally:
        sender.close()
        replayer.close()


def test_a_forged_frame_with_a_future_timestamp_does_not_lock_the_real_sender_out(
    key_file: Path, receiver: tuple[MavLink, int]
) -> None:
    """pymavlink's own check moves a stream's timestamp before verifying the signature; ours
    verifies first, so a forgery cannot make the real sender's next frames look old."""
    link, port = receiver
    sender = _sender(port, key_file)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        raw = bytearray(sender.send(_heartbeat()))
        assert len(_poll_all(link)) == 1
        forged = raw[:-12] + struct.pack("<IH", 0xFFFFFFFF, 0xFFFF) + b"\x00" * 6
        attacker.sendto(bytes(forged), ("127.0.0.1", port))
        assert _poll_all(link) == [] and link.stats.rx_bad_signature == 1
        sender.send(_heartbeat())
        assert len(_poll_all(link)) == 1
    finally:
        sender.close()
        attacker.close()


def test_timestamps_follow_the_wall_clock_and_never_go_backwards(key_file: Path) -> None:
    port = free_udp_port()
    key = load_key(key_file)
    before = timestamp_now()
    sender = MavLink(
        f"udpout:127.0.0.1:{port}",
        source_system=1,
        source_component=1,
        signing=SigningSession(key, "plant"),
    )
    stamps = [_frame_timestamp(sender.send(_heartbeat())) for _ in range(5)]
    after = timestamp_now()
    sender.close()
    assert before <= stamps[0] and stamps[-1] <= after + 5
    assert all(b > a for a, b in itertools.pairwise(stamps))
    saved = SigningState.read(key.state_path("plant")).timestamp
    assert saved >= stamps[-1]
    # A state file ahead of the clock (the clock was set back, or a previous run signed into
    # the future): the next run starts after it, not at the wall clock.
    ahead = timestamp_now() + 10**9
    SigningState(ahead, {}).write(key.state_path("plant"))
    again = MavLink(
        f"udpout:127.0.0.1:{port}",
        source_system=1,
        source_component=1,
        signing=SigningSession(key, "plant"),
    )
    try:
        assert _frame_timestamp(again.send(_heartbeat())) > ahead
    finally:
        again.close()
    assert SigningState.read(key.state_path("plant")).timestamp > ahead


def test_a_damaged_state_file_is_a_clear_error(key_file: Path) -> None:
    key = load_key(key_file)
    key.state_path("plant").write_text("{not json")
    with pytest.raises(SigningError, match=r"signing state .* is damaged"):
        SigningSession(key, "plant")


def test_a_state_file_that_cannot_be_written_in_flight_is_kept_as_an_error(
    key_file: Path,
) -> None:
    key = load_key(key_file)
    session = SigningSession(key, "plant")
    link = MavLink(f"udpout:127.0.0.1:{free_udp_port()}", source_system=1, source_component=1,
                   signing=session)  # fmt: skip
    state = key.state_path("plant")
    state.unlink()
    state.mkdir()  # the file cannot be replaced now (as a full disk would refuse it)
    try:
        session.save_quietly()
        assert session.last_save_error is not None and "signing state" in session.last_save_error
        link.send(_heartbeat())  # the flight goes on
        link.close()  # and the exit too
        assert session.last_save_error is not None
    finally:
        state.rmdir()

"""MAVLink 2 message signing: the key file, the persisted timestamps, and the check.

The byte format is pymavlink's (the spec's): a signed frame carries link id (1 byte),
timestamp (6 bytes, 10 us units since 2015-01-01 00:00 UTC) and the first 6 bytes of
SHA-256(secret key + header + payload + CRC + link id + timestamp). This module adds what a
process needs around it:

- the key file: 64 hex characters (32 bytes), readable by its owner only (`load_key`,
  `write_new_key`; the command `slung-signing-key`);
- the state file beside the key (`KEY.<role>.state`, JSON): the last timestamp this process
  signed with and the newest timestamp of every stream it accepted, so that a restart never
  signs with a timestamp it already used and never accepts a packet it already accepted;
- `Signer`: attached to one pymavlink MAVLink object (one link), it signs every outgoing
  frame with a timestamp that follows the wall clock and never goes backwards, and checks
  every incoming frame. Its check verifies the signature *before* it updates a stream's
  timestamp (pymavlink's own updates it first, so a forged frame with a far-future
  timestamp would lock the real sender out), and says why a frame was refused.

Frames refused by the check reach the link as pymavlink's BAD_DATA "Invalid signature"; the
link counts them by `Signer.take_verdict()` (unsigned, bad signature, replayed).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import stat
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from .errors import BridgeError

KEY_BYTES = 32
KEY_HEX_CHARS = 2 * KEY_BYTES
SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01 00:00:00 UTC
TICKS_PER_S = 100_000  # the timestamp counts 10 us
NEW_STREAM_MAX_AGE_TICKS = 60 * TICKS_PER_S  # the spec: a new stream may be 1 min behind
SAVE_PERIOD_S = 10.0  # the state file is rewritten at most this often (and at close)
SIGNATURE_BLOCK_LEN = 13
_SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED in incompat_flags
_MAX_STREAMS = 256  # streams remembered in the state file


class SigningError(BridgeError):
    """The signing key or its state file cannot be used (names the file and the fix)."""


class Verdict(StrEnum):
    """Why an incoming frame was refused."""

    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"  # signed, but not with our key (or altered)
    REPLAYED = "replayed"  # signed with our key, but its timestamp was already used


@dataclass(frozen=True)
class SigningKey:
    """A 32-byte secret and where it came from (the state file lives beside it)."""

    secret: bytes
    path: Path

    def state_path(self, role: str) -> Path:
        return self.path.with_name(f"{self.path.name}.{role}.state")

    @property
    def fingerprint(self) -> str:
        """A short public name for the key (never the key): SHA-256 of it, 8 hex digits."""
        return hashlib.sha256(self.secret).hexdigest()[:8]


def timestamp_now(unix_s: float | None = None) -> int:
    """The signing timestamp of a wall-clock time (now by default), 10 us since 2015."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


def parse_key(text: str, where: str) -> bytes:
    """The secret of a key file's text: 64 hex digits, surrounding whitespace allowed."""
    body = text.strip()
    if len(body) != KEY_HEX_CHARS:
        raise SigningError(
            f"{where}: a signing key is {KEY_HEX_CHARS} hex digits (32 bytes), this file has "
            f"{len(body)} characters; create one with `slung-signing-key new FILE`"
        )
    try:
        secret = bytes.fromhex(body)
    except ValueError:
        raise SigningError(
            f"{where}: the signing key is not hexadecimal (only 0-9 and a-f); create one with "
            "`slung-signing-key new FILE`"
        ) from None
    if secret == bytes(KEY_BYTES):
        raise SigningError(f"{where}: an all-zero key means 'no signing' in MAVLink")
    return secret


def load_key(path: Path) -> SigningKey:
    """Read a key file; SigningError if it is missing, malformed or readable by others."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise SigningError(
            f"signing key {path} does not exist; create one with `slung-signing-key new {path}`"
        ) from None
    except OSError as exc:
        raise SigningError(f"cannot read the signing key {path}: {exc.strerror}") from None
    if not stat.S_ISREG(mode):
        raise SigningError(f"signing key {path} is not a regular file")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningError(
            f"signing key {path} can be read by other users (mode {stat.S_IMODE(mode):03o}); "
            f"a key others can read signs nothing: `chmod 600 {path}`"
        )
    try:
        text = path.read_bytes().decode("ascii")
    except UnicodeDecodeError:
        raise SigningError(f"{path}: the signing key is not hexadecimal text") from None
    except OSError as exc:
        raise SigningError(f"cannot read the signing key {path}: {exc.strerror}") from None
    return SigningKey(parse_key(text, str(path)), path)


def write_new_key(path: Path, *, overwrite: bool = False) -> SigningKey:
    """Create a key file (mode 600) with a fresh random secret; refuses to overwrite."""
    secret = secrets.token_bytes(KEY_BYTES)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise SigningError(
            f"{path} exists; not overwriting a key (pass --force to replace it)"
        ) from None
    except OSError as exc:
        raise SigningError(f"cannot create the signing key {path}: {exc.strerror}") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        os.fchmod(f.fileno(), 0o600)
        f.write(secret.hex() + "\n")
    for role in ("plant", "offboard"):  # a new key starts new streams
        with contextlib.suppress(OSError):
            SigningKey(secret, path).state_path(role).unlink()
    return SigningKey(secret, path)


StreamKey = tuple[int, int, int]  # (link id, system id, component id), as the spec keys them


@dataclass
class SigningState:
    """What survives a restart: the last timestamp signed with, the accepted streams'."""

    timestamp: int = 0
    streams: dict[StreamKey, int] | None = None

    def to_json(self) -> str:
        streams = {f"{k[0]}/{k[1]}/{k[2]}": v for k, v in (self.streams or {}).items()}
        return json.dumps({"timestamp": self.timestamp, "streams": streams}) + "\n"

    @staticmethod
    def read(path: Path) -> SigningState:
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return SigningState(0, {})
        except (OSError, UnicodeDecodeError) as exc:
            raise SigningError(f"cannot read the signing state {path}: {exc}") from None
        try:
            data = json.loads(text)
            streams: dict[StreamKey, int] = {}
            for name, value in dict(data.get("streams", {})).items():
                link_id, system, component = (int(p) for p in str(name).split("/"))
                streams[(link_id, system, component)] = int(value)
            return SigningState(int(data["timestamp"]), streams)
        except (ValueError, KeyError, TypeError, AttributeError):
            raise SigningError(
                f"the signing state {path} is damaged; delete it only if no one can replay "
                "this key's old traffic (it holds the last timestamps used)"
            ) from None

    def write(self, path: Path) -> None:
        tmp = path.with_name(path.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(self.to_json())
            os.replace(tmp, path)
        except OSError as exc:
            raise SigningError(f"cannot write the signing state {path}: {exc.strerror}") from None


class SigningSession:
    """One process's signing: the key, its state file, and a `Signer` per link."""

    def __init__(
        self, key: SigningKey, role: str, clock_unix_s: Callable[[], float] = time.time
    ) -> None:
        self.key = key
        self.state_path = key.state_path(role)
        self._clock = clock_unix_s
        self.state = SigningState.read(self.state_path)
        self.signers: list[Signer] = []
        self._saved_wall_s = -float("inf")
        self.last_save_error: str | None = None  # a failed save in flight (kept, not raised)
        self.save()  # fails now (clear error) rather than at the end of a flight

    def signer(self, link_id: int) -> Signer:
        streams = dict(self.state.streams or {})
        start = max(timestamp_now(self._clock()), self.state.timestamp + 1)
        s = Signer(self.key.secret, link_id, start, streams, self._clock)
        self.signers.append(s)
        return s

    def save_if_due(self) -> None:
        if self._clock() - self._saved_wall_s >= SAVE_PERIOD_S:
            self.save_quietly()

    def save_quietly(self) -> None:
        """Save; a failure (a full disk) is kept in `last_save_error`, never raised: the
        flight goes on, and the process reports it at the end."""
        try:
            self.save()
            self.last_save_error = None
        except SigningError as exc:
            self.last_save_error = str(exc)
            self._saved_wall_s = self._clock()  # retry at the next period, not every frame

    def save(self) -> None:
        stamps = [self.state.timestamp] + [s.timestamp for s in self.signers]
        streams = dict(self.state.streams or {})
        for s in self.signers:
            for k, v in s.stream_timestamps.items():
                streams[k] = max(v, streams.get(k, 0))
        if len(streams) > _MAX_STREAMS:  # keep the newest
            streams = dict(sorted(streams.items(), key=lambda kv: kv[1])[-_MAX_STREAMS:])
        self.state = SigningState(max(stamps), streams)
        self.state.write(self.state_path)
        self._saved_wall_s = self._clock()


class Signer:
    """Signing of one link (one pymavlink MAVLink object); see the module docstring."""

    def __init__(
        self,
        secret: bytes,
        link_id: int,
        initial_timestamp: int,
        stream_timestamps: dict[StreamKey, int],
        clock_unix_s: Callable[[], float] = time.time,
    ) -> None:
        if not 0 <= link_id <= 255:
            raise SigningError(f"link id {link_id} is not in 0..255")
        self.secret = secret
        self.link_id = link_id
        self._clock = clock_unix_s
        self._initial = initial_timestamp
        self.stream_timestamps = stream_timestamps
        self._mav: Any = None
        self._verdict: Verdict | None = None

    def attach(self, mav: Any) -> None:
        """Sign and check on `mav` (a pymavlink MAVLink) from now on."""
        self._mav = mav
        mav.signing.secret_key = self.secret
        mav.signing.sign_outgoing = True
        mav.signing.link_id = self.link_id
        mav.signing.timestamp = self._initial
        mav.signing.stream_timestamps = self.stream_timestamps
        mav.signing.allow_unsigned_callback = self._refuse_unsigned
        mav.check_signature = self.check_signature  # the decoder calls it by attribute

    @property
    def timestamp(self) -> int:
        """The timestamp the next outgoing frame is signed with."""
        return int(self._mav.signing.timestamp) if self._mav is not None else self._initial

    def before_send(self) -> None:
        """Follow the wall clock: the next frame's timestamp is at least now, never less
        than the last one + 1 (pymavlink adds 1 per frame)."""
        sig = self._mav.signing
        sig.timestamp = max(int(sig.timestamp), timestamp_now(self._clock()))

    def _refuse_unsigned(self, mav: Any, msg_id: int) -> bool:
        if self._verdict is None:
            self._verdict = Verdict.UNSIGNED
        return False

    def take_verdict(self) -> Verdict:
        """Why the frame just refused was refused (then forgotten)."""
        verdict, self._verdict = self._verdict or Verdict.UNSIGNED, None
        return verdict

    def check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """The spec's check, signature first: only an authentic frame moves a stream on."""
        self._verdict = None
        if len(msgbuf) < SIGNATURE_BLOCK_LEN + 12:
            self._verdict = Verdict.BAD_SIGNATURE
            return False
        link_id = msgbuf[-SIGNATURE_BLOCK_LEN]
        low, high = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = low + (high << 32)
        digest = hashlib.sha256(self.secret + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            self._verdict = Verdict.BAD_SIGNATURE
            return False
        stream = (int(link_id), src_system, src_component)
        sig = self._mav.signing
        newest = self.stream_timestamps.get(stream)
        if newest is not None:
            if timestamp <= newest:
                self._verdict = Verdict.REPLAYED
                return False
        elif timestamp + NEW_STREAM_MAX_AGE_TICKS < int(sig.timestamp):
            self._verdict = Verdict.REPLAYED
            return False
        self.stream_timestamps[stream] = timestamp
        sig.timestamp = max(int(sig.timestamp), timestamp)
        return True


def is_signed_frame(raw: bytes) -> bool:
    """Whether a MAVLink 2 frame carries the signed flag."""
    return len(raw) > 2 and raw[0] == 0xFD and bool(raw[2] & _SIGNED_FLAG)


def open_session(path: Path | None, role: str) -> SigningSession | None:
    """The signing session of a `--signing-key` option (None: no signing)."""
    return None if path is None else SigningSession(load_key(path), role)


__all__ = [
    "Signer",
    "SigningError",
    "SigningKey",
    "SigningSession",
    "SigningState",
    "Verdict",
    "is_signed_frame",
    "load_key",
    "open_session",
    "timestamp_now",
    "write_new_key",
]

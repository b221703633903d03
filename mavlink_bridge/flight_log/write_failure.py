"""`LogWriteFailure`: a flight log that stopped being written (disk full, I/O error, file too
large), and where the readable part of it ends."""

from __future__ import annotations

import errno
from dataclasses import dataclass
from datetime import UTC, datetime


def error_text(exc: BaseException) -> str:
    """'ENOSPC: No space left on device' for an OSError, the exception's text otherwise."""
    if isinstance(exc, OSError) and exc.errno is not None:
        name = errno.errorcode.get(exc.errno, str(exc.errno))
        return f"{name}: {exc.strerror or exc}"
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def utc_text(t_ns: int) -> str:
    """A log time [ns since the Unix epoch] as 'YYYY-MM-DD HH:MM:SS.mmm UTC'."""
    stamp = datetime.fromtimestamp(t_ns / 1e9, tz=UTC)
    return stamp.strftime("%Y-%m-%d %H:%M:%S.") + f"{stamp.microsecond // 1000:03d} UTC"


@dataclass(frozen=True)
class LogWriteFailure:
    """The first write that failed. `last_written_ns` is the log time of the newest record
    the file is known to hold (flushed before the failure; None if none was), so the reader
    recovers at least up to it."""

    path: str
    error: str  # "ENOSPC: No space left on device"
    failed_at_ns: int  # wall clock of the failure [ns since the Unix epoch]
    first_ns: int | None  # log time of the first record logged
    last_written_ns: int | None

    @property
    def written_s(self) -> float:
        """Seconds of records the file holds (first record to the last one written)."""
        if self.first_ns is None or self.last_written_ns is None:
            return 0.0
        return (self.last_written_ns - self.first_ns) / 1e9

    def where_it_ends(self) -> str:
        if self.last_written_ns is None:
            return "it holds no records"
        return (
            f"it ends at the last record written, {utc_text(self.last_written_ns)} "
            f"({self.written_s:.3f} s after its first record)"
        )

    def describe(self) -> str:
        """The one line said when the failure happens (and again at exit)."""
        return (
            f"flight log {self.path}: cannot write ({self.error}); the log is INCOMPLETE: "
            f"{self.where_it_ends()}. The flight goes on without it"
        )

    def at_exit(self) -> str:
        """The line a program says when it exits with an incomplete log."""
        return (
            f"the flight log {self.path} is INCOMPLETE: writing failed at "
            f"{utc_text(self.failed_at_ns)} ({self.error}); {self.where_it_ends()}"
        )

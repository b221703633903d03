"""`internal_error`: the last resort of every command line: an unexpected exception (a bug) is
said in one line naming where it happened, and the program exits INTERNAL (70), instead of a
traceback. Set `SLUNG_TRACEBACK=1` to get the whole traceback for a bug report."""

from __future__ import annotations

import os
import sys
import traceback
from pathlib import Path

from .exit_codes import ExitCode

TRACEBACK_ENV = "SLUNG_TRACEBACK"


def describe_bug(exc: BaseException) -> str:
    """'ZeroDivisionError: division by zero at loop.py:123 (in _cycle)'."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = ""
    if frames:
        last = frames[-1]
        where = f" at {Path(last.filename).name}:{last.lineno} (in {last.name})"
    text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return text + where


def internal_error(program: str, exc: BaseException) -> int:
    """Say `exc` as a bug of `program` on stderr; returns ExitCode.INTERNAL."""
    print(
        f"{program}: internal error: {describe_bug(exc)}. This is a bug: please report it "
        f"with this line (and {TRACEBACK_ENV}=1 for the whole traceback)",
        file=sys.stderr,
        flush=True,
    )
    if os.environ.get(TRACEBACK_ENV) == "1":
        traceback.print_exception(exc, file=sys.stderr)
    return ExitCode.INTERNAL

"""`check_output_file`: can a file be written where a command-line option asks, before a
flight starts (so a typo is not discovered after ten minutes of flying)?

The rules (docs/architecture.md, "Exit codes"; every CLI answers a failure with FILE):
the path must not be a directory; its directory is created if missing (as the writers do),
and must then be a writable directory; an existing file must be writable.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import BridgeError


class OutputPathError(BridgeError):
    """An output file cannot be written where it was asked (one line, names the option)."""


def check_output_file(path: Path, option: str) -> Path:
    """Return `path` if a file can be written there; OutputPathError (naming `option`) if not.
    Creates the missing parent directories, as the log and summary writers do."""
    if path.is_dir():
        raise OutputPathError(f"{option} {path} is a directory; give a file name in it")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputPathError(
            f"{option} {path}: {_first_file(parent)} is a file, not a directory"
        ) from None
    except OSError as exc:
        raise OutputPathError(
            f"{option} {path}: cannot create the directory {parent} ({exc.strerror})"
        ) from None
    if not parent.is_dir():
        raise OutputPathError(f"{option} {path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option} {path}: the directory {parent} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputPathError(f"{option} {path}: the file exists and is not writable")
    return path


def _first_file(parent: Path) -> Path:
    """The first component of `parent` that exists and is not a directory."""
    for candidate in (*reversed(parent.parents), parent):
        if candidate.exists() and not candidate.is_dir():
            return candidate
    return parent


def check_output_dir(path: Path, option: str) -> Path:
    """Return `path` once it is (created as) a writable directory; OutputPathError if not."""
    if path.exists() and not path.is_dir():
        raise OutputPathError(f"{option} {path} is a file, not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(
            f"{option} {path}: cannot create the directory ({exc.strerror})"
        ) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option} {path}: the directory is not writable")
    return path

"""What every command line shares: argparse's exit as a code, and checked number types."""

from __future__ import annotations

import argparse
import math

from .exit_codes import ExitCode


def usage_exit_code(exc: SystemExit) -> int:
    """The code of argparse's own exit: 0 after --help, USAGE after an error it printed."""
    return int(exc.code) if isinstance(exc.code, int) else ExitCode.USAGE


def positive_float(text: str) -> float:
    """An argparse type: a finite number above 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v

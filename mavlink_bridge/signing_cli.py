"""`slung-signing-key`: create or check a MAVLink 2 signing key file (docs/security.md).

Exit codes (`ExitCode`): OK; USAGE a bad command line; CONFIG the key file is malformed or
readable by others (`check`); FILE the key cannot be created (it exists, or the directory is
not writable).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .cli_args import usage_exit_code
from .exit_codes import ExitCode
from .signing import SigningError, SigningState, load_key, write_new_key

DESCRIPTION = """\
Create or check the shared secret of MAVLink 2 message signing. Give the same file to both
processes: `slung-plant-sim --signing-key FILE` and `slung-offboard --signing-key FILE`.
The file holds 32 random bytes as 64 hex digits and is readable by its owner only (mode 600);
each process keeps its last signing timestamps beside it (FILE.plant.state,
FILE.offboard.state), so that a restart can be neither replayed nor go back in time.
"""

EPILOG = """\
examples:
  slung-signing-key new ~/.config/slung/link.key
  slung-signing-key check ~/.config/slung/link.key
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slung-signing-key",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    new = sub.add_parser("new", help="create a key file with a fresh random key (mode 600)")
    new.add_argument("file", type=Path, metavar="FILE")
    new.add_argument("--force", action="store_true", help="replace an existing key file")
    check = sub.add_parser("check", help="check a key file; print its fingerprint, not the key")
    check.add_argument("file", type=Path, metavar="FILE")
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error it printed
        return usage_exit_code(exc)
    if args.command == "new":
        try:
            key = write_new_key(args.file, overwrite=args.force)
        except SigningError as exc:
            print(f"slung-signing-key: error: {exc}", file=sys.stderr)
            return ExitCode.FILE
        print(f"signing key {key.path} created (fingerprint {key.fingerprint}, mode 600)")
        return ExitCode.OK
    try:
        key = load_key(args.file)
        states = {role: SigningState.read(key.state_path(role)) for role in ("plant", "offboard")}
    except SigningError as exc:
        print(f"slung-signing-key: error: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    print(f"signing key {key.path}: valid, fingerprint {key.fingerprint}")
    for role, state in states.items():
        if state.timestamp:
            print(f"  {role}: last timestamp {state.timestamp}, {len(state.streams or {})} streams")
    return ExitCode.OK


if __name__ == "__main__":
    sys.exit(main())

"""Run a module as `python -m` would, with the size of any file it writes limited
(RLIMIT_FSIZE): a write beyond the limit fails with EFBIG, as a full disk fails with ENOSPC.
Python ignores SIGXFSZ, so the process sees the error instead of being killed.

    python tests/support/limit_file_size.py BYTES -m MODULE [ARGS...]
"""

from __future__ import annotations

import resource
import runpy
import sys


def main(argv: list[str]) -> None:
    if len(argv) < 3 or argv[1] != "-m":
        raise SystemExit("usage: limit_file_size.py BYTES -m MODULE [ARGS...]")
    limit = int(argv[0])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    sys.argv = [argv[2], *argv[3:]]
    runpy.run_module(argv[2], run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main(sys.argv[1:])

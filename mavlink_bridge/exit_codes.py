"""Exit codes: one table for every command-line program of the project.

`slung-offboard`, `slung-plant-sim`, `slung-replay`, `slung-rerun` and the tools in `tools/`
all return these (docs/architecture.md lists them). It lives in the bridge, the lowest
package that has a command line, so every program can import it.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    OK = 0  # done; or stopped by the user after a clean hand-back
    FAILED = 1  # ran, but the result is a failure (rerun differs, a flight in a tool failed)
    USAGE = 2  # bad command line (argparse's own code)
    CONFIG = 3  # bad configuration: parameter / scenario file, option value, controller
    FILE = 4  # a file cannot be read or written (log, summary, output directory); or the log
    # failed in flight (disk full): the flight went on, the log is incomplete
    LINK = 5  # the MAVLink link cannot be opened, or no vehicle answers on it
    ENGAGE = 6  # the autopilot refused, or did not answer, taking or handing back control
    LOST = 7  # control was lost in flight (the vehicle left offboard control, telemetry lost)
    DEGRADED = 8  # the link was too slow, or the vehicle did not follow the model: handed back
    INTERNAL = 70  # a bug: an unexpected error (the message says where)
    INTERRUPTED = 130  # Ctrl-C / SIGTERM before anything could be finished cleanly

"""`slung-rerun FILE [--controller NAME]`: feed a flight log's telemetry to a fresh controller
and compare its commands with the setpoints that were sent.

Exit codes (`ExitCode`): OK the commands agree within the tolerances; FAILED they differ;
USAGE a bad command line; CONFIG the controller cannot be built; FILE the log cannot be read
or lacks what rerun needs (an offboard log, `slung-offboard --log`); INTERRUPTED.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mavlink_bridge.cli_args import usage_exit_code
from mavlink_bridge.errors import FlightLogError
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import open_flight_log
from mavlink_bridge.internal_error import internal_error

from ..errors import OffboardError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slung-rerun",
        description="Feed an offboard flight log's received telemetry to a fresh controller "
        "(the logged one, or --controller) and compare its commands with the setpoints the "
        "flight sent. Same commands within the tolerances = exit 0.",
    )
    p.add_argument("file", type=Path, help="an offboard MCAP log (slung-offboard --log FILE)")
    p.add_argument("--controller", metavar="NAME", help="default: the logged controller")
    p.add_argument("--hover-thrust", type=float, help="hover throttle 0..1 (default: logged)")
    p.add_argument(
        "--tol-theta-deg", type=float, default=0.1, help="pitch (3-D: and roll), default 0.1 deg"
    )
    p.add_argument("--tol-thrust-n", type=float, default=0.1, help="default 0.1 N")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error it printed
        return usage_exit_code(exc)
    from .compare import rerun  # builds controllers: only when asked

    try:
        log = open_flight_log(args.file)
        if log.damaged:
            print(f"warning: {log.recovery_message}", file=sys.stderr)
        r = rerun(log, args.controller, args.hover_thrust)
    except FlightLogError as exc:
        print(f"slung-rerun: error: {exc}", file=sys.stderr)
        return ExitCode.FILE
    except OffboardError as exc:
        print(f"slung-rerun: error: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    except KeyboardInterrupt:
        print("slung-rerun: interrupted", file=sys.stderr)
        return ExitCode.INTERRUPTED
    except Exception as exc:  # a bug: one line and INTERNAL, not a traceback
        return internal_error("slung-rerun", exc)
    print(
        f"{args.file}: {r.cycles} controller cycles compared with the logged setpoints\n"
        f"  theta  max {r.max_theta_deg:.4f} deg (t={r.worst_t_s:.2f} s), "
        f"RMS {r.rms_theta_deg:.4f} deg  (tolerance {args.tol_theta_deg} deg)\n"
        f"  thrust max {r.max_thrust_n:.4f} N, RMS {r.rms_thrust_n:.4f} N  "
        f"(tolerance {args.tol_thrust_n} N)"
    )
    if r.max_roll_deg is not None:
        print(f"  roll   max {r.max_roll_deg:.4f} deg  (tolerance {args.tol_theta_deg} deg)")
    same = r.max_theta_deg <= args.tol_theta_deg and r.max_thrust_n <= args.tol_thrust_n
    same = same and (r.max_roll_deg is None or r.max_roll_deg <= args.tol_theta_deg)
    print("same commands within tolerance" if same else "commands DIFFER beyond tolerance")
    return ExitCode.OK if same else ExitCode.FAILED


if __name__ == "__main__":
    sys.exit(main())

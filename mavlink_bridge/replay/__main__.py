"""Command line of the flight-log tools (console script `slung-replay`).

Exit codes (`ExitCode`): OK; USAGE a bad command line; FILE the file cannot be read or lacks
what was asked for; LINK the link cannot be opened; INTERRUPTED. A truncated log is read as
far as it goes, with a warning on stderr. Re-running a controller on a log is the offboard's
job: `slung-rerun` (`python -m offboard.rerun`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from ..cli_args import usage_exit_code
from ..errors import FlightLogError, LinkError
from ..exit_codes import ExitCode
from ..flight_log import FlightLog, open_flight_log
from ..internal_error import internal_error
from ..link_url import check_link_url
from .selection import DIRECTION_CHOICES, TimeWindow, directions, json_topics, raw_topics

EXIT_OK = ExitCode.OK
EXIT_USAGE = ExitCode.USAGE
EXIT_FILE = ExitCode.FILE
EXIT_LINK = ExitCode.LINK
EXIT_INTERRUPTED = ExitCode.INTERRUPTED


def _add_window(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--start", type=float, metavar="S", help="from S seconds after log start")
    parser.add_argument("--end", type=float, metavar="S", help="up to S seconds after log start")


def _add_clock(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--clock",
        choices=("wall", "sim"),
        default="wall",
        help="time base (of t_s, the pacing, --start and --end): the log times (wall, "
        "default) or the vehicle's boot clock, the simulation clock of a lockstep run (sim)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slung-replay",
        description="Inspect, dump, plot and re-send MCAP flight logs. (To re-run a controller "
        "on a log: slung-rerun.)",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    info = sub.add_parser("info", help="duration, channels, counts per type, truncation")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="machine-readable output")

    dump = sub.add_parser(
        "dump",
        help="every JSON channel (decoded MAVLink, /sim/truth, /offboard/...) as JSON lines or CSV",
    )
    dump.add_argument("file", type=Path)
    dump.add_argument("--type", dest="types", nargs="+", action="extend", metavar="T",
                      help="MAVLink message types (case-insensitive)")  # fmt: skip
    dump.add_argument("--topic", dest="topics", nargs="+", action="extend", metavar="TOPIC",
                      help="channels by topic, e.g. /sim/truth /offboard/diagnostics")  # fmt: skip
    dump.add_argument("--direction", choices=DIRECTION_CHOICES, default="both")
    dump.add_argument("--format", choices=("json", "csv"), default="json")
    _add_clock(dump)
    _add_window(dump)

    export = sub.add_parser(
        "export", help="the MAVLink traffic as a .tlog (MAVProxy, QGC), or a Parquet table"
    )
    export.add_argument("file", type=Path)
    target = export.add_mutually_exclusive_group(required=True)
    target.add_argument("--tlog", type=Path, metavar="OUT.tlog", help="raw packets, pymavlink tlog")
    target.add_argument("--parquet", type=Path, metavar="OUT.parquet",
                        help="decoded channels as the CSV's table (needs pyarrow)")  # fmt: skip
    export.add_argument("--type", dest="types", nargs="+", action="extend", metavar="T",
                        help="Parquet: message types (default: every channel)")  # fmt: skip
    export.add_argument("--topic", dest="topics", nargs="+", action="extend", metavar="TOPIC",
                        help="Parquet: channels by topic")  # fmt: skip
    export.add_argument("--direction", choices=DIRECTION_CHOICES, default="both")
    _add_clock(export)
    _add_window(export)

    send = sub.add_parser("send", help="re-send the raw packets onto a MAVLink link")
    send.add_argument("file", type=Path)
    send.add_argument("--to", required=True, type=str, metavar="URL",
                      help="e.g. udpout:127.0.0.1:14540")  # fmt: skip
    send.add_argument("--speed", type=float, default=1.0, help="time scale; 0 = fast as possible")
    send.add_argument("--direction", choices=DIRECTION_CHOICES, default="rx")
    send.add_argument("--include-bad", action="store_true", help="also re-send bad data bytes")
    _add_clock(send)
    _add_window(send)

    plot = sub.add_parser("plot", help="x, z, load angle, pitch and thrust vs time (PNG)")
    plot.add_argument("file", type=Path)
    plot.add_argument("-o", "--output", type=Path, help="PNG path (default: FILE.png)")

    fox = sub.add_parser(
        "foxglove",
        help="copy of the log with Foxglove 3-D channels (vehicle, cable, load, reference, "
        "predicted path) on the simulation clock",
    )
    fox.add_argument("file", type=Path)
    fox.add_argument("--out", type=Path, help="output MCAP (default: FILE.foxglove.mcap)")
    fox.add_argument(
        "--clock",
        choices=("auto", "sim", "wall"),
        default="auto",
        help="log times of the copy: the simulation (vehicle boot) clock where the log has "
        "one (auto, default), always (sim), or the live wall-clock times (wall)",
    )
    fox.add_argument("--hz", type=float, default=50.0, help="3-D scene rate [Hz] (default 50)")
    fox.add_argument(
        "--offboard",
        type=Path,
        metavar="OFFBOARD.mcap",
        help="with a plant log: also draw this offboard log's predicted paths",
    )
    anim = sub.add_parser(
        "animate",
        help="the flight as a GIF / MP4: side view (vehicle, rotors, cable, load, reference, "
        "NMPC prediction) and the load angle vs time",
    )
    anim.add_argument("file", type=Path, help="a plant log (/sim/truth) or an offboard log")
    anim.add_argument("--out", type=Path, required=True, metavar="F.gif|F.mp4",
                      help="output (.gif with Pillow; .mp4 needs ffmpeg)")  # fmt: skip
    anim.add_argument(
        "--offboard",
        type=Path,
        metavar="OFFBOARD.mcap",
        help="with a plant log: also draw this offboard log's predicted paths",
    )
    anim.add_argument("--fps", type=int, default=20, help="frames per second (default 20)")
    anim.add_argument("--speed", type=float, default=1.0,
                      help="flight seconds per second of animation (default 1)")  # fmt: skip
    return parser


def _open(path: Path) -> FlightLog:
    log = open_flight_log(path)
    if log.damaged:
        print(f"warning: {log.recovery_message}", file=sys.stderr)
    return log


def _info(args: argparse.Namespace) -> int:
    from .info import print_info

    print_info(_open(args.file), as_json=args.json)
    return EXIT_OK


def _clock(log: FlightLog, args: argparse.Namespace) -> tuple[Callable[[int], int], TimeWindow]:
    """The chosen clock (log time -> that clock) and the --start/--end window on it."""
    if args.clock == "wall":
        return (lambda t: t), TimeWindow.of(log, args.start, args.end)
    from ..flight_log.sim_clock import sim_clock

    clock = sim_clock(log)
    if clock is None:
        raise FlightLogError(
            f"{log.path}: no simulation clock (no vehicle telemetry with a boot stamp); "
            "use --clock wall"
        )
    origin = clock.to_sim_ns(log.first_time_ns or 0)
    return clock.to_sim_ns, TimeWindow(
        start_ns=None if args.start is None else origin + round(args.start * 1e9),
        end_ns=None if args.end is None else origin + round(args.end * 1e9),
    )


def _dump(args: argparse.Namespace) -> int:
    from .dump import dump

    log = _open(args.file)
    selected = json_topics(log, args.types, args.topics, directions(args.direction))
    retime, window = _clock(log, args)
    count = dump(log, selected, window, args.format, retime=retime)
    print(f"dumped {count} messages from {args.file}", file=sys.stderr)
    return EXIT_OK


def _export(args: argparse.Namespace) -> int:
    from .tlog import export_tlog

    log = _open(args.file)
    if args.parquet is not None:
        from .parquet import export_parquet

        selected = json_topics(log, args.types, args.topics, directions(args.direction))
        retime, window = _clock(log, args)
        rows = export_parquet(log, selected, args.parquet, window, retime)
        print(f"wrote {args.parquet}: {rows} rows ({args.clock} clock)", file=sys.stderr)
        return EXIT_OK
    topics = raw_topics(log, directions(args.direction), include_bad=False)
    if not sum(log.counts.get(t, 0) for t in topics):
        raise FlightLogError(f"{args.file}: no raw {args.direction} packets to export")
    retime, window = _clock(log, args)
    count = export_tlog(log, topics, args.tlog, window, retime)
    print(f"wrote {args.tlog}: {count} packets ({args.clock} clock)", file=sys.stderr)
    return EXIT_OK


def _send(args: argparse.Namespace) -> int:
    from .send import send

    if args.speed < 0:
        raise _UsageError(f"--speed must be >= 0, got {args.speed}")
    check_link_url(args.to)  # before reading the log: a port above 65535 is said at once
    log = _open(args.file)
    topics = raw_topics(log, directions(args.direction), args.include_bad)
    if not topics:
        raise FlightLogError(f"{args.file}: no raw {args.direction} packets to send")
    retime, window = _clock(log, args)
    result = send(log, topics, args.to, args.speed, window, retime=retime)
    print(
        f"sent {result.packets} packets ({result.bytes} bytes) from {args.file} to {args.to} "
        f"in {result.elapsed_s:.3f} s; worst lateness {1e3 * result.max_lateness_s:.1f} ms",
        file=sys.stderr,
    )
    return EXIT_OK


def _plot(args: argparse.Namespace) -> int:
    from .plot import plot_flight

    log = _open(args.file)
    output = args.output or args.file.with_suffix(".png")
    plot_flight(log, output)
    print(f"wrote {output}", file=sys.stderr)
    return EXIT_OK


def _foxglove(args: argparse.Namespace) -> int:
    from ..foxglove import convert

    if not args.hz > 0:
        raise _UsageError(f"--hz must be > 0, got {args.hz}")
    out = args.out or args.file.with_suffix(".foxglove.mcap")
    result = convert(
        args.file, out, clock=args.clock, scene_hz=args.hz, offboard_path=args.offboard
    )
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    counts = ", ".join(f"{t} {n}" for t, n in sorted(result.counts.items()))
    print(
        f"wrote {out}: {result.copied_messages} messages copied, added {counts}\n"
        f"clock: {result.clock}\nworld frame: x North, y West, z up; {result.frame}",
        file=sys.stderr,
    )
    return EXIT_OK


def _animate(args: argparse.Namespace) -> int:
    from .animate import AnimationError, animate, check_output

    if not args.fps > 0 or not args.speed > 0:
        raise _UsageError(f"--fps and --speed must be > 0, got {args.fps}, {args.speed}")
    try:
        check_output(args.out)
    except AnimationError as exc:
        raise _UsageError(str(exc)) from None
    result = animate(args.file, args.out, args.offboard, fps=args.fps, speed=args.speed)
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(
        f"wrote {args.out}: {result.frames} frames, {result.duration_s:.1f} s of flight",
        file=sys.stderr,
    )
    return EXIT_OK


class _UsageError(Exception):
    pass


COMMANDS = {
    "info": _info,
    "dump": _dump,
    "send": _send,
    "plot": _plot,
    "foxglove": _foxglove,
    "export": _export,
    "animate": _animate,
}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error it printed
        return usage_exit_code(exc)
    try:
        return COMMANDS[args.command](args)
    except _UsageError as exc:
        print(f"{parser.prog} {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except FlightLogError as exc:
        print(f"{parser.prog} {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FILE
    except LinkError as exc:
        print(f"{parser.prog} {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_LINK
    except KeyboardInterrupt:
        print(f"{parser.prog} {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `dump ... | head`
        sys.stderr.close()
        return EXIT_OK
    except Exception as exc:  # a bug: one line and INTERNAL, not a traceback
        return internal_error(f"{parser.prog} {args.command}", exc)


if __name__ == "__main__":
    sys.exit(main())

"""`slung-replay foxglove`: a copy of a flight log with the Foxglove 3-D channels added.

The live writer cannot host the SDK's channels (and a log should stay a plain record of the
run), so the conversion writes a new MCAP: every original record copied (schemas, channels,
messages with their sequence numbers, attachments, metadata), plus the `foxglove.*` channels of
`scene.py`, plus a `foxglove` metadata record saying which clock and frame were used.

Clock: on the simulation clock where the log has one (`--clock auto`, the default): every
message's log_time becomes `SimClock.to_sim_ns` of its wall log time (records stamped with the
boot clock, `/sim/truth` and `/offboard/diagnostics`, are placed by their own stamp), so a
lockstep flight plays at its real pace; publish_time keeps the original wall-clock log time.
`--clock wall` keeps the wall log times.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Literal

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from ..errors import FlightLogError
from ..flight_log import FlightLog, iter_records, open_flight_log
from ..flight_log.run_info import PACKAGE_DISTRIBUTION
from ..flight_log.sim_clock import SimClock, sim_clock
from . import scene
from .geometry import WORLD_FRAME
from .sources import SceneInputs, Stamp, scene_inputs, with_offboard

Clock = Literal["auto", "sim", "wall"]
FOXGLOVE_MESSAGE_ENCODING = "protobuf"
METADATA_NAME = "foxglove"
REFERENCE_REPEAT_S = 0.5


@dataclass
class ConvertResult:
    out: Path
    copied_messages: int
    clock: str
    frame: str
    counts: Counter[str] = field(default_factory=Counter)
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Times:
    clock: SimClock | None

    def of_wall(self, wall_ns: int) -> int:
        return self.clock.to_sim_ns(wall_ns) if self.clock is not None else wall_ns

    def of(self, stamp: Stamp) -> int:
        if self.clock is not None and stamp.boot_s is not None:
            return self.clock.boot_to_log_ns(stamp.boot_s)
        return self.of_wall(stamp.wall_ns)


def _choose_clock(log: FlightLog, clock: Clock) -> tuple[_Times, str]:
    if clock == "wall":
        return _Times(None), "wall (the live log times)"
    found = sim_clock(log)
    if found is None:
        if clock == "sim":
            raise FlightLogError(
                f"{log.path}: no simulation clock (no vehicle telemetry with a boot stamp); "
                "use --clock wall"
            )
        return _Times(None), "wall (the log has no simulation clock)"
    return _Times(found), (
        f"sim (vehicle boot clock from {found.source}; {found.speedup():.2f} s of flight per "
        "wall second)"
    )


class _Copier:
    """Copies the records of one MCAP file into a writer, re-timing its messages."""

    def __init__(self, writer: Writer, retime: Callable[[int], int]) -> None:
        self.writer = writer
        self.retime = retime
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}
        self.messages = 0

    def copy(self, path: Path) -> None:
        for record in iter_records(path):
            if isinstance(record, Schema):
                self._schema(record)
            elif isinstance(record, Channel):
                self._channel(record)
            elif isinstance(record, Message):
                self._message(record)
            elif isinstance(record, Attachment):
                self.writer.add_attachment(
                    create_time=record.create_time,
                    log_time=self.retime(record.log_time),
                    name=record.name,
                    media_type=record.media_type,
                    data=bytes(record.data),
                )
            elif isinstance(record, Metadata):
                self.writer.add_metadata(record.name, dict(record.metadata))

    def _schema(self, r: Schema) -> None:
        if r.id not in self.schemas:  # the summary section repeats schemas and channels
            self.schemas[r.id] = self.writer.register_schema(
                name=r.name, encoding=r.encoding, data=bytes(r.data)
            )

    def _channel(self, r: Channel) -> None:
        if r.id not in self.channels:
            self.channels[r.id] = self.writer.register_channel(
                topic=r.topic,
                message_encoding=r.message_encoding,
                schema_id=self.schemas.get(r.schema_id, 0) if r.schema_id else 0,
                metadata=dict(r.metadata),
            )

    def _message(self, r: Message) -> None:
        channel = self.channels.get(r.channel_id)
        if channel is None:
            return
        self.writer.add_message(
            channel_id=channel,
            log_time=self.retime(r.log_time),
            data=bytes(r.data),
            publish_time=r.publish_time,
            sequence=r.sequence,
        )
        self.messages += 1


class _SceneWriter:
    def __init__(self, writer: Writer, source: str) -> None:
        self.writer = writer
        self.channels: dict[str, int] = {}
        self.sequence: Counter[str] = Counter()
        for topic, schema in scene.schemas().items():
            schema_id = writer.register_schema(
                name=schema.name, encoding=schema.encoding, data=schema.data
            )
            self.channels[topic] = writer.register_channel(
                topic=topic,
                message_encoding=FOXGLOVE_MESSAGE_ENCODING,
                schema_id=schema_id,
                metadata={"process": "slung-replay foxglove", "source": source},
            )

    def add(self, topic: str, t_ns: int, data: bytes, wall_ns: int) -> None:
        """`t_ns` on the chosen clock; publish_time = the source record's wall log time."""
        self.writer.add_message(
            channel_id=self.channels[topic],
            log_time=t_ns,
            data=data,
            publish_time=wall_ns,
            sequence=self.sequence[topic],
        )
        self.sequence[topic] += 1


def _write_scene(
    out: _SceneWriter, inputs: SceneInputs, times: _Times, hz: float, trail_s: float
) -> None:
    min_gap_ns = round(1e9 / hz) - 1_000_000 if hz > 0 else 0  # 1 ms slack for jittery stamps
    last_ns: int | None = None
    trail: deque[tuple[int, tuple[float, float, float]]] = deque()
    for s in inputs.vehicle:
        t = times.of(s.stamp)
        if last_ns is not None and t - last_ns < min_gap_ns:
            continue
        last_ns = t
        trail.append((t, s.load_m))
        while trail and trail[0][0] < t - round(trail_s * 1e9):
            trail.popleft()
        wall = s.stamp.wall_ns
        out.add(scene.TF_TOPIC, t, scene.transforms(s, t).encode(), wall)
        update = scene.vehicle_scene(s, inputs.drawing, t, [p for _, p in trail])
        out.add(scene.VEHICLE_TOPIC, t, update.encode(), wall)
    last_ref: tuple[int, float, float, float] | None = None
    for r in inputs.references:
        t = times.of(r.stamp)
        if last_ref is not None:
            same = (r.x_m, r.z_m, r.y_m) == last_ref[1:]
            if same and t - last_ref[0] < round(REFERENCE_REPEAT_S * 1e9):
                continue
        last_ref = (t, r.x_m, r.z_m, r.y_m)
        update = scene.reference_scene(r.x_m, r.z_m, t, 0.0, r.y_m)
        out.add(scene.REFERENCE_TOPIC, t, update.encode(), r.stamp.wall_ns)
    for p in inputs.predictions:
        if p.vehicle_xz_m:
            t = times.of(p.stamp)
            update = scene.prediction_scene(p, t)
            out.add(scene.PREDICTION_TOPIC, t, update.encode(), p.stamp.wall_ns)
    for line in inputs.log_lines:
        t = times.of(line.stamp)
        out.add(scene.LOG_TOPIC, t, scene.log_message(line, t).encode(), line.stamp.wall_ns)


def _open_out(path: Path) -> IO[bytes]:
    try:
        return open(path, "wb")  # closed by the caller
    except OSError as exc:
        raise FlightLogError(f"cannot create {path}: {exc.strerror}") from exc


def convert(
    log_path: Path,
    out_path: Path,
    *,
    clock: Clock = "auto",
    scene_hz: float = 50.0,
    trail_s: float = 3.0,
    offboard_path: Path | None = None,
) -> ConvertResult:
    """Write `out_path`: the log at `log_path` with the Foxglove 3-D channels added."""
    if out_path.resolve() == log_path.resolve():
        raise FlightLogError(f"{out_path}: the output would overwrite the log it is made from")
    log = open_flight_log(log_path)
    inputs = scene_inputs(log)
    if offboard_path is not None:
        with_offboard(inputs, open_flight_log(offboard_path))
    times, clock_text = _choose_clock(log, clock)
    result = ConvertResult(out_path, 0, clock_text, inputs.frame, warnings=list(inputs.warnings))
    if log.damaged:
        result.warnings.append(log.recovery_message)
    stream = _open_out(out_path)
    try:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library=f"{PACKAGE_DISTRIBUTION} slung-replay foxglove")
        copier = _Copier(writer, times.of_wall)
        copier.copy(log_path)
        scene_writer = _SceneWriter(writer, log_path.name)
        _write_scene(scene_writer, inputs, times, scene_hz, trail_s)
        writer.add_metadata(
            METADATA_NAME,
            {
                "source": str(log_path),
                "clock": clock_text,
                "world_frame": f"{WORLD_FRAME}: x North, y West, z up (NWU, right-handed)",
                "frame": inputs.frame,
                "publish_time": "the original (wall-clock) log time",
                "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            },
        )
        writer.finish()
        result.copied_messages = copier.messages
        result.counts.update(scene_writer.sequence)
    except OSError as exc:
        raise FlightLogError(f"cannot write {out_path}: {exc}") from exc
    finally:
        stream.close()
    return result

"""ArduCopter's telemetry streams: nothing but the heartbeat until a client asks.

ArduPilot schedules its messages per link (per serial port), in stream groups whose rates are
the SRn_* parameters of link n (SR0_ for the first link, SR1_ for the second, ...), all 0 on
a fresh SITL. A client asks in one of three ways, all of them per link:

- REQUEST_DATA_STREAM (a group, or all groups, at a rate in Hz; start_stop 0 stops it): sets
  that link's SRn_* parameters, as ArduPilot does;
- PARAM_SET of an SRn_* parameter;
- SET_MESSAGE_INTERVAL of one message (interval in us; 0: back to its group's rate; -1: stop):
  it overrides the group rate of that message on that link only.

Groups (which of this vehicle's streams are in which of ArduCopter's groups):
EXTENDED_STATUS: SYS_STATUS; POSITION: GLOBAL_POSITION_INT, LOCAL_POSITION_NED; EXTRA1:
ATTITUDE; EXTRA2: VFR_HUD; EXTRA3: the terrain report and requests (ArduCopter's lists in its
GCS_MAVLink_Copter.cpp). The others (ATTITUDE_QUATERNION, ATTITUDE_TARGET, EXTENDED_SYS_STATE,
HOME_POSITION, HIGHRES_IMU, the load sensor's message) come only by
SET_MESSAGE_INTERVAL (or once by REQUEST_MESSAGE). The heartbeat goes at 1 Hz on every link
whatever is asked. Rates are capped at 50 Hz (ArduPilot's SRn_* range); times are the boot
clock (simulated time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mavlink_bridge.vehicle_events import Stream, StreamGroup

from .params import ParamSpec, ParamStore

MAX_RATE_HZ = 50.0
HEARTBEAT_INTERVAL_S = 1.0

GROUP_STREAMS: dict[StreamGroup, tuple[Stream, ...]] = {
    StreamGroup.EXTENDED_STATUS: (Stream.HEALTH,),
    StreamGroup.POSITION: (Stream.GLOBAL_FIX, Stream.LOCAL_NED),
    StreamGroup.EXTRA1: (Stream.EULER_ANGLES,),
    StreamGroup.EXTRA2: (Stream.HUD,),
    StreamGroup.EXTRA3: (Stream.TERRAIN,),
}
_GROUP_OF: dict[Stream, StreamGroup] = {s: g for g, ss in GROUP_STREAMS.items() for s in ss}
# Streams a client may ask for by SET_MESSAGE_INTERVAL (the heartbeat keeps its 1 Hz).
REQUESTABLE: tuple[Stream, ...] = (
    Stream.EULER_ANGLES,
    Stream.QUATERNION,
    Stream.LOCAL_NED,
    Stream.LOAD_ANGLE,
    Stream.LOAD_DIRECTION,
    Stream.IMU,  # HIGHRES_IMU (ArduPilot sends it on request)
    Stream.GLOBAL_FIX,
    Stream.HOME,
    Stream.HEALTH,
    Stream.EXTENDED_STATE,
    Stream.ATTITUDE_DEMAND,
    Stream.HUD,
    Stream.TERRAIN,
)
# The SRn_* parameter suffix of each group (ArduPilot's names).
SR_SUFFIX: dict[StreamGroup, str] = {
    StreamGroup.RAW_SENSORS: "RAW_SENS",
    StreamGroup.EXTENDED_STATUS: "EXT_STAT",
    StreamGroup.RADIO: "RC_CHAN",
    StreamGroup.RAW_CONTROLLER: "RAW_CTRL",
    StreamGroup.POSITION: "POSITION",
    StreamGroup.EXTRA1: "EXTRA1",
    StreamGroup.EXTRA2: "EXTRA2",
    StreamGroup.EXTRA3: "EXTRA3",
    StreamGroup.PARAMS: "PARAMS",
    StreamGroup.ADSB: "ADSB",
}


def sr_name(link: int, group: StreamGroup) -> str:
    return f"SR{link}_{SR_SUFFIX[group]}"


def stream_rate_specs(links: int) -> tuple[ParamSpec, ...]:
    """SRn_* of every link: the group rates [Hz], 0 on a fresh SITL."""
    return tuple(
        ParamSpec(sr_name(i, g), 0, 0, MAX_RATE_HZ, integer=True,
                  description=f"link {i}: {g.value} stream group rate [Hz]")
        for i in range(links)
        for g in StreamGroup
    )  # fmt: skip


@dataclass
class _LinkSchedule:
    overrides: dict[Stream, float] = field(default_factory=dict)  # SET_MESSAGE_INTERVAL [s]
    next_due_ms: dict[Stream, int] = field(default_factory=dict)  # boot clock


class ArduStreams:
    """Per-link, per-stream schedule (see the module docstring)."""

    def __init__(self, store: ParamStore, links: int) -> None:
        self.store = store
        self.links = [_LinkSchedule() for _ in range(links)]

    def interval_s(self, link: int, stream: Stream) -> float:
        """The interval of `stream` on `link` [s]; inf when not streamed."""
        if stream is Stream.LIVENESS:
            return HEARTBEAT_INTERVAL_S
        override = self.links[link].overrides.get(stream)
        if override is not None:
            return override
        group = _GROUP_OF.get(stream)
        if group is None:
            return math.inf
        rate = self.store.get(sr_name(link, group))
        return 1.0 / rate if rate > 0 else math.inf

    def rate_hz(self, link: int, stream: Stream) -> float:
        interval = self.interval_s(link, stream)
        return 0.0 if not math.isfinite(interval) else 1.0 / interval

    def set_interval(
        self, link: int, stream: Stream, interval_s: float | None, now_s: float
    ) -> bool:
        """SET_MESSAGE_INTERVAL on `link` (None: back to the group rate; inf: stop). False for
        a stream a client cannot set."""
        if stream not in REQUESTABLE:
            return False
        schedule = self.links[link]
        if interval_s is None:
            schedule.overrides.pop(stream, None)
        else:
            schedule.overrides[stream] = (
                max(interval_s, 1.0 / MAX_RATE_HZ) if interval_s > 0 else interval_s
            )
        schedule.next_due_ms[stream] = round(now_s * 1000.0)
        return True

    def request_group(
        self, link: int, group: StreamGroup | None, rate_hz: float, now_s: float
    ) -> None:
        """REQUEST_DATA_STREAM on `link`: sets its SRn_* parameter(s) (rate rounded, capped)."""
        rate = float(min(MAX_RATE_HZ, max(0.0, round(rate_hz))))
        for g in [group] if group is not None else list(StreamGroup):
            self.store.set(sr_name(link, g), rate)
            for s in GROUP_STREAMS.get(g, ()):
                self.links[link].next_due_ms[s] = round(now_s * 1000.0)

    def due(self, link: int, now_s: float) -> list[Stream]:
        """The streams due on `link` now (their next time advances by one interval). The
        schedule is kept in whole milliseconds of the boot clock, so it does not drift."""
        out = []
        now_ms = round(now_s * 1000.0)
        schedule = self.links[link]
        for stream in (Stream.LIVENESS, *REQUESTABLE):
            interval = self.interval_s(link, stream)
            if not math.isfinite(interval):
                continue
            step_ms = max(1, round(interval * 1000.0))
            due_ms = schedule.next_due_ms.get(stream, now_ms)
            if due_ms > now_ms:
                continue
            nxt = due_ms + step_ms
            schedule.next_due_ms[stream] = nxt if nxt > now_ms - step_ms else now_ms + step_ms
            out.append(stream)
        return out

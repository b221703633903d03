"""MCAP flight log: every MAVLink packet of a process run, application records, and a reader
that recovers truncated files. See docs/flight-log.md."""

from .channel_log import ChannelLog
from .reader import ChannelInfo, FlightLog, LogMessage, iter_records, open_flight_log
from .schema import message_json_schema
from .shutdown import install_shutdown_handlers
from .stats import CostSummary, WriterStats
from .topics import bad_topic, decoded_topic, parse_mavlink_topic, raw_topic
from .write_failure import LogWriteFailure
from .writer import FlightLogWriter

__all__ = [
    "ChannelInfo",
    "ChannelLog",
    "CostSummary",
    "FlightLog",
    "FlightLogWriter",
    "LogMessage",
    "LogWriteFailure",
    "WriterStats",
    "bad_topic",
    "decoded_topic",
    "install_shutdown_handlers",
    "iter_records",
    "message_json_schema",
    "open_flight_log",
    "parse_mavlink_topic",
    "raw_topic",
]

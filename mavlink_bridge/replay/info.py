"""`info FILE`: what is in a flight log, and whether it is complete."""

from __future__ import annotations

import json
import sys
import time
from collections import defaultdict
from typing import Any, TextIO

from ..flight_log import FlightLog, parse_mavlink_topic
from ..flight_log.topics import (
    BAD_SUFFIX,
    CONFIG_METADATA_NAME,
    RAW_SUFFIX,
    RUN_METADATA_NAME,
    STATS_METADATA_NAME,
)

RUN_KEYS = ("process", "link", "dialect", "package_version", "git_revision", "command_line")


def _utc(t_ns: int | None) -> str:
    if t_ns is None:
        return "-"
    seconds, ns = divmod(t_ns, 1_000_000_000)
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(seconds)) + f".{ns // 1_000_000:03d}Z"


def summary(log: FlightLog) -> dict[str, Any]:
    """Everything `info` prints, as plain data (also the `--json` output)."""
    per_type: dict[str, dict[str, int]] = defaultdict(lambda: {"rx": 0, "tx": 0})
    packets = {"rx": 0, "tx": 0}
    bad = {"rx": 0, "tx": 0}
    application: dict[str, dict[str, Any]] = {}
    for channel in log.channels.values():
        count = log.counts.get(channel.topic, 0)
        parsed = parse_mavlink_topic(channel.topic)
        if parsed is None:
            application[channel.topic] = {"count": count, "schema": channel.schema_name}
            continue
        direction, suffix = parsed
        if suffix == RAW_SUFFIX:
            packets[direction] += count
        elif suffix == BAD_SUFFIX:
            bad[direction] += count
        else:
            per_type[suffix][direction] += count
    return {
        "file": str(log.path),
        "file_size": log.file_size,
        "complete": not log.damaged,
        "truncated": log.truncated,
        "corrupted_chunks": [c.describe() for c in log.corrupted],
        "messages_lost": log.messages_lost,
        "status": log.recovery_message,
        "run": log.metadata.get(RUN_METADATA_NAME, {}),
        "config": log.metadata.get(CONFIG_METADATA_NAME, {}),
        "writer_stats": log.metadata.get(STATS_METADATA_NAME, {}),
        "start_ns": log.first_time_ns,
        "end_ns": log.last_time_ns,
        "duration_s": log.duration_s,
        "messages": log.message_count,
        "packets": packets,
        "bad_data": bad,
        "types": dict(sorted(per_type.items())),
        "application_channels": dict(sorted(application.items())),
        "attachments": {name: len(data) for name, data in sorted(log.attachments.items())},
    }


def print_info(log: FlightLog, as_json: bool = False, out: TextIO | None = None) -> None:
    out = out if out is not None else sys.stdout
    data = summary(log)
    if as_json:
        json.dump(data, out, indent=2)
        out.write("\n")
        return
    w = out.write
    w(f"file:      {data['file']} ({data['file_size']} bytes)\n")
    w(f"status:    {data['status']}\n")
    for key in RUN_KEYS:
        if data["run"].get(key):
            w(f"{key + ':':<10} {data['run'][key]}\n")
    w(f"start:     {_utc(data['start_ns'])}\n")
    w(f"end:       {_utc(data['end_ns'])}\n")
    w(f"duration:  {data['duration_s']:.3f} s\n")
    p, b = data["packets"], data["bad_data"]
    w(f"packets:   rx {p['rx']}, tx {p['tx']}; bad data rx {b['rx']}, tx {b['tx']}\n")
    if data["types"]:
        w(f"\n{'message type':<32}{'rx':>10}{'tx':>10}\n")
        for name, counts in data["types"].items():
            w(f"{name:<32}{counts['rx']:>10}{counts['tx']:>10}\n")
    if data["application_channels"]:
        w(f"\n{'application channel':<32}{'count':>10}  schema\n")
        for topic, info in data["application_channels"].items():
            w(f"{topic:<32}{info['count']:>10}  {info['schema']}\n")
    if data["attachments"]:
        w("\nattachments:\n")
        for name, size in data["attachments"].items():
            w(f"  {name} ({size} bytes)\n")
    if data["config"]:
        w("\nconfig:\n")
        for key, value in sorted(data["config"].items()):
            w(f"  {key} = {value}\n")
    stats = data["writer_stats"]
    if stats.get("packet_cost_median_us"):
        w(
            f"\nwriter cost per packet: median {stats['packet_cost_median_us']} us, "
            f"p99 {stats['packet_cost_p99_us']} us, max {stats['packet_cost_max_us']} us\n"
        )

"""JSON Schemas generated from pymavlink's field definitions, and records that match them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.flight_log import FlightLogWriter, message_json_schema, open_flight_log
from mavlink_bridge.flight_log.schema import field_array_lengths
from mavlink_bridge.flight_log.traffic import offboard_traffic

ALL_MESSAGE_CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.msgname)
JSON_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list,),
    "string": (str,),
    "integer": (int,),
    "number": (int, float),
    "null": (type(None),),
}


def violations(value: Any, schema: dict[str, Any], where: str = "$") -> list[str]:
    """The subset of JSON Schema the generator uses: type, properties, required, items,
    min/maxItems, maxLength, minimum/maximum."""
    types = schema.get("type")
    if types is not None:
        allowed = [types] if isinstance(types, str) else types
        ok = any(isinstance(value, JSON_TYPES[t]) for t in allowed)
        if isinstance(value, bool) or (isinstance(value, float) and "integer" in allowed):
            ok = ok and "number" in allowed
        if not ok:
            return [f"{where}: {value!r} is not {allowed}"]
    out: list[str] = []
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                out.append(f"{where}: missing {key}")
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                out += violations(value[key], sub, f"{where}.{key}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", 1 << 30):
            out.append(f"{where}: {len(value)} items")
        for i, item in enumerate(value):
            out += violations(item, schema.get("items", {}), f"{where}[{i}]")
    if isinstance(value, str) and len(value) > schema.get("maxLength", 1 << 30):
        out.append(f"{where}: string longer than {schema['maxLength']}")
    low, high = schema.get("minimum", -float("inf")), schema.get("maximum", float("inf"))
    if isinstance(value, int | float) and not isinstance(value, bool) and not low <= value <= high:
        out.append(f"{where}: {value} out of range")
    return out


@pytest.mark.parametrize("message_class", ALL_MESSAGE_CLASSES, ids=lambda c: c.msgname)
def test_every_field_is_in_the_schema_with_its_type(message_class: Any) -> None:
    schema = message_json_schema(message_class)
    json.dumps(schema)  # serialisable
    properties = schema["properties"]
    lengths = field_array_lengths(message_class)
    assert set(properties) == {"header", *message_class.fieldnames}
    assert set(schema["required"]) == set(properties)
    for name, mavlink_type in zip(message_class.fieldnames, message_class.fieldtypes, strict=True):
        prop = properties[name]
        assert mavlink_type in prop["description"]
        unit = message_class.fieldunits_by_name.get(name)
        if unit:
            assert f"unit: {unit}" in prop["description"]
        length = lengths[name]
        if mavlink_type == "char":
            assert prop["type"] == "string" and prop["maxLength"] == max(length, 1)
        elif length:
            assert prop["type"] == "array"
            assert prop["minItems"] == prop["maxItems"] == length
            expected = ["number", "null"] if mavlink_type in ("float", "double") else "integer"
            assert prop["items"]["type"] == expected
        elif mavlink_type in ("float", "double"):
            assert prop["type"] == ["number", "null"]
        else:
            assert prop["type"] == "integer" and prop["minimum"] <= 0 < prop["maximum"]


def test_known_array_lengths_and_units() -> None:
    schema = message_json_schema(mavlink.MAVLink_set_attitude_target_message)["properties"]
    assert schema["q"]["maxItems"] == 4 and schema["q"]["items"]["type"] == ["number", "null"]
    assert "unit: rad/s" in schema["body_roll_rate"]["description"]
    assert "enum: ATTITUDE_TARGET_TYPEMASK" in schema["type_mask"]["description"]
    debug = message_json_schema(mavlink.MAVLink_debug_vect_message)["properties"]
    assert debug["name"] == {"type": "string", "maxLength": 10, "description": "char[10]"}
    ftp = message_json_schema(mavlink.MAVLink_file_transfer_protocol_message)["properties"]
    assert ftp["payload"]["maxItems"] == 251 and ftp["payload"]["items"]["maximum"] == 255


def test_logged_records_validate_against_their_logged_schema(tmp_path: Path) -> None:
    path = tmp_path / "schema.mcap"
    mav = mavlink.MAVLink(None, 1, 1)
    ftp = mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(range(251)))
    with FlightLogWriter(path, process="test", link_name="x") as log:
        for p in offboard_traffic(1.0):
            log.packet(p.direction, p.data, p.t_ns, p.msg)
        log.packet("tx", bytes(ftp.pack(mav)), 1, ftp)
    read = open_flight_log(path)
    checked = 0
    for message in read.messages():
        schema = message.channel.schema
        if schema is None:
            assert message.topic.endswith("/raw")
            continue
        assert violations(message.json(), schema) == [], message.topic
        checked += 1
    assert checked > 200
    assert read.counts["/mavlink/tx/FILE_TRANSFER_PROTOCOL"] == 1


def test_the_validator_rejects_a_wrong_record() -> None:
    schema = message_json_schema(mavlink.MAVLink_set_attitude_target_message)
    record: dict[str, Any] = {
        "header": {"msg_id": 82, "src_system": 1, "src_component": 1, "seq": 0}
    }
    assert any("missing q" in v for v in violations(record, schema))
    record.update({n: 0 for n in mavlink.MAVLink_set_attitude_target_message.fieldnames})
    record["q"] = [1.0, 0.0, 0.0]
    assert violations(record, schema) == ["$.q: 3 items"]

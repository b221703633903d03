"""Reading back a converted log's Foxglove channels with the official `mcap` reader and its
protobuf decoder, and validating every message against Foxglove's own JSON Schemas
(`foxglove_jsonschema/`). Shared by tests/bridge/test_foxglove.py and the system test."""

from __future__ import annotations

import base64
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import jsonschema
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message as ProtoMessage
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

SCHEMA_DIR = Path(__file__).with_name("foxglove_jsonschema")
EXPECTED_SCHEMAS = {
    "/foxglove/tf": "foxglove.FrameTransforms",
    "/foxglove/vehicle": "foxglove.SceneUpdate",
    "/foxglove/reference": "foxglove.SceneUpdate",
    "/foxglove/prediction": "foxglove.SceneUpdate",
    "/foxglove/log": "foxglove.Log",
}
Decoded = dict[str, list[tuple[int, int, dict[str, Any]]]]


_TIME_TYPES = ("google.protobuf.Timestamp", "google.protobuf.Duration")


def foxglove_json(msg: ProtoMessage) -> dict[str, Any]:
    """Every field (defaults included, as the JSON Schemas require them), times as
    {sec, nsec}, enums as numbers, bytes as base64: Foxglove's JSON encoding."""
    out: dict[str, Any] = {}
    for field in msg.DESCRIPTOR.fields:
        value = getattr(msg, field.name)
        if field.is_repeated:
            out[field.name] = [_json_value(field, v) for v in value]
        else:
            out[field.name] = _json_value(field, value)
    return out


def _json_value(field: FieldDescriptor, value: Any) -> Any:
    if field.type == FieldDescriptor.TYPE_MESSAGE:
        if field.message_type.full_name in _TIME_TYPES:
            return {"sec": value.seconds, "nsec": value.nanos}
        return foxglove_json(value)
    if field.type == FieldDescriptor.TYPE_BYTES:
        return base64.b64encode(value).decode()
    if field.type == FieldDescriptor.TYPE_ENUM:
        return int(value)
    return value


def _validators() -> dict[str, jsonschema.protocols.Validator]:
    out = {}
    for name in ("SceneUpdate", "FrameTransforms", "Log"):
        schema = json.loads((SCHEMA_DIR / f"{name}.json").read_text())
        cls = jsonschema.validators.validator_for(schema)
        cls.check_schema(schema)
        out[schema["title"]] = cls(schema)
    return out


def read_foxglove(path: Path) -> Decoded:
    """Topic -> [(log_time, publish_time, message as Foxglove JSON)], every message checked
    against its channel's schema name and Foxglove's JSON Schema."""
    validators = _validators()
    out: Decoded = defaultdict(list)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=list(EXPECTED_SCHEMAS)
        ):
            assert schema is not None
            assert schema.name == EXPECTED_SCHEMAS[channel.topic]
            assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf")
            as_json = foxglove_json(decoded)
            validators[schema.name].validate(as_json)
            out[channel.topic].append((message.log_time, message.publish_time, as_json))
    return out

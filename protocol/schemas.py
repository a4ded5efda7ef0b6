"""JSON Schemas of the protocol's messages (the channel schemas of an MCAP recording), produced by
msgspec from the message types themselves.

A schema describes a message's map as a receiver unpacks it, `v` included. A float with no range
of its own is bounded in `protocol.messages` by the largest finite double, only to refuse
infinities; JSON has no infinities, so those bounds are left out here.

The schema of a channel whose messages are JSON (a recording's Foxglove form) is self-contained:
every `$ref` is replaced by what it refers to and every enum says its JSON type, so that a viewer
that reads field types from the schema (Foxglove's plot paths) needs to resolve nothing.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import msgspec

from protocol.messages import PROTOCOL_VERSION, Message

_DBL_MAX = sys.float_info.max
MESSAGE_ENCODINGS = ("msgpack", "json")


def json_schema(cls: type[Message], message_encoding: str = "msgpack") -> bytes:
    """The JSON schema of a message class for a channel of `message_encoding` messages: for
    msgpack its own definition at the top, nested ones in `$defs`; for json self-contained."""
    if message_encoding not in MESSAGE_ENCODINGS:
        raise ValueError(f"message encoding {message_encoding!r}: choose one of {', '.join(MESSAGE_ENCODINGS)}")
    schema = msgspec.json.schema(cls)
    defs = schema.pop("$defs")
    schema = {**defs.pop(cls.__name__),
              "$comment": f"cocarry protocol v{PROTOCOL_VERSION}, {message_encoding}-encoded"}
    if message_encoding == "json":
        schema = self_contained(schema, defs)
    elif defs:  # enums and nested items, referred to as "#/$defs/<name>"
        schema["$defs"] = defs
    return json.dumps(_without_float_limits(schema), separators=(",", ":")).encode()


def self_contained(node: Any, defs: dict[str, Any]) -> Any:
    """`node` with every `{"$ref": "#/$defs/<name>"}` replaced by `defs[name]` (recursively) and
    every enum given the JSON type of its values."""
    if isinstance(node, list):
        return [self_contained(v, defs) for v in node]
    if not isinstance(node, dict):
        return node
    ref = node.get("$ref")
    if isinstance(ref, str) and ref.startswith("#/$defs/"):
        node = {**defs[ref.removeprefix("#/$defs/")], **{k: v for k, v in node.items() if k != "$ref"}}
    out = {k: self_contained(v, defs) for k, v in node.items()}
    if "enum" in out and "type" not in out:
        kinds = {_json_type(v) for v in out["enum"]}
        if len(kinds) == 1:
            out["type"] = kinds.pop()
    return out


def _json_type(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    return "string"


def _without_float_limits(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _without_float_limits(v) for k, v in node.items()
                if not (k in ("minimum", "maximum") and abs(v) == _DBL_MAX)}
    if isinstance(node, list):
        return [_without_float_limits(v) for v in node]
    return node

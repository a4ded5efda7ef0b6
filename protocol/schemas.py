"""JSON Schemas of the protocol's messages (the channel schemas of an MCAP recording), produced by
msgspec from the message types themselves.

A schema describes a message's map as a receiver unpacks it, `v` included. A float with no range
of its own is bounded in `protocol.messages` by the largest finite double, only to refuse
infinities; JSON has no infinities, so those bounds are left out here.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import msgspec

from protocol.messages import PROTOCOL_VERSION, Message

_DBL_MAX = sys.float_info.max


def json_schema(cls: type[Message]) -> bytes:
    """The JSON schema of a message class: its own definition at the top, nested ones in `$defs`."""
    schema = msgspec.json.schema(cls)
    defs = schema.pop("$defs")
    schema = {**defs.pop(cls.__name__), "$comment": f"cocarry protocol v{PROTOCOL_VERSION}, msgpack-encoded"}
    if defs:  # enums and nested items, referred to as "#/$defs/<name>"
        schema["$defs"] = defs
    return json.dumps(_without_float_limits(schema), separators=(",", ":")).encode()


def _without_float_limits(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _without_float_limits(v) for k, v in node.items()
                if not (k in ("minimum", "maximum") and abs(v) == _DBL_MAX)}
    if isinstance(node, list):
        return [_without_float_limits(v) for v in node]
    return node

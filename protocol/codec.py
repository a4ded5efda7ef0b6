"""msgpack codec of protocol v1: `encode` a message; `decode` and validate a payload at the edge.

msgspec does the work in C. It writes a message as a map whose first entry is the version
`"v": 1` (the struct's tag), then every field in declaration order, defaults included; it checks
a payload against the field annotations of `protocol.messages` and ignores unknown fields. Every
refusal raises `ProtocolError`, whose text names the key, the field and the reason: msgspec's
error gives the field's path, and `_reason` says in words what is wrong with the value there.
"""

from __future__ import annotations

import functools
import math
import re
from typing import Any, TypeVar

import msgspec

from protocol.messages import PROTOCOL_VERSION, Message

__all__ = ["MAX_PAYLOAD_BYTES", "PROTOCOL_VERSION", "ProtocolError", "decode", "encode"]

MAX_PAYLOAD_BYTES = 256 * 1024  # [bytes] anything larger is refused before unpacking

M = TypeVar("M")


class ProtocolError(ValueError):
    """A payload was refused; `key`, `field` and `reason` say where and why."""

    def __init__(self, key: str, field_name: str, reason: str):
        self.key = key
        self.field = field_name
        self.reason = reason
        super().__init__(f"{key}: field '{field_name}': {reason}" if field_name else f"{key}: {reason}")


class _Version(msgspec.Struct):
    """The version of a payload alone: a struct decoded on its own checks its tag when the tag is
    there but takes a map without one, so `decode` reads `v` first."""

    v: Any = msgspec.UNSET


_ENCODER = msgspec.msgpack.Encoder()
_VERSION = msgspec.msgpack.Decoder(_Version)
_DECODERS: dict[type, msgspec.msgpack.Decoder[Any]] = {}
_NOT_UTF8 = "not a valid msgpack payload (a string that is not UTF-8: {})"


def encode(msg: Message) -> bytes:
    """The msgpack bytes of a message: `"v": 1`, then its fields (`t` included)."""
    return _ENCODER.encode(msg)


def decode(key: str, cls: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Decode and validate `payload` received on `key` into a `cls` message."""
    size = len(payload)
    if size > MAX_PAYLOAD_BYTES:
        raise ProtocolError(key, "", f"payload of {size} bytes exceeds the limit of {MAX_PAYLOAD_BYTES}")
    decoder = _DECODERS.get(cls)
    if decoder is None:
        decoder = _DECODERS[cls] = msgspec.msgpack.Decoder(cls)
    try:
        version = _VERSION.decode(payload).v
        if version.__class__ is not int or version != PROTOCOL_VERSION:
            raise ProtocolError(key, "v", _version_reason(version))
        return decoder.decode(payload)
    except msgspec.ValidationError as exc:
        raise _refusal(key, cls, payload, str(exc)) from None
    except msgspec.DecodeError as exc:
        raise ProtocolError(key, "", f"not a valid msgpack payload ({exc})") from None
    except UnicodeDecodeError as exc:  # msgspec raises it, not DecodeError, for a string that is not UTF-8
        raise ProtocolError(key, "", _NOT_UTF8.format(exc.reason)) from None


def _version_reason(version: Any) -> str:
    if version is msgspec.UNSET:
        return "missing (the protocol version)"
    return f"protocol version {version!r} is not supported: this peer speaks version {PROTOCOL_VERSION}"


# -- why a payload was refused --------------------------------------------------------------------

_STEP = re.compile(r"\.(\w+)|\[(\d+|\.\.\.)\]")  # ".name", "[3]", "[...]" (a map's value)
_MISSING = re.compile(r"Object missing required field `(\w+)`")


def _refusal(key: str, cls: type, payload: Any, text: str) -> ProtocolError:
    """The ProtocolError of a payload that msgspec refused with `text` ("<what> - at `$.path`")."""
    mi = msgspec.inspect
    what, _, where = text.partition(" - at `")
    path = where.rstrip("`")
    if path.startswith("key` in `"):  # a map key that is not a string
        return ProtocolError(key, _field_name(path.removeprefix("key` in `")), "map keys must be strings")
    in_words = ProtocolError(key, _field_name(path), what)  # msgspec's own, where a step is not followed
    try:
        value = msgspec.msgpack.decode(payload)
    except msgspec.DecodeError:  # a map key msgspec skipped unread in an unknown field
        return in_words
    except UnicodeDecodeError as exc:  # a string msgspec skipped unread, that is not UTF-8
        return ProtocolError(key, "", _NOT_UTF8.format(exc.reason))
    t, field = _type_info(cls), ""
    for name, index in _STEP.findall(path.removeprefix("$")):
        if name and isinstance(t, mi.StructType) and isinstance(value, dict) and name in value:
            t = next(f.type for f in t.fields if f.encode_name == name)
            value, field = value[name], f"{field}.{name}" if field else name
        elif index == "..." and isinstance(t, mi.DictType) and isinstance(value, dict):
            t = t.value_type  # msgspec does not say which entry: the first one refused
            name, value = next(((n, x) for n, x in value.items() if _reason(t, x)), ("", None))
            field = f"{field}.{name}"
        elif index.isdigit() and isinstance(t, (mi.VarTupleType, mi.ListType)) and isinstance(value, list):
            t, value, field = t.item_type, value[int(index)], f"{field}[{index}]"
        else:
            return in_words
    missing = _MISSING.match(what)
    if missing:
        return ProtocolError(key, f"{field}.{missing[1]}" if field else missing[1], "missing")
    if not field and not isinstance(value, dict):
        return ProtocolError(key, "", f"expected a msgpack map, got {type(value).__name__}")
    return ProtocolError(key, field, _reason(t, value) or what)


@functools.cache
def _type_info(cls: type) -> msgspec.inspect.Type:
    return msgspec.inspect.type_info(cls)


def _field_name(path: str) -> str:
    return path.removeprefix("$").removeprefix(".")


def _reason(t: msgspec.inspect.Type, x: Any) -> str | None:
    """What is wrong with `x` (as msgspec decodes it untyped) as a value of wire type `t`, or None."""
    mi = msgspec.inspect
    got = type(x).__name__
    if isinstance(t, mi.FloatType):
        if x.__class__ not in (int, float):
            return f"expected a number, got {got}"
        if not math.isfinite(x):
            return f"must be finite, got {x}"
        return _range(x, t.ge, t.le)
    if isinstance(t, mi.IntType):
        return _range(x, t.ge, t.le) if x.__class__ is int else f"expected an integer, got {got}"
    if isinstance(t, mi.BoolType):
        return None if x.__class__ is bool else f"expected true or false, got {got}"
    if isinstance(t, (mi.StrType, mi.EnumType)):
        if x.__class__ is not str:
            return f"expected a string, got {got}"
        limit = getattr(t, "max_length", None)
        if limit is not None and len(x) > limit:
            return f"string of {len(x)} characters exceeds {limit}"
        if isinstance(t, mi.EnumType) and x not in {m.value for m in t.cls}:
            return f"{x!r} is not one of {', '.join(m.value for m in t.cls)}"
        return None
    if isinstance(t, (mi.VarTupleType, mi.ListType, mi.DictType)):
        kind = "a map" if isinstance(t, mi.DictType) else "a list"
        if x.__class__ is not (dict if isinstance(t, mi.DictType) else list):
            return f"expected {kind}, got {got}"
        if t.min_length is not None and t.min_length == t.max_length and len(x) != t.max_length:
            return f"expected {t.max_length} elements, got {len(x)}"
        if t.max_length is not None and len(x) > t.max_length:
            return f"{len(x)} {'entries' if kind == 'a map' else 'elements'} exceed the limit of {t.max_length}"
        return None
    if isinstance(t, mi.StructType):
        return None if x.__class__ is dict else f"expected a map, got {got}"
    return None


def _range(x: float, lo: float | None, hi: float | None) -> str | None:
    if lo is not None and x < lo:
        return f"{x} is below the minimum {lo}"
    if hi is not None and x > hi:
        return f"{x} is above the maximum {hi}"
    return None

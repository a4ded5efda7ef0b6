"""msgpack codec of protocol v1: encode frozen message dataclasses, decode and validate at the edge.

Every field of a message declares its wire shape with one of the spec helpers below (`flt`,
`vec`, ...). `decode` refuses anything that does not match with a single exception type,
`ProtocolError`, whose text names the key, the field and the reason.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, TypeVar

import msgpack

PROTOCOL_VERSION = 1
SUPPORTED_VERSIONS = (1,)
MAX_PAYLOAD_BYTES = 256 * 1024  # [bytes] anything larger is refused before unpacking
MAX_VECTOR_LEN = 512
MAX_STRING_LEN = 4096
MAX_LIST_LEN = 256

M = TypeVar("M")


class ProtocolError(ValueError):
    """A payload was refused; `key`, `field` and `reason` say where and why."""

    def __init__(self, key: str, field_name: str, reason: str):
        self.key = key
        self.field = field_name
        self.reason = reason
        super().__init__(f"{key}: field '{field_name}': {reason}" if field_name else f"{key}: {reason}")


@dataclass(frozen=True)
class Spec:
    """Wire shape of one field."""

    kind: str  # "float" | "int" | "bool" | "str" | "vec" | "bools" | "strs" | "floatmap" | "list"
    length: int | None = None  # fixed length of a vector, None = any length up to the maximum
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    item: type | None = None  # nested message class of a "list"
    optional: bool = False  # may be absent on the wire (the dataclass default is used)


def _f(spec: Spec, default: Any = dataclasses.MISSING) -> Any:
    if default is dataclasses.MISSING:
        return field(metadata={"spec": spec})
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata={"spec": spec})
    return field(default=default, metadata={"spec": spec})


def flt(lo: float | None = None, hi: float | None = None, default: Any = dataclasses.MISSING) -> Any:
    return _f(Spec("float", lo=lo, hi=hi, optional=default is not dataclasses.MISSING), default)


def integer(lo: int | None = None, hi: int | None = None, default: Any = dataclasses.MISSING) -> Any:
    return _f(Spec("int", lo=lo, hi=hi, optional=default is not dataclasses.MISSING), default)


def boolean(default: Any = dataclasses.MISSING) -> Any:
    return _f(Spec("bool", optional=default is not dataclasses.MISSING), default)


def string(choices: tuple[str, ...] | None = None, default: Any = dataclasses.MISSING) -> Any:
    return _f(Spec("str", choices=choices, optional=default is not dataclasses.MISSING), default)


def vec(length: int | None = None, lo: float | None = None, hi: float | None = None,
        default: Any = dataclasses.MISSING) -> Any:
    """A list of finite floats (stored as a tuple), of fixed `length` or any length."""
    return _f(Spec("vec", length=length, lo=lo, hi=hi, optional=default is not dataclasses.MISSING),
              default)


def bools(length: int | None = None, default: Any = dataclasses.MISSING) -> Any:
    return _f(Spec("bools", length=length, optional=default is not dataclasses.MISSING), default)


def strings(default: Any = dataclasses.MISSING) -> Any:
    return _f(Spec("strs", optional=default is not dataclasses.MISSING), default)


def floatmap(default: Any = dataclasses.MISSING) -> Any:
    """A map of string names to finite floats."""
    return _f(Spec("floatmap", optional=default is not dataclasses.MISSING), default)


def items(item: type, default: Any = dataclasses.MISSING) -> Any:
    """A list of nested messages (maps without `v`/`t`)."""
    return _f(Spec("list", item=item, optional=default is not dataclasses.MISSING), default)


def _finite(key: str, name: str, value: Any, spec: Spec) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError(key, name, f"expected a number, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x):
        raise ProtocolError(key, name, f"must be finite, got {x}")
    if spec.lo is not None and x < spec.lo:
        raise ProtocolError(key, name, f"{x} is below the minimum {spec.lo}")
    if spec.hi is not None and x > spec.hi:
        raise ProtocolError(key, name, f"{x} is above the maximum {spec.hi}")
    return x


def _check_len(key: str, name: str, value: Any, spec: Spec, limit: int) -> None:
    if not isinstance(value, (list, tuple)):
        raise ProtocolError(key, name, f"expected a list, got {type(value).__name__}")
    if spec.length is not None and len(value) != spec.length:
        raise ProtocolError(key, name, f"expected {spec.length} elements, got {len(value)}")
    if len(value) > limit:
        raise ProtocolError(key, name, f"{len(value)} elements exceed the limit of {limit}")


def _decode_value(key: str, name: str, value: Any, spec: Spec) -> Any:
    k = spec.kind
    if k == "float":
        return _finite(key, name, value, spec)
    if k == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ProtocolError(key, name, f"expected an integer, got {type(value).__name__}")
        if spec.lo is not None and value < spec.lo:
            raise ProtocolError(key, name, f"{value} is below the minimum {int(spec.lo)}")
        if spec.hi is not None and value > spec.hi:
            raise ProtocolError(key, name, f"{value} is above the maximum {int(spec.hi)}")
        return value
    if k == "bool":
        if not isinstance(value, bool):
            raise ProtocolError(key, name, f"expected true or false, got {type(value).__name__}")
        return value
    if k == "str":
        if not isinstance(value, str):
            raise ProtocolError(key, name, f"expected a string, got {type(value).__name__}")
        if len(value) > MAX_STRING_LEN:
            raise ProtocolError(key, name, f"string of {len(value)} characters exceeds {MAX_STRING_LEN}")
        if spec.choices is not None and value not in spec.choices:
            raise ProtocolError(key, name, f"{value!r} is not one of {', '.join(spec.choices)}")
        return value
    if k == "vec":
        _check_len(key, name, value, spec, MAX_VECTOR_LEN)
        # fast path: plain finite floats within range; the slow path names the bad element
        if all(type(x) is float for x in value) and all(map(math.isfinite, value)) and (
            (spec.lo is None or min(value, default=0.0) >= spec.lo)
            and (spec.hi is None or max(value, default=0.0) <= spec.hi)
        ):
            return tuple(value)
        return tuple(_finite(key, f"{name}[{i}]", x, spec) for i, x in enumerate(value))
    if k == "bools":
        _check_len(key, name, value, spec, MAX_VECTOR_LEN)
        for i, x in enumerate(value):
            if not isinstance(x, bool):
                raise ProtocolError(key, f"{name}[{i}]", f"expected true or false, got {type(x).__name__}")
        return tuple(value)
    if k == "strs":
        _check_len(key, name, value, spec, MAX_VECTOR_LEN)
        for i, x in enumerate(value):
            if not isinstance(x, str) or len(x) > MAX_STRING_LEN:
                raise ProtocolError(key, f"{name}[{i}]", "expected a string")
        return tuple(value)
    if k == "floatmap":
        if not isinstance(value, dict):
            raise ProtocolError(key, name, f"expected a map, got {type(value).__name__}")
        if len(value) > MAX_LIST_LEN:
            raise ProtocolError(key, name, f"{len(value)} entries exceed the limit of {MAX_LIST_LEN}")
        out = {}
        for n, x in value.items():
            if not isinstance(n, str):
                raise ProtocolError(key, name, "map keys must be strings")
            out[n] = _finite(key, f"{name}.{n}", x, Spec("float"))
        return out
    if k == "list":
        _check_len(key, name, value, spec, MAX_LIST_LEN)
        assert spec.item is not None
        return tuple(
            _decode_fields(key, spec.item, x, prefix=f"{name}[{i}].") for i, x in enumerate(value)
        )
    raise AssertionError(f"unknown spec kind {k}")


_SPECS: dict[type, tuple[tuple[str, Spec], ...]] = {}


def specs_of(cls: type) -> tuple[tuple[str, Spec], ...]:
    """(field name, wire spec) of a message class, in declaration order (cached)."""
    specs = _SPECS.get(cls)
    if specs is None:
        specs = tuple((f.name, f.metadata["spec"]) for f in dataclasses.fields(cls))
        _SPECS[cls] = specs
    return specs


def _decode_fields(key: str, cls: type[M], data: Any, prefix: str = "") -> M:
    if not isinstance(data, dict):
        raise ProtocolError(key, prefix.rstrip("."), f"expected a map, got {type(data).__name__}")
    kwargs = {}
    for name, spec in specs_of(cls):
        if name not in data:
            if spec.optional:
                continue
            raise ProtocolError(key, prefix + name, "missing")
        value = data[name]
        kind = spec.kind
        # fast paths for the common valid scalars; anything else gets the full check and its reason
        if kind == "float" and type(value) is float and math.isfinite(value) and (
            (spec.lo is None or value >= spec.lo) and (spec.hi is None or value <= spec.hi)
        ):
            kwargs[name] = value
        elif kind == "bool" and type(value) is bool:
            kwargs[name] = value
        else:
            kwargs[name] = _decode_value(key, prefix + name, value, spec)
    return cls(**kwargs)


def _encode_value(value: Any, spec: Spec) -> Any:
    if spec.kind == "vec":
        # numpy arrays (the simulator's state) convert in C; other sequences element by element
        if getattr(getattr(value, "dtype", None), "kind", None) == "f":
            return value.tolist()
        return [float(x) for x in value]
    if spec.kind in ("bools",):
        return [bool(x) for x in value]
    if spec.kind == "strs":
        return [str(x) for x in value]
    if spec.kind == "float":
        return float(value)
    if spec.kind == "int":
        return int(value)
    if spec.kind == "bool":
        return bool(value)
    if spec.kind == "floatmap":
        return {str(n): float(x) for n, x in value.items()}
    if spec.kind == "list":
        return [to_map(x) for x in value]
    return value


def to_map(msg: Any) -> dict[str, Any]:
    """The fields of a message (or nested item) as plain msgpack-ready values."""
    return {name: _encode_value(getattr(msg, name), spec) for name, spec in specs_of(type(msg))}


def encode(msg: Any) -> bytes:
    """Encode a message (its `t` field included) with the protocol version."""
    body: dict[str, Any] = {"v": PROTOCOL_VERSION}
    for name, spec in specs_of(type(msg)):
        body[name] = _encode_value(getattr(msg, name), spec)
    return msgpack.packb(body, use_bin_type=True)


def decode(key: str, cls: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Decode and validate `payload` received on `key` into a `cls` message."""
    size = len(payload)
    if size > MAX_PAYLOAD_BYTES:
        raise ProtocolError(key, "", f"payload of {size} bytes exceeds the limit of {MAX_PAYLOAD_BYTES}")
    try:
        data = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise ProtocolError(key, "", f"not a valid msgpack payload ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise ProtocolError(key, "", f"expected a msgpack map, got {type(data).__name__}")
    if "v" not in data:
        raise ProtocolError(key, "v", "missing (the protocol version)")
    version = data["v"]
    if isinstance(version, bool) or version not in SUPPORTED_VERSIONS:
        raise ProtocolError(
            key, "v",
            f"protocol version {version!r} is not supported: this peer speaks version "
            f"{', '.join(str(v) for v in SUPPORTED_VERSIONS)}",
        )
    return _decode_fields(key, cls, data)

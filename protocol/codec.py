"""msgpack codec of protocol v1: encode frozen message dataclasses, decode and validate at the edge.

Every field of a message declares its wire shape with one of the spec helpers below (`flt`,
`vec`, ...). `decode` refuses anything that does not match with a single exception type,
`ProtocolError`, whose text names the key, the field and the reason.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass, field
from typing import Any, TypeVar

import msgpack
import numpy as np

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


# ------------------------------------------------------------------------------------------
# Compiled paths. Each message class gets an encoder and a decoder generated from its specs
# (straight-line Python, no per-field dispatch), because the codec runs on every hop of every
# tick and, between two messages, the interpreter's caches go cold: the generic loops above cost
# ~4x their warm microbenchmark in a real round trip. The compiled decoder only *accepts*: it
# returns the message when every field is plainly valid (exact wire types, finite, in range,
# right lengths) and None otherwise, and then the checking path above decodes the same map and
# names the reason. So both paths accept exactly the same payloads (pinned by tests).

_PACKERS = threading.local()  # one msgpack Packer per thread (a Packer is not thread-safe; packb
# builds one, with its buffer, per call)
_FLOAT_ONLY = frozenset((float,))
_BOOL_ONLY = frozenset((bool,))
_STR_ONLY = frozenset((str,))


def _float_list_out(value: Any) -> list[float]:
    """A vector as a list of Python floats (numpy arrays convert in C)."""
    c = value.__class__
    if c is np.ndarray:
        return (value if value.dtype.kind == "f" else value.astype(float)).tolist()
    if c is list and _FLOAT_ONLY.issuperset(map(type, value)):
        return value
    return list(map(float, value))


def _float_list_in(x: Any, n: int | None, lo: float | None, hi: float | None) -> tuple[float, ...] | None:
    """`x` as a tuple if it is a list of finite floats (of length n, within [lo, hi]), else None."""
    if x.__class__ is not list or (len(x) != n if n is not None else len(x) > MAX_VECTOR_LEN):
        return None
    if not _FLOAT_ONLY.issuperset(map(type, x)):
        return None
    total = sum(x)  # nan or inf if any element is (or if finite elements overflow: slow path then)
    if total - total != 0.0 and x:
        return None
    if (lo is not None and x and min(x) < lo) or (hi is not None and x and max(x) > hi):
        return None
    return tuple(x)


def _float_check(spec: Spec, name: str) -> str:
    if spec.lo is not None and spec.hi is not None:
        return f"{spec.lo!r} <= {name} <= {spec.hi!r}"  # nan and out-of-range infinities fail
    if spec.lo is not None:
        return f"{spec.lo!r} <= {name} and {name} - {name} == 0.0"
    if spec.hi is not None:
        return f"{name} <= {spec.hi!r} and {name} - {name} == 0.0"
    return f"{name} - {name} == 0.0"


# the compiled encoder's expression for a field `a` of each kind (wire types forced)
_ENCODE_TEMPLATES = {
    "float": "float({a})",
    "int": "int({a})",
    "bool": "bool({a})",
    "str": "{a}",
    # float numpy arrays (the simulator's state) inline, any other sequence via _vout
    "vec": "{a}.tolist() if {a}.__class__ is _ndarray and {a}.dtype.kind == 'f' else _vout({a})",
    "bools": "[bool(x) for x in {a}]",
    "strs": "[str(x) for x in {a}]",
    "floatmap": "{{str(n): float(x) for n, x in {a}.items()}}",
}


def _compile(cls: type) -> tuple[Any, Any, Any]:
    """(to_map, encoder, accepting decoder) generated for message class `cls`."""
    env: dict[str, Any] = {
        "_cls": cls, "_new": object.__new__, "_setattr": object.__setattr__,
        "_Packer": msgpack.Packer, "_local": _PACKERS,
        "_vout": _float_list_out, "_ndarray": np.ndarray, "_vin": _float_list_in, "_FLOAT_ONLY": _FLOAT_ONLY,
        "_BOOL_ONLY": _BOOL_ONLY, "_STR_ONLY": _STR_ONLY, "_MISSING": dataclasses.MISSING,
        "MAX_VECTOR_LEN": MAX_VECTOR_LEN, "MAX_STRING_LEN": MAX_STRING_LEN, "MAX_LIST_LEN": MAX_LIST_LEN,
    }
    out_items: list[str] = []
    dec: list[str] = ["def _decode(d):", "    get = d.get", "    out = {}"]
    defaults = {f.name: f for f in dataclasses.fields(cls)}
    for i, (name, spec) in enumerate(specs_of(cls)):
        a = f"m.{name}"
        k = spec.kind
        if k in _ENCODE_TEMPLATES:
            out_items.append(f"{name!r}: " + _ENCODE_TEMPLATES[k].format(a=a))
        elif k == "list":
            assert spec.item is not None  # items() always names the nested class
            env[f"_item_map{i}"] = compiled(spec.item)[0]
            out_items.append(f"{name!r}: [_item_map{i}(x) for x in {a}]")
        else:
            raise AssertionError(f"unknown spec kind {k}")
        # the decoder: x is the wire value; anything not plainly valid returns None
        dec.append(f"    x = get({name!r}, _MISSING)")
        if spec.optional:
            f = defaults[name]
            env[f"_default{i}"] = f.default if f.default is not dataclasses.MISSING else f.default_factory
            call = "" if f.default is not dataclasses.MISSING else "()"
            dec.append(f"    if x is _MISSING: out[{name!r}] = _default{i}{call}")
            dec.append("    else:")
            ind = "        "
        else:
            dec.append("    if x is _MISSING: return None")
            ind = "    "
        # each kind: lines that refuse (return None) or transform x, then the accepted value
        checks: list[str]
        value = "x"
        if k == "float":
            checks = [f"if x.__class__ is not float or not ({_float_check(spec, 'x')}): return None"]
        elif k == "int":
            cond = "x.__class__ is not int"
            if spec.lo is not None:
                cond += f" or x < {spec.lo!r}"
            if spec.hi is not None:
                cond += f" or x > {spec.hi!r}"
            checks = [f"if {cond}: return None"]
        elif k == "bool":
            checks = ["if x.__class__ is not bool: return None"]
        elif k == "str":
            cond = "x.__class__ is not str or len(x) > MAX_STRING_LEN"
            if spec.choices is not None:
                env[f"_choices{i}"] = frozenset(spec.choices)
                cond += f" or x not in _choices{i}"
            checks = [f"if {cond}: return None"]
        elif k == "vec":
            checks = [f"x = _vin(x, {spec.length!r}, {spec.lo!r}, {spec.hi!r})", "if x is None: return None"]
        elif k in ("bools", "strs"):
            only = "_BOOL_ONLY" if k == "bools" else "_STR_ONLY"
            length = f"len(x) != {spec.length}" if spec.length is not None else "len(x) > MAX_VECTOR_LEN"
            cond = f"x.__class__ is not list or {length} or not {only}.issuperset(map(type, x))"
            if k == "strs":
                cond += " or max(map(len, x), default=0) > MAX_STRING_LEN"
            checks, value = [f"if {cond}: return None"], "tuple(x)"
        elif k == "floatmap":
            checks = [
                "if x.__class__ is not dict or len(x) > MAX_LIST_LEN: return None",
                "if not _STR_ONLY.issuperset(map(type, x)): return None",
                "if not _FLOAT_ONLY.issuperset(map(type, x.values())): return None",
                "s = sum(x.values())",
                "if s - s != 0.0: return None",
            ]
            value = "dict(x)"
        else:  # "list"
            assert spec.item is not None
            env[f"_item_dec{i}"] = compiled(spec.item)[2]
            checks = [
                "if x.__class__ is not list or len(x) > MAX_LIST_LEN: return None",
                f"x = tuple(_item_dec{i}(e) if e.__class__ is dict else None for e in x)",
                "if None in x: return None",
            ]
        dec.extend(ind + line for line in checks)
        dec.append(f"{ind}out[{name!r}] = {value}")
    # a frozen dataclass's __init__ sets each field through object.__setattr__; with no
    # __post_init__ in any message, filling __dict__ at once builds the same object
    dec.append("    msg = _new(_cls)")
    dec.append("    _setattr(msg, '__dict__', out)")
    dec.append("    return msg")
    body = ", ".join(out_items)
    src = "\n".join([
        f"def _to_map(m): return {{{body}}}",
        "def _encode(m):",
        "    try: pack = _local.pack",
        "    except AttributeError: pack = _local.pack = _Packer(use_bin_type=True).pack",
        f"    return pack({{'v': {PROTOCOL_VERSION}, {body}}})",
        *dec,
    ])
    exec(compile(src, f"<protocol.codec compiled {cls.__name__}>", "exec"), env)
    return env["_to_map"], env["_encode"], env["_decode"]


_COMPILED: dict[type, tuple[Any, Any, Any]] = {}


def compiled(cls: type) -> tuple[Any, Any, Any]:
    """(to_map, encode, accepting decode) of `cls`, generated once."""
    c = _COMPILED.get(cls)
    if c is None:
        if getattr(cls, "__post_init__", None) is not None:
            raise TypeError(f"{cls.__name__}: compiled decoders bypass __init__; no __post_init__ allowed")
        c = _COMPILED[cls] = _compile(cls)
    return c


def new(cls: type[M], fields: dict[str, Any]) -> M:
    """A message of class `cls` holding exactly `fields` (every field, nothing else), built
    without the dataclass __init__: a frozen dataclass sets each field through
    object.__setattr__, which costs ~15 µs for the 20 fields of a state on every tick. No check
    is made: for messages a service builds itself (what it receives goes through `decode`)."""
    msg = object.__new__(cls)
    object.__setattr__(msg, "__dict__", fields)
    return msg


def encode(msg: Any) -> bytes:
    """Encode a message (its `t` field included) with the protocol version."""
    c = _COMPILED.get(msg.__class__) or compiled(msg.__class__)
    return c[1](msg)


def encode_checked(msg: Any) -> bytes:
    """`encode` through the generic path (the reference the compiled one is tested against)."""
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
        data = msgpack.unpackb(payload)  # defaults: str keys and values, lists, str-only map keys
    except Exception as exc:  # msgpack raises several unrelated types
        raise ProtocolError(key, "", f"not a valid msgpack payload ({exc.__class__.__name__}: {exc})") from None
    if data.__class__ is dict and data.get("v", None).__class__ is int and data["v"] in SUPPORTED_VERSIONS:
        c = _COMPILED.get(cls) or compiled(cls)
        msg = c[2](data)
        if msg is not None:
            return msg
    return decode_checked(key, cls, data)


def decode_checked(key: str, cls: type[M], data: Any) -> M:
    """The checking path of `decode` on an unpacked payload: a message, or the ProtocolError
    that names the field and the reason."""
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

"""Bad input for the services' subscribed keys and queryables, as hypothesis strategies.

A payload is drawn as one of: arbitrary bytes; a valid message's bytes cut short; valid msgpack
of another shape (a list, a number, a string, a map with non-string keys, an extension type);
a payload over the size limit; a valid message's map with its version changed or removed; or
with one field replaced by an odd value (another type, a wrong length, NaN, an infinity, a
huge number, a huge string, nested garbage) or removed. Each comes with the field it targets
(None when the whole payload is wrong), so a test can check that the refusal names it.

`FUZZ` is the settings profile of the property tests: 10 000 examples per key or queryable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import msgpack
import msgspec
import zenoh
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from protocol.codec import MAX_PAYLOAD_BYTES, encode
from protocol.messages import MAX_STRING_LEN, MAX_VECTOR_LEN, Message

settings.register_profile(
    "fuzz",
    max_examples=10_000,
    deadline=None,  # a per-example deadline would fail on a loaded CI machine, not on a bug
    database=None,  # each run draws afresh; a failure prints its example
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
FUZZ = settings.get_profile("fuzz")

INTS = st.integers(min_value=-(2**63), max_value=2**64 - 1)  # what msgpack can carry
HUGE_INTS = st.sampled_from([2**63 - 1, -(2**63), 2**64 - 1, -1, 0])
ODD_FLOATS = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 1e10 + 1, 101.0])
SCALARS = st.one_of(
    st.none(), st.booleans(), INTS, HUGE_INTS, st.floats(), ODD_FLOATS,
    st.text(max_size=20), st.binary(max_size=20),
    st.integers(min_value=MAX_STRING_LEN - 2, max_value=MAX_STRING_LEN + 2).map(lambda n: "x" * n),
)
ODD_VALUES = st.one_of(
    SCALARS,
    st.lists(st.floats(), max_size=8),
    st.lists(SCALARS, max_size=5),
    st.integers(min_value=0, max_value=MAX_VECTOR_LEN + 2).map(lambda n: [0.0] * n),  # every length
    st.dictionaries(st.text(max_size=8), SCALARS, max_size=4),
    st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner,
                                                                                       max_size=3), max_leaves=8),
)


@dataclass(frozen=True)
class Bad:
    """A payload drawn to be refused, and the field it targets (None: the payload as a whole)."""

    payload: bytes
    field: str | None = None
    how: str = ""

    def __repr__(self) -> str:  # hypothesis prints the falsifying example
        return f"Bad({self.how}, field={self.field!r}, {len(self.payload)} bytes: {self.payload[:80]!r})"


def _pack(body: Any) -> bytes:
    return msgpack.packb(body, use_bin_type=True, strict_types=False)


def bad_payloads(valid: Message) -> st.SearchStrategy[Bad]:
    """Payloads for the key that carries messages like `valid` (a valid one the draws start from)."""
    wire = encode(valid)
    body: dict[str, Any] = msgpack.unpackb(wire)
    names = [f for f in body if f != "v"]

    def field_replaced(name: str, value: Any) -> Bad:
        return Bad(_pack({**body, name: value}), name, "field replaced")

    def field_removed(name: str) -> Bad:
        required = next(f.required for f in msgspec.structs.fields(type(valid)) if f.name == name)
        return Bad(_pack({k: v for k, v in body.items() if k != name}), name if required else None, "field removed")

    return st.one_of(
        st.binary(max_size=64).map(lambda b: Bad(b, None, "bytes")),
        st.integers(min_value=0, max_value=len(wire) - 1).map(lambda n: Bad(wire[:n], None, "truncated")),
        st.builds(lambda n, b: Bad(wire[:n] + b, None, "truncated, then garbage"),
                  st.integers(min_value=1, max_value=len(wire) - 1), st.binary(min_size=1, max_size=16)),
        ODD_VALUES.filter(lambda x: not isinstance(x, dict)).map(lambda x: Bad(_pack(x), None, "not a map")),
        st.just(Bad(_pack({1: 2, **body}), None, "a map key that is not a string")),
        st.just(Bad(msgpack.packb(msgpack.ExtType(5, wire)), None, "an extension type")),
        st.integers(min_value=1, max_value=4096).map(
            lambda n: Bad(wire + b"\0" * (MAX_PAYLOAD_BYTES - len(wire) + n), None, "over the size limit")),
        st.one_of(SCALARS, st.integers(-5, 5)).filter(lambda v: not (type(v) is int and v == 1)).map(
            lambda v: Bad(_pack({**body, "v": v}), "v", "another version")),
        st.just(Bad(_pack({k: x for k, x in body.items() if k != "v"}), "v", "no version")),
        st.builds(field_replaced, st.sampled_from(names), ODD_VALUES),
        st.sampled_from(names).map(field_removed),
        st.builds(lambda name, i, x: _element_replaced(body, name, i, x),
                  st.sampled_from([n for n in names if isinstance(body[n], list)] or names),
                  st.integers(min_value=0, max_value=40), st.one_of(ODD_FLOATS, SCALARS)),
    )


def _element_replaced(body: dict[str, Any], name: str, i: int, x: Any) -> Bad:
    value = body[name]
    if not isinstance(value, list) or not value:
        return Bad(_pack({**body, name: x}), name, "field replaced")
    items = list(value)
    items[i % len(items)] = x
    return Bad(_pack({**body, name: items}), name, "an element replaced")


# -- queries ---------------------------------------------------------------------------------------

NAMES = st.one_of(st.sampled_from(["set", "", "_time", "x", "reset", "k_xy", "mode"]), st.text(max_size=12))
VALUES = st.one_of(
    st.sampled_from(["", "true", "false", "True", "1", "nan", "inf", "-inf", "1e400", "-1e308", "0x10", "follower",
                     "leader", "none"]),
    st.floats().map(repr), st.integers().map(str), st.text(max_size=12),
    st.integers(min_value=MAX_STRING_LEN - 2, max_value=MAX_STRING_LEN + 8).map(lambda n: "9" * n),
)


def parameters(names: st.SearchStrategy[str] = NAMES) -> st.SearchStrategy[str]:
    """A query's parameters, as they follow '?' in a selector: `name=value;...` (or just `name`)."""
    pair = st.builds(lambda n, v, bare: n if bare else f"{n}={v}", names, VALUES, st.booleans())
    return st.lists(pair, min_size=0, max_size=4).map(";".join)


@dataclass
class FakeQuery:
    """What a queryable's handler reads of a `zenoh.Query`, and what it answered."""

    key_expr: str
    parameters: zenoh.Parameters
    payload: zenoh.ZBytes | None = None
    replies: list[bytes] = field(default_factory=list)
    errors: list[bytes] = field(default_factory=list)
    dropped: bool = False

    @classmethod
    def of(cls, key: str, params: str, payload: bytes | None = None) -> FakeQuery:
        return cls(key, zenoh.Parameters(params), None if payload is None else zenoh.ZBytes(payload))

    def reply(self, key_expr: Any, payload: bytes) -> None:
        self.replies.append(payload)

    def reply_err(self, payload: bytes) -> None:
        self.errors.append(payload)

    def drop(self) -> None:
        self.dropped = True

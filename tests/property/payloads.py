"""Bad input for the services' subscribed keys and queryables, as hypothesis strategies.

A payload is drawn as one of: arbitrary bytes; a valid message's bytes cut short (and garbage
after); valid msgpack of another shape (a list, a number, a string, a map with non-string keys,
an extension type); a payload over the size limit; a valid message's map with its version
changed or removed; or with one field (or one element of a list) replaced by an odd value
(another type, a wrong length, NaN, an infinity, a huge number, a huge string, nested garbage)
or removed. Each comes with the field it targets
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
# Odd values, drawn with one choice each: hypothesis spends about 0.2 ms on an example whatever it
# draws, and a few more per choice, so 10 000 examples per key stay cheap when an example is a
# few choices.
ODD = [
    None, True, False, 0, 1, -1, 2**63 - 1, -(2**63), 2**64 - 1, 0.5, -0.5, 101.0, 1e10 + 1, 1e300, -1e300, 1e308,
    5e-324, -0.0, math.nan, math.inf, -math.inf, "", "x", "follower", "left", "stay", "true", "\u00e9\u0000",
    "x" * (MAX_STRING_LEN + 1), b"", b"\x00\xff", [], [1.0], [1, 2, 3], [1.0, 2.0, 3.0], [0.0, math.nan, 0.0],
    [math.inf, 0.0, 0.0], [500.0, 0.0, 0.0], [True, False], [True, 0.0, 0.0], ["a", "b"], [None], [[1.0]],
    [0.0] * 4, [0.0] * 31, [0.0] * 33, [0.0] * (MAX_VECTOR_LEN + 1), [1e308] * 3, {}, {"a": 1.0}, {"a": math.inf},
    {"": None}, {"x": [{}]}, [{"x": 0.0, "y": 0.0, "yaw": 0.0, "side": "left"}], [{"kind": "stay", "V": 0.1, "T": 1.0}],
    [{"kind": "stay", "V": 9.0, "T": 1.0}], [{"kind": "stay", "V": 0.1}], [{"kind": "fly", "V": 0.1, "T": 1.0}],
    [{"kind": "stay", "V": 0.1, "T": 1.0}] * 300,
]
VALUES = st.one_of(st.floats(), INTS, st.text(max_size=8), st.binary(max_size=8))  # and ODD, drawn apart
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
    required = {f.name for f in msgspec.structs.fields(type(valid)) if f.required}
    whole = [  # wrong as a whole, drawn with one choice
        *(Bad(_pack(x), None, "not a map") for x in ODD if not isinstance(x, dict)),
        Bad(_pack({1: 2, **body}), None, "a map key that is not a string"),
        Bad(msgpack.packb(msgpack.ExtType(5, wire)), None, "an extension type"),
        Bad(b"", None, "empty"),
        *(Bad(_pack({**body, "v": v}), "v", "another version")
          for v in (0, 2, -1, 2**64 - 1, 1.0, True, None, "1", [1], {"v": 1})),
        Bad(_pack({k: x for k, x in body.items() if k != "v"}), "v", "no version"),
        *(Bad(_pack({k: x for k, x in body.items() if k != name}), name if name in required else None,
              "field removed") for name in names),
        *(Bad(_pack({**body, name: x}), name, "field replaced") for name in names for x in ODD),
    ]
    lists = [n for n in names if isinstance(body[n], list) and body[n]]
    return st.one_of(
        st.sampled_from(whole),
        st.binary(max_size=64).map(lambda b: Bad(b, None, "bytes")),
        st.integers(min_value=0, max_value=len(wire) - 1).map(lambda n: Bad(wire[:n], None, "truncated")),
        st.builds(lambda n, b: Bad(wire[:n] + b, None, "truncated, then garbage"),
                  st.integers(min_value=1, max_value=len(wire) - 1), st.binary(min_size=1, max_size=8)),
        st.integers(min_value=1, max_value=4096).map(
            lambda n: Bad(wire + b"\0" * (MAX_PAYLOAD_BYTES - len(wire) + n), None, "over the size limit")),
        st.builds(lambda name, x: Bad(_pack({**body, name: x}), name, "field replaced"),
                  st.sampled_from(names), VALUES),
        st.builds(lambda name, i, x: _element_replaced(body, name, i, x),
                  st.sampled_from(lists or names), st.integers(min_value=0, max_value=63), VALUES),
    )


def _element_replaced(body: dict[str, Any], name: str, i: int, x: Any) -> Bad:
    value = body[name]
    if not isinstance(value, list) or not value:
        return Bad(_pack({**body, name: x}), name, "field replaced")
    items = list(value)
    items[i % len(items)] = x
    return Bad(_pack({**body, name: items}), name, "an element replaced")


# -- queries ---------------------------------------------------------------------------------------

PARAMETER_VALUES = ["", "true", "false", "True", "1", "-1", "0.5", "nan", "inf", "-inf", "1e400", "-1e308", "0x10",
                    "follower", "leader", "passive", "none", "\u00e9", "9" * (MAX_STRING_LEN + 8)]


def parameters(names: tuple[str, ...] = ()) -> st.SearchStrategy[str]:
    """A query's parameters, as they follow '?' in a selector (`name=value;...`): one or two of
    `names` and a few others, each with an odd value or none, or any text at all."""
    pieces = [f"{n}={v}" for n in (*names, "set", "x", "", "_time") for v in PARAMETER_VALUES]
    pieces += [*names, "set", "x", ";;", "=", "==", "set=true;set=maybe"]
    pairs = [f"{a};{b}" for a in pieces[::7] for b in pieces[3::5]]
    return st.one_of(st.sampled_from(["", *pieces, *pairs]), st.text(max_size=16))


PAYLOADS = st.sampled_from([None, b"", b"x", b"\xc1", b"\x81\xa1v\x01", b"\0" * 300_000])  # of a query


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

"""Foxglove's own message types in a recording's Foxglove form (`cocarry record --foxglove`,
`cocarry export`): `foxglove.FrameTransform` and `foxglove.FrameTransforms` as msgspec Structs,
whose JSON is Foxglove's JSON encoding of them, and their JSON Schema.

They are no cocarry wire messages (those are `protocol.messages`): nothing publishes them on
zenoh, they exist only inside a recording, under Foxglove's names. Their fields follow Foxglove's
published schema (docs.foxglove.dev, message schemas, FrameTransform; the foxglove-sdk
repository's schemas/jsonschema/FrameTransforms.json): `timestamp` {sec, nsec}, `parent_frame_id`,
`child_frame_id`, `translation` {x, y, z} [m], the child frame's origin in the parent frame, and
`rotation` {x, y, z, w}, the child frame's orientation in the parent frame. Foxglove writes a
quaternion x, y, z, w; the protocol writes (w, x, y, z): `quaternion` turns one into the other.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Annotated, Any

import msgspec
from msgspec import Meta

from protocol.schemas import self_contained

FRAME_TRANSFORMS = "foxglove.FrameTransforms"  # the schema name Foxglove's 3D panel recognises
WORLD = "world"  # the protocol's world frame: z up, the robot initially facing +x
BEAM = "beam"  # the beam's centre, axes of the beam body (`sim/state` beam_pos, beam_quat)
LEADER_HAND = "leader_hand"  # the leader's hand (`sim/state` leader_target), axes of the world
NS_PER_S = 1_000_000_000


class Time(msgspec.Struct, frozen=True):
    """A time stamp: whole seconds and nanoseconds."""

    sec: Annotated[int, Meta(ge=0)]
    nsec: Annotated[int, Meta(ge=0, le=NS_PER_S - 1)]


class Vector3(msgspec.Struct, frozen=True):
    """A vector [m]."""

    x: float
    y: float
    z: float


class Quaternion(msgspec.Struct, frozen=True):
    """A rotation as a unit quaternion, in Foxglove's order x, y, z, w."""

    x: float
    y: float
    z: float
    w: float


class FrameTransform(msgspec.Struct, frozen=True):
    """The pose of frame `child_frame_id` in frame `parent_frame_id` at `timestamp`."""

    timestamp: Time
    parent_frame_id: str
    child_frame_id: str
    translation: Vector3
    rotation: Quaternion


class FrameTransforms(msgspec.Struct, frozen=True):
    """Several frame transforms of one instant."""

    transforms: list[FrameTransform]


def stamp(t_ns: int) -> Time:
    """The Foxglove time stamp of a time [ns] >= 0."""
    return Time(sec=t_ns // NS_PER_S, nsec=t_ns % NS_PER_S)


def quaternion(q_wxyz: Iterable[float]) -> Quaternion:
    """Foxglove's quaternion of a protocol quaternion (w, x, y, z)."""
    w, x, y, z = q_wxyz
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def vector3(p: Iterable[float]) -> Vector3:
    x, y, z = p
    return Vector3(x=float(x), y=float(y), z=float(z))


def frame_transforms_schema() -> bytes:
    """The JSON schema of `foxglove.FrameTransforms`, self-contained, each type under Foxglove's name."""
    schema = msgspec.json.schema(FrameTransforms)
    defs = schema.pop("$defs")
    for name, d in defs.items():
        d["title"] = f"foxglove.{name}"
    defs["Time"]["title"] = "time"  # Foxglove's name for its time stamp type
    root: dict[str, Any] = self_contained(defs.pop("FrameTransforms"), defs)
    return json.dumps(root, separators=(",", ":")).encode()

"""The pure parts of a recording's Foxglove form: its log time (simulation time, going on across
a reset), Foxglove's quaternion order and time stamps, and the FrameTransforms schema against the
fields Foxglove's published `foxglove.FrameTransform` schema names."""

from __future__ import annotations

import json

import msgspec

from protocol.foxglove import (
    FrameTransform,
    FrameTransforms,
    Quaternion,
    frame_transforms_schema,
    quaternion,
    stamp,
    vector3,
)
from tools.foxglove import SimClock

NS = 1_000_000_000


def test_log_time_is_simulation_time_and_goes_on_across_a_reset() -> None:
    clock = SimClock()
    assert clock.of("leader/hand", 1.7e9) == 0  # a wall clock, before any state: the start
    assert [clock.of("sim/state", t) for t in (0.0, 0.005, 0.01)] == [0, 5_000_000, 10_000_000]
    assert clock.of("controller/telemetry", 0.01) == 10_000_000  # its own t: the state it answers
    assert clock.of("leader/hand", 1.7e9) == 10_000_000  # a wall clock: the last state's time
    assert clock.of("errors/ui", 1.7e9) == 10_000_000
    # a reset: simulation time starts again at 0, the log time goes on from 10 ms
    assert clock.of("sim/state", 0.0) == 10_000_000
    assert clock.of("sim/state", 0.005) == 15_000_000
    # telemetry answering a state from before the reset arrives late: it keeps its place in time
    clock.of("sim/state", 2.0)
    clock.of("sim/state", 0.0)  # a second reset, at 2.01 s of log time
    assert clock.of("controller/telemetry", 1.995) == round((1.995 + 0.01) * NS)
    assert clock.of("controller/telemetry", 0.0) == round(2.01 * NS)


def test_foxglove_writes_a_quaternion_x_y_z_w_and_time_as_sec_nsec() -> None:
    assert quaternion((0.5, 0.1, 0.2, 0.3)) == Quaternion(x=0.1, y=0.2, z=0.3, w=0.5)  # from (w, x, y, z)
    assert (stamp(3 * NS + 7).sec, stamp(3 * NS + 7).nsec) == (3, 7)
    tf = FrameTransforms([FrameTransform(stamp(NS), "world", "beam", vector3((1, 2, 3)), quaternion((1, 0, 0, 0)))])
    assert json.loads(msgspec.json.encode(tf)) == {"transforms": [{
        "timestamp": {"sec": 1, "nsec": 0}, "parent_frame_id": "world", "child_frame_id": "beam",
        "translation": {"x": 1.0, "y": 2.0, "z": 3.0}, "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}]}


def test_the_schema_is_foxgloves_frame_transforms() -> None:
    """Foxglove's 3D panel takes a channel by its schema's name; the fields and their types are
    those of Foxglove's published schema (docs.foxglove.dev, message schemas, FrameTransform)."""
    schema = json.loads(frame_transforms_schema())
    assert schema["title"] == "foxglove.FrameTransforms" and schema["required"] == ["transforms"]
    item = schema["properties"]["transforms"]["items"]
    assert item["title"] == "foxglove.FrameTransform"
    assert item["required"] == ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]
    p = item["properties"]
    assert p["timestamp"]["properties"] == {"sec": {"type": "integer", "minimum": 0},
                                            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}
    assert p["parent_frame_id"]["type"] == p["child_frame_id"]["type"] == "string"
    assert p["translation"]["title"] == "foxglove.Vector3" and p["translation"]["required"] == ["x", "y", "z"]
    assert p["rotation"]["title"] == "foxglove.Quaternion" and p["rotation"]["required"] == ["x", "y", "z", "w"]
    assert all(v == {"type": "number"} for v in (*p["translation"]["properties"].values(),
                                                 *p["rotation"]["properties"].values()))

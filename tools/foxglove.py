"""The Foxglove form of a recording: what `cocarry record --foxglove` writes and `cocarry export
IN.mcap OUT.mcap` makes of an existing recording, a file Foxglove opens without a plugin.

- Every message of a protocol key is on that key's channel (topic = the full key, as in the
  msgpack form) as JSON (message encoding "json"), with the self-contained JSON Schema of its
  protocol message class (schema encoding "jsonschema", `protocol.schemas`): Foxglove's plot
  panel plots `cocarry/<rig>/controller/telemetry.x` and the paper's other signals.
- Every `sim/state` also gives one `foxglove.FrameTransforms` message on `/tf`: world -> the
  robot's base (`base_link`), world -> `beam`, world -> `leader_hand`, and, at most every
  `joints_period` of simulation time, every joint of the robot's URDF from its parent link to its
  child link (the hands' grasp frames `left_hand` and `right_hand`, the soles, the wrist sensors
  among them): Foxglove's 3D panel shows the robot's frames, the beam and the leader's hand move.
  The link frames carry the URDF's names, so Foxglove's URDF layer can draw the robot on them.
- Log time is simulation time [ns]: a message of the simulator or the controller (`sim/state`,
  `robot/command`, `controller/telemetry`) is logged at its own `t`, any other (`leader/hand`,
  `errors/*`), whose `t` may be a wall clock, at the `t` of the last `sim/state` before it (0
  before the first). A simulator reset takes simulation time back to 0; the log time goes on
  from where it was, so that a recording that spans a reset still plays forward. publish_time is
  the message's own `t`, as in the msgpack form. A transform's `timestamp` is its log time.
- JSON has no NaN or infinity, and the form needs none: the protocol refuses them, and a payload
  the protocol refuses (or on a key without a message type) is left out of the Foxglove form and
  counted in the file's `cocarry.left_out` metadata and in what the command prints.

`tools.record.read_messages` reads the form back (its JSON as msgpack), so `cocarry report`,
`cocarry replay` and the experiment take either form.
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path
from typing import BinaryIO

import msgspec
import mujoco
import numpy as np
from mcap.writer import MCAP0_MAGIC

from cfg import add_flags, from_flags
from protocol.codec import ProtocolError, decode
from protocol.foxglove import (
    BEAM,
    FRAME_TRANSFORMS,
    LEADER_HAND,
    WORLD,
    FrameTransform,
    FrameTransforms,
    Quaternion,
    Time,
    frame_transforms_schema,
    quaternion,
    stamp,
    vector3,
)
from protocol.keys import CONTROLLER_TELEMETRY, ROBOT_COMMAND, SIM_STATE, split_key
from protocol.messages import Message, SimState, message_class_for
from protocol.schemas import json_schema
from tools.record import (
    DEFAULT_CHUNK_KIB,
    FOXGLOVE_FLAGS,
    JSON_ENCODING,
    FoxgloveCfg,
    McapSink,
    read_messages,
)
from web_ui.kinematics import Kinematics

TF_TOPIC = "/tf"  # no protocol key: `cocarry replay` republishes nothing of it
SIM_TIME_KEYS = frozenset((SIM_STATE, ROBOT_COMMAND, CONTROLLER_TELEMETRY))  # their `t` is simulation time
STALE_S = 1.0  # [s] a `t` this far ahead of the last state's is from before a reset
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


class RobotFrames:
    """The robot's link frames from its joint positions: one transform per URDF joint, from its
    parent link to its child link (the root link is the base, `base_link` for Talos)."""

    def __init__(self, kin: Kinematics) -> None:
        self.kin = kin
        self.root = next(j.parent for j in kin.joints if j.parent not in {k.child for k in kin.joints})
        rev = {j.name: i for i, j in enumerate(kin.revolute)}
        self._joints = [(j, rev.get(j.name), vector3(j.origin[:3, 3]), _quat_of(j.origin)) for j in kin.joints]

    @classmethod
    def load(cls) -> RobotFrames:
        """The frames of the one robot description (`robot.description`), its URDF without meshes."""
        import yourdfpy

        from robot.description import load_description

        urdf_path = load_description().urdf_path
        urdf = yourdfpy.URDF.load(str(urdf_path), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False, load_collision_meshes=False,
                                  filename_handler=partial(yourdfpy.filename_handler_magic, dir=urdf_path.parent))
        return cls(Kinematics.from_yourdfpy(urdf))

    def transforms(self, q: tuple[float, ...], at: Time) -> list[FrameTransform]:
        """Every joint's transform at joint positions `q` (the project's joint order)."""
        quats = self.kin.revolute_quats(q)
        out = []
        for j, i, translation, rotation in self._joints:
            if i is not None:  # a revolute joint turns about its axis; its origin stays
                rotation = quaternion(quats[i])
            elif j.moves:
                T = j.local(float(q[self.kin.joint_order.index(j.name)]))
                translation, rotation = vector3(T[:3, 3]), _quat_of(T)
            out.append(FrameTransform(at, j.parent, j.child, translation, rotation))
        return out


def _quat_of(T: np.ndarray) -> Quaternion:
    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, np.ascontiguousarray(T[:3, :3]).flatten())
    return quaternion(wxyz)


def state_transforms(s: SimState, at: Time, robot: RobotFrames, links: bool) -> FrameTransforms:
    """The world's transforms of a state: the robot's base, the beam, the leader's hand; with
    `links`, every link of the robot too."""
    tfs = [
        FrameTransform(at, WORLD, robot.root, vector3(s.base_pos), quaternion(s.base_quat)),
        FrameTransform(at, WORLD, BEAM, vector3(s.beam_pos), quaternion(s.beam_quat)),
        FrameTransform(at, WORLD, LEADER_HAND, vector3(s.leader_target), _IDENTITY),
    ]
    if links:
        tfs += robot.transforms(s.q, at)
    return FrameTransforms(tfs)


class SimClock:
    """A recording's log time in the Foxglove form: simulation time, going on across resets."""

    def __init__(self) -> None:
        self._offset = self._previous_offset = 0.0  # [s] the simulation time before the last reset(s)
        self._t_state: float | None = None  # [s] `t` of the last sim/state

    def of_state(self, t: float) -> int:
        if self._t_state is not None and t < self._t_state - 1e-9:  # a reset: time starts again
            self._previous_offset = self._offset
            self._offset += self._t_state - t
        self._t_state = t
        return round((t + self._offset) * 1e9)

    def of(self, suffix: str, t: float) -> int:
        """The log time [ns] of a message on `suffix` whose own time is `t` [s]."""
        if suffix == SIM_STATE:
            return self.of_state(t)
        last = 0.0 if self._t_state is None else self._t_state
        if suffix not in SIM_TIME_KEYS:
            return round((last + self._offset) * 1e9)
        offset = self._previous_offset if t > last + STALE_S else self._offset  # answered before the reset
        return round((t + offset) * 1e9)


class FoxgloveSink:
    """Writes protocol payloads in the Foxglove form; the same calls as `tools.record.McapSink`."""

    def __init__(self, out: BinaryIO, rig: str, cfg: FoxgloveCfg, robot: RobotFrames | None = None,
                 chunk_size: int = DEFAULT_CHUNK_KIB * 1024) -> None:
        """`robot`: the robot's frames (default: `RobotFrames.load()`, at the first state, so that
        a recorder subscribes as soon as the msgpack one does)."""
        self.cfg = cfg
        self._robot = robot
        self._mcap = McapSink(out, rig, chunk_size=chunk_size, form="foxglove")
        self._clock = SimClock()
        self._json = msgspec.json.Encoder()
        self._joints_at: float | None = None  # [s] log time of the last link transforms
        self.count = 0  # messages of protocol keys written
        self.per_key: dict[str, int] = {}
        self.transforms = 0  # FrameTransforms messages written
        self.refused = 0  # payloads the protocol refuses, left out
        self.unknown = 0  # payloads on keys without a message type, left out

    def write(self, key: str, payload: bytes, log_time_ns: int = 0) -> None:
        """Write one payload received on `key`; `log_time_ns` (the reception wall time) is not
        used: the form's log time is simulation time."""
        parts = split_key(key)
        cls = None if parts is None else message_class_for(parts[1])
        if parts is None or cls is None:
            self.unknown += 1
            return
        try:
            msg: Message = decode(key, cls, payload)
        except ProtocolError:
            self.refused += 1
            return
        suffix, t = parts[1], float(getattr(msg, "t", 0.0))
        log_ns = self._clock.of(suffix, t)
        cid = self._mcap.channel(key, JSON_ENCODING, (cls.__name__, _schema_of(cls)))
        self._mcap.add(cid, log_ns, self._json.encode(msg), round(t * 1e9))
        self.count += 1
        self.per_key[key] = self.per_key.get(key, 0) + 1
        if isinstance(msg, SimState):
            self._write_transforms(msg, log_ns)

    @property
    def robot(self) -> RobotFrames:
        if self._robot is None:
            self._robot = RobotFrames.load()
        return self._robot

    def _write_transforms(self, s: SimState, log_ns: int) -> None:
        t_log = log_ns / 1e9
        due = len(s.q) == len(self.robot.kin.joint_order) and (  # a state of another robot: no links
            self._joints_at is None or t_log - self._joints_at >= self.cfg.joints_period - 1e-9)
        if due:
            self._joints_at = t_log
        tfs = state_transforms(s, stamp(log_ns), self.robot, links=due)
        cid = self._mcap.channel(TF_TOPIC, JSON_ENCODING, (FRAME_TRANSFORMS, _TF_SCHEMA))
        self._mcap.add(cid, log_ns, self._json.encode(tfs), log_ns)
        self.transforms += 1

    def notes(self) -> str:
        """The transforms written and the payloads left out, for the closing line."""
        left_out = f"; left out {self.refused} payloads the protocol refuses and {self.unknown} on keys " \
                   "without a message type" if self.refused or self.unknown else ""
        return f" and {self.transforms} frame transforms on {TF_TOPIC}{left_out}"

    def flush(self) -> None:
        self._mcap.flush()

    def close(self) -> None:
        self._mcap.add_metadata("cocarry.left_out", {"refused": str(self.refused), "unknown_key": str(self.unknown)})
        self._mcap.close()


_TF_SCHEMA = frame_transforms_schema()
_SCHEMAS: dict[type, bytes] = {}


def _schema_of(cls: type[Message]) -> bytes:
    data = _SCHEMAS.get(cls)
    if data is None:
        data = _SCHEMAS[cls] = json_schema(cls, JSON_ENCODING)
    return data


# -- cocarry export -------------------------------------------------------------------------------


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="an MCAP file written by `cocarry record` (either form)")
    parser.add_argument("out", type=Path, help="the MCAP file to write, in the Foxglove form")
    add_flags(parser, FoxgloveCfg(), FOXGLOVE_FLAGS)


def run(args: argparse.Namespace) -> int:
    cfg = from_flags(FoxgloveCfg(), args, FOXGLOVE_FLAGS)
    src, dst = args.recording, args.out
    if not src.is_file():
        raise ValueError(f"{src}: no such file")
    with open(src, "rb") as f:
        if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise ValueError(f"{src}: not an MCAP file (it does not start with MCAP's magic bytes)")
    if dst.exists() and dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: the output would overwrite the recording it is made from")
    if dst.parent and not dst.parent.is_dir():
        raise ValueError(f"{dst}: directory {str(dst.parent)!r} does not exist")
    messages = read_messages(src)
    first = next(messages, None)
    if first is None:
        raise ValueError(f"{src}: no messages recorded")
    parts = split_key(first.key)
    if parts is None:
        raise ValueError(f"{src}: {first.key!r} is not a cocarry key")
    partial_out = dst.with_name(dst.name + ".partial")  # renamed once complete: no half file named OUT
    try:
        with open(partial_out, "wb") as f:
            sink = FoxgloveSink(f, parts[0], cfg)
            sink.write(first.key, first.payload)
            for rec in messages:
                sink.write(rec.key, rec.payload)
            sink.close()
        partial_out.replace(dst)
    finally:
        partial_out.unlink(missing_ok=True)
    print(f"export: wrote {sink.count} messages on {len(sink.per_key)} channels{sink.notes()} to {dst}",
          file=sys.stderr, flush=True)
    return 0

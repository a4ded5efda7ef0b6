"""The Foxglove form of a recording (`cocarry export`, `cocarry record --foxglove`), read back with
the mcap library as Foxglove reads it.

The recording is made by the real code in one process: the simulator and the carrying controller
in lockstep for 0.3 s of simulation time, a reset, 0.1 s more, each message encoded by the
protocol's codec and written by the msgpack recorder's own sink (`McapSink`), with a leader
stamping a wall clock, an error report, a payload the protocol refuses (a NaN) and a key without a
message type beside them. `cocarry export` rewrites it.

Tolerances. A quaternion built from unit quaternions is a unit one to float64 rounding (1e-12);
1e-9 leaves room and still catches any quaternion written in the wrong order or unnormalised.
The hands' grasp frames, composed through the transforms from the world down the URDF's joints,
must be where MuJoCo puts the grasp sites of the same URDF at the same joint positions: both are
exact kinematics of one model, so they agree to rounding, and 1e-6 m catches a wrong joint, axis
or order (each is off by centimetres).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import jsonschema
import msgpack
import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader

from control.carry import CarryCfg, CarryController
from protocol.codec import encode
from protocol.foxglove import BEAM, LEADER_HAND, WORLD
from protocol.keys import RigKeys
from protocol.messages import ErrorReport, LeaderHand, RobotCommand
from services.cli import run_command
from services.simulator import state_message
from sim import Simulator
from tools import report as rp
from tools.record import McapSink, decode_messages
from web_ui.kinematics import quat_to_matrix

RIG = "fox"
KEYS = RigKeys(RIG)
TICKS_BEFORE, TICKS_AFTER = 60, 20  # 0.3 s, a reset, 0.1 s
JOINTS_PERIOD = 0.02  # [s] the default: the robot's links every 4th state at 200 Hz
QUAT_TOL = 1e-9
FK_TOL = 1e-6  # [m]


def record(sim: Simulator, cc: CarryController, sink: McapSink, ticks: int, sites: dict) -> float:
    """`ticks` control ticks in lockstep, every message written as the recorder would; returns the last t."""
    info = sim.model_info()
    p0 = np.array(info.leader_handle_pos)
    kin = mujoco.MjData(sim.model)
    state = sim.state()
    for k in range(ticks):
        kin.qpos[:] = sim.data.qpos
        mujoco.mj_kinematics(sim.model, kin)
        sites.setdefault(state.tick, {s: kin.site_xpos[sim.model.site(f"{s}_hand").id].copy()
                                      for s in ("left", "right")})
        now = time.time_ns()
        sink.write(KEYS.sim_state, encode(state_message(state, 0.0, False, True)), now)
        out = cc.step(state)
        sink.write(KEYS.controller_telemetry, encode(out.telemetry), now)
        sink.write(KEYS.robot_command, encode(RobotCommand(t=state.t, tick=state.tick, q=out.q_target)), now)
        if k % 10 == 0:  # a browser's leader: its own wall clock
            target = p0 + np.array([0.05 * k / ticks, 0.0, 0.0])
            sink.write(KEYS.leader_hand, encode(LeaderHand(t=time.time(), pos=target, grip=True)), now)
            sim.set_leader_target(target)
        sim.apply_command(out.q_target)
        cc.do_pending_work()
        sim.step_control()
        last_t = state.t
        state = sim.state()
    return last_t


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("foxglove")
    src, dst = d / "run.mcap", d / "run-foxglove.mcap"
    sim = Simulator()
    cc = CarryController(CarryCfg(), sim.model_info(), sim.state(), sim.description.urdf_path)
    sites: dict[int, dict] = {}  # tick -> MuJoCo's grasp sites, before the reset
    with open(src, "wb") as f:
        sink = McapSink(f, RIG)
        t_reset = record(sim, cc, sink, TICKS_BEFORE, sites)
        sink.write(KEYS.errors("ui"), encode(ErrorReport(t=time.time(), service="ui", key=KEYS.leader_hand,
                                                         reason="field 'pos': expected 3 elements, got 2")), 0)
        bad = msgpack.unpackb(encode(state_message(sim.state(), 0.0, False, True)))
        sink.write(KEYS.sim_state, msgpack.packb({**bad, "base_pos": [math.nan, 0.0, 1.0]}), 0)
        sink.write(KEYS.key("notes/free-text"), b"not a protocol message", 0)
        sim.reset()
        cc = CarryController(CarryCfg(), sim.model_info(), sim.state(), sim.description.urdf_path)
        record(sim, cc, sink, TICKS_AFTER, {})
        sink.close()
    assert run_command(["export", str(src), str(dst)]) == 0
    with open(dst, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = [(summary.channels[m.channel_id], m) for _, _, m in reader.iter_messages(log_time_order=False)]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return dict(src=src, dst=dst, summary=summary, messages=messages, metadata=metadata, sites=sites,
                t_reset=t_reset)


def by_topic(files: dict, topic: str) -> list:
    return [m for ch, m in files["messages"] if ch.topic == topic]


def test_every_channel_is_json_with_a_jsonschema_schema_and_every_message_validates(files):
    summary = files["summary"]
    topics = {c.topic for c in summary.channels.values()}
    assert topics == {KEYS.sim_state, KEYS.controller_telemetry, KEYS.robot_command, KEYS.leader_hand,
                      KEYS.errors("ui"), "/tf"}  # the key without a message type is left out
    validators = {}
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "json", ch.topic
        assert schema.encoding == "jsonschema", ch.topic
        parsed = json.loads(schema.data)
        assert "$ref" not in schema.data.decode(), f"{ch.topic}: the schema is not self-contained"
        jsonschema.Draft202012Validator.check_schema(parsed)
        validators[ch.id] = jsonschema.Draft202012Validator(parsed)
    assert summary.schemas[next(c for c in summary.channels.values() if c.topic == "/tf").schema_id].name == \
        "foxglove.FrameTransforms"
    for ch, m in files["messages"]:
        validators[ch.id].validate(json.loads(m.data))
    # the schema refuses what is not the message: it says something
    tel = next(m for ch, m in files["messages"] if ch.topic == KEYS.controller_telemetry)
    tel_ch = next(c for c in summary.channels.values() if c.topic == KEYS.controller_telemetry)
    with pytest.raises(jsonschema.ValidationError):
        validators[tel_ch.id].validate({**json.loads(tel.data), "fsm": "sideways"})


def transforms(files: dict) -> list[tuple[int, list[dict]]]:
    return [(m.log_time, json.loads(m.data)["transforms"]) for m in by_topic(files, "/tf")]


def test_frame_transforms_are_well_formed_with_unit_quaternions_and_the_states_poses(files):
    states = [json.loads(m.data) for m in by_topic(files, KEYS.sim_state)]
    tfs = transforms(files)
    assert len(tfs) == len(states) == TICKS_BEFORE + TICKS_AFTER  # one per state, the refused one left out
    for (log_time, tf), s in zip(tfs, states, strict=True):
        for t in tf:
            r = t["rotation"]
            assert abs(math.sqrt(r["x"] ** 2 + r["y"] ** 2 + r["z"] ** 2 + r["w"] ** 2) - 1.0) < QUAT_TOL
            assert t["timestamp"]["sec"] * 10**9 + t["timestamp"]["nsec"] == log_time
        parents = {t["child_frame_id"]: t["parent_frame_id"] for t in tf}
        assert len(parents) == len(tf)  # each frame has one parent
        for frame in parents:  # and every one hangs from the world
            seen = set()
            while frame != WORLD:
                assert frame not in seen, f"a cycle through {frame}"
                seen.add(frame)
                frame = parents[frame]
        by_child = {t["child_frame_id"]: t for t in tf}
        # the protocol's (w, x, y, z) becomes Foxglove's x, y, z, w
        for child, pos, quat in (("base_link", s["base_pos"], s["base_quat"]), (BEAM, s["beam_pos"], s["beam_quat"]),
                                 (LEADER_HAND, s["leader_target"], [1.0, 0.0, 0.0, 0.0])):
            t = by_child[child]
            assert t["parent_frame_id"] == WORLD
            assert [t["translation"][a] for a in "xyz"] == pos
            assert [t["rotation"][a] for a in "wxyz"] == quat


def world_pose(tf: list[dict], frame: str) -> np.ndarray:
    by_child = {t["child_frame_id"]: t for t in tf}
    T = np.eye(4)
    while frame != WORLD:
        t = by_child[frame]
        r, p = t["rotation"], t["translation"]
        A = np.eye(4)
        A[:3, :3] = quat_to_matrix((r["w"], r["x"], r["y"], r["z"]))
        A[:3, 3] = (p["x"], p["y"], p["z"])
        T = A @ T
        frame = t["parent_frame_id"]
    return T


def test_the_hands_frames_are_where_mujoco_puts_the_grasp_sites(files):
    with_links = [(log, tf) for log, tf in transforms(files) if len(tf) > 3]
    before = [(log, tf) for log, tf in with_links if log <= round(files["t_reset"] * 1e9)]
    assert len(before) >= TICKS_BEFORE * 0.005 / JOINTS_PERIOD  # at least every joints_period
    gaps = np.diff([log for log, _ in before]) / 1e9
    assert np.all(gaps >= JOINTS_PERIOD - 1e-9) and np.all(gaps <= JOINTS_PERIOD + 0.005 + 1e-9)
    tick_at = {m.log_time: json.loads(m.data)["tick"] for m in by_topic(files, KEYS.sim_state)[:TICKS_BEFORE]}
    for log, tf in before:
        sites = files["sites"][tick_at[log]]
        for side in ("left", "right"):
            np.testing.assert_allclose(world_pose(tf, f"{side}_hand")[:3, 3], sites[side], atol=FK_TOL)


def test_log_time_is_simulation_time_and_goes_on_across_a_reset(files):
    t_reset = files["t_reset"]
    states = [(m.log_time, m.publish_time, json.loads(m.data)) for m in by_topic(files, KEYS.sim_state)]
    logs = [log for log, _, _ in states]
    assert logs == sorted(logs)
    for _, pub, s in states:
        assert pub == round(s["t"] * 1e9)  # publish time: the message's own t
    before = [(log, s) for log, _, s in states[:TICKS_BEFORE]]
    after = [(log, s) for log, _, s in states[TICKS_BEFORE:]]
    assert all(log == round(s["t"] * 1e9) for log, s in before)  # simulation time itself
    assert after[0][1]["t"] < t_reset  # the reset took simulation time back ...
    assert all(log == round((s["t"] + t_reset - after[0][1]["t"]) * 1e9) for log, s in after)  # ... not the log
    # a leader stamping its wall clock is logged at the simulation time of the last state before it
    for m in by_topic(files, KEYS.leader_hand):
        assert m.log_time in set(logs)
        assert json.loads(m.data)["t"] > 1e9  # its own t, a wall clock, is kept in the message
    tel = {json.loads(m.data)["tick"]: m.log_time for m in by_topic(files, KEYS.controller_telemetry)[:TICKS_BEFORE]}
    assert tel == {s["tick"]: log for log, s in before}  # telemetry at the time of the state it answers


def test_the_foxglove_form_reads_back_as_the_recording_and_reports_alike(files):
    original = [(suffix, msg) for suffix, msg, _ in decode_messages(files["src"])]
    exported = [(suffix, msg) for suffix, msg, _ in decode_messages(files["dst"])]
    assert exported == original  # the NaN state was refused by the reader too
    assert files["metadata"]["cocarry.left_out"] == {"refused": "1", "unknown_key": "1"}
    assert files["metadata"]["cocarry"]["form"] == "foxglove"
    a, b = rp.load_run(files["src"]), rp.load_run(files["dst"])
    for name in ("s_t", "beam_pos", "x", "x_0", "F"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_export_refuses_what_is_not_a_recording_with_a_clear_error(files, tmp_path: Path, capsys):
    text = tmp_path / "notes.mcap"
    text.write_text("these are not the bytes of an MCAP file\n")
    out = tmp_path / "out.mcap"
    assert run_command(["export", str(text), str(out)]) == 2
    err = capsys.readouterr().err
    assert f"cocarry export: error: {text}: not an MCAP file" in err
    assert not out.exists()
    assert run_command(["export", str(tmp_path / "missing.mcap"), str(out)]) == 2
    assert "missing.mcap: no such file" in capsys.readouterr().err
    assert run_command(["export", str(files["src"]), str(files["src"])]) == 2
    assert "would overwrite the recording" in capsys.readouterr().err
    assert run_command(["export", str(files["src"]), str(tmp_path / "nowhere" / "out.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert run_command(["export", str(files["src"]), str(out), "--joints-period", "-1"]) == 2
    assert "--joints-period -1: out of range" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob("*.partial"))


def test_foxgloves_own_sdk_encodes_the_transforms_as_written(files):
    """Foxglove's SDK (foxglove-sdk) builds its `foxglove.FrameTransforms` from the JSON's field
    names, and its protobuf encoding, read back through the SDK's own schema, holds the same
    numbers: the JSON is Foxglove's message, not a look-alike."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    schema = FrameTransforms.get_schema()
    assert schema.name == "foxglove.FrameTransforms"
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(fd)
    decoded_cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.FrameTransforms"))
    ours = [tf for _, tf in transforms(files) if len(tf) > 3][-1]  # a time stamp with seconds and nanoseconds
    sdk = FrameTransforms(transforms=[
        FrameTransform(timestamp=Timestamp(**t["timestamp"]), parent_frame_id=t["parent_frame_id"],
                       child_frame_id=t["child_frame_id"], translation=Vector3(**t["translation"]),
                       rotation=Quaternion(**t["rotation"])) for t in ours])
    theirs = decoded_cls.FromString(sdk.encode()).transforms
    assert len(theirs) == len(ours)
    for a, b in zip(ours, theirs, strict=True):
        assert (a["timestamp"]["sec"], a["timestamp"]["nsec"]) == (b.timestamp.seconds, b.timestamp.nanos)
        assert (a["parent_frame_id"], a["child_frame_id"]) == (b.parent_frame_id, b.child_frame_id)
        assert [a["translation"][k] for k in "xyz"] == [getattr(b.translation, k) for k in "xyz"]
        assert [a["rotation"][k] for k in "xyzw"] == [getattr(b.rotation, k) for k in "xyzw"]

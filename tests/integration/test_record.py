"""`cocarry record` and `cocarry replay` on a loopback router: every message of a rig lands in an
MCAP file (one channel per key, schema, metadata, times), a recorder killed with SIGKILL leaves a
readable file, a replay republishes with the original timing, and `--foxglove` writes the form
Foxglove opens (tests/integration/test_foxglove.py checks that form in depth)."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import threading
import time
from pathlib import Path

import jsonschema
import msgpack
import pytest
import zenoh
from conftest import cocarry, stop
from mcap.reader import make_reader

from protocol.client import QueryFailed, RigClient
from protocol.codec import decode, encode
from protocol.keys import RigKeys
from protocol.messages import ControllerTelemetry, LeaderHand, SimModel, SimState
from protocol.schemas import json_schema
from protocol.session import ZenohCfg, open_session
from tools.experiment import Recorder
from tools.record import McapSink, decode_messages, read_messages, replay_schedule

DT = 0.005  # [s] the control tick


def state(tick: int) -> SimState:
    return SimState(
        t=tick * DT, tick=tick, base_pos=(0.0, 0.0, 1.0), base_quat=(1.0, 0.0, 0.0, 0.0),
        q=(0.1,) * 32, dq=(0.0,) * 32, beam_pos=(1.0, 0.0, 0.9), beam_quat=(1.0, 0.0, 0.0, 0.0),
        beam_vel=(0.0,) * 6, wrench_left=(0.0,) * 6, wrench_right=(0.0,) * 6,
        leader_force=(1.0, 0.0, 0.0), leader_target=(1.8, 0.0, 0.9), leader_active=True,
        feet_contact=(True, True), fallen=False,
    )


def model(beam_mass: float = 10.0, rig: str = "default") -> SimModel:
    return SimModel(
        t=0.0, robot="talos", joint_names=tuple(f"joint_{i}" for i in range(32)), joint_lower=(-1.0,) * 32,
        joint_upper=(1.0,) * 32, dt_physics=0.001, dt_control=DT, beam_mass=beam_mass, beam_length=1.6,
        leader_handle_pos=(1.7, 0.0, 0.9), robot_handle_left=(0.35, 0.25, 0.9), robot_handle_right=(0.35, -0.25, 0.9),
        standing_q=(0.1,) * 32, standing_base_pos=(0.0, 0.0, 1.02), standing_base_quat=(1.0, 0.0, 0.0, 0.0),
        lockstep=False, rig=rig)


def telemetry(tick: int) -> ControllerTelemetry:
    return ControllerTelemetry(t=tick * DT, tick=tick, mode="follower", fsm="0", x=0.0, x_d=0.0, x_0=0.0,
                               X=0.0, xdot=0.0, v_d=0.0, V=0.0, F=1.0, F_passive=0.0, cycle_ms=0.1)


class Stderr:
    """Collects a subprocess's stderr lines on a thread; `wait_for` waits for a line containing text."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._pump, args=(proc,), daemon=True).start()

    def _pump(self, proc: subprocess.Popen) -> None:
        for raw in proc.stderr:
            self.lines.put(raw.decode(errors="replace"))

    def wait_for(self, text: str, timeout: float = 20.0, poke=None) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if poke is not None:
                poke()
            try:
                line = self.lines.get(timeout=0.05)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"no stderr line containing {text!r} within {timeout} s; got {self.seen}")


@pytest.fixture
def session(router):
    s = open_session(ZenohCfg(connect=(router,)))
    yield s
    s.close()


def wait_recorded_tick(out: Path, tick: int, timeout: float = 10.0) -> None:
    """Wait until the flushed part of the recording holds sim/state `tick`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(r.key.endswith("/sim/state") and decode(r.key, SimState, r.payload).tick == tick
               for r in read_messages(out)):
            return
        time.sleep(0.1)
    raise AssertionError(f"tick {tick} not in {out} after {timeout} s")


def start_recorder(router: str, out: Path, rig: str, *extra: str) -> tuple[subprocess.Popen, Stderr]:
    proc = cocarry("record", str(out), "--rig", rig, "--connect", router, *extra, stderr=subprocess.PIPE)
    err = Stderr(proc)
    err.wait_for("recording cocarry/")
    return proc, err


def prime(err: Stderr, pub: zenoh.Publisher) -> None:
    """Publish a throw-away tick until the recorder has received its first message (no fixed sleep
    for the subscription to propagate)."""
    err.wait_for("first message received", poke=lambda: pub.put(encode(state(0))))


def test_record_writes_one_channel_per_key_with_schema_metadata_and_times(router, session, tmp_path):
    rig = "rec1"
    keys = RigKeys(rig)
    out = tmp_path / "run.mcap"
    proc, err = start_recorder(router, out, rig)
    block = zenoh.CongestionControl.BLOCK
    pub_state = session.declare_publisher(keys.sim_state, congestion_control=block)
    pub_tel = session.declare_publisher(keys.controller_telemetry, congestion_control=block)
    pub_lead = session.declare_publisher(keys.leader_hand, congestion_control=block)
    prime(err, pub_state)
    n = 1000
    sent_lead = []
    for k in range(1, n + 1):
        pub_state.put(encode(state(k)))
        pub_tel.put(encode(telemetry(k)))
        if k % 10 == 0:
            msg = LeaderHand(t=k * DT, pos=(1.8 + k * 1e-4, 0.0, 0.9), grip=True)
            sent_lead.append(msg)
            pub_lead.put(encode(msg))
    session.put(keys.key("notes/free-text"), b"not a protocol message")
    pub_state.put(encode(state(n + 1)))  # published last: once it is in the file, all is
    wait_recorded_tick(out, n + 1)
    assert stop(proc) == 0

    recs = list(read_messages(out))
    by_key: dict[str, list] = {}
    for r in recs:
        by_key.setdefault(r.key, []).append(r)
    assert set(by_key) == {keys.sim_state, keys.controller_telemetry, keys.leader_hand,
                           keys.key("notes/free-text")}
    ticks = [decode(r.key, SimState, r.payload).tick for r in by_key[keys.sim_state]]
    assert ticks[-(n + 1):] == list(range(1, n + 2))  # every tick, in order, no gap
    assert [decode(r.key, ControllerTelemetry, r.payload).tick for r in by_key[keys.controller_telemetry]] == \
        list(range(1, n + 1))
    assert [decode(r.key, LeaderHand, r.payload) for r in by_key[keys.leader_hand]] == sent_lead
    # publish_time is the message's own t (simulation time here), log_time the reception wall time
    for r in by_key[keys.sim_state][-n:]:
        assert r.publish_time == round(decode(r.key, SimState, r.payload).t * 1e9)
    log_times = [r.log_time for r in recs]
    assert log_times == sorted(log_times)
    assert abs(log_times[-1] / 1e9 - time.time()) < 60
    free = by_key[keys.key("notes/free-text")][0]
    assert free.payload == b"not a protocol message" and free.schema == ""
    assert free.publish_time == free.log_time

    # the file is a complete MCAP (summary, statistics) that the standard reader opens
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(recs)
        channels = {c.topic: c for c in summary.channels.values()}
        st = channels[keys.sim_state]
        assert st.message_encoding == "msgpack"
        assert st.metadata["protocol_version"] == "1" and st.metadata["rig"] == rig
        assert summary.schemas[st.schema_id].name == "SimState"
        assert summary.schemas[st.schema_id].encoding == "jsonschema"
        assert summary.schemas[channels[keys.leader_hand].schema_id].name == "LeaderHand"
    suffixes = {s for s, _, _ in decode_messages(out)}
    assert suffixes == {"sim/state", "controller/telemetry", "leader/hand"}


def test_a_recorder_killed_with_sigkill_leaves_a_readable_file(router, session, tmp_path):
    rig = "rec2"
    keys = RigKeys(rig)
    out = tmp_path / "killed.mcap"
    proc, err = start_recorder(router, out, rig, "--flush-interval", "0.2", "--chunk-size", "64")
    pub = session.declare_publisher(keys.sim_state, congestion_control=zenoh.CongestionControl.BLOCK)
    prime(err, pub)
    n = 3000
    for k in range(1, n + 1):
        pub.put(encode(state(k)))
        if k % 200 == 0:
            time.sleep(0.02)
    wait_recorded_tick(out, n)  # the flushed part of the file holds the last tick: kill, no warning
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(Exception):  # noqa: B017 - no footer, no summary: the strict reader gives up
        with open(out, "rb") as f:
            make_reader(f).get_summary().statistics  # noqa: B018
    ticks = [decode(r.key, SimState, r.payload).tick for r in read_messages(out)]
    assert ticks[-n:] == list(range(1, n + 1))
    # and a file cut anywhere inside is still read up to its last complete chunk
    data = out.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    cut_ticks = [decode(r.key, SimState, r.payload).tick for r in read_messages(cut)]
    assert 0 < len(cut_ticks) < len(ticks)
    assert cut_ticks == ticks[: len(cut_ticks)]


def test_replay_republishes_with_the_original_timing_and_refuses_a_live_sim(router, session, tmp_path):
    rig = "rec3"
    keys = RigKeys(rig)
    out = tmp_path / "timed.mcap"
    proc, err = start_recorder(router, out, rig)
    pub = session.declare_publisher(keys.sim_state, congestion_control=zenoh.CongestionControl.BLOCK)
    prime(err, pub)
    n, period = 100, 0.01  # 1 s of messages every 10 ms
    t0 = time.monotonic()
    for k in range(1, n + 1):
        pub.put(encode(state(k)))
        time.sleep(max(0.0, t0 + k * period - time.monotonic()))
    wait_recorded_tick(out, n)
    assert stop(proc) == 0
    recorded = [r for r in read_messages(out) if decode(r.key, SimState, r.payload).tick >= 1]
    assert len(recorded) == n
    offsets = replay_schedule(recorded, 1.0)
    assert offsets[-1] == pytest.approx((n - 1) * period, abs=0.1)

    # replay into another rig at twice the speed: same payloads, in order, half the span
    target = RigKeys("rec3-replay")
    got: list[tuple[float, bytes]] = []
    sub = session.declare_subscriber(target.sim_state,
                                     lambda s: got.append((time.monotonic(), s.payload.to_bytes())))
    # the subscription is routed once a probe from another session reaches it
    other = open_session(ZenohCfg(connect=(router,)))
    deadline = time.monotonic() + 10.0
    while not got and time.monotonic() < deadline:
        other.put(target.sim_state, b"probe")
        time.sleep(0.05)
    other.close()
    assert got, "the test's subscription never got routed"
    got.clear()
    rp = cocarry("replay", str(out), "--rig", target.rig, "--speed", "2", "--connect", router,
                 stderr=subprocess.PIPE)
    assert rp.wait(timeout=30) == 0, rp.stderr.read().decode()
    sub.undeclare()
    payloads = [p for _, p in got]
    replayed_ticks = [decode(target.sim_state, SimState, p).tick for p in payloads]
    assert replayed_ticks[-n:] == list(range(1, n + 1))
    span = got[-1][0] - got[-n][0]
    assert span == pytest.approx((n - 1) * period / 2, abs=0.15)

    # a rig whose simulator is alive is refused, unless --force
    token = session.liveliness().declare_token(target.alive("sim"))
    try:
        refused = cocarry("replay", str(out), "--rig", target.rig, "--connect", router, stderr=subprocess.PIPE)
        assert refused.wait(timeout=30) == 2
        assert "live simulator" in refused.stderr.read().decode()
        forced = cocarry("replay", str(out), "--rig", target.rig, "--connect", router, "--force",
                         "--speed", "10", stderr=subprocess.PIPE)
        assert forced.wait(timeout=30) == 0
    finally:
        token.undeclare()


def test_the_recorder_asks_for_sim_model_at_the_start_and_after_the_ticks_go_back(router, session, tmp_path):
    """Each reply lands on channel .../sim/model (schema SimModel), in order with the states; a
    simulator that is reset (ticks back to 1) is asked again and its new model recorded."""
    rig = "rec5"
    keys = RigKeys(rig)
    answering = [model(beam_mass=10.0, rig=rig)]
    asked: list[float] = []

    def answer(query: zenoh.Query) -> None:
        asked.append(time.monotonic())
        query.reply(query.key_expr, encode(answering[0]))

    queryable = session.declare_queryable(keys.sim_model, answer)
    out = tmp_path / "model.mcap"
    proc, err = start_recorder(router, out, rig)
    pub = session.declare_publisher(keys.sim_state, congestion_control=zenoh.CongestionControl.BLOCK)
    prime(err, pub)
    for k in range(1, 31):
        pub.put(encode(state(k)))
        time.sleep(0.005)
    wait_recorded_tick(out, 30)
    answering[0] = model(beam_mass=12.0, rig=rig)  # the simulator restarted with another beam
    for k in range(1, 11):
        pub.put(encode(state(k)))
        time.sleep(0.005)
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline and sum(r.key == keys.sim_model for r in read_messages(out)) < 2:
        time.sleep(0.1)
    assert stop(proc) == 0
    queryable.undeclare()
    recs = list(read_messages(out))
    models = [(i, r) for i, r in enumerate(recs) if r.key == keys.sim_model]
    assert [decode(r.key, SimModel, r.payload).beam_mass for _, r in models] == [10.0, 12.0]
    assert all(r.schema == "SimModel" for _, r in models)
    assert len(asked) == 2  # at the start, and once after the ticks went back: not at every state
    ticks = [(i, decode(r.key, SimState, r.payload).tick) for i, r in enumerate(recs) if r.key == keys.sim_state]
    back = next(i for (i, t), (_, prev) in zip(ticks[1:], ticks[:-1], strict=True) if t < prev)
    assert models[0][0] < back < models[1][0]  # the second model came after the reset


def _recording(path: Path, rig: str, models: dict[int, SimModel], ticks: int, period_s: float) -> None:
    """sim/state ticks 1..`ticks` every `period_s` of log time, and each of `models` logged just
    after the state of its tick (as the recorder logs a reply)."""
    keys = RigKeys(rig)
    with path.open("wb") as f:
        sink = McapSink(f, rig)
        for k in range(1, ticks + 1):
            log_ns = round(k * period_s * 1e9)
            sink.write(keys.sim_state, encode(state(k)), log_ns)
            if k in models:
                sink.write(keys.sim_model, encode(models[k]), log_ns + 1000)
        sink.close()


def first_answer(client: RigClient, timeout: float = 10.0) -> SimModel:
    """`sim/model`, asked until the replay's queryable is routed (before that a query ends with no
    reply; one that reaches it ends the loop, refused or not)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return client.model(timeout=timeout)
        except QueryFailed as exc:
            if "no reply" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def test_the_replay_answers_sim_model_from_the_recording_on_the_replay_rig(router, tmp_path):
    """The model in force at the replayed time, with the replay rig's name and the replayed
    state's time; republished as a reply, never as a put."""
    out = tmp_path / "rec.mcap"
    _recording(out, "default", {1: model(10.0), 250: model(12.0)}, ticks=300, period_s=0.01)  # 3 s
    target = "rec6-replay"
    client = RigClient(target, ZenohCfg(connect=(router,)))
    puts: list[str] = []
    sub = client.session.declare_subscriber(RigKeys(target).sim_model, lambda s: puts.append(str(s.key_expr)))
    rp = cocarry("replay", str(out), "--rig", target, "--connect", router, stderr=subprocess.PIPE)
    err = Stderr(rp)
    try:
        err.wait_for("replay: 302 messages over 3.0 s")
        first = first_answer(client)  # within the first 2.5 s: before the second model's place
        assert first.beam_mass == 10.0 and first.rig == target
        assert 0.0 < first.t < 2.5 and first.t == pytest.approx(round(first.t / DT) * DT)  # a replayed state's
        assert rp.wait(timeout=30) == 0
    finally:
        client.close()
    err.wait_for("answered 1 sim/model queries")
    sub.undeclare()
    assert puts == []


def test_the_replay_of_a_recording_without_sim_model_says_so_in_its_answer(router, tmp_path):
    out = tmp_path / "old.mcap"
    _recording(out, "default", {}, ticks=200, period_s=0.01)
    client = RigClient("rec7-replay", ZenohCfg(connect=(router,)))
    rp = cocarry("replay", str(out), "--rig", "rec7-replay", "--connect", router, stderr=subprocess.PIPE)
    err = Stderr(rp)
    try:
        err.wait_for("holds no sim/model reply: a web UI on rig 'rec7-replay' cannot draw the robot")
        with pytest.raises(QueryFailed, match="the recording holds no sim/model reply"):
            first_answer(client)
        assert rp.wait(timeout=30) == 0
    finally:
        client.close()


def test_each_schema_validates_the_messages_of_its_channel():
    for cls, msg in ((SimState, state(3)), (ControllerTelemetry, telemetry(3)),
                     (LeaderHand, LeaderHand(t=1.0, pos=(1.0, 0.0, 0.9), grip=True))):
        schema = json.loads(json_schema(cls))
        assert schema["title"] == cls.__name__
        wire = msgpack.unpackb(encode(msg))
        jsonschema.validate(wire, schema)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate({**wire, "t": "late"}, schema)


def test_the_experiments_recorder_writes_the_foxglove_form_and_reads_it_back(router, session, tmp_path):
    """`cocarry record --foxglove` through the experiment's own `Recorder` (what a trial's replay
    records with): JSON channels with their schemas, the poses on /tf, log time = simulation time,
    and `wait_recorded` and the report read the file it writes."""
    rig = "rec4"
    keys = RigKeys(rig)
    out = tmp_path / "fox.mcap"
    block = zenoh.CongestionControl.BLOCK
    pub_state = session.declare_publisher(keys.sim_state, congestion_control=block)
    pub_tel = session.declare_publisher(keys.controller_telemetry, congestion_control=block)
    rec = Recorder(out, rig, ["--connect", router], foxglove=True)
    primed = threading.Event()

    def poke() -> None:  # a throw-away tick until the recorder has its first message
        while not primed.wait(0.05):
            pub_state.put(encode(state(0)))

    threading.Thread(target=poke, daemon=True).start()
    try:
        rec.wait_for("first message received", timeout=30.0)
    finally:
        primed.set()
    n = 200
    for k in range(1, n + 1):
        pub_state.put(encode(state(k)))
        pub_tel.put(encode(telemetry(k)))
    rec.wait_recorded(n * DT, timeout=20.0)
    assert rec.stop() == 0

    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert {c.topic for c in summary.channels.values()} == {keys.sim_state, keys.controller_telemetry, "/tf"}
        for c in summary.channels.values():
            assert c.message_encoding == "json" and summary.schemas[c.schema_id].encoding == "jsonschema"
        states = [(m.log_time, json.loads(m.data)) for _, ch, m in reader.iter_messages(topics=[keys.sim_state])]
        tf_times = [m.log_time for _, _, m in reader.iter_messages(topics=["/tf"])]
    assert [s["tick"] for _, s in states][-n:] == list(range(1, n + 1))
    assert all(log == round(s["t"] * 1e9) for log, s in states)  # simulation time, not the reception's
    assert tf_times == [log for log, _ in states]  # one FrameTransforms per state, at its time
    assert [decode(r.key, SimState, r.payload) for r in read_messages(out) if r.key == keys.sim_state][-n:] == \
        [state(k) for k in range(1, n + 1)]

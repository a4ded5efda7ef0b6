"""Protocol v1 codec: round trips of every message, and refusal of each kind of bad input."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import messages as m
from protocol.codec import (
    MAX_PAYLOAD_BYTES,
    MAX_STRING_LEN,
    PROTOCOL_VERSION,
    ProtocolError,
    Spec,
    decode,
    decode_checked,
    encode,
    encode_checked,
    to_map,
)
from protocol.keys import RigKeys, check_name

ALL_MESSAGES = [
    m.SimState, m.SimModel, m.ResetReply, m.PauseReply, m.RobotCommand, m.LeaderHand,
    m.ControllerTelemetry, m.ModeReply, m.ConfigReply, m.Plan, m.PlanReply, m.ErrorReport,
]


def _bounded_floats(spec: Spec) -> st.SearchStrategy[float]:
    lo = -1e6 if spec.lo is None else spec.lo
    hi = 1e6 if spec.hi is None else spec.hi
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


def strategy_for(cls: type) -> st.SearchStrategy:
    """A hypothesis strategy that builds valid messages of `cls` from its wire specs."""
    kwargs = {}
    for f in dataclasses.fields(cls):
        spec: Spec = f.metadata["spec"]
        if spec.kind == "float":
            s = _bounded_floats(spec)
        elif spec.kind == "int":
            s = st.integers(min_value=int(spec.lo or 0), max_value=int(spec.hi or 2**40))
        elif spec.kind == "bool":
            s = st.booleans()
        elif spec.kind == "str":
            s = st.sampled_from(spec.choices) if spec.choices else st.text(max_size=40)
        elif spec.kind == "vec":
            n = spec.length
            s = st.lists(_bounded_floats(spec), min_size=n or 0, max_size=n or 40).map(tuple)
        elif spec.kind == "bools":
            n = spec.length
            s = st.lists(st.booleans(), min_size=n or 0, max_size=n or 10).map(tuple)
        elif spec.kind == "strs":
            s = st.lists(st.text(max_size=20), max_size=40).map(tuple)
        elif spec.kind == "floatmap":
            s = st.dictionaries(st.text(min_size=1, max_size=20), _bounded_floats(Spec("float")), max_size=10)
        elif spec.kind == "list":
            s = st.lists(strategy_for(spec.item), max_size=8).map(tuple)
        else:
            raise AssertionError(spec.kind)
        kwargs[f.name] = s
    return st.builds(cls, **kwargs)


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_round_trip(cls: type) -> None:
    @settings(max_examples=60, deadline=None)
    @given(strategy_for(cls))
    def check(msg) -> None:
        assert decode("cocarry/default/x", cls, encode(msg)) == msg

    check()


def test_every_key_has_a_message_and_every_message_a_docstring() -> None:
    for cls in ALL_MESSAGES:
        assert cls.__doc__ and "\n" not in cls.__doc__.strip(), cls
        assert dataclasses.fields(cls)[0].name == "t", f"{cls.__name__} must carry `t`"
    for suffix in ("sim/state", "robot/command", "leader/hand", "controller/telemetry"):
        assert m.message_class_for(suffix) is not None
    assert m.message_class_for("errors/sim") is m.ErrorReport


def test_leader_hand_bytes_match_the_documented_example() -> None:
    """protocol/README.md shows these exact bytes; a client in another language can rely on them."""
    msg = m.LeaderHand(t=1.5, pos=(1.0, 0.0, 0.9), grip=True)
    expected = bytes.fromhex(
        "84 a1 76 01 a1 74 cb 3f f8 00 00 00 00 00 00 a3 70 6f 73 93 cb 3f f0 00 00 00 00 00 00"
        " cb 00 00 00 00 00 00 00 00 cb 3f ec cc cc cc cc cc cd a4 67 72 69 70 c3"
    )
    assert encode(msg) == expected
    assert msgpack.unpackb(expected) == {"v": 1, "t": 1.5, "pos": [1.0, 0.0, 0.9], "grip": True}


# Protocol v1's bytes, pinned: a representative message of every class (numpy-filled vectors, ints
# and numpy scalars given for floats, defaults left out) and the exact bytes v1 puts on the wire
# for it. A change to these bytes is a change of the protocol.
V1_BYTES: dict[str, str] = json.loads(Path(__file__).with_name("protocol_v1_bytes.json").read_text())


def representative_messages() -> list[tuple[str, object]]:
    q = [0.1 * i - 0.7 for i in range(17)]
    sup = [m.Support(x=0.0, y=0.1, yaw=-0.25, side="left"), m.Support(x=0.3, y=-0.1, yaw=0.0, side="right"),
           m.Support(x=0.15, y=0.0, yaw=3.14159, side="both")]
    return [
        ("SimState", m.SimState(
            t=12.345, tick=2469, base_pos=(0.01, -0.02, 1.02), base_quat=(1.0, 0.0, -0.0, 1e-9),
            q=tuple(q), dq=tuple(-x for x in q), beam_pos=(0.9, 0.0, 0.95), beam_quat=(0.7071, 0.0, 0.0, 0.7071),
            beam_vel=(0.1, 0.0, 0.0, 0.0, 0.0, 0.001), wrench_left=(1.5, -2.5, 30.0, 0.1, 0.2, 0.3),
            wrench_right=(-1.5, 2.5, 30.0, -0.1, -0.2, -0.3), leader_force=(10.0, 0.0, -5.0),
            leader_target=(1.2, 0.0, 0.9), leader_active=True, feet_contact=(True, False), fallen=False,
            leader_stamp=1.7e9, peak_torque_ratio=0.42, paused=False, lockstep=True)),
        ("SimState_defaults_numpy", m.SimState(
            t=0.005, tick=1, base_pos=np.array([0.0, 0.0, 1.0]), base_quat=np.array([1.0, 0.0, 0.0, 0.0]),
            q=np.linspace(-1.0, 1.0, 17), dq=np.zeros(17), beam_pos=np.array([0.9, 0.0, 0.95]),
            beam_quat=np.array([1.0, 0.0, 0.0, 0.0]), beam_vel=np.zeros(6), wrench_left=np.arange(6.0),
            wrench_right=-np.arange(6.0), leader_force=np.zeros(3), leader_target=np.array([1.5, 0.0, 0.9]),
            leader_active=False, feet_contact=(True, True), fallen=False)),
        ("SimModel", m.SimModel(
            t=0.0, robot="talos", joint_names=tuple(f"joint_{i}" for i in range(17)) + ("épaule",),
            joint_lower=tuple(-1.0 - 0.01 * i for i in range(18)), joint_upper=tuple(1.0 + 0.01 * i for i in range(18)),
            dt_physics=0.001, dt_control=0.005, beam_mass=10.0, beam_length=1.6, leader_handle_pos=(1.7, 0.0, 0.9),
            robot_handle_left=(0.35, 0.25, 0.9), robot_handle_right=(0.35, -0.25, 0.9), standing_q=tuple(q) + (0.0,),
            standing_base_pos=(0.0, 0.0, 1.02), standing_base_quat=(1.0, 0.0, 0.0, 0.0), lockstep=False)),
        ("SimModel_rig", m.SimModel(
            t=3.0, robot="r" * 40, joint_names=(), joint_lower=(), joint_upper=(), dt_physics=0.002, dt_control=0.01,
            beam_mass=0.0, beam_length=20.0, leader_handle_pos=(0.0, 0.0, 0.0), robot_handle_left=(0.0, 0.0, 0.0),
            robot_handle_right=(0.0, 0.0, 0.0), standing_q=(), standing_base_pos=(0.0, 0.0, 0.0),
            standing_base_quat=(0.0, 0.0, 0.0, 1.0), lockstep=True, rig="lab-2")),
        ("ResetReply", m.ResetReply(t=1.0, ok=True)),
        ("PauseReply", m.PauseReply(t=2.5, paused=False)),
        ("RobotCommand", m.RobotCommand(t=12.345, tick=2469, q=tuple(q))),
        ("RobotCommand_numpy", m.RobotCommand(t=0.01, tick=2, q=np.linspace(0.0, 0.5, 17))),
        ("RobotCommand_ints", m.RobotCommand(t=np.float64(1.0), tick=np.int64(3), q=[1, 2.5, np.float32(0.5)])),
        ("LeaderHand", m.LeaderHand(t=1.5, pos=(1.0, 0.0, 0.9), grip=True)),
        ("LeaderHand_int_t", m.LeaderHand(t=1700000000, pos=(-100.0, 100, 0.0), grip=False)),
        ("ControllerTelemetry", m.ControllerTelemetry(
            t=12.345, tick=2469, mode="follower", fsm="TV", x=0.01, x_d=0.02, x_0=0.03, X=0.04, xdot=-0.1,
            v_d=0.2, V=0.25, F=-12.5, F_passive=3.0, cycle_ms=0.8, walking=True, walk_vx=0.15,
            hands_pos=(0.35, 0.0, 0.9), supports=tuple(sup) * 3)),
        ("ControllerTelemetry_defaults", m.ControllerTelemetry(
            t=0, tick=0, mode="passive", fsm="0", x=0, x_d=0, x_0=0, X=0, xdot=0, v_d=0, V=0, F=0, F_passive=0,
            cycle_ms=0)),
        ("ModeReply", m.ModeReply(t=4.0, mode="standalone")),
        ("ConfigReply", m.ConfigReply(t=5.0, params={"k_xy": 40.0, "b_xy": 60, "follower.T": 0.5, "V_default": -0.2})),
        ("ConfigReply_empty", m.ConfigReply(t=5.0, params={})),
        ("Plan", m.Plan(t=6.0, primitives=(m.Primitive("change", 0.2, 1.0), m.Primitive("stay", 0.2, 5.0),
                                            m.Primitive("change", 0, 2)))),
        ("Plan_no_start", m.Plan(t=6.0, primitives=(), start=False)),
        ("PlanReply", m.PlanReply(t=6.5, ok=True, n=3, duration=8.0)),
        ("ErrorReport", m.ErrorReport(t=7.0, service="sim", key="cocarry/default/robot/command",
                                      reason="field 'q': expected 32 elements, got 31 " + "·" * 20)),
    ]


def test_every_message_class_keeps_its_v1_bytes() -> None:
    built = representative_messages()
    assert {type(msg) for _, msg in built} >= set(ALL_MESSAGES)
    assert [label for label, _ in built] == list(V1_BYTES)
    for label, msg in built:
        assert encode(msg).hex() == V1_BYTES[label], label


def _hand(**override) -> bytes:
    body = {"v": PROTOCOL_VERSION, "t": 0.0, "pos": [1.0, 0.0, 0.9], "grip": True}
    body.update(override)
    return msgpack.packb({k: v for k, v in body.items() if v is not ...})


KEY = "cocarry/default/leader/hand"


@pytest.mark.parametrize(
    ("payload", "field", "reason"),
    [
        (_hand(pos="up"), "pos", "expected a list"),
        (_hand(grip=1), "grip", "expected true or false"),
        (_hand(grip=...), "grip", "missing"),
        (_hand(pos=[1.0, 2.0]), "pos", "expected 3 elements, got 2"),
        (_hand(pos=[1.0, 2.0, math.nan]), "pos[2]", "must be finite"),
        (_hand(pos=[1.0, math.inf, 0.0]), "pos[1]", "must be finite"),
        (_hand(pos=[1e9, 0.0, 0.0]), "pos[0]", "above the maximum"),
        (_hand(t=-1.0), "t", "below the minimum"),
        (_hand(t=...), "t", "missing"),
        (_hand(v=...), "v", "missing"),
        (_hand(pos=[True, 0.0, 0.0]), "pos[0]", "expected a number"),
        (b"\xc1\xc1\xc1", "", "not a valid msgpack payload"),
        (msgpack.packb([1, 2, 3]), "", "expected a msgpack map"),
    ],
)
def test_bad_input_is_refused_naming_key_field_and_reason(payload: bytes, field: str, reason: str) -> None:
    with pytest.raises(ProtocolError) as info:
        decode(KEY, m.LeaderHand, payload)
    err = info.value
    assert err.key == KEY
    assert err.field == field
    assert reason in err.reason
    assert KEY in str(err) and reason in str(err)


def test_version_mismatch_says_which_versions() -> None:
    with pytest.raises(ProtocolError) as info:
        decode(KEY, m.LeaderHand, _hand(v=2))
    assert info.value.field == "v"
    assert "2" in info.value.reason and "version 1" in info.value.reason


def test_oversized_payload_is_refused_before_unpacking() -> None:
    payload = _hand(junk="x" * (MAX_PAYLOAD_BYTES + 1))
    with pytest.raises(ProtocolError) as info:
        decode(KEY, m.LeaderHand, payload)
    assert "exceeds the limit" in info.value.reason


def test_out_of_range_choice_and_nested_item_errors_name_the_path() -> None:
    mode = msgpack.packb({"v": 1, "t": 0.0, "mode": "dancing"})
    with pytest.raises(ProtocolError, match="'dancing' is not one of follower"):
        decode("k", m.ModeReply, mode)
    plan = msgpack.packb({"v": 1, "t": 0.0, "primitives": [{"kind": "stay", "V": 0.1, "T": 1.0},
                                                           {"kind": "change", "V": 5.0, "T": 1.0}]})
    with pytest.raises(ProtocolError) as info:
        decode("cocarry/default/controller/plan", m.Plan, plan)
    assert info.value.field == "primitives[1].V"


def test_unknown_extra_fields_are_ignored_for_forward_compatibility() -> None:
    msg = decode(KEY, m.LeaderHand, _hand(extra=[1, 2, 3]))
    assert msg.pos == (1.0, 0.0, 0.9)


def test_optional_fields_take_their_defaults() -> None:
    body = to_map(m.ControllerTelemetry(t=0, tick=1, mode="follower", fsm="0", x=0, x_d=0, x_0=0, X=0,
                                        xdot=0, v_d=0, V=0, F=0, F_passive=0, cycle_ms=0.1))
    del body["supports"], body["walking"]
    msg = decode("k", m.ControllerTelemetry, msgpack.packb({"v": 1, **body}))
    assert msg.supports == () and msg.walking is False


def test_rig_names_are_validated() -> None:
    assert RigKeys("lab-2").sim_state == "cocarry/lab-2/sim/state"
    for bad in ("", "a/b", "a*", "with space", "x" * 65):
        with pytest.raises(ValueError, match="rig name"):
            check_name("rig", bad)


def test_no_message_field_shadows_the_version_key() -> None:
    for cls in ALL_MESSAGES:
        assert "v" not in {f.name for f in dataclasses.fields(cls)}, cls.__name__


# The compiled codec (generated per class) must accept exactly what the checking path accepts,
# build equal messages and write identical bytes: the checking path is the specification.

ODD_VALUES = [
    None, True, False, 0, 1, -1, 2**63 - 1, 0.5, -0.5, 1e300, -1e300, math.nan, math.inf, -math.inf,
    "", "follower", "left", "x" * (MAX_STRING_LEN + 1), [], [1.0], [1.0, 2.0, 3.0], [1, 2, 3],
    [0.0, math.nan, 0.0], [500.0, 0.0, 0.0], [0.0, -1.5, 0.0, 0.0], [True, False], ["a", "b"],
    [1e308, 1e308, 1e308], [0.0] * 4, [0.1] * 32,
    [0.0] * 600, {}, {"a": 1.0}, {"a": 1}, {"a": math.inf}, {1: 2.0},
    [{"x": 0.0, "y": 0.0, "yaw": 0.0, "side": "left"}], [{"kind": "stay", "V": 0.1, "T": 1.0}],
    [{"kind": "stay", "V": 9.0, "T": 1.0}], [[1.0]],
]


def _outcome(fn, *args):
    try:
        return ("ok", fn(*args))
    except ProtocolError as exc:
        return ("refused", str(exc))


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_compiled_decoder_accepts_exactly_what_the_checking_path_accepts(cls: type) -> None:
    names = [f.name for f in dataclasses.fields(cls)] + ["v"]

    @settings(max_examples=8, deadline=None)
    @given(strategy_for(cls))
    def check(msg) -> None:  # every field of a random valid message, replaced by every odd value
        for name in names:
            for value in [*ODD_VALUES, DELETE]:
                body = {"v": PROTOCOL_VERSION, **to_map(msg)}
                if value is DELETE:
                    body.pop(name)
                else:
                    body[name] = value
                _same_outcome(cls, msgpack.packb(body))

    check()


DELETE = object()


def _same_outcome(cls: type, payload: bytes) -> None:
    compiled = _outcome(decode, "k", cls, payload)
    try:
        data = msgpack.unpackb(payload)
    except ValueError:  # e.g. a non-string map key: refused before any field is looked at
        assert compiled[0] == "refused" and "not a valid msgpack payload" in compiled[1]
        return
    checked = _outcome(decode_checked, "k", cls, data)
    assert compiled == checked, payload
    if compiled[0] == "ok":  # same fields with the same types, not only equal values
        assert {k: type(v) for k, v in vars(compiled[1]).items()} == {
            k: type(v) for k, v in vars(checked[1]).items()}


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_compiled_encoder_writes_the_checking_encoders_bytes(cls: type) -> None:
    @settings(max_examples=60, deadline=None)
    @given(strategy_for(cls), st.booleans())
    def check(msg, as_numpy: bool) -> None:
        if as_numpy:  # the simulator fills vectors with numpy arrays
            msg = dataclasses.replace(msg, **{
                f.name: np.asarray(getattr(msg, f.name), dtype=float) for f in dataclasses.fields(cls)
                if f.metadata["spec"].kind == "vec"})
        assert encode(msg) == encode_checked(msg)

    check()


def test_compiled_encoder_converts_numbers_to_the_wire_types() -> None:
    msg = m.RobotCommand(t=np.float64(1.0), tick=np.int64(3), q=[1, 2.5, np.float32(0.5)])  # type: ignore[arg-type]
    assert msgpack.unpackb(encode(msg)) == {"v": 1, "t": 1.0, "tick": 3, "q": [1.0, 2.5, 0.5]}
    assert [type(x) for x in msgpack.unpackb(encode(msg))["q"]] == [float] * 3


def test_new_builds_the_same_message_as_the_constructor() -> None:
    from protocol.codec import new

    msg = m.LeaderHand(t=1.5, pos=(1.0, 0.0, 0.9), grip=True)
    built = new(m.LeaderHand, {"t": 1.5, "pos": (1.0, 0.0, 0.9), "grip": True})
    assert built == msg and hash(built) == hash(msg) and encode(built) == encode(msg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.t = 2.0  # type: ignore[misc]

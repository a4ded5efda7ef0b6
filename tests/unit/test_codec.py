"""Protocol v1 codec: round trips of every message, and refusal of each kind of bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import jsonschema
import msgpack
import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import messages as m
from protocol.codec import MAX_PAYLOAD_BYTES, PROTOCOL_VERSION, ProtocolError, decode, encode
from protocol.keys import RigKeys, check_name
from protocol.messages import MAX_LIST_LEN, MAX_STRING_LEN, MAX_VECTOR_LEN
from protocol.schemas import json_schema
from protocol.vocabulary import FsmState, Mode

mi = msgspec.inspect
ALL_MESSAGES = [
    m.SimState, m.SimModel, m.ResetReply, m.PauseReply, m.RobotCommand, m.LeaderHand,
    m.ControllerTelemetry, m.ModeReply, m.ConfigReply, m.Plan, m.PlanReply, m.ErrorReport, m.EstopReply,
]


def _fields(cls: type) -> tuple[mi.Field, ...]:
    info = mi.type_info(cls)
    assert isinstance(info, mi.StructType)
    return info.fields


def _bounded_floats(t: mi.FloatType) -> st.SearchStrategy[float]:
    lo = -1e6 if t.ge is None or t.ge < -1e300 else t.ge  # a float with no range of its own
    hi = 1e6 if t.le is None or t.le > 1e300 else t.le
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


def _strategy(t: mi.Type) -> st.SearchStrategy:
    """Valid values of wire type `t`."""
    if isinstance(t, mi.FloatType):
        return _bounded_floats(t)
    if isinstance(t, mi.IntType):
        return st.integers(min_value=int(t.ge or 0), max_value=int(t.le or 2**40))
    if isinstance(t, mi.BoolType):
        return st.booleans()
    if isinstance(t, mi.EnumType):
        return st.sampled_from(list(t.cls))
    if isinstance(t, mi.StrType):
        return st.text(max_size=40)
    if isinstance(t, mi.VarTupleType):
        n, item = t.min_length if t.min_length == t.max_length else None, t.item_type
        default_max = {mi.BoolType: 10, mi.StructType: 8}.get(type(item), 40)
        items = st.text(max_size=20) if isinstance(item, mi.StrType) else _strategy(item)
        longest = default_max if t.max_length is None else min(default_max, t.max_length)
        return st.lists(items, min_size=n or 0, max_size=n or longest).map(tuple)
    if isinstance(t, mi.DictType):
        return st.dictionaries(st.text(min_size=1, max_size=20), _strategy(t.value_type), max_size=10)
    if isinstance(t, mi.StructType):
        return strategy_for(t.cls)
    raise AssertionError(t)


def strategy_for(cls: type) -> st.SearchStrategy:
    """A hypothesis strategy that builds valid messages of `cls` from its field types."""
    return st.builds(cls, **{f.name: _strategy(f.type) for f in _fields(cls)})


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
        assert msgspec.structs.fields(cls)[0].name == "t", f"{cls.__name__} must carry `t`"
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
            leader_stamp=1.7e9, peak_torque_ratio=0.42, p99_torque_ratio=0.31, paused=False, lockstep=True)),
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
        ("ControllerTelemetry_estop", m.ControllerTelemetry(
            t=20.0, tick=4000, mode="follower", fsm="0", x=1.09, x_d=1.09, x_0=1.09, X=1.09, xdot=0.0, v_d=0.0,
            V=0.0, F=-0.5, F_passive=-0.5, cycle_ms=0.9, estop=True, estop_causes=("operator", "force"))),
        ("ControllerTelemetry_planar", m.ControllerTelemetry(
            t=30.0, tick=6000, mode="follower", fsm="V", x=0.5, x_d=0.5, x_0=0.52, X=0.5, xdot=0.2, v_d=0.2,
            V=0.2, F=-4.0, F_passive=-12.0, cycle_ms=1.1, walking=True, walk_vx=0.2, planar=True,
            plane_x=(0.5, -0.25, 0.3), plane_x_d=(0.5, -0.25, 0.3), plane_x_0=(0.52, -0.24, 0.31),
            plane_X=(0.5, -0.25, 0.3), plane_xdot=(0.2, -0.1, 0.05), plane_v_d=(0.2, -0.1, 0.05),
            plane_V=(0.2, -0.1, 0.05), plane_F=(-4.0, 2.0, -1.5), plane_fsm=("V", "TV"),
            plane_fsm_axes=("travel", "yaw"), walk_vy=-0.05, walk_wz=0.1)),
        ("ModeReply", m.ModeReply(t=4.0, mode="standalone")),
        ("ConfigReply", m.ConfigReply(t=5.0, params={"k_xy": 40.0, "b_xy": 60, "follower.T": 0.5, "V_default": -0.2})),
        ("ConfigReply_empty", m.ConfigReply(t=5.0, params={})),
        ("Plan", m.Plan(t=6.0, primitives=(m.Primitive("change", 0.2, 1.0), m.Primitive("stay", 0.2, 5.0),
                                            m.Primitive("change", 0, 2)))),
        ("Plan_no_start", m.Plan(t=6.0, primitives=(), start=False)),
        ("PlanReply", m.PlanReply(t=6.5, ok=True, n=3, duration=8.0)),
        ("ErrorReport", m.ErrorReport(t=7.0, service="sim", key="cocarry/default/robot/command",
                                      reason="field 'q': expected 32 elements, got 31 " + "·" * 20)),
        ("EstopReply", m.EstopReply(t=8.0, engaged=True, causes=("fallen", "operator"))),
        ("EstopReply_released", m.EstopReply(t=8.5, engaged=False)),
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
        (b"\xa4\x00\x00\x00\x80", "", "a string that is not UTF-8"),  # found by tests/property
        (b"\x81\xa1v\xa1\x80", "", "a string that is not UTF-8"),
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
    body = msgspec.to_builtins(m.ControllerTelemetry(t=0, tick=1, mode="follower", fsm="0", x=0, x_d=0, x_0=0,
                                                     X=0, xdot=0, v_d=0, V=0, F=0, F_passive=0, cycle_ms=0.1))
    del body["supports"], body["walking"]
    msg = decode("k", m.ControllerTelemetry, msgpack.packb(body))
    assert msg.supports == () and msg.walking is False


PLANAR_FIELDS = ("planar", "plane_x", "plane_x_d", "plane_x_0", "plane_X", "plane_xdot", "plane_v_d", "plane_V",
                 "plane_F", "plane_fsm", "plane_fsm_axes", "walk_vy", "walk_wz")


def test_telemetry_from_before_the_planar_fields_still_decodes_and_a_1_dof_client_reads_planar_telemetry() -> None:
    """The planar follower's fields (issue 14) are optional additions to v1: a controller that does
    not send them is read as a 1-DoF one, and a client that knows only the older fields reads a
    planar controller's telemetry (msgspec ignores unknown fields)."""
    built = dict(representative_messages())
    old = msgspec.to_builtins(built["ControllerTelemetry"])
    for name in PLANAR_FIELDS:
        del old[name]
    msg = decode("k", m.ControllerTelemetry, msgpack.packb(old))
    assert msg == built["ControllerTelemetry"] and not msg.planar and msg.plane_fsm == ()

    class Before(msgspec.Struct):  # the 1-DoF fields a v1 client of the earlier release knows
        v: int
        t: float
        mode: str
        fsm: str
        x: float
        F: float
        walk_vx: float = 0.0

    planar = built["ControllerTelemetry_planar"]
    seen = msgspec.msgpack.decode(encode(planar), type=Before)
    assert (seen.x, seen.F, seen.fsm, seen.walk_vx) == (planar.x, planar.F, planar.fsm, planar.walk_vx)


def test_a_sim_state_from_before_p99_torque_ratio_still_decodes() -> None:
    """`p99_torque_ratio` came after protocol v1's first release: a simulator that does not send it
    is read as not having measured it."""
    label, state = representative_messages()[0]
    body = msgspec.to_builtins(state)
    del body["p99_torque_ratio"]
    msg = decode("k", m.SimState, msgpack.packb(body))
    assert msg.p99_torque_ratio == 0.0 and msg.peak_torque_ratio == state.peak_torque_ratio


def test_rig_names_are_validated() -> None:
    assert RigKeys("lab-2").sim_state == "cocarry/lab-2/sim/state"
    for bad in ("", "a/b", "a*", "with space", "x" * 65):
        with pytest.raises(ValueError, match="rig name"):
            check_name("rig", bad)


def test_no_message_field_shadows_the_version_key() -> None:
    for cls in ALL_MESSAGES:
        assert "v" not in {f.name for f in msgspec.structs.fields(cls)}, cls.__name__


def test_ints_are_accepted_for_floats_and_decode_as_floats() -> None:
    msg = decode(KEY, m.LeaderHand, _hand(t=2, pos=[1, 0, -3]))
    assert msg == m.LeaderHand(t=2.0, pos=(1.0, 0.0, -3.0), grip=True)
    assert [type(x) for x in (msg.t, *msg.pos)] == [float] * 4


def _wire_map(msg: Any) -> dict[str, Any]:
    """The map a receiver unpacks from a message (`v` included)."""
    return msgpack.unpackb(encode(msg))


def _float_slots(t: mi.Type, value: Any, path: str = ""):
    """(field path, container, key) of every float in `value`, a valid wire value of type `t`."""
    if isinstance(t, mi.StructType):
        for f in t.fields:
            sub = f"{path}.{f.name}" if path else f.name
            if isinstance(f.type, mi.FloatType):
                yield sub, value, f.name
            else:
                yield from _float_slots(f.type, value[f.name], sub)
    elif isinstance(t, (mi.VarTupleType, mi.DictType)):
        item = t.item_type if isinstance(t, mi.VarTupleType) else t.value_type
        for k in range(len(value)) if isinstance(value, list) else list(value):
            sub = f"{path}[{k}]" if isinstance(value, list) else f"{path}.{k}"
            if isinstance(item, mi.FloatType):
                yield sub, value, k
            else:
                yield from _float_slots(item, value[k], sub)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=str)
def test_a_non_finite_number_anywhere_is_refused_naming_its_place(bad: float) -> None:
    checked = set()
    for label, msg in representative_messages():
        body = _wire_map(msg)
        for path, container, k in list(_float_slots(mi.type_info(type(msg)), body)):
            good = container[k]
            container[k] = bad
            with pytest.raises(ProtocolError) as info:
                decode("k", type(msg), msgpack.packb(body))
            container[k] = good
            assert (info.value.field, info.value.reason) == (path, f"must be finite, got {bad}"), label
            checked.add(path.split("[")[0].split(".")[0])
    assert {"t", "q", "params", "supports", "primitives", "beam_quat", "pos"} <= checked


@pytest.mark.parametrize(
    ("cls", "field", "value", "reason"),
    [
        (m.ErrorReport, "reason", "x" * (MAX_STRING_LEN + 1), f"string of {MAX_STRING_LEN + 1} characters exceeds"),
        (m.SimModel, "joint_names", ["j"] * (MAX_VECTOR_LEN + 1), f"{MAX_VECTOR_LEN + 1} elements exceed the limit"),
        (m.RobotCommand, "q", [0.0] * (MAX_VECTOR_LEN + 1), f"{MAX_VECTOR_LEN + 1} elements exceed the limit"),
        (m.ConfigReply, "params", {f"p{i}": 1.0 for i in range(MAX_LIST_LEN + 1)},
         f"{MAX_LIST_LEN + 1} entries exceed the limit"),
        (m.Plan, "primitives", [{"kind": "stay", "V": 0.0, "T": 1.0}] * (MAX_LIST_LEN + 1),
         f"{MAX_LIST_LEN + 1} elements exceed the limit"),
        (m.ControllerTelemetry, "supports[1].side", "up", "'up' is not one of left, right, both"),
        (m.ConfigReply, "params", {1: 2.0}, "map keys must be strings"),
    ],
)
def test_over_long_strings_lists_and_maps_are_refused(cls: type, field: str, value: Any, reason: str) -> None:
    msg = dict(representative_messages())[cls.__name__]
    body = _wire_map(msg)
    if "[" in field:  # one nested item
        name, rest = field.split("[", 1)
        index, sub = rest.split("].")
        body[name][int(index)][sub] = value
    else:
        body[field] = value
    with pytest.raises(ProtocolError) as info:
        decode("k", cls, msgpack.packb(body, strict_types=False))
    assert info.value.field == field and reason in info.value.reason, info.value


# Every field of a random valid message, replaced by each odd value: refused naming that field (and
# nothing else raised), or accepted as the value given.

ODD_VALUES = [
    None, True, False, 0, 1, -1, 2**63 - 1, 0.5, -0.5, 1e300, -1e300, math.nan, math.inf, -math.inf,
    "", "follower", "left", "x" * (MAX_STRING_LEN + 1), [], [1.0], [1.0, 2.0, 3.0], [1, 2, 3],
    [0.0, math.nan, 0.0], [500.0, 0.0, 0.0], [0.0, -1.5, 0.0, 0.0], [True, False], ["a", "b"],
    [1e308, 1e308, 1e308], [0.0] * 4, [0.1] * 32,
    [0.0] * 600, {}, {"a": 1.0}, {"a": 1}, {"a": math.inf}, {1: 2.0}, b"bytes",
    [{"x": 0.0, "y": 0.0, "yaw": 0.0, "side": "left"}], [{"kind": "stay", "V": 0.1, "T": 1.0}],
    [{"kind": "stay", "V": 9.0, "T": 1.0}], [{"kind": "stay", "V": 0.1}], [[1.0]],
]
DELETE = object()


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_each_odd_value_is_refused_naming_its_field_or_accepted_as_given(cls: type) -> None:
    fields = {f.name: f for f in _fields(cls)}

    @settings(max_examples=8, deadline=None)
    @given(strategy_for(cls))
    def check(msg) -> None:
        for name in [*fields, "v"]:
            for value in [*ODD_VALUES, DELETE]:
                body = _wire_map(msg)
                if value is DELETE:
                    body.pop(name)
                else:
                    body[name] = value
                try:
                    got = decode("k", cls, msgpack.packb(body, strict_types=False))
                except ProtocolError as exc:
                    assert exc.field == name or exc.field.startswith((f"{name}[", f"{name}.")), (name, value, exc)
                    continue
                if name == "v":
                    assert value == PROTOCOL_VERSION and type(value) is int, value
                    continue
                wire = _wire_map(got)
                if value is DELETE:
                    default = msgpack.unpackb(msgpack.packb(fields[name].default))
                    assert not fields[name].required and wire[name] == default, name
                elif isinstance(fields[name].type, mi.FloatType):
                    assert type(wire[name]) is float and wire[name] == float(value), (name, value)
                else:
                    assert wire[name] == value, (name, value)

    check()


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_encode_writes_what_msgpack_writes_for_the_same_map(cls: type) -> None:
    """msgpack-python, a second encoder, as the reference: `v` first, floats as float 64, ints compact."""

    @settings(max_examples=60, deadline=None)
    @given(strategy_for(cls), st.booleans())
    def check(msg, as_numpy: bool) -> None:
        fields = msgspec.to_builtins(msg)  # enums as their strings, tuples kept
        reference = msgpack.packb({"v": PROTOCOL_VERSION, **{k: v for k, v in fields.items() if k != "v"}})
        if as_numpy:  # the simulator fills vectors with numpy arrays
            msg = msgspec.structs.replace(msg, **{
                f.name: np.asarray(getattr(msg, f.name), dtype=float) for f in _fields(cls)
                if isinstance(f.type, mi.VarTupleType) and isinstance(f.type.item_type, mi.FloatType)})
        assert encode(msg) == reference

    check()


def test_each_json_schema_validates_its_messages_and_refuses_a_wrong_type() -> None:
    for label, msg in representative_messages():
        schema = json.loads(json_schema(type(msg)))
        assert schema["title"] == type(msg).__name__ and schema["required"][:2] == ["v", "t"], label
        wire = _wire_map(msg)
        jsonschema.validate(wire, schema)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate({**wire, "t": "late"}, schema)


def test_building_a_message_converts_numbers_to_the_wire_types() -> None:
    msg = m.RobotCommand(t=np.float64(1.0), tick=np.int64(3), q=[1, 2.5, np.float32(0.5)])  # type: ignore[arg-type]
    assert msgpack.unpackb(encode(msg)) == {"v": 1, "t": 1.0, "tick": 3, "q": [1.0, 2.5, 0.5]}
    assert [type(x) for x in msgpack.unpackb(encode(msg))["q"]] == [float] * 3


def test_a_message_built_from_numpy_arrays_equals_the_decoded_one() -> None:
    built = m.LeaderHand(t=1.5, pos=np.array([1.0, 0.0, 0.9]), grip=np.bool_(True))  # type: ignore[arg-type]
    decoded = decode(KEY, m.LeaderHand, encode(built))
    assert built == decoded and hash(built) == hash(decoded) and built.pos == (1.0, 0.0, 0.9)
    tel = m.ControllerTelemetry(t=0.0, tick=0, mode="leader", fsm="TV", x=0, x_d=0, x_0=0, X=0, xdot=0,  # type: ignore[arg-type]
                                v_d=0, V=0, F=0, F_passive=0, cycle_ms=0)
    assert tel.mode is Mode.LEADER and tel.fsm is FsmState.TV
    assert decode("k", m.ControllerTelemetry, encode(tel)) == tel
    with pytest.raises(AttributeError):
        built.t = 2.0  # type: ignore[misc]


def _refs_and_untyped(node: Any, path: str = "$") -> list[str]:
    """Where a schema refers elsewhere (`$ref`) or gives an enum or a property no JSON type."""
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in _refs_and_untyped(v, f"{path}[{i}]")]
    if not isinstance(node, dict):
        return []
    found = [f"{path}: $ref"] if "$ref" in node else []
    if "enum" in node and "type" not in node:
        found.append(f"{path}: an enum without a type")
    for name, sub in node.get("properties", {}).items():
        if "type" not in sub:
            found.append(f"{path}.{name}: no type")
    return found + [p for k, v in node.items() if k != "enum" for p in _refs_and_untyped(v, f"{path}.{k}")]


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_the_json_form_of_a_message_validates_its_self_contained_schema_and_reads_back_as_its_msgpack(cls) -> None:
    """A recording's Foxglove form: each message as JSON, the schema Foxglove reads field types
    from without resolving anything, and `read_messages` turning the JSON back into the very
    bytes the protocol encodes."""
    from tools.record import msgpack_of_json

    schema = json.loads(json_schema(cls, "json"))
    assert _refs_and_untyped(schema) == []
    validator = jsonschema.Draft202012Validator(schema)

    @settings(max_examples=40, deadline=None)
    @given(strategy_for(cls))
    def check(msg) -> None:
        as_json = msgspec.json.encode(msg)
        validator.validate(json.loads(as_json))
        assert msgpack_of_json(as_json) == encode(msg)

    check()


def test_a_sim_state_from_before_command_tick_decodes_with_none_in_force():
    # v1 states sent without the optional field (the pinned bytes leave defaults out) still decode
    state = decode("cocarry/default/sim/state", m.SimState, bytes.fromhex(V1_BYTES["SimState"]))
    assert state.command_tick == -1
    with pytest.raises(ProtocolError, match="command_tick"):
        decode("cocarry/default/sim/state", m.SimState,
               encode(msgspec.structs.replace(state, command_tick=-1))[:-1] + b"\xfe")

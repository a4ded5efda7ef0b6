"""The simulator service over zenoh: refusals on errors/sim, stale inputs, lockstep determinism."""

from __future__ import annotations

import math
import time

import msgpack
import pytest

from protocol.client import RigClient
from protocol.codec import encode
from protocol.messages import RobotCommand, SimState
from protocol.session import ZenohCfg
from tests.conftest import Errors, cocarry, sim_service, stop


@pytest.fixture
def realtime_sim(router: str):
    with sim_service(router, "simrt") as client:
        yield client


def test_bad_commands_are_refused_with_the_field_and_the_service_keeps_stepping(realtime_sim: RigClient) -> None:
    client = realtime_sim
    errors = Errors(client)
    model = client.model()
    n = len(model.joint_names)
    pub = client.session.declare_publisher(client.keys.robot_command)
    before = client.wait_state()

    pub.put(encode(RobotCommand(t=0.0, tick=before.tick, q=tuple(model.standing_q[:-1]))))
    e = errors.wait_for(f"expected {n}")
    assert e.service == "sim" and e.key.endswith("robot/command")

    q_nan = list(model.standing_q)
    q_nan[3] = math.nan
    pub.put(msgpack.packb({"v": 1, "t": 0.0, "tick": before.tick, "q": q_nan}))
    assert "q[3]" in errors.wait_for("must be finite").reason

    q_far = list(model.standing_q)
    q_far[0] = model.joint_upper[0] + 0.5
    pub.put(encode(RobotCommand(t=0.0, tick=before.tick, q=tuple(q_far))))
    errors.wait_for("limit")

    pub.put(msgpack.packb({"v": 7, "t": 0.0, "tick": 0, "q": list(model.standing_q)}))
    errors.wait_for("protocol version 7 is not supported")

    after = client.wait_state(predicate=lambda s: s.tick > before.tick + 50)
    assert not after.fallen
    # none of the refused targets reached the physics: the robot still stands where it stood
    assert math.dist(after.base_pos, before.base_pos) < 0.01


def test_stale_leader_holds_still_and_is_reported(realtime_sim: RigClient) -> None:
    client = realtime_sim
    errors = Errors(client)
    model = client.model()
    x0, y0, z0 = model.leader_handle_pos
    client.send_leader((x0 + 0.05, y0, z0), grip=True)
    active = client.wait_state(predicate=lambda s: s.leader_active)
    assert active.leader_stamp > 0
    report = errors.wait_for("the leader's hand holds still")
    assert report.key.endswith("leader/hand")
    still = client.wait_state(predicate=lambda s: not s.leader_active)
    later = client.wait_state(predicate=lambda s: s.tick > still.tick + 40)
    # the person stops where they are: the hand target does not run away
    assert math.dist(later.leader_target, still.leader_target) < 0.01
    # a bad leader target is refused, naming the field
    client.session.put(client.keys.leader_hand, msgpack.packb({"v": 1, "t": 1.0, "pos": [0, 0], "grip": True}))
    assert "pos" in errors.wait_for("expected 3 elements").reason


def test_a_command_for_a_tick_not_reached_yet_is_ignored(realtime_sim: RigClient) -> None:
    # what a controller still answering the states from before a reset (or from the simulator
    # this one replaced) sends: targets for another posture, which must not reach this robot
    client = realtime_sim
    model = client.model()
    elbow = model.joint_names.index("arm_left_4_joint")
    q = list(model.standing_q)
    q[elbow] = min(q[elbow] + 0.5, model.joint_upper[elbow])
    pub = client.session.declare_publisher(client.keys.robot_command)
    state = client.wait_state()
    for _ in range(40):
        pub.put(encode(RobotCommand(t=state.t, tick=state.tick + 100_000, q=tuple(q))))
        state = client.wait_state()
    later = client.wait_state(predicate=lambda s: s.tick > state.tick + 20)
    assert abs(later.q[elbow] - model.standing_q[elbow]) < 0.1


def test_commands_that_stop_make_the_robot_hold_and_are_reported(realtime_sim: RigClient) -> None:
    client = realtime_sim
    errors = Errors(client)
    model = client.model()
    pub = client.session.declare_publisher(client.keys.robot_command)
    state = client.wait_state()
    for _ in range(20):  # a controller that answers a few ticks, then dies
        pub.put(encode(RobotCommand(t=state.t, tick=state.tick, q=model.standing_q)))
        state = client.wait_state()
    errors.wait_for("holding the last safe targets")
    later = client.wait_state(predicate=lambda s: s.tick > state.tick + 100)
    assert not later.fallen


def _run_lockstep(client: RigClient, q: tuple[float, ...], ticks: int, leader: str | None = None) -> list[SimState]:
    """Answer `ticks` states with `q`, as a lockstep controller would; returns the states.

    With `leader` ("first" or "after"), a scripted leader answers every state too (its target
    stamped with the state's simulation time, pulling the hand 1 mm further each tick), its answer
    sent before the controller's or 20 ms after it."""
    pub = client.session.declare_publisher(client.keys.robot_command)
    x0, y0, z0 = client.model().leader_handle_pos if leader else (0.0, 0.0, 0.0)
    states = [client.wait_state(predicate=lambda s: s.tick == 0, timeout=10)]
    for k in range(ticks):
        s = states[-1]
        if leader == "first":
            client.send_leader((x0 + 0.001 * k, y0, z0), grip=True, t=s.t)
        pub.put(encode(RobotCommand(t=s.t, tick=s.tick, q=q)))
        if leader == "after":
            time.sleep(0.02)  # long enough for a simulator that does not wait to step without it
            client.send_leader((x0 + 0.001 * k, y0, z0), grip=True, t=s.t)
        states.append(client.wait_state(predicate=lambda s, k=k: s.tick == k + 1, timeout=10))
    pub.undeclare()
    return states


def test_lockstep_steps_only_when_answered_and_is_bit_identical_after_reset(router: str) -> None:
    proc = cocarry("sim", "--rig", "simls", "--connect", router, "--lockstep")
    client = RigClient("simls", ZenohCfg(connect=(router,)))
    try:
        client.wait_alive(["sim"], timeout=120)
        model = client.model()
        assert model.lockstep
        client.reset()
        # unanswered, the world does not move on
        waiting = client.wait_state()
        assert waiting.tick == 0 and waiting.lockstep
        q = tuple(v + (0.05 if name.startswith("arm_left") else 0.0)
                  for name, v in zip(model.joint_names, model.standing_q, strict=True))
        first = _run_lockstep(client, q, 120)
        client.reset()
        second = _run_lockstep(client, q, 120)
        assert [s.tick for s in first] == list(range(121))
        for a, b in zip(first, second, strict=True):
            assert a.q == b.q and a.base_pos == b.base_pos and a.wrench_left == b.wrench_left
            assert a.t == b.t
        assert first[-1].q != first[0].q  # the command really moved the arm
    finally:
        client.close()
        assert stop(proc) == 0


def test_a_lockstep_leader_is_applied_on_the_tick_it_answers_whenever_it_arrives(router: str) -> None:
    proc = cocarry("sim", "--rig", "simlead", "--connect", router, "--lockstep")
    client = RigClient("simlead", ZenohCfg(connect=(router,)))
    try:
        client.wait_alive(["sim"], timeout=120)
        model = client.model()
        q = tuple(model.standing_q)
        client.reset()
        first = _run_lockstep(client, q, 40, leader="first")
        client.reset()
        second = _run_lockstep(client, q, 40, leader="after")
        for k in range(1, 41):
            # state k comes from the step from state k-1, with the leader's answer to state k-1
            assert first[k].leader_stamp == first[k - 1].t and second[k].leader_stamp == second[k - 1].t
        for a, b in zip(first, second, strict=True):
            assert a.leader_target == b.leader_target and a.leader_force == b.leader_force
            assert a.q == b.q and a.beam_pos == b.beam_pos
        assert first[-1].leader_target[0] > first[0].leader_target[0]  # the leader really pulled
        # a target stamped with a wall clock (a browser's, or the scripted leader's last): the
        # simulator no longer waits for the leader, a command alone steps it
        pub = client.session.declare_publisher(client.keys.robot_command)
        client.send_leader(model.leader_handle_pos, grip=True)
        pub.put(encode(RobotCommand(t=second[-1].t, tick=40, q=q)))
        released = client.wait_state(predicate=lambda n: n.tick == 41, timeout=10)
        assert released.leader_stamp > 1e6  # the wall-clock stamp, taken on arrival
        pub.put(encode(RobotCommand(t=released.t, tick=41, q=q)))
        client.wait_state(predicate=lambda n: n.tick == 42, timeout=10)
    finally:
        client.close()
        assert stop(proc) == 0

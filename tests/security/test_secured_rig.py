"""A secured rig on loopback, as `cocarry up --secure DIR` starts it (`launcher.secure_plan`):
the router on TLS with passwords and access control, the simulator a client of it with the
`sim` role. No controller runs, so that the commands the test sends are the only ones the
simulator gets. The test's sessions each take a role's `DIR/<role>.json5` as it is.

A message the router refuses never reaches the simulator, so a refusal is read as an absence,
after markers. Probes are invalid messages, which the simulator answers on `errors/sim` every
time one reaches it: an invalid `robot/command` or `leader/hand` that leaves no report was
never delivered. A marker is an allowed message of the same session on the same route (an
invalid `leader/hand` for the leader, a `sim/model` query for the observer), waited for; zenoh
delivers one session's messages in order, and the simulator reports its inputs in the order it
drains them, so once the *second* marker is answered, the report of a probe sent before the
first would have come.
"""

from __future__ import annotations

import argparse
import itertools
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import msgpack
import pytest

from protocol.client import RigClient
from protocol.codec import encode
from protocol.messages import LeaderHand, RobotCommand, SimState
from protocol.session import Unreachable, open_session, resolve_zenoh_cfg
from services import launcher, security
from services.processes import spawn
from tests.conftest import REPO, Errors, free_port, stop, wait_port

RIG = "secured"
SETTLED = 0.1  # [rad] a head joint driven 0.3 rad by its position actuator settles well within this
_stamps = itertools.count(1)  # distinct leader/hand stamps


class SecuredRig:
    def __init__(self, d: security.SecureDir) -> None:
        self.dir = d
        self.clients: list[RigClient] = []

    def client(self, role: str) -> RigClient:
        c = RigClient(RIG, resolve_zenoh_cfg(config_file=self.dir.role_config(role)))
        self.clients.append(c)
        return c


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecuredRig]:
    secure_dir = tmp_path_factory.mktemp("secure")
    port = free_port()
    parser = argparse.ArgumentParser()
    launcher.add_args(parser)
    args = parser.parse_args(["--secure", str(secure_dir), "--listen", f"tls/127.0.0.1:{port}", "--rig", RIG,
                              "--headless"])
    d = security.ensure(secure_dir, launcher.listen_endpoint(args))
    children = {c.name: c.argv for c in launcher.plan_children(args)}
    procs: list[subprocess.Popen] = []
    try:
        procs.append(spawn(children["router"], cwd=REPO))
        wait_port(port)
        procs.append(spawn(children["sim"], cwd=REPO))
        rig = SecuredRig(d)
        rig.client("observer").wait_alive(["sim"], timeout=120)  # the sim's token, through the ACL
        yield rig
        for c in rig.clients:
            c.close()
    finally:
        for p in reversed(procs):
            assert stop(p) == 0


@pytest.fixture(scope="module")
def observer(rig: SecuredRig) -> tuple[RigClient, Errors]:
    client = rig.client("observer")
    return client, Errors(client)


MARK = "expected 3 elements, got 2"  # how the simulator refuses `bad_hand()`


def bad_hand() -> bytes:
    """A `leader/hand` the simulator refuses, reporting `MARK` (its `pos` has 2 elements)."""
    return msgpack.packb({"v": 1, "t": 0.0, "pos": [0.0, 0.0], "grip": True})


def leader_marker(client: RigClient, errors: Errors) -> None:
    """Two markers, each waited for: the simulator's report of each of two `bad_hand()`."""
    for _ in range(2):
        n = len(errors.about(MARK))
        client.session.put(client.keys.leader_hand, bad_hand())
        deadline = time.monotonic() + 30.0
        while len(errors.about(MARK)) <= n:
            assert time.monotonic() < deadline, "the simulator did not report a marker"
            time.sleep(0.02)


def bad_command(tick: int) -> bytes:
    """A `robot/command` the simulator refuses with a reason naming `q`'s length."""
    return encode(RobotCommand(t=0.0, tick=tick, q=(0.0,)))


def test_a_client_without_credentials_is_refused(rig: SecuredRig, tmp_path: Path) -> None:
    anonymous = tmp_path / "anonymous.json5"
    anonymous.write_text(f'{{ mode: "client", connect: {{ endpoints: ["{security.client_endpoint(_listen(rig))}"] }}, '
                         f'transport: {{ link: {{ tls: {{ root_ca_certificate: "{rig.dir.ca_cert}" }} }} }} }}')
    with pytest.raises(Unreachable):
        open_session(resolve_zenoh_cfg(config_file=anonymous))


def _listen(rig: SecuredRig) -> str:
    conf = resolve_zenoh_cfg(config_file=rig.dir.role_config("observer"))
    return conf.connect[0]


def test_the_observer_reads_the_rig(rig: SecuredRig, observer: tuple[RigClient, Errors]) -> None:
    client, _ = observer
    model = client.model(timeout=30.0)
    state = client.wait_state(timeout=30.0)
    assert len(state.q) == len(model.joint_names) and state.tick >= 0


def test_the_observer_cannot_move_the_leader(rig: SecuredRig, observer: tuple[RigClient, Errors]) -> None:
    watcher, errors = observer
    intruder = rig.client("observer")
    model = intruder.model(timeout=30.0)
    stamp = 1000.0 + next(_stamps)
    x, y, z = model.leader_handle_pos
    before = len(errors.items)
    intruder.session.put(intruder.keys.leader_hand, encode(LeaderHand(t=stamp, pos=(x + 0.3, y, z), grip=True)))
    intruder.session.put(intruder.keys.leader_hand, bad_hand())
    intruder.model(timeout=30.0)  # markers: queries, answered by the simulator in the order they came
    intruder.model(timeout=30.0)
    after = watcher.wait_state(timeout=30.0)
    assert [e for e in errors.items[before:] if e.key.endswith("leader/hand")] == []
    assert after.leader_stamp != stamp and not after.leader_active

    # the same message from the leader role moves the leader's hand target: the probe works
    leader = rig.client("leader")
    leader.session.put(leader.keys.leader_hand, encode(LeaderHand(t=stamp, pos=(x + 0.3, y, z), grip=True)))
    moved = watcher.wait_state(timeout=30.0, predicate=lambda s: s.leader_stamp == stamp)
    assert moved.leader_active


def test_the_leader_cannot_command_the_robot(rig: SecuredRig, observer: tuple[RigClient, Errors]) -> None:
    watcher, errors = observer
    leader = rig.client("leader")
    tick = watcher.wait_state(timeout=30.0).tick
    before = len(errors.items)
    leader.session.put(leader.keys.robot_command, bad_command(tick))
    leader_marker(leader, errors)
    refused = [e for e in errors.items[before:] if e.key.endswith("robot/command") and "expected" in e.reason]
    assert refused == []


def test_the_controller_role_commands_the_robot(rig: SecuredRig, observer: tuple[RigClient, Errors]) -> None:
    watcher, errors = observer
    controller = rig.client("controller")
    model = controller.model(timeout=30.0)
    controller.session.put(controller.keys.robot_command, bad_command(0))  # the probe above reaches the simulator
    e = errors.wait_for(f"expected {len(model.joint_names)}", timeout=30.0)
    assert e.key.endswith("robot/command")

    j = model.joint_names.index("head_1_joint")
    q = list(model.standing_q)
    q[j] = min(q[j] + 0.3, model.joint_upper[j] - 0.05)
    pub = controller.session.declare_publisher(controller.keys.robot_command)

    def settled(s: SimState) -> bool:
        pub.put(encode(RobotCommand(t=s.t, tick=s.tick, q=tuple(q))))  # answer every state, as a controller does
        return abs(s.q[j] - q[j]) < SETTLED

    reached = watcher.wait_state(timeout=120.0, predicate=settled)
    assert abs(reached.q[j] - model.standing_q[j]) > 0.3 - SETTLED

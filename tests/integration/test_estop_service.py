"""The safety stop over zenoh, against the real simulator in lockstep: `controller/estop` and
`cocarry estop [--release|--status]`, a refused `?set=`, the latch kept across a simulator reset,
and a protective stop whose cause reaches `errors/controller` and the telemetry.

The force limit is lowered to 20 N through `controller/config`, and the leader pulls a robot the
operator has stopped: its arm pulls 350 N/m × its 0.3 m lead, about 100 N, and the force falls
under 20 N only once the beam has moved 0.24 m, which the stopped robot's hands, dampers up to
the edge of their reach 0.17 m ahead, do not allow within 0.2 s. The leader then holds the beam
where it is (a stopped robot pulled on for seconds topples: `README.md`, Safety), which ends the
force and lets the operator release the stop.
"""

from __future__ import annotations

import subprocess
import threading
import time

import pytest

from protocol.client import QueryFailed, RigClient
from protocol.messages import EstopReply
from protocol.session import ZenohCfg
from protocol.vocabulary import StopCause
from services.processes import cocarry_argv
from tests.conftest import REPO, cocarry, stop

RIG = "estop"
LEAD = 0.3  # [m] how far ahead of its handle the leader's hand pulls


def estop_cli(router: str, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run(cocarry_argv("estop", "--rig", RIG, "--connect", router, *flags),
                          cwd=REPO, capture_output=True, text=True, timeout=60)


def wait_for(find, timeout: float = 30.0):
    """The first non-None `find()`, asked until `timeout` [s] (reports arrive on zenoh's thread)."""
    deadline = time.monotonic() + timeout
    while (found := find()) is None:
        if time.monotonic() > deadline:
            raise TimeoutError(f"nothing found within {timeout} s")
        time.sleep(0.05)
    return found


class Leader:
    """Re-sends the leader's hand target at 30 Hz (a target older than 250 ms goes stale)."""

    def __init__(self, client: RigClient, home: tuple[float, ...]) -> None:
        self.client, self.home, self.dx = client, home, 0.0
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.done.wait(1 / 30):
            x, y, z = self.home
            self.client.send_leader((x + self.dx, y, z), grip=True)

    def close(self) -> None:
        self.done.set()
        self.thread.join(timeout=5)


@pytest.fixture
def rig(router: str):
    sim = cocarry("sim", "--rig", RIG, "--connect", router, "--lockstep")
    controller = cocarry("controller", "--rig", RIG, "--connect", router)
    client = RigClient(RIG, ZenohCfg(connect=(router,)))
    try:
        client.wait_alive(["sim", "controller"], timeout=120)
        client.wait_telemetry(timeout=60)
        yield client, router
    finally:
        client.close()
        for p in (controller, sim):
            assert stop(p, timeout=30) == 0


def test_estop_query_cli_and_protective_stop(rig) -> None:
    client, router = rig
    errors = []
    client.on_error(errors.append)
    assert not client.estop_state().engaged
    beam_x0 = client.wait_state().beam_pos[0]

    with pytest.raises(QueryFailed, match="parameter 'set': 'maybe' is not true or false"):
        client._query(client.keys.controller_estop, EstopReply, {"set": "maybe"})
    assert not client.estop_state().engaged  # refused, nothing changed, still answering
    wait_for(lambda: next((e for e in errors if "'maybe'" in e.reason), None))

    engaged = estop_cli(router)
    assert engaged.returncode == 0 and engaged.stdout.strip() == "safety stop engaged (operator)", engaged
    tel = client.wait_telemetry(timeout=30, predicate=lambda m: m.estop)
    assert tel.estop_causes == (StopCause.OPERATOR,)
    assert estop_cli(router, "--status").stdout.strip() == "safety stop engaged (operator)"
    assert client.reset()  # a reset releases no stop: the controller re-initialised on the new ticks keeps it
    after = client.wait_telemetry(timeout=30, predicate=lambda m: m.tick < tel.tick)
    assert after.estop and after.estop_causes == (StopCause.OPERATOR,)
    beam_x0 = client.wait_state().beam_pos[0]

    assert client.set_config(F_limit=20.0)["F_limit"] == 20.0
    leader = Leader(client, client.model().leader_handle_pos)
    try:
        leader.dx = LEAD  # the leader pulls the stopped robot
        report = wait_for(lambda: next((e for e in errors if "protective stop" in e.reason), None), timeout=60)
        assert report.service == "controller" and report.key.endswith("controller/estop")
        assert "above 20 N for more than 0.2 s" in report.reason
        tel = client.wait_telemetry(timeout=30, predicate=lambda m: StopCause.FORCE in m.estop_causes)
        assert tel.estop_causes == (StopCause.OPERATOR, StopCause.FORCE)

        def release_once_the_leader_holds_the_beam() -> subprocess.CompletedProcess | None:
            leader.dx = client.wait_state().beam_pos[0] - beam_x0  # where the beam is now
            client.wait_state(timeout=60, predicate=lambda s: abs(s.leader_force[0]) < 5.0
                              and abs(s.beam_vel[0]) < 0.02)
            done = estop_cli(router, "--release")  # refused (status 1) if the beam moved on meanwhile
            return done if done.returncode == 0 else None

        released = wait_for(release_once_the_leader_holds_the_beam, timeout=120)
        assert released.stdout.strip() == "safety stop released", released
        tel = client.wait_telemetry(timeout=30, predicate=lambda m: not m.estop)
        assert tel.estop_causes == ()
        assert not client.wait_state(timeout=30).fallen
    finally:
        leader.close()

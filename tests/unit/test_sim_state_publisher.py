"""The simulator service's state publisher: every state, in order, whichever thread publishes."""

from __future__ import annotations

import logging
import threading

import pytest

from protocol.codec import decode
from protocol.messages import SimState
from services.simulator import StatePublisher
from sim import Simulator


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


@pytest.mark.parametrize("threaded", [True, False], ids=["threaded", "inline"])
def test_every_state_is_published_in_order_with_its_own_values(sim: Simulator, threaded: bool) -> None:
    sim.reset()
    sent: list[bytes] = []
    publisher = StatePublisher(sim, sent.append, logging.getLogger("test"), threaded=threaded, max_pending=2)
    expected = []
    for _ in range(50):
        sim.step_control()
        expected.append(sim.state())
        publisher.submit(sim.snapshot(), leader_stamp=1.5, paused=False, lockstep=not threaded)
    publisher.close()
    got = [decode("k", SimState, b) for b in sent]
    assert [m.tick for m in got] == [s.tick for s in expected]
    for m, s in zip(got, expected, strict=True):
        assert m.q == tuple(s.q) and m.wrench_left == tuple(s.wrench_left) and m.t == s.t
        assert m.leader_stamp == 1.5 and m.lockstep is (not threaded)


def test_a_failing_put_is_logged_and_publishing_goes_on(sim: Simulator, caplog) -> None:
    sim.reset()
    sent: list[bytes] = []
    calls = threading.local()

    def put(payload: bytes) -> None:
        calls.n = getattr(calls, "n", 0) + 1
        if calls.n == 2:
            raise RuntimeError("zenoh session closed")
        sent.append(payload)

    publisher = StatePublisher(sim, put, logging.getLogger("test"), threaded=True)
    with caplog.at_level(logging.ERROR):
        for _ in range(5):
            sim.step_control()
            publisher.submit(sim.snapshot(), 0.0, False, False)
        publisher.close()
    assert [decode("k", SimState, b).tick for b in sent] == [1, 3, 4, 5]
    assert "publishing sim/state failed" in caplog.text


def test_flush_returns_once_every_submitted_state_is_out(sim: Simulator) -> None:
    sim.reset()
    sent: list[bytes] = []
    gate = threading.Event()

    def slow_put(payload: bytes) -> None:
        gate.wait(5.0)
        sent.append(payload)

    publisher = StatePublisher(sim, slow_put, logging.getLogger("test"), threaded=True)
    for _ in range(3):
        sim.step_control()
        publisher.submit(sim.snapshot(), 0.0, False, False)
    assert len(sent) == 0
    threading.Timer(0.05, gate.set).start()
    publisher.flush()
    assert len(sent) == 3
    publisher.close()

"""Bad input on every key the UI reads through its `RigClient`: `sim/state`,
`controller/telemetry` and `errors/*`, 10 000 drawn payloads each.

Each goes down the client's own path (`RigClient._receive`, what its zenoh callback runs): a
refused payload raises nothing into zenoh's thread, is counted in `rejected` with the key and
the reason kept in `last_rejection` (the UI reports both, once a second, on `errors/ui`), and
neither replaces the stream's latest message nor reaches the UI's callbacks.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from hypothesis import given

from protocol.client import RigClient
from protocol.messages import ControllerTelemetry, ErrorReport, Message, SimState
from protocol.session import ZenohCfg, close_session, open_session
from protocol.vocabulary import FsmState, Mode
from tests.property.payloads import FUZZ, Bad, bad_payloads

STATE = SimState(t=1.0, tick=200, base_pos=(0.0, 0.0, 1.0), base_quat=(1.0, 0.0, 0.0, 0.0), q=(0.1,) * 32,
                 dq=(0.0,) * 32, beam_pos=(0.6, 0.0, 0.9), beam_quat=(1.0, 0.0, 0.0, 0.0), beam_vel=(0.0,) * 6,
                 wrench_left=(1.0,) * 6, wrench_right=(-1.0,) * 6, leader_force=(0.0, 0.0, 50.0),
                 leader_target=(1.5, 0.0, 0.9), leader_active=True, feet_contact=(True, True), fallen=False)
TELEMETRY = ControllerTelemetry(t=1.0, tick=200, mode=Mode.FOLLOWER, fsm=FsmState.TV, x=0.1, x_d=0.1, x_0=0.1, X=0.0,
                                xdot=0.01, v_d=0.0, V=0.2, F=1.0, F_passive=-0.8, cycle_ms=1.5)
REPORT = ErrorReport(t=1.0, service="sim", key="cocarry/fuzzui/robot/command", reason="field 'q': expected a list")


@pytest.fixture(scope="module")
def client() -> Iterator[RigClient]:
    session = open_session(ZenohCfg(mode="peer", connect=(), listen=()))
    c = RigClient("fuzzui", session=session)
    try:
        yield c
    finally:
        c.close()
        close_session(session)


@pytest.mark.parametrize("valid", [STATE, TELEMETRY, REPORT], ids=lambda m: type(m).__name__)
def test_refused_payloads_reach_no_callback(client: RigClient, valid: Message) -> None:
    key = {SimState: client.keys.sim_state, ControllerTelemetry: client.keys.controller_telemetry,
           ErrorReport: client.keys.errors("*")}[type(valid)]
    stream = client._stream(key, type(valid))
    seen: list[Message] = []
    stream.callbacks.append(seen.append)

    @FUZZ
    @given(bad_payloads(valid))
    def check(bad: Bad) -> None:
        latest, count, rejected, n_seen = stream.latest, stream.count, client.rejected, len(seen)
        client._receive(key, type(valid), stream, bad.payload)
        if client.rejected == rejected:  # a valid message: the latest, and handed on
            assert stream.count == count + 1 and seen[-1] is stream.latest
            return
        assert client.rejected == rejected + 1 and client.last_rejection is not None
        assert client.last_rejection.key == key
        assert (stream.latest, stream.count, len(seen)) == (latest, count, n_seen), bad
        if bad.field is not None:
            assert client.last_rejection.field.startswith(bad.field), (client.last_rejection, bad)

    check()

"""Bad input through real zenoh: a few hundred of the property tests' payloads (those the codec
refuses) put on `robot/command` and `leader/hand` of a real-time `cocarry sim`, and bad queries
on its queryables. The 10 000 per key run in-process (tests/property/); here the question is the
wire: the simulator keeps stepping with the robot standing where it stood, every bad query gets
an error reply and none a good one, and `errors/sim` says how many more came than it reported.
"""

from __future__ import annotations

import math

import pytest
import zenoh
from hypothesis import given, settings

from protocol.client import QueryFailed, RigClient
from protocol.codec import ProtocolError, decode
from protocol.messages import LeaderHand, Message, RobotCommand
from tests.conftest import Errors, sim_service
from tests.property.payloads import FUZZ, Bad, bad_payloads

OVER_ZENOH = settings(FUZZ, max_examples=300)


def refused_by_the_codec(key: str, cls: type, bad: Bad) -> bool:
    try:
        decode(key, cls, bad.payload)
    except ProtocolError:
        return True
    return False


def send_bad(pub: zenoh.Publisher, key: str, valid: Message) -> None:
    """Put `OVER_ZENOH` payloads drawn for `valid`'s key, those the codec refuses, on `pub`."""
    cls = type(valid)

    @OVER_ZENOH
    @given(bad_payloads(valid).filter(lambda b: refused_by_the_codec(key, cls, b)))
    def send(bad: Bad) -> None:
        pub.put(bad.payload)

    send()
    pub.undeclare()


@pytest.fixture
def sim(router: str):
    with sim_service(router, "fuzzwire") as client:
        yield client


def test_bad_payloads_over_zenoh_leave_the_robot_standing_and_are_counted(sim: RigClient) -> None:
    client = sim
    errors = Errors(client)
    model = client.model()
    before = client.wait_state()
    keys = client.keys
    for key, valid in ((keys.robot_command, RobotCommand(t=1.0, tick=before.tick, q=model.standing_q)),
                       (keys.leader_hand, LeaderHand(t=1.0, pos=model.leader_handle_pos, grip=True))):
        send_bad(client.session.declare_publisher(key), key, valid)
    for selector in ("sim/reset?now=please", "sim/pause?set=maybe", "sim/model?x=1"):
        with pytest.raises(QueryFailed, match="parameter"):
            client._query(keys.key(selector), RobotCommand, timeout=5.0)
    errors.wait_for("more refused on this key")  # once its second is up, even with nothing after it
    after = client.wait_state(predicate=lambda s: s.tick > before.tick + 100)
    assert not after.fallen and not after.paused
    assert after.tick > before.tick  # no reset: ticks went on
    # none of it reached the physics: the robot stands where it stood, the leader's hand never moved
    assert math.dist(after.base_pos, before.base_pos) < 0.01
    assert not after.leader_active

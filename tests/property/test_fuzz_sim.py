"""Bad input on every key the simulator service reads: `robot/command`, `leader/hand` and the
`sim/model`, `sim/reset` and `sim/pause` queries, 10 000 drawn inputs each.

Each one goes down the service's own path (`_apply_newest_command`, `_apply_leader_inputs`,
`_answer_query`: decode, validate, apply) on one real `SimService`, its zenoh session a peer on
nothing. An input is either applied (a draw that happens to be valid) or refused; a refusal
raises nothing, leaves the rig as it was (the physics, the targets in force, the leader's hand,
the pause, the command watchdog's clock: a refused command is no command), counts once on its
key with a text that names the field it targets, and a refused query gets an error reply that a
receiver can decode.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.codec import decode, encode
from protocol.messages import MAX_STRING_LEN, ErrorReport, LeaderHand, RobotCommand
from protocol.session import ZenohCfg
from services.runtime import QUERIES_PER_TICK, Received
from services.simulator import SimService, SimServiceCfg
from tests.property.payloads import FUZZ, PAYLOADS, Bad, FakeQuery, bad_payloads, parameters

ISOLATED = ZenohCfg(mode="peer", connect=(), listen=())


@pytest.fixture(scope="module")
def service() -> Iterator[SimService]:
    svc = SimService(SimServiceCfg(rig="fuzz"), ISOLATED, logging.getLogger("fuzz.sim"))
    for _ in range(20):  # a few ticks in, so that the state is not the one a reset gives
        svc._step()
    try:
        yield svc
    finally:
        svc.close()


def fingerprint(s: SimService) -> tuple[Any, ...]:
    """Everything a refused input must leave as it was."""
    sim, d = s.sim, s.sim.data
    leader = sim.leader
    return (sim.tick, float(d.time), d.qpos.tobytes(), d.qvel.tobytes(), d.ctrl.tobytes(), sim.q_target.tobytes(),
            leader.p_ref, leader.p_hand, leader.v_hand, leader.grip, leader.active, s.paused, s.leader_stamp,
            s.leader_last_wall, s.leader_lockstep, s.leader_answered, s.command_last_t, s.holding, s.commanded)


def check_refused(s: SimService, key: str, before: tuple[Any, ...], refused_before: int, bad: Bad) -> None:
    assert fingerprint(s) == before, f"a refused input changed the rig: {bad}"
    assert s.svc.limiter.refused[key] == refused_before + 1, bad
    text = s.svc.last_refusal
    assert text and len(text) < 2 * MAX_STRING_LEN, bad
    if bad.field is not None:
        named = (f"'{bad.field}", "q_target", "leader target pos")  # the codec's, or the simulator's own words
        assert any(n in text for n in named), (text, bad)


def command_payloads(s: SimService) -> st.SearchStrategy[Bad]:
    return bad_payloads(RobotCommand(t=1.0, tick=s.sim.tick, q=s.model_msg.standing_q))


def test_refused_commands_change_nothing_and_do_not_feed_the_watchdog(service: SimService) -> None:
    key = service.svc.keys.robot_command

    @FUZZ
    @given(command_payloads(service), st.booleans())
    def check(bad: Bad, lockstep: bool) -> None:
        before, refused = fingerprint(service), service.svc.limiter.refused[key]
        item = Received(key, bad.payload, time.monotonic() + 1.0)  # later than any command before it
        expected_tick = service.sim.tick if lockstep else None
        if service._apply_newest_command([item], expected_tick):
            decode(key, RobotCommand, bad.payload)  # applied: it was a valid command
            return
        if service.svc.limiter.refused[key] == refused:  # valid, but it answers another tick: dropped
            tick = decode(key, RobotCommand, bad.payload).tick
            # lockstep applies only the answer to this tick; neither mode a tick not reached yet
            assert (lockstep and tick != service.sim.tick) or tick > service.sim.tick
            assert fingerprint(service) == before
            return
        check_refused(service, key, before, refused, bad)

    check()


def test_garbage_after_a_command_does_not_displace_it(service: SimService) -> None:
    """A flood between two ticks: the newest valid command is applied, whatever came after it."""
    key = service.svc.keys.robot_command
    q = service.model_msg.standing_q

    @settings(FUZZ, max_examples=1_000)  # a property of the order of arrival, not of each payload
    @given(st.lists(command_payloads(service), min_size=1, max_size=5))
    def check(garbage: list[Bad]) -> None:
        now = time.monotonic()
        good = Received(key, encode(RobotCommand(t=1.0, tick=service.sim.tick, q=q)), now)
        after = [Received(key, b.payload, now) for b in garbage]
        service.command_last_t = -1.0
        assert service._apply_newest_command([good, *after], service.sim.tick)
        assert service.command_last_t == float(service.sim.data.time)  # the watchdog fed by the good one

    check()


def test_refused_leader_targets_change_nothing(service: SimService) -> None:
    key = service.svc.keys.leader_hand
    x, y, z = service.model_msg.leader_handle_pos

    @FUZZ
    @given(bad_payloads(LeaderHand(t=1.0, pos=(x, y, z), grip=True)))
    def check(bad: Bad) -> None:
        before, refused = fingerprint(service), service.svc.limiter.refused[key]
        now = service.leader_last_wall if service.leader_last_wall is not None else time.monotonic()
        service.leader_inbox.put(Received(key, bad.payload, now))
        service._apply_leader_inputs(now)
        if service.svc.limiter.refused[key] == refused:
            decode(key, LeaderHand, bad.payload)  # applied: it was a valid target
            return
        check_refused(service, key, before, refused, bad)

    check()


@pytest.mark.parametrize("suffix", ["sim/model", "sim/reset", "sim/pause"])
def test_refused_queries_change_nothing_and_get_an_error_reply(service: SimService, suffix: str) -> None:
    key = service.svc.keys.key(suffix)

    @FUZZ
    @given(parameters(), PAYLOADS)
    def check(params: str, payload: bytes | None) -> None:
        before, refused = fingerprint(service), service.svc.limiter.refused[key]
        query = FakeQuery.of(key, params, payload)
        service._answer_query(query)  # type: ignore[arg-type]
        assert query.dropped and len(query.replies) + len(query.errors) == 1, (params, payload)
        if query.replies:
            return  # a valid query (a reset, a pause or a resume among them)
        assert fingerprint(service) == before, (params, payload)
        assert service.svc.limiter.refused[key] == refused + 1
        report = decode(key, ErrorReport, query.errors[0])  # a receiver can read why
        assert report.reason and report.key == key

    check()


class Waiting:
    """Queries waiting, as a `QueryInbox` holds them."""

    def __init__(self, queries: list[FakeQuery]) -> None:
        self.queries = queries

    def drain(self) -> list[FakeQuery]:
        out, self.queries = self.queries, []
        return out


def test_a_tick_answers_a_bounded_number_of_queries_and_drops_the_rest_reported(service: SimService) -> None:
    key = service.svc.keys.sim_pause
    waiting = [FakeQuery.of(key, "set=maybe") for _ in range(3 * QUERIES_PER_TICK)]
    refused = service.svc.limiter.refused[key]
    taken = service.svc.take_queries(Waiting(waiting))  # type: ignore[arg-type]
    assert taken == waiting[:QUERIES_PER_TICK]  # the oldest, answered this tick
    dropped = waiting[QUERIES_PER_TICK:]
    assert all(q.dropped and not q.replies and not q.errors for q in dropped)  # their queriers see no reply
    assert service.svc.limiter.refused[key] == refused + len(dropped)
    assert f"more than {QUERIES_PER_TICK} queries in one tick" in service.svc.last_refusal


@pytest.mark.parametrize("suffix", ["sim/*", "sim/**", "**"])
def test_a_wildcard_query_resets_nothing_and_is_told_which_keys_are_answered(service: SimService,
                                                                            suffix: str) -> None:
    key = service.svc.keys.key(suffix)
    before = fingerprint(service)
    query = FakeQuery.of(key, "")
    service._answer_query(query)  # type: ignore[arg-type]
    assert query.dropped and not query.replies and len(query.errors) == 1
    assert fingerprint(service) == before
    report = decode(key, ErrorReport, query.errors[0])
    assert "sim/reset" in report.reason and "not answered" in report.reason

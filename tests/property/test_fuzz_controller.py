"""Bad input on every key the controller service reads: `sim/state` and the `controller/mode`,
`controller/config` and `controller/plan` queries, 10 000 drawn inputs each.

Each one goes down the service's own path (`_newest_state`, `_answer_query`: decode, validate,
apply) on one real `ControllerService` whose core runs on the real simulator's model and
state (both services' zenoh sessions are peers on nothing). A refusal raises nothing, leaves
the controller as it was (its mode, gains, plan, the tick it last answered, its core), counts
once on its key with a text a receiver can decode, and a refused query gets an error reply.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import given

from control.carry import CarryCfg, params
from protocol.codec import decode, encode
from protocol.messages import ErrorReport, Plan, Primitive, SimState
from protocol.session import ZenohCfg
from protocol.vocabulary import PrimitiveKind
from services.controller import ControllerService
from services.runtime import Received
from services.simulator import SimService, SimServiceCfg, state_message
from tests.property.payloads import FUZZ, PAYLOADS, Bad, FakeQuery, bad_payloads, parameters

ISOLATED = ZenohCfg(mode="peer", connect=(), listen=())


@pytest.fixture(scope="module")
def rig() -> Iterator[tuple[ControllerService, SimState]]:
    """A controller that has answered a first state of the real simulator, and that state."""
    sim = SimService(SimServiceCfg(rig="fuzzctl"), ISOLATED, logging.getLogger("fuzz.sim"))
    ctl = ControllerService("fuzzctl", ISOLATED, CarryCfg(), logging.getLogger("fuzz.controller"))
    try:
        for _ in range(20):  # past tick 0, which makes a controller fetch the model over zenoh
            sim._step()
        state = state_message(sim.sim.state(), 0.0, False, False)
        ctl.model = sim.model_msg
        ctl._answer_state(state)
        assert ctl.core is not None and ctl.last_tick == state.tick
        yield ctl, state
    finally:
        ctl.close()
        sim.close()


def fingerprint(c: ControllerService) -> tuple[Any, ...]:
    """Everything a refused input must leave as it was."""
    core = c.core
    assert core is not None
    return (c.mode, c.cfg, c.plan, c.last_tick, c.t_sim, id(core), core.cfg, core.mode, id(core.admittance.planner),
            core._plan)


def test_refused_states_change_nothing(rig: tuple[ControllerService, SimState]) -> None:
    ctl, state = rig
    key = ctl.svc.keys.sim_state

    @FUZZ
    @given(bad_payloads(state))
    def check(bad: Bad) -> None:
        before, refused = fingerprint(ctl), ctl.svc.limiter.refused[key]
        got = ctl._newest_state([Received(key, bad.payload, 0.0)])
        if got is not None:
            assert got == decode(key, SimState, bad.payload)  # a valid state: the controller would answer it
            return
        assert fingerprint(ctl) == before, bad
        assert ctl.svc.limiter.refused[key] == refused + 1, bad
        if bad.field is not None:
            assert f"'{bad.field}" in ctl.svc.last_refusal, (ctl.svc.last_refusal, bad)

    check()


def check_query(ctl: ControllerService, key: str, params: str, payload: bytes | None) -> bool:
    """Answer one query; True if it was accepted. A refused one changed nothing and says why."""
    before, refused = fingerprint(ctl), ctl.svc.limiter.refused[key]
    query = FakeQuery.of(key, params, payload)
    ctl._answer_query(query, ctl.t_sim)  # type: ignore[arg-type]
    assert query.dropped and len(query.replies) + len(query.errors) == 1, (params, payload)
    if query.replies:
        return True
    assert fingerprint(ctl) == before, (params, payload)
    assert ctl.svc.limiter.refused[key] == refused + 1
    report = decode(key, ErrorReport, query.errors[0])  # a receiver can read why
    assert report.reason and report.key == key
    return False


@pytest.mark.parametrize("suffix", ["controller/mode", "controller/config"])
def test_refused_mode_and_config_queries_change_nothing(rig: tuple[ControllerService, SimState], suffix: str) -> None:
    ctl, _ = rig
    key = ctl.svc.keys.key(suffix)
    names = tuple(params(CarryCfg()))[:: 3] + ("carry.mode", "walk.v_max")  # some real ones, live or not

    @FUZZ
    @given(parameters(names), PAYLOADS)
    def check(params: str, payload: bytes | None) -> None:
        check_query(ctl, key, params, payload)

    check()


def test_refused_plans_change_nothing(rig: tuple[ControllerService, SimState]) -> None:
    ctl, _ = rig
    key = ctl.svc.keys.controller_plan
    plan = Plan(t=1.0, primitives=(Primitive(PrimitiveKind.CHANGE, 0.1, 1.0), Primitive(PrimitiveKind.STAY, 0.1, 2.0)))

    @FUZZ
    @given(bad_payloads(plan))  # its parameters are checked as the mode's are
    def check(bad: Bad) -> None:
        if check_query(ctl, key, "", bad.payload):
            assert decode(key, Plan, bad.payload).primitives  # accepted: a valid plan

    check()
    ctl.cfg = CarryCfg()  # the config test may have narrowed the primitives' limits
    assert ctl.core is not None
    ctl.core.set_cfg(ctl.cfg)
    assert check_query(ctl, key, "", encode(plan))  # and a valid plan still goes through


@pytest.mark.parametrize("suffix", ["controller/*", "controller/**", "**"])
def test_a_wildcard_query_changes_nothing_and_is_told_which_keys_are_answered(
        rig: tuple[ControllerService, SimState], suffix: str) -> None:
    ctl, _ = rig
    key = ctl.svc.keys.key(suffix)
    assert not check_query(ctl, key, "set=passive", None)
    assert "controller/mode" in ctl.svc.last_refusal and "not answered" in ctl.svc.last_refusal

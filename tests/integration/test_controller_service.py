"""The controller service over zenoh, against the real simulator in lockstep: its queryables,
refusals on errors/controller, a simulator reset, and its own restart."""

from __future__ import annotations

import pytest

from protocol.client import QueryFailed, RigClient
from protocol.session import ZenohCfg
from tests.conftest import cocarry, stop


@pytest.fixture
def rig(router: str):
    """A lockstep simulator and a controller on a fresh rig; yields (client, router endpoint)."""
    sim = cocarry("sim", "--rig", "ctl", "--connect", router, "--lockstep")
    controller = cocarry("controller", "--rig", "ctl", "--connect", router)
    client = RigClient("ctl", ZenohCfg(connect=(router,)))
    procs = {"controller": controller}
    try:
        client.wait_alive(["sim", "controller"], timeout=120)
        client.wait_telemetry(timeout=60)
        yield client, router, procs
    finally:
        client.close()
        for p in (procs["controller"], sim):
            assert stop(p, timeout=30) == 0


def test_mode_and_config_queries_switch_and_validate(rig) -> None:
    client, _, _ = rig
    errors = []
    client.on_error(errors.append)
    assert client.mode() == "follower"
    assert client.set_mode("passive") == "passive"
    assert client.wait_telemetry(predicate=lambda m: m.mode == "passive").mode == "passive"
    with pytest.raises(QueryFailed, match="'dancing' is not one of follower"):
        client.set_mode("dancing")
    assert client.mode() == "passive"  # a refused switch changes nothing

    params = client.set_config(k_xy=50.0, V_default=0.15)
    assert params["k_xy"] == 50.0 and params["V_default"] == 0.15
    with pytest.raises(QueryFailed, match="k_xy"):
        client.set_config(k_xy=-1.0)
    assert client.config()["k_xy"] == 50.0
    assert any(e.service == "controller" and "k_xy" in e.reason for e in errors)


def test_standalone_plan_drives_the_desired_velocity(rig) -> None:
    client, _, _ = rig
    reply = client.send_plan([("change", 0.05, 1.0), ("stay", 0.05, 1.0), ("change", 0.0, 1.0)])
    assert reply.ok and reply.n == 3 and reply.duration == pytest.approx(3.0)
    assert client.set_mode("standalone") == "standalone"
    moving = client.wait_telemetry(timeout=30, predicate=lambda m: m.mode == "standalone" and m.V > 0.04)
    assert moving.v_d > 0.0
    with pytest.raises(QueryFailed, match="V"):
        client.send_plan([("change", 9.0, 1.0)])


def test_controller_reinitialises_after_a_sim_reset_and_after_its_own_restart(rig) -> None:
    client, router, procs = rig
    before = client.wait_telemetry(predicate=lambda m: m.tick > 100, timeout=60)
    assert client.reset()
    after = client.wait_telemetry(predicate=lambda m: m.tick < before.tick, timeout=30)
    # it answers the new ticks: lockstep moves on only when the controller answers
    client.wait_state(predicate=lambda s: s.tick > after.tick + 50, timeout=60)

    last = client.wait_state()
    assert stop(procs["controller"], timeout=30) == 0
    procs["controller"] = cocarry("controller", "--rig", "ctl", "--connect", router)
    resumed = client.wait_telemetry(timeout=120, predicate=lambda m: m.tick >= last.tick)
    state = client.wait_state(predicate=lambda s: s.tick > resumed.tick + 50, timeout=60)
    assert not state.fallen


def test_a_reset_before_the_first_step_is_a_new_run_the_controller_answers_again(rig) -> None:
    # paused, the simulator does not step: after a reset the controller's last answer is for
    # tick 0, and the next reset's tick 0 looks the same but for `resets`; a controller that
    # took it for a republished state left the new run without its tick-0 command and telemetry
    client, _, _ = rig
    assert client.pause(True)
    assert client.reset()
    first = client.wait_state(predicate=lambda s: s.tick == 0 and s.paused, timeout=30)
    client.wait_telemetry(predicate=lambda m: m.tick == 0, timeout=30)
    assert client.reset()
    again = client.wait_state(predicate=lambda s: s.resets > first.resets, timeout=30)
    assert again.tick == 0
    client.wait_telemetry(predicate=lambda m: m.tick == 0, timeout=30)  # answered afresh
    assert not client.pause(False)
    assert not client.wait_state(predicate=lambda s: s.tick > 50, timeout=60).fallen

"""The controller's core keeps the simulator's clock when it answers only some states.

A loaded real-time rig answers only the newest `sim/state` it finds (`services.controller`), so
the physics runs 2 or 3 control ticks between two answers, on the last command. The same
Simulator + CarryController loop as `test_closed_loop_inprocess`, with the 1 m minimum-jerk
leader (peak 0.2 m/s), answers every 2nd state, or 2 of every 3 (the 68% a flooded rig
answered). The walk pattern must keep the simulator's time (its clock may not
fall behind the physics, or the commanded gait stops matching the body's dynamics, and the
robot falls), so the walker's time minus the state's time stays what it was at the first tick,
to rounding (1 µs against a 5 ms tick). Bounds as in `test_closed_loop_inprocess`: the trunk tilt
that keeps the CoM (0.85 m high) over the sole (0.10 m half length) is atan(0.10/0.85); the
body goes forward with the beam within the arms' reach; the leader's force stays under twice the
passive damper's b·V at the peak speed (the proactive follower's peak bound there).
"""

from __future__ import annotations

import itertools
import logging
import math

import numpy as np
import pytest

from control.carry import CarryCfg, CarryController
from protocol.session import ZenohCfg
from services.controller import ControllerService
from services.simulator import SimService, SimServiceCfg, state_message
from sim import Simulator
from tools.profiles import ProfileOpts, minjerk

V_PEAK, DIST = 0.2, 1.0  # [m/s], [m]
PROFILE = minjerk(ProfileOpts(distance=DIST, speed=V_PEAK, hold_start=1.0, hold_mid=3.0, hold_end=3.0))
T_BACK = 1.0 + PROFILE.move_time + 3.0  # [s] when the leader starts back


def tilt_deg(q) -> float:
    _, x, y, _ = q
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))


# physics ticks between two answered states, in turn
@pytest.fixture(scope="module", params=[(2,), (1, 2)], ids=["every-2nd", "2-of-3"])
def skipping(request) -> dict:
    sim = Simulator()
    info = sim.model_info()
    state = sim.state()
    cc = CarryController(CarryCfg(), info, state, sim.description.urdf_path)
    p0 = np.array(info.leader_handle_pos)
    n_ticks = round(PROFILE.duration / info.dt_control)
    offsets, t, base, tilt, F, walking = [], [], [], [], [], []
    skips = itertools.cycle(request.param)
    while state.tick < n_ticks and not state.fallen:
        out = cc.step(state)
        offsets.append(cc.walker.t - state.t)
        walking.append(out.telemetry.walking)
        sim.apply_command(out.q_target)
        cc.do_pending_work()
        for _ in range(next(skips)):  # the states the loaded controller never sees
            sim.set_leader_target(p0 + np.array(PROFILE.offset(state.t)))
            sim.step_control()
            state = sim.state()
            t.append(state.t)
            base.append(state.base_pos[0])
            tilt.append(tilt_deg(state.base_quat))
            F.append(np.linalg.norm(state.leader_force[:2]))
            if state.fallen:
                break
    return dict(offsets=np.array(offsets), t=np.array(t), base=np.array(base), tilt=np.array(tilt),
                F=np.array(F), walking=walking, skips=request.param, fallen=state.fallen, dt=info.dt_control,
                cfg=cc.cfg)


def test_the_walker_keeps_the_simulators_time(skipping):
    offsets = skipping["offsets"]
    assert len(offsets) > 100
    np.testing.assert_allclose(offsets, offsets[0], atol=1e-6)
    assert abs(offsets[0] - skipping["dt"]) < 1e-9  # the first tick's, as when every state is answered


def test_answering_every_2nd_or_3rd_state_carries_forward_and_back_without_falling(skipping):
    r = skipping
    assert not r["fallen"], f"fell at t = {r['t'][-1]:.2f} s"
    assert r["t"][-1] >= PROFILE.duration - 0.02
    assert any(r["walking"])
    assert r["tilt"].max() < math.degrees(math.atan(0.10 / 0.85))
    reach = r["cfg"].walk
    x_fwd = r["base"][np.searchsorted(r["t"], T_BACK)] - r["base"][0]
    assert DIST - reach.reach_forward - reach.reach_backward < x_fwd < DIST + reach.reach_backward
    assert abs(r["base"][-1] - r["base"][0]) < reach.reach_forward + reach.reach_backward
    b = r["cfg"].controller.admittance.b_xy
    print(f"\nphysics ticks per answer {r['skips']}: leader |F_xy| peak {r['F'].max():.1f} N, forward {x_fwd:.2f} m")
    assert r["F"].max() < 2 * b * V_PEAK


def test_a_state_not_after_the_last_one_stepped_is_refused():
    """A republished state (the same tick) or an older one would run the core's clock backwards:
    refused, the core unchanged (the service skips the one and starts a new core on the other)."""
    sim = Simulator()
    dt = sim.model_info().dt_control
    first = sim.state()
    cc = CarryController(CarryCfg(), sim.model_info(), first, sim.description.urdf_path)
    cc.step(first)
    sim.step_control()
    sim.step_control()
    third = sim.state()
    cc.step(third)  # two ticks later: the walker jumps two ticks
    assert cc.walker.k == 3 and cc.walker.t == pytest.approx(third.t + dt, abs=1e-9)
    for stale in (third, first):
        with pytest.raises(ValueError, match=f"tick {stale.tick}"):
            cc.step(stale)
    assert cc.walker.k == 3


@pytest.fixture(scope="module")
def service():
    """A controller service and a simulator service on nothing (their zenoh sessions are peers
    that connect nowhere), the states handed to the controller's own path directly."""
    isolated = ZenohCfg(mode="peer", connect=(), listen=())
    sim = SimService(SimServiceCfg(rig="skipped"), isolated, logging.getLogger("skipped.sim"))
    ctl = ControllerService("skipped", isolated, CarryCfg(), logging.getLogger("skipped.controller"))
    ctl.model = sim.model_msg
    try:
        yield ctl, sim
    finally:
        ctl.close()
        sim.close()


def test_the_service_jumps_a_short_gap_and_takes_a_stalled_robot_over_afresh(service):
    """A gap under `takeover_gap` is one step of the same core over every tick elapsed; a longer
    one (the simulator's watchdog has begun to take the legs to standing) a new core that takes
    the robot over from the state it finds."""
    ctl, sim = service
    dt = sim.model_msg.dt_control

    def answer_after(ticks: int):
        for _ in range(ticks):
            sim._step()
        state = state_message(sim.sim.state(), 0.0, False, False)
        ctl._answer_state(state)
        assert ctl.last_tick == state.tick
        return state

    first = answer_after(20)
    core = ctl.core
    assert core is not None
    offset = core.walker.t - first.t
    short = answer_after(round(0.5 * ctl.service_cfg.takeover_gap / dt))
    assert ctl.core is core and core.walker.t - short.t == pytest.approx(offset, abs=1e-9)
    answer_after(round(2 * ctl.service_cfg.takeover_gap / dt))
    assert ctl.core is not core and ctl.core is not None and ctl.core.walker.k == 1

"""The carrying controller in one process with its commands applied late: Simulator +
CarryController, the paper task (1.5 m forward at 0.15 m/s, straight back).

A loaded rig, or a controller on another machine, answers every `sim/state` but its command
reaches the servos some ticks after the state it answers: the wrist forces it reads are that old
when its hand targets act. The hands' admittance closes a force loop through the beam, and with
the rendered inertia below the one the hands carry (the paper's m, the robot's share: along the
beam the hands accelerate all of it) that delay makes the loop ring: measured, 15-30 ms late the
leader's peak went from 12 N to 48-62 N and 40 ms late the follower fell (the passive one at 30
ms). The hands render `AdmittanceCfg.inertia_factor` times the share. Bounds as in
`test_closed_loop_inprocess`: the trunk tilt that keeps the CoM (0.85 m high) over the sole
(0.10 m half length), atan(0.10/0.85) = 6.7°; the leader's peak force of a follower in the paper
task, 30 N (human dyads carry with 10-30 N; 12 N on time).
"""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest

from control.carry import CarryCfg, CarryController
from sim import Simulator
from tests.integration.test_closed_loop_inprocess import tilt_deg
from tools.profiles import ProfileOpts, paper

TILT_MAX = math.degrees(math.atan(0.10 / 0.85))  # [deg]
F_PEAK = 30.0  # [N]
PROFILE = paper(ProfileOpts())


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


def late_loop(sim: Simulator, mode: str, latency: int) -> dict:
    """Every state answered, each command applied `latency` ticks after the state it answers
    (the servos hold the last one meanwhile)."""
    sim.reset()
    info = sim.model_info()
    state = sim.state()
    cc = CarryController(CarryCfg(), info, state, sim.description.urdf_path)
    cc.set_mode(mode)
    p0 = np.array(info.leader_handle_pos)
    in_flight: collections.deque[tuple[int, int, np.ndarray]] = collections.deque()
    tilt, F = [], []
    n_ticks = round(PROFILE.duration / info.dt_control)
    while state.tick < n_ticks and not state.fallen:
        out = cc.step(state)
        cc.do_pending_work()
        in_flight.append((state.tick + latency, state.tick, out.q_target))
        while in_flight and in_flight[0][0] <= state.tick:
            _, answers, q = in_flight.popleft()
            sim.apply_command(q, answers=answers)
        sim.set_leader_target(p0 + np.array(PROFILE.offset(state.t)))
        sim.step_control()
        state = sim.state()
        tilt.append(tilt_deg(state.base_quat))
        F.append(float(np.linalg.norm(state.leader_force[:2])))
    return dict(t=state.t, fallen=state.fallen, tilt=max(tilt), F=max(F))


@pytest.mark.parametrize(("mode", "latency"), [("follower", 4), ("follower", 8), ("passive", 4), ("passive", 6)],
                         ids=["follower-20ms", "follower-40ms", "passive-20ms", "passive-30ms"])
def test_the_paper_task_is_followed_with_commands_applied_late(sim, mode, latency):
    r = late_loop(sim, mode, latency)
    print(f"\n{mode}, commands {latency} ticks late: peak leader |F_xy| {r['F']:.1f} N, tilt {r['tilt']:.1f} deg")
    assert not r["fallen"], f"fell at {r['t']:.2f} s"
    assert r["t"] == pytest.approx(PROFILE.duration, abs=0.01)
    assert r["tilt"] < TILT_MAX
    assert r["F"] < F_PEAK

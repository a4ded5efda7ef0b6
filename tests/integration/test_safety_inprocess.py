"""The safety stop on the real simulator, in one process (deterministic, like lockstep): the
operator's e-stop mid-walk while the leader keeps pulling, its release, and the protective stop
on the partner's force.

Bounds from the walker and the law. The walk command falls to zero at `WalkCfg.a_max`, so from
at most v_max it is zero v_max/a_max = 0.25 s after the stop; the walker then finishes the step
it is in (at most one step period, single support 0.4 s × 1.25) and its closing step with its
end double support (another step period and startend_double_support_ratio × 0.4 s), so it stands
within 0.25 + 2 × 0.5 + 0.2 = 1.45 s. Engaged, eq. (1) has x_0 = x: F = -b·v exactly (to
rounding). A force "held longer than t_limit" is 0.2 s / 5 ms = 40 ticks above the limit, the trip
on the 41st.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from control.carry import CarryCfg, CarryController, TickOutput
from control.safety import partner_force
from protocol.vocabulary import StopCause
from sim import Simulator
from sim.config import SimCfg

V_LEAD = 0.2  # [m/s] the leader's pace, the paper's V_default
T_ENGAGE, T_LEADER_STOPS, T_RELEASE, T_RESUME = 4.0, 6.0, 8.0, 8.5  # [s]


def stand_within(cfg: CarryCfg) -> float:
    """The time [s] by which a walk the stop interrupted is closed (the module docstring)."""
    w = cfg.walk
    step = w.single_support_duration * (1.0 + w.double_support_ratio)
    return w.v_max / w.a_max + 2.0 * step + w.startend_double_support_ratio * w.single_support_duration


def leader_dx(t: float) -> float:
    """The leader walks from 1 s, does not stop when the robot does (2 s more, 0.4 m), holds, and
    walks on 1 m once the stop is released."""
    out = V_LEAD * min(max(t - 1.0, 0.0), T_LEADER_STOPS - 1.0)
    return out + V_LEAD * min(max(t - T_RESUME, 0.0), 1.0 / V_LEAD)


@dataclasses.dataclass
class Tick:
    out: TickOutput
    fallen: bool
    feet: tuple[bool, bool]
    base_x: float  # [m]
    F_partner: float  # [N] what the latch saw this tick


def run(sim: Simulator, cc: CarryController, seconds: float, dx, actions=None) -> list[Tick]:
    """Closed loop for `seconds`; `actions` maps a tick index to a call made before that tick
    (whose telemetry is the first to show it)."""
    info = sim.model_info()
    p0 = np.array(info.leader_handle_pos)
    state = sim.state()
    ticks = []
    for k in range(round(seconds / info.dt_control)):
        if actions and k in actions:
            actions[k](cc)
        sim.set_leader_target(p0 + np.array([dx(state.t), 0.0, 0.0]))
        F = np.add(state.wrench_left[:3], state.wrench_right[:3])
        F_partner = partner_force(F, cc.admittance.admittance.m, cc.cfg.controller.admittance.g)
        out = cc.step(state)
        sim.apply_command(out.q_target)
        cc.do_pending_work()
        sim.step_control()
        state = sim.state()
        ticks.append(Tick(out, state.fallen, tuple(state.feet_contact), float(state.base_pos[0]), F_partner))
        if state.fallen:
            break
    return ticks


@pytest.fixture(scope="module")
def estop_run():
    sim = Simulator()
    sim.reset()
    cc = CarryController(CarryCfg(), sim.model_info(), sim.state(), sim.description.urdf_path)
    dt = sim.model_info().dt_control
    k_engage, k_release = round(T_ENGAGE / dt), round(T_RELEASE / dt)
    ticks = run(sim, cc, 12.0, leader_dx, {k_engage: lambda c: c.estop(True), k_release: lambda c: c.estop(False)})
    return cc.cfg, ticks[:k_engage], ticks[k_engage:k_release], ticks[k_release:]


def test_an_estop_mid_walk_stands_the_robot_on_both_feet_while_the_leader_keeps_pulling(estop_run):
    cfg, before_ticks, stopped_ticks, after_ticks = estop_run
    assert not any(t.fallen for t in before_ticks + stopped_ticks + after_ticks)
    before = [t.out.telemetry for t in before_ticks]
    stopped = [(t, t.out.telemetry) for t in stopped_ticks]
    assert before[-1].walking and abs(before[-1].walk_vx) > 0.1  # it was walking when stopped
    assert all(m.estop and m.estop_causes == (StopCause.OPERATOR,) for _, m in stopped)
    assert not any(m.estop for m in before)
    # hands pure dampers: x_0 = x, F = -b·v
    assert all(abs(m.x_0 - m.x) < 1e-9 and abs(m.F - m.F_passive) < 1e-6 for _, m in stopped)
    # the walk command is zero once it has ramped down, and the walk is over soon after
    ramp = cfg.walk.v_max / cfg.walk.a_max
    assert all(m.walk_vx == 0.0 for _, m in stopped if m.t > T_ENGAGE + ramp)
    standing = [(t, m) for t, m in stopped if m.t > T_ENGAGE + stand_within(cfg)]
    assert standing and all(not m.walking and t.feet == (True, True) for t, m in standing)
    # the leader went on pulling: the hands gave way at first (dampers), then held at their reach
    assert max(m.x for _, m in stopped) - stopped[0][1].x > 0.1
    assert max(abs(m.F) for _, m in stopped) > 10.0


def test_a_release_resumes_following_from_where_the_robot_stands(estop_run):
    after = [(t, t.out.telemetry) for t in estop_run[3]]
    first = after[0][1]
    assert not first.estop and first.estop_causes == ()
    assert abs(first.x_d - first.x) < 0.01  # the plan starts from the hands: no spring force built up
    assert any(m.walking for _, m in after)
    base_at_release = after[0][0].base_x
    assert after[-1][0].base_x - base_at_release > 0.5  # it followed the leader's 1 m


def test_a_force_above_the_limit_for_longer_than_t_limit_is_a_protective_stop():
    """The leader's hand jumps 0.7 m ahead of a standing robot, with an arm that may pull up to
    400 N: the pull goes over 140 N for longer than 0.2 s (0.27 s; at 0.6 m the hands, held in
    the world against the body's sway, give way within 0.17 s). The robot then falls, stopped or not (it
    cannot take such a yank), and the next tick adds the fall to the causes."""
    cfg = SimCfg()
    sim = Simulator(dataclasses.replace(cfg, leader=dataclasses.replace(cfg.leader, max_force=400.0)))
    sim.reset()
    cc = CarryController(CarryCfg(), sim.model_info(), sim.state(), sim.description.urdf_path)
    limit, n = cc.cfg.safety.F_limit, round(cc.cfg.safety.t_limit / sim.model_info().dt_control)
    ticks = run(sim, cc, 4.0, lambda t: 0.7 if t > 1.0 else 0.0)
    trips = [(i, trip) for i, t in enumerate(ticks) for trip in t.out.diagnostics.stop.trips]
    i, trip = trips[0]
    assert trip.cause is StopCause.FORCE and f"{limit:g} N" in trip.reason
    over = [t.F_partner > limit for t in ticks]
    assert all(over[i - n:i + 1])  # held above the limit for the 41 ticks up to the trip ...
    run_start = max(j for j in range(i + 1) if not over[j]) + 1
    assert i - run_start == n  # ... and tripped on the first tick past t_limit, not later
    assert all(t.out.telemetry.estop and StopCause.FORCE in t.out.telemetry.estop_causes for t in ticks[i:])
    assert ticks[-1].fallen  # the loop ends at the fall
    fall = cc.step(sim.state()).diagnostics.stop
    assert [t.cause for t in fall.trips] == [StopCause.FALLEN] and "fallen" in fall.trips[0].reason
    assert fall.causes[0] is StopCause.FORCE and StopCause.FALLEN in fall.causes

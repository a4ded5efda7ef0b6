"""The controller lost mid-step, in one process: Simulator + SafeHold + a fresh CarryController.

What the simulator's watchdog does when `robot/command` stops (`sim.safe_hold`) and what a
restarted controller does (a new `CarryController` from the live state), without zenoh. A leader
walks the robot forward; each time the robot is in single support the controller is dropped, the
leader holds still (a person feels the robot stiffen), the watchdog holds for 1.5 s, and a new
controller takes over from the state it finds (`CarryController.take_over`). Frozen targets in
single support fall within about 1.2 s (the walk keeps the CoM between the feet, not over the
stance foot): 1.5 s of hold shows the safe posture holds. Following resumes when, after the last
takeover, the body walks what the leader moved less `LAG`: the follower trails by about a step,
1.1-1.4 s at 0.15 m/s (0.21 m), plus its walk start (half a second of a leader starting again).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.carry import CarryCfg, CarryController
from services.simulator import SimServiceCfg, safe_hold_of
from sim import Simulator
from sim.safe_hold import CAPTURE_GAIN, CaptureSteps, SafeHold, capture_stride, smoothstep

V_LEADER = 0.15  # [m/s]
HOLD = 1.5  # [s] without a controller
CUT_DELAYS = (0.05, 0.15, 0.25, 0.1)  # [s] into a single support (0.4 s long) when the controller goes
T_AFTER = 4.0  # [s] of leading after the last takeover
STANCES = ((True, False), (False, True))  # the cuts alternate between the feet
LAG = 0.3  # [m]
WALK_BEFORE_CUT = 1.6  # [s] of walking (three steps) before a cut: the robot is in its stride


def test_smoothstep_and_no_blend_on_two_feet():
    assert smoothstep(-1.0) == 0.0 and smoothstep(0.5) == 0.5 and smoothstep(2.0) == 1.0
    names = ("leg_left_1_joint", "arm_left_1_joint")
    hold = SafeHold(names, np.array([0.0, 0.0]), blend_time=0.3)
    assert not hold.begin(np.array([0.4, 0.2]), (True, True))
    assert hold.targets(1.0).tolist() == [0.4, 0.2]
    assert hold.begin(np.array([0.4, 0.2]), (False, True))
    assert hold.targets(0.0).tolist() == [0.4, 0.2]
    assert hold.targets(0.3).tolist() == [0.0, 0.2]  # the legs stand, the arm keeps its target
    delayed = SafeHold(names, np.array([0.0, 0.0]), blend_time=0.3, delay=0.2)
    assert delayed.begin(np.array([0.4, 0.2]), (True, False))
    assert delayed.targets(0.2).tolist() == [0.4, 0.2]  # a short loss is a freeze
    assert delayed.targets(0.35).tolist() == pytest.approx([0.2, 0.2])
    assert delayed.targets(0.5).tolist() == [0.0, 0.2]


def test_the_capture_stride_puts_the_feet_midpoint_on_the_capture_point():
    omega = math.sqrt(9.81 / 0.85)
    # at rest over the stance foot: no stride; moving at v: the capture point v/ω ahead, the stride twice that
    assert capture_stride((0.3, 0.1), (0.0, 0.0), (0.3, 0.1), 0.0, 0.85) == pytest.approx(0.0)
    assert capture_stride((0.3, 0.1), (0.34, 0.0), (0.3, 0.1), 0.0, 0.85) == pytest.approx(CAPTURE_GAIN * 0.34 / omega)
    # the CoM already 0.05 m behind the stance foot, walking back: a step behind
    assert capture_stride((0.25, 0.0), (-0.2, 0.0), (0.3, 0.0), 0.0, 0.85) == pytest.approx(
        CAPTURE_GAIN * (-0.05 - 0.2 / omega))
    # along the heading only: facing +y, a motion along x asks no stride
    assert capture_stride((0.0, 0.0), (0.3, 0.0), (0.0, 0.0), math.pi / 2, 0.85) == pytest.approx(0.0, abs=1e-12)


def test_a_capture_step_lifts_the_swing_foot_half_way_then_lands_it_at_the_stride():
    names = ("leg_left_1_joint", "leg_right_1_joint", "arm_left_1_joint")
    strides = np.array([-0.2, 0.0, 0.2])
    # the postures as numbers that say what they are: land = stride, lift = stride + 1 (left swing) ...
    land = {"left": np.array([[d, d, 0.0] for d in strides]), "right": np.array([[-d, -d, 0.0] for d in strides])}
    lift = {side: rows + np.array([1.0, 1.0, 0.0]) for side, rows in land.items()}
    steps = CaptureSteps(strides, land, lift)
    up, down = steps.postures("left", 0.1)  # between grid points: interpolated
    assert down.tolist() == pytest.approx([0.1, 0.1, 0.0]) and up.tolist() == pytest.approx([1.1, 1.1, 0.0])
    assert steps.postures("right", 0.5)[1].tolist() == pytest.approx([-0.2, -0.2, 0.0])  # clipped to the grid
    hold = SafeHold(names, np.zeros(3), blend_time=0.4, captures=steps)
    assert hold.begin(np.array([0.5, 0.5, 0.3]), (False, True), stride=0.1)  # the left foot swings
    assert hold.stride == pytest.approx(0.1)
    assert hold.targets(0.0).tolist() == [0.5, 0.5, 0.3]
    assert hold.targets(0.2).tolist() == pytest.approx([1.1, 1.1, 0.3])  # half-way: lifted; the arm held
    assert hold.targets(0.4).tolist() == pytest.approx([0.1, 0.1, 0.3])  # landed at the stride
    assert hold.begin(np.array([0.5, 0.5, 0.3]), (True, False), stride=-0.4)  # the right foot, clipped
    assert hold.stride == pytest.approx(-0.2) and hold.targets(1.0).tolist() == pytest.approx([0.2, 0.2, 0.3])
    # no stride (the caller could not say): the standing posture, as without capture steps
    assert hold.begin(np.array([0.5, 0.5, 0.3]), (True, False), stride=None) and hold.stride is None
    assert hold.targets(0.4).tolist() == [0.0, 0.0, 0.3]
    assert not hold.begin(np.array([0.5, 0.5, 0.3]), (True, True), stride=0.1) and hold.stride is None
    with pytest.raises(ValueError, match="increasing"):
        CaptureSteps(np.array([0.0, 0.0]), land, lift)


def test_robot_left_mid_step_without_a_controller_stands_and_a_new_controller_walks_on():
    sim = Simulator()
    info = sim.model_info()
    dt = info.dt_control
    service = SimServiceCfg()  # the simulator service's settings
    hold = safe_hold_of(service, sim)
    state = sim.state()
    cc: CarryController | None = CarryController(CarryCfg(), info, state, sim.description.urdf_path)
    p_leader = np.array(info.leader_handle_pos)
    v = 0.0
    cuts: list[tuple[bool, bool]] = []  # feet contacts when each controller went
    in_single_since: float | None = None
    walking_since: float | None = None
    down_since = 0.0
    x_after = 0.0  # leader and base position at the last takeover
    base_after = 0.0
    t_last = None
    while True:
        single = tuple(state.feet_contact) == STANCES[len(cuts) % 2]
        if cc is not None:
            walking_since = (walking_since or state.t) if cc.walker.is_walking else None
            steady = walking_since is not None and state.t - walking_since >= WALK_BEFORE_CUT
            in_single_since = (in_single_since or state.t) if single and steady else None
            if (len(cuts) < len(CUT_DELAYS) and in_single_since is not None
                    and state.t - in_single_since >= CUT_DELAYS[len(cuts)]):
                cuts.append(tuple(state.feet_contact))
                cc = None  # the controller is killed
                down_since = state.t
                hold.begin(sim.q_target, state.feet_contact, sim.capture_stride())
                in_single_since = walking_since = None
        elif state.t - down_since >= HOLD:
            cc = CarryController.take_over(CarryCfg(), info, state, sim.description.urdf_path)  # restarted
            v = 0.0
            if len(cuts) == len(CUT_DELAYS):
                t_last, x_after, base_after = state.t, p_leader[0], state.base_pos[0]
        if cc is None:
            sim.apply_command(hold.targets(state.t - down_since))
        else:
            v = min(V_LEADER, v + V_LEADER * dt)  # the leader starts again over 1 s
            p_leader[0] += v * dt
            sim.set_leader_target(p_leader)
            out = cc.step(state)
            sim.apply_command(out.q_target)
            cc.do_pending_work()
        sim.step_control()
        state = sim.state()
        assert not state.fallen, f"fell at t = {state.t:.2f} s after {len(cuts)} cuts {cuts}"
        assert state.t < 60.0, f"only {len(cuts)} cuts in 60 s: the robot stopped walking"
        if t_last is not None and state.t - t_last >= T_AFTER:
            break
    assert set(cuts) == set(STANCES), f"cuts on one foot only: {cuts}"
    leader_moved = p_leader[0] - x_after
    walked = state.base_pos[0] - base_after
    assert walked >= leader_moved - LAG, f"walked {walked:.2f} m while the leader moved {leader_moved:.2f} m"


# [m/s] brisk carrying walks, forward and back: the faster the walk, the less time a frozen stance
# leaves and the more momentum the hold must spend. 0.4 m/s is issue 13's figure and about the
# fastest the walker goes (README); back, the paper task's reversal walks at 0.25 m/s.
WALKS = {"forward-0.4": 0.4, "back-0.25": -0.25}
PHASES = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35)  # [s] into a single support (about 0.4 s long)
WATCH = 2.5  # [s] after the cut


@pytest.fixture(scope="module")
def brisk_sim() -> Simulator:
    return Simulator()


@pytest.mark.parametrize("stance", STANCES, ids=("left-stance", "right-stance"))
@pytest.mark.parametrize("phase", PHASES)
@pytest.mark.parametrize("walk", WALKS)
def test_the_safe_hold_stands_in_every_phase_of_single_support_at_a_brisk_walk(brisk_sim, walk, stance, phase):
    """The controller goes `phase` into a single support of a walk at `walk`'s speed and the
    watchdog's hold (its 50 ms, then the service's delay and capture step) must keep the robot
    up for WATCH: longer than the ~1.2 s a frozen robot takes to fall, and long enough for the
    momentum of the walk to be spent on two feet. The capture step's stride points the way the
    body walked. (Blended to the standing posture instead, 3 of the 16 cuts at 0.4 m/s fell.)"""
    sim = brisk_sim
    sim.reset()
    info = sim.model_info()
    dt = info.dt_control
    service = SimServiceCfg()
    hold = safe_hold_of(service, sim)
    V = WALKS[walk]
    state = sim.state()
    cc = CarryController(CarryCfg(), info, state, sim.description.urdf_path)
    p_leader = np.array(info.leader_handle_pos)
    v = 0.0
    walking_since = single_since = lost_at = fired_at = None
    while True:
        if lost_at is None:
            walking_since = (walking_since or state.t) if cc.walker.is_walking else None
            steady = walking_since is not None and state.t - walking_since >= WALK_BEFORE_CUT
            single_since = (single_since or state.t) if tuple(state.feet_contact) == stance and steady else None
            if single_since is not None and state.t - single_since >= phase - 1e-9:
                lost_at = state.t  # the last command was the one before: the watchdog fires 50 ms on
                q_last = sim.q_target.copy()
        if lost_at is None:
            v = min(abs(V), v + abs(V) * dt)
            p_leader[0] += np.sign(V) * v * dt
            sim.set_leader_target(p_leader)
            sim.apply_command(cc.step(state).q_target)
            cc.do_pending_work()
        elif state.t - lost_at > service.command_timeout - dt / 2:  # the watchdog's condition, in ticks
            if fired_at is None:
                fired_at = state.t
                if hold.begin(q_last, state.feet_contact, sim.capture_stride()):  # still on one foot
                    assert hold.stride is not None  # a capture step, not the standing posture
            sim.apply_command(hold.targets(state.t - fired_at))
        sim.step_control()
        state = sim.state()
        assert state.t < 30.0, f"no single support of {phase} s in 30 s of walking"
        if lost_at is not None:
            assert not state.fallen, f"fell {state.t - lost_at:.2f} s after the controller went"
            if state.t - lost_at >= WATCH:
                break

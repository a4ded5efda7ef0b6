"""The walking + whole-body IK core (control/walking.py) on the shared Talos posture.

Tolerances come from the walk itself: the planned body trails the integral of the velocity
command by about one step (the foot in the air keeps its landing spot), and one step is `v * step_period` long.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from control.walking import (
    ReachLimits,
    RobotState,
    WalkCfg,
    WalkCommand,
    WalkingController,
    clamp_reach,
    walk_velocity,
)
from robot.description import kinematics_urdf_text, load_description, urdf_joints
from sim.config import PostureCfg
from sim.posture import standing_posture

V_WALK = 0.15  # [m/s] the notes' validated walking speed


@pytest.fixture(scope="module")
def description():
    return load_description()


@pytest.fixture(scope="module")
def standing(description) -> RobotState:
    posture = standing_posture(description, PostureCfg())
    names = [j.name for j in urdf_joints(description.urdf_path)]
    return RobotState(posture.q_in(names), np.array(posture.base_pos), np.array(posture.base_quat))


def make(description, standing, cfg: WalkCfg | None = None) -> WalkingController:
    return WalkingController(cfg or WalkCfg(), standing, description.urdf_path)


def hands_at_reach(wc: WalkingController) -> np.ndarray:
    """The hands' midpoint at the nominal reach ahead of the commanded trunk (a following caller)."""
    p = wc.p_world_trunk + np.array([wc.reach.nominal, 0.0, 0.0])
    p[2] = wc.p_world_hands_target[2]
    return p


def hand_error(wc: WalkingController) -> float:
    """Largest distance between a hand's target and where the IK put it [m]."""
    targets = wc.hand_targets()
    return max(
        float(np.linalg.norm(targets[s][:3, 3] - wc.robot.get_T_world_frame(f"{s}_hand")[:3, 3]))
        for s in ("left", "right")
    )


def frames(wc: WalkingController) -> np.ndarray:
    r = wc.robot
    names = ("trunk", "left_foot", "right_foot", "left_hand", "right_hand")
    return np.array([r.get_T_world_frame(n)[:3, 3] for n in names] + [r.com_world()])


def test_standing_still_holds_the_measured_posture(description, standing):
    wc = make(description, standing)
    q0, p0 = wc.q_targets(), frames(wc)
    np.testing.assert_allclose(q0, standing.q, atol=1e-9)
    for _ in range(round(2.0 / wc.cfg.dt)):
        q = wc.step(WalkCommand())
        wc.do_pending_work()
    assert not wc.is_walking and wc.n_plans == 0
    assert np.abs(frames(wc) - p0).max() < 1e-3  # [m]
    assert np.abs(q - q0).max() < 1e-3  # [rad]


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["forward", "backward"])
def test_walk_command_moves_the_body_by_its_integral_and_stops(description, standing, sign):
    wc = make(description, standing)
    cfg = wc.cfg
    v = sign * V_WALK
    step_length = V_WALK * wc.step_period  # [m]
    x0_com, x0_trunk = wc.p_world_com_target[0], wc.p_world_trunk[0]
    integral, err_hands, x_com_end_of_cmd = 0.0, 0.0, None
    t_on, t_off, t_end = 1.0, 6.0, 12.0
    for k in range(1, round(t_end / cfg.dt) + 1):
        t = k * cfg.dt
        vx = v if t_on <= t < t_off else 0.0
        integral += vx * cfg.dt
        wc.step(WalkCommand(vx), hands_at_reach(wc))
        wc.do_pending_work()
        err_hands = max(err_hands, hand_error(wc))
        if x_com_end_of_cmd is None and t >= t_off:
            x_com_end_of_cmd = wc.p_world_com_target[0] - x0_com
    # While commanded, the body lags the integral by about one step, never leads it.
    lag = sign * (integral - x_com_end_of_cmd)
    assert -0.01 < lag < 1.5 * step_length, lag
    # Stopped, one closing step later: at rest where the command integral says, within a step.
    assert not wc.is_walking
    dx_com = wc.p_world_com_target[0] - x0_com
    dx_trunk = wc.p_world_trunk[0] - x0_trunk
    assert abs(dx_com - integral) < 0.5 * step_length, (dx_com, integral)
    assert abs(dx_trunk - integral) < 0.5 * step_length, (dx_trunk, integral)
    assert abs(wc.p_world_com_target[1]) < 0.01  # no lateral drift [m]
    feet = wc.footprints()
    assert len(feet.current) == 2 and not feet.planned
    assert all(abs(f.x - x0_com - integral) < 0.5 * step_length for f in feet.current)
    # Hands following the trunk at their nominal reach stay tracked while walking.
    assert err_hands < 0.005, err_hands
    # Standing again: the targets hold.
    q = wc.q_targets()
    for _ in range(round(0.5 / cfg.dt)):
        q_next = wc.step(WalkCommand(), hands_at_reach(wc))
    assert np.abs(q_next - q).max() < 1e-3


def test_hands_are_tracked_within_reach(description, standing):
    wc = make(description, standing)
    reach = wc.reach
    assert reach.min < reach.nominal < reach.max
    x_trunk = wc.p_world_trunk[0]
    p_home = wc.p_world_hands_target
    com0 = wc.p_world_com.copy()
    for rel_x, dz in ((reach.max, 0.0), (reach.min, 0.05), (reach.nominal, -0.05)):
        target = p_home.copy()
        target[0], target[2] = x_trunk + rel_x, p_home[2] + dz
        for _ in range(round(0.5 / wc.cfg.dt)):
            wc.step(WalkCommand(), target)
        assert np.linalg.norm(wc.p_world_hands - target) < 0.003, (rel_x, dz)
        assert hand_error(wc) < 0.003
        # the CoM task outweighs the hands: they do not drag the CoM
        assert np.linalg.norm(wc.p_world_com[:2] - com0[:2]) < 0.005


def test_walk_velocity_law_sign_gain_and_cap():
    reach = ReachLimits(nominal=0.37, min=0.12, max=0.56)
    k_c, v_max = 0.3, 0.18
    # hands at nominal reach: walk at the planner's velocity
    assert walk_velocity(0.1, 1.37, 1.0, reach, k_c, v_max) == pytest.approx(0.1)
    # hands ahead of nominal: walk faster (catch up); behind: slower / backwards
    assert walk_velocity(0.0, 1.47, 1.0, reach, k_c, v_max) == pytest.approx(k_c * 0.1)
    assert walk_velocity(0.0, 1.27, 1.0, reach, k_c, v_max) == pytest.approx(-k_c * 0.1)
    # capped both ways
    assert walk_velocity(0.3, 1.37, 1.0, reach, k_c, v_max) == pytest.approx(v_max)
    assert walk_velocity(-0.1, 0.9, 1.0, reach, k_c, v_max) == pytest.approx(-v_max)
    # the default gain stays below the notes' limit-cycle threshold
    assert 0.0 < WalkCfg().k_c < 0.5
    # reach clamp, for the admittance's anti-windup
    assert clamp_reach(1.5, 1.0, reach) == (pytest.approx(1.5), False)
    assert clamp_reach(1.7, 1.0, reach) == (pytest.approx(1.56), True)
    assert clamp_reach(1.05, 1.0, reach) == (pytest.approx(1.12), True)


def test_the_lateral_cap_is_vy_max_unless_a_side_step_cap_is_set_then_fades_with_forward_speed():
    cfg = WalkCfg()
    assert cfg.vy_max_side is None  # off by default: vy_max at every forward speed
    assert [cfg.vy_cap(vx) for vx in (0.0, 0.05, -0.3)] == [cfg.vy_max] * 3
    side = dataclasses.replace(cfg, vy_max=0.05, vy_max_side=0.1, vy_side_fade=0.1)
    assert side.vy_cap(0.0) == pytest.approx(0.1)
    assert side.vy_cap(0.05) == pytest.approx(0.075) and side.vy_cap(-0.05) == pytest.approx(0.075)
    assert side.vy_cap(0.1) == pytest.approx(0.05) and side.vy_cap(0.4) == pytest.approx(0.05)


def _run_profile(wc: WalkingController, idle_work: bool) -> list[np.ndarray]:
    out = []
    for k in range(1, round(5.0 / wc.cfg.dt) + 1):
        t = k * wc.cfg.dt
        vx = V_WALK if 0.2 <= t < 2.0 else (-0.1 if 2.0 <= t < 3.0 else 0.0)
        out.append(wc.step(WalkCommand(vx, 0.0, 0.05 if t < 1.0 else 0.0), hands_at_reach(wc)))
        if idle_work:
            wc.do_pending_work()
    return out


def test_same_inputs_give_same_targets_with_or_without_idle_replanning(description, standing):
    a = _run_profile(make(description, standing), idle_work=True)
    b = _run_profile(make(description, standing), idle_work=False)
    assert all(np.array_equal(qa, qb) for qa, qb in zip(a, b, strict=True))
    assert np.abs(a[-1] - a[0]).max() > 0.01  # it did walk


def test_a_plan_requested_at_tick_k_is_applied_at_tick_k_plus_d(description, standing):
    d = 3
    wc = make(description, standing, WalkCfg(replan_delay_ticks=d))
    for _ in range(10):
        wc.step(WalkCommand())
    k_request = wc.k + 1
    wc.step(WalkCommand(V_WALK))
    for _ in range(d - 1):
        wc.do_pending_work()  # computed early, held back until its tick
        wc.step(WalkCommand(V_WALK))
        assert not wc.is_walking
    wc.step(WalkCommand(V_WALK))
    assert wc.is_walking and wc.n_plans == 1 and wc.k == k_request + d


class _RefusingPlans:
    """placo's walk pattern generator, refusing every first plan (`plan`) as placo refuses some."""

    def __init__(self, walk) -> None:
        self._walk = walk
        self.asked = 0

    def plan(self, *args):
        self.asked += 1
        raise RuntimeError("Trying to add a point in a cubic spline before a previous one")

    def __getattr__(self, name):
        return getattr(self._walk, name)


def test_a_refused_first_plan_is_asked_again_a_replan_period_later_not_every_tick(description, standing):
    cfg = WalkCfg()
    wc = make(description, standing, cfg)
    wc.walk = refusing = _RefusingPlans(wc.walk)
    n_ticks = round(1.0 / cfg.dt)  # 1 s of a walk command placo keeps refusing
    for _ in range(n_ticks):
        wc.step(WalkCommand(V_WALK))
        wc.do_pending_work()
    assert not wc.is_walking
    # one ask per replan period (plus the first), not one per tick
    assert refusing.asked == wc.n_failed_plans
    assert 1.0 / cfg.replan_period - 1 <= refusing.asked <= 1.0 / cfg.replan_period + 1 < n_ticks
    wc.walk = refusing._walk  # placo plans again: the walk starts
    for _ in range(round(2 * cfg.replan_period / cfg.dt)):
        wc.step(WalkCommand(V_WALK))
        wc.do_pending_work()
    assert wc.is_walking


def test_joint_order_is_the_callers(description, standing):
    names = [j.name for j in urdf_joints(description.urdf_path)]
    order = list(reversed(names))
    perm = [names.index(n) for n in order]
    state = RobotState(standing.q[perm], standing.p_world_base, standing.quat_world_base)
    a = make(description, standing)
    b = WalkingController(WalkCfg(), state, description.urdf_path, joint_names=order)
    for _ in range(3):
        qa = a.step(WalkCommand(), a.p_world_hands_target + [0.05, 0.0, 0.0])
        qb = b.step(WalkCommand(), b.p_world_hands_target + [0.05, 0.0, 0.0])
    np.testing.assert_allclose(qb, qa[perm], atol=1e-12)
    with pytest.raises(ValueError, match="RobotState.q"):
        WalkingController(
            WalkCfg(),
            RobotState(standing.q[:5], standing.p_world_base, standing.quat_world_base),
            description.urdf_path,
        )


def test_the_walkers_robot_is_the_urdfs_kinematics_without_its_meshes(description, standing):
    """The same tree, masses and frames as placo's robot of the whole URDF (meshes and all):
    the IK and the walk pattern see the same robot."""
    import xml.etree.ElementTree as ET

    import placo

    text = kinematics_urdf_text(description.urdf_path)
    assert "<mesh" not in text and "<visual" not in text and "<collision" not in text
    assert [j.name for j in urdf_joints(description.urdf_path)] == [
        j.get("name") for j in ET.fromstring(text).findall("joint") if j.get("type") != "fixed"]
    full = placo.HumanoidRobot(str(description.urdf_path), placo.Flags.ignore_collisions)
    wc = make(description, standing)
    for name in wc.joint_names:
        full.set_joint(name, wc.robot.get_joint(name))
    full.set_T_world_fbase(wc.robot.get_T_world_fbase())
    full.update_kinematics()
    assert list(wc.robot.joint_names()) == list(full.joint_names())
    assert wc.robot.total_mass() == pytest.approx(full.total_mass(), abs=1e-12)
    np.testing.assert_allclose(wc.robot.com_world(), full.com_world(), atol=1e-12)
    for frame in ("trunk", "left_foot", "right_foot", "left_hand", "right_hand", "left_wrist_ft"):
        np.testing.assert_allclose(wc.robot.get_T_world_frame(frame), full.get_T_world_frame(frame), atol=1e-12)


def test_planned_footprints_lead_when_walking_forward(description, standing):
    wc = make(description, standing)
    for _ in range(round(2.0 / wc.cfg.dt)):
        wc.step(WalkCommand(V_WALK))
        wc.do_pending_work()
    feet = wc.footprints()
    assert wc.is_walking and feet.planned
    x_now = max(f.x for f in feet.current)
    assert max(f.x for s in feet.planned for f in s) > x_now


def _ik_state(wc: WalkingController, dp=(0.0, 0.0, 0.0), pitch: float = 0.0, yaw: float = 0.0) -> RobotState:
    """The IK's own posture as a measured state, its base moved by dp [m], pitched and turned
    about the vertical [rad] (in the world frame)."""
    T = wc.robot.get_T_world_fbase()
    c, s = np.cos(pitch), np.sin(pitch)
    cz, sz = np.cos(yaw), np.sin(yaw)
    R_yaw = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    R = R_yaw @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ T[:3, :3]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, R.ravel())
    return RobotState(wc.q_targets(), T[:3, 3] + np.asarray(dp), quat)


def _walk_with_measured(wc: WalkingController, seconds: float) -> None:
    for _ in range(round(seconds / wc.cfg.dt)):
        wc.step(WalkCommand(V_WALK), None, _ik_state(wc))
        wc.do_pending_work()


def test_hands_hold_their_world_target_against_the_measured_body_sway(description, standing):
    # A measured base that sways to 1 cm ahead of the IK's and 0.02 rad pitched in 0.1 s (a
    # quarter of a step's sway) carries the hands with it; the hold moves the IK's hands against
    # it, so the measured body puts them on the target, within the IK's own hand tracking (3 mm,
    # test_hands_are_tracked_within_reach).
    cfg = WalkCfg(hold_hands_gain=1.0, hold_fade=0.1)
    held, free = make(description, standing, cfg), make(description, standing, cfg)
    for wc in (held, free):
        _walk_with_measured(wc, 1.0)  # walking, the hold faded in; no sway so far
    assert held.is_walking
    n = round(0.1 / cfg.dt)
    for i in range(1, n + 1):
        T_ik = held.robot.get_T_world_fbase()
        swayed = _ik_state(held, dp=(0.01 * i / n, 0.0, 0.0), pitch=0.02 * i / n)
        held.step(WalkCommand(V_WALK), None, swayed)
        free.step(WalkCommand(V_WALK), None, _ik_state(free))
        held.do_pending_work()
        free.do_pending_work()
    R = mujoco_mat(swayed) @ T_ik[:3, :3].T
    p_measured = R @ (held.p_world_hands - T_ik[:3, 3]) + swayed.p_world_base
    target = free.p_world_hands
    tol = 0.003  # [m]
    assert np.linalg.norm(p_measured - target) < tol
    # without the hold the measured body would have taken them off by about the sway (~1 cm)
    p_unheld = R @ (target - T_ik[:3, 3]) + swayed.p_world_base
    assert np.linalg.norm(p_unheld - target) > 3 * tol


def test_the_hold_leaves_the_sway_across_the_heading_and_the_twist_to_the_planar_law(description, standing):
    # A measured base 1 cm to the side of the IK's and twisted 0.02 rad about the vertical (the
    # body's shift over its stance foot, its twist with the step): the hold moves the hands
    # against neither, so their targets stay those of a walker without the measured state. The
    # twist moves the hands' midpoint, 0.4 m ahead, 0.4·0.02²/2 = 0.08 mm along the heading.
    cfg = WalkCfg(hold_hands_gain=1.0, hold_fade=0.1)
    held, free = make(description, standing, cfg), make(description, standing, cfg)
    for wc in (held, free):
        _walk_with_measured(wc, 1.0)
    n = round(0.1 / cfg.dt)
    for i in range(1, n + 1):
        swayed = _ik_state(held, dp=(0.0, 0.01 * i / n, 0.0), yaw=0.02 * i / n)
        held.step(WalkCommand(V_WALK), None, swayed)
        free.step(WalkCommand(V_WALK), None, _ik_state(free))
        held.do_pending_work()
        free.do_pending_work()
    for side, T in held.hand_targets().items():
        T_free = free.hand_targets()[side]
        assert np.linalg.norm(T[:3, 3] - T_free[:3, 3]) < 1e-3  # [m]
        assert np.abs(T[:3, :3] - T_free[:3, :3]).max() < 1e-6


def test_the_hold_fades_out_while_states_are_skipped(description, standing):
    # Given only every 2nd state (ticks=2), the measured sway is a tick old: the hold fades out
    # over hold_fade, and the hands' targets become those of a walker without the measured state.
    cfg = WalkCfg(hold_hands_gain=1.0, hold_fade=0.1)
    held, free = make(description, standing, cfg), make(description, standing, cfg)
    for wc in (held, free):
        _walk_with_measured(wc, 1.0)
    for _ in range(round(0.2 / (2 * cfg.dt))):
        held.step(WalkCommand(V_WALK), None, _ik_state(held, dp=(0.01, 0.0, 0.0), pitch=0.02), ticks=2)
        free.step(WalkCommand(V_WALK), None, _ik_state(free), ticks=2)
        held.do_pending_work()
        free.do_pending_work()
    for side, T in held.hand_targets().items():
        np.testing.assert_allclose(T, free.hand_targets()[side], atol=1e-9)


def test_the_hold_fades_out_while_the_commands_act_late(description, standing):
    # Every state given, but the command in force answers a state 3 ticks back (command_lag 3):
    # the measured sway is older than the targets it would correct, so the hold fades out as for
    # skipped states.
    cfg = WalkCfg(hold_hands_gain=1.0, hold_fade=0.1)
    held, free = make(description, standing, cfg), make(description, standing, cfg)
    for wc in (held, free):
        _walk_with_measured(wc, 1.0)
    for _ in range(round(0.2 / cfg.dt)):
        held.step(WalkCommand(V_WALK), None, _ik_state(held, dp=(0.01, 0.0, 0.0), pitch=0.02), command_lag=3)
        free.step(WalkCommand(V_WALK), None, _ik_state(free))
        held.do_pending_work()
        free.do_pending_work()
    for side, T in held.hand_targets().items():
        np.testing.assert_allclose(T, free.hand_targets()[side], atol=1e-9)


def test_without_the_hold_and_the_ankle_feedback_the_measured_state_changes_nothing(description, standing):
    cfg = WalkCfg(hold_hands_gain=0.0, tilt_gain=0.0, tilt_rate_gain=0.0)
    a, b = make(description, standing, cfg), make(description, standing, cfg)
    for _ in range(round(1.0 / a.cfg.dt)):
        qa = a.step(WalkCommand(V_WALK), None, _ik_state(a, dp=(0.02, 0.01, 0.0), pitch=0.03))
        qb = b.step(WalkCommand(V_WALK))
        a.do_pending_work()
        b.do_pending_work()
        assert np.array_equal(qa, qb)


def mujoco_mat(state: RobotState) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(state.quat_world_base, dtype=float))
    return R.reshape(3, 3)


ANKLES = {side: (f"leg_{side}_5_joint", f"leg_{side}_6_joint") for side in ("left", "right")}  # pitch, roll


def _tilted(wc: WalkingController, pitch: float = 0.0, roll: float = 0.0) -> RobotState:
    """The IK's own posture as a measured state, its base tilted about the world's y (pitch,
    positive: leaning forward, x down) and x (roll) axes [rad]."""
    T = wc.robot.get_T_world_fbase()
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, _quat_of_rotvec((roll, pitch, 0.0)))
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (R.reshape(3, 3) @ T[:3, :3]).ravel())
    return RobotState(wc.q_targets(), T[:3, 3].copy(), quat)


def _quat_of_rotvec(w) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(w, dtype=float) / max(np.linalg.norm(w), 1e-300),
                              float(np.linalg.norm(w)))
    return q


@pytest.mark.parametrize(("pitch", "roll"), [(0.02, 0.0), (-0.015, 0.0), (0.0, 0.01), (0.01, -0.02)])
def test_the_stance_ankles_turn_against_the_measured_tilt(description, standing, pitch, roll):
    # Standing (both feet stance), the IK's posture measured tilted by a constant (pitch, roll)
    # from the first tick: the body's slow tilt low-passes it (tau body_drift_tau), so the fast
    # tilt after k ticks is (1 - alpha)^k of it, and its rate the difference over dt. Each stance
    # ankle's target moves by tilt_gain * tilt + tilt_rate_gain * rate (the walker's heading is the
    # world's x), its other joints not at all.
    cfg = WalkCfg(tilt_gain=1.0, tilt_rate_gain=0.05)
    fed, free = make(description, standing, cfg), make(description, standing,
                                                       WalkCfg(tilt_gain=0.0, tilt_rate_gain=0.0))
    names = fed.joint_names
    alpha = cfg.dt / (cfg.body_drift_tau + cfg.dt)
    for k in range(1, 6):
        q_fed = fed.step(WalkCommand(), None, _tilted(fed, pitch, roll))
        q_free = free.step(WalkCommand(), None, _tilted(free, pitch, roll))
        fast, before = (1.0 - alpha) ** k, (1.0 - alpha) ** (k - 1)
        rate = 0.0 if k == 1 else (fast - before) / cfg.dt
        expect = {"pitch": cfg.tilt_gain * fast * pitch + cfg.tilt_rate_gain * rate * pitch,
                  "roll": cfg.tilt_gain * fast * roll + cfg.tilt_rate_gain * rate * roll}
        d = q_fed - q_free
        for j_pitch, j_roll in ANKLES.values():
            assert d[names.index(j_pitch)] == pytest.approx(expect["pitch"], abs=1e-4)
            assert d[names.index(j_roll)] == pytest.approx(expect["roll"], abs=1e-4)
        others = [i for i, n in enumerate(names) if n not in {j for pair in ANKLES.values() for j in pair}]
        assert np.abs(d[others]).max() < 1e-9


def test_the_ankle_correction_is_clipped_at_tilt_max(description, standing):
    cfg = WalkCfg(tilt_gain=10.0, tilt_rate_gain=0.0, tilt_max=0.05)
    fed, free = make(description, standing, cfg), make(description, standing,
                                                       WalkCfg(tilt_gain=0.0, tilt_rate_gain=0.0))
    d = fed.step(WalkCommand(), None, _tilted(fed, pitch=0.1)) - free.step(WalkCommand(), None, _tilted(free, 0.1))
    for j_pitch, _ in ANKLES.values():
        assert d[fed.joint_names.index(j_pitch)] == pytest.approx(0.05, abs=1e-9)


def test_in_single_support_only_the_stance_ankle_is_turned(description, standing):
    # Walking, at a tick of single support: the swing foot's ankle keeps the IK's target (turned,
    # the foot would land on its edge).
    cfg = WalkCfg(tilt_gain=1.0, tilt_rate_gain=0.0)
    fed, free = make(description, standing, cfg), make(description, standing,
                                                       WalkCfg(tilt_gain=0.0, tilt_rate_gain=0.0))
    for _ in range(round(3.0 / cfg.dt)):
        q_fed = fed.step(WalkCommand(V_WALK), None, _tilted(fed, pitch=0.02))
        q_free = free.step(WalkCommand(V_WALK), None, _tilted(free, pitch=0.02))
        fed.do_pending_work()
        free.do_pending_work()
        stance = [f.side.value for f in fed.footprints().current]
        if len(stance) == 1:
            break
    else:
        raise AssertionError("no single support within 3 s of walking")
    names = fed.joint_names
    d = q_fed - q_free
    for side, (j_pitch, _) in ANKLES.items():
        turned = abs(d[names.index(j_pitch)]) > 1e-4
        assert turned == (side in stance), (side, stance, d[names.index(j_pitch)])

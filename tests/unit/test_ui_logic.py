"""The web UI's pure parts, without a browser or services: who holds the handle and what is sent,
the plots' FSM markers, the latency echo, the parameter order, the URDF kinematics.

(These are unit tests; they live here because the UI's tests are confined to tests/e2e/test_ui_*.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.messages import FSM_STATES, ControllerTelemetry
from web_ui.health import Latency, TickRate
from web_ui.history import FIGURES, MARKER_Y, History
from web_ui.leader import DRAG, HOLD, HandleArbiter, MoveGizmo, Publish, Refuse
from web_ui.panel import ModeShown, param_order

HOME = (2.0, 0.0, 0.9)


def test_first_tab_to_drag_owns_the_handle_until_its_drag_ends() -> None:
    arb = HandleArbiter(HOME, hold_period=0.05)
    [p] = arb.drag(1, "start", (2.1, 0.0, 0.9), t=10.0)
    assert isinstance(p, Publish) and p.kind == DRAG and p.t == 10.0 and p.pos == (2.1, 0.0, 0.9)
    [r] = arb.drag(2, "start", (1.0, 0.0, 0.9), t=10.1)
    assert isinstance(r, Refuse) and r.client_id == 2 and r.pos == (2.1, 0.0, 0.9)
    [r] = arb.drag(2, "update", (1.0, 0.0, 0.9), t=10.2)
    assert isinstance(r, Refuse)
    assert arb.drag(2, "end", (1.0, 0.0, 0.9), t=10.3) == [Refuse(2, (2.1, 0.0, 0.9), r.reason)]
    arb.drag(1, "end", (2.2, 0.0, 0.9), t=10.4)
    assert arb.owner is None and arb.holder == 1
    [p] = arb.drag(2, "start", (2.3, 0.0, 0.9), t=11.0)  # released: another tab may take over
    assert isinstance(p, Publish) and arb.holder == 2


def test_a_held_target_is_resent_until_the_holder_disconnects() -> None:
    arb = HandleArbiter(HOME, hold_period=0.05)
    assert arb.tick(0.0) == []  # nobody holds it: nothing is sent
    arb.drag(7, "start", (2.1, 0.0, 0.9), t=1.0)
    arb.drag(7, "end", (2.1, 0.0, 0.9), t=1.0)
    sent = [a for k in range(1, 41) for a in arb.tick(1.0 + 0.0125 * k)]  # 0.5 s of 80 Hz ticks
    assert len(sent) / 0.5 >= 1.0 / 0.05 * 0.9
    assert all(isinstance(a, Publish) and a.kind == HOLD and a.pos == (2.1, 0.0, 0.9) for a in sent)
    arb.disconnect(3)  # someone else leaving changes nothing
    assert arb.tick(2.0)
    arb.disconnect(7)
    assert arb.tick(3.0) == []


def test_grip_is_sent_with_the_target_and_reset_moves_the_handle_home() -> None:
    arb = HandleArbiter(HOME)
    arb.drag(1, "start", (2.1, 0.0, 0.9), t=1.0)
    [p] = arb.set_grip(1, False, t=1.1)
    assert p.grip is False and p.pos == (2.1, 0.0, 0.9)
    assert arb.tick(2.0)[0].grip is False
    [m] = arb.home(HOME)
    assert m == MoveGizmo(HOME) and arb.holder is None and arb.tick(3.0) == []


def test_an_unheld_gizmo_follows_the_simulated_hand_after_a_reset() -> None:
    arb = HandleArbiter(HOME)
    assert arb.follow((2.01, 0.0, 0.9), t=5.0) == []  # within tolerance
    assert arb.follow((1.5, 0.0, 0.9), t=5.0) == [MoveGizmo((1.5, 0.0, 0.9))]
    arb.drag(1, "start", (2.1, 0.0, 0.9), t=6.0)
    assert arb.follow((1.0, 0.0, 0.9), t=6.1) == []  # held: the person's target wins


def _tel(t: float, fsm: str, x: float = 0.0) -> ControllerTelemetry:
    return ControllerTelemetry(t=t, tick=int(t * 100), mode="follower", fsm=fsm, x=x, x_d=x, x_0=x, X=x, xdot=0.1,
                               v_d=0.1, V=0.1, F=1.0, F_passive=-1.0, cycle_ms=0.5)


def test_fsm_switches_are_full_height_markers_whose_joins_are_clipped() -> None:
    h = History(window=20.0, min_dt=0.02)
    states = ["0"] * 100 + ["TV"] * 100 + ["V"] * 100 + ["TV"] * 100
    for k, s in enumerate(states):
        h.add(_tel(0.01 * k, s, x=0.01 * k))
    assert [st for _, st in h.switches["x"]] == ["TV", "V", "TV"]
    data = h.chart(FIGURES[0])
    x, signals, markers = data[0], data[1:5], data[5:]
    assert len(markers) == len(FSM_STATES) and all(len(c) == len(x) for c in data)
    assert np.all(np.diff(x) >= 0)
    tv = markers[FSM_STATES.index("TV")]
    vals = tv[~np.isnan(tv)]
    # two switches into TV: (+Y, -Y) then (-Y, +Y): each a vertical line, the join at -Y is off-scale
    assert list(vals) == [MARKER_Y, -MARKER_Y, -MARKER_Y, MARKER_Y]
    assert np.allclose(x[~np.isnan(tv)], [1.0, 1.0, 3.0, 3.0])
    assert np.all(np.isnan(signals[0][~np.isnan(tv)]))  # other series have no sample at a marker


def test_history_keeps_the_window_and_restarts_when_time_goes_back() -> None:
    h = History(window=2.0, min_dt=0.02)
    for k in range(500):
        h.add(_tel(0.01 * k, "0"))
    x = h.chart(FIGURES[2], max_points=50)[0]
    assert x[-1] - x[0] <= 2.0 + 1e-9 and len(x) <= 52
    h.add(_tel(0.0, "0"))
    assert len(h) == 1 and h.restarts == 1


def test_latency_is_measured_when_a_sent_stamp_first_comes_back() -> None:
    lat = Latency()
    lat.sent(100.0, DRAG)
    assert lat.seen(99.0, arrival=100.001) is None  # a stamp we did not send
    assert math.isclose(lat.seen(100.0, arrival=100.012), 0.012)
    assert lat.seen(100.0, arrival=100.050) is None  # the same stamp again
    assert lat.stats_ms(DRAG)["n"] == 1


def test_tick_rate_and_restart_detection() -> None:
    r = TickRate(window=2.0)
    for k in range(200):
        assert not r.add(tick=k, sim_t=0.005 * k, wall=0.005 * k)
    assert math.isclose(r.rate(), 200.0, rel_tol=1e-6)
    last_wall = r._q[-1][0]
    assert r.rate(now=last_wall + 0.5 * r.window) == r.rate()
    assert r.rate(now=last_wall + 1.5 * r.window) == 0.0  # the simulator went quiet
    assert r.add(tick=0, sim_t=0.0, wall=1.5)


def test_paper_parameters_come_first() -> None:
    names = ["zmp_margin", "V_default", "k_xy", "T", "b_z", "follower.T", "m_default", "b_xy", "k_z"]
    ordered = sorted(names, key=param_order)
    assert ordered[:4] == ["k_xy", "k_z", "b_xy", "b_z"]
    assert ordered[-1] == "zmp_margin" and ordered.index("V_default") < ordered.index("zmp_margin")


def test_kinematics_agree_with_yourdfpy() -> None:
    import yourdfpy

    from robot.description import load_description
    from web_ui.kinematics import Kinematics, quat_to_matrix

    urdf = yourdfpy.URDF.load(str(load_description().urdf_path), build_scene_graph=True, load_meshes=False)
    kin = Kinematics.from_yourdfpy(urdf)
    q = np.random.default_rng(0).uniform(-0.5, 0.5, len(kin.joint_order))
    urdf.update_cfg(q)
    for link in ("left_hand", "right_hand"):
        assert np.allclose(kin.link_pose(link, q), urdf.get_transform(link, "base_link"), atol=1e-9)
    for joint, quat in zip(kin.revolute, kin.revolute_quats(q), strict=True):
        assert np.allclose(quat_to_matrix(quat), urdf.get_transform(joint.child, joint.parent)[:3, :3], atol=1e-9)


def test_the_scene_poses_each_revolute_joint_through_the_node_viser_draws_it_with() -> None:
    import viser
    import yourdfpy
    from viser.extras import ViserUrdf

    from robot.description import load_description
    from tests.conftest import free_port
    from web_ui.kinematics import Kinematics
    from web_ui.scene import ROBOT_ROOT, joint_frame

    urdf = yourdfpy.URDF.load(str(load_description().urdf_path), build_scene_graph=True, load_meshes=False)
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        drawn = ViserUrdf(server, urdf, root_node_name=ROBOT_ROOT)
        kin = Kinematics.from_yourdfpy(urdf)
        frames = [joint_frame(server, urdf, j.child) for j in kin.revolute]
        assert len({id(f) for f in frames}) == len(frames) == len(kin.revolute)
        # viser's own posing path moves exactly the nodes the scene poses, by the same rotations
        q = np.random.default_rng(1).uniform(-0.5, 0.5, len(kin.joint_order))
        drawn.update_cfg(q)
        for frame, quat in zip(frames, kin.revolute_quats(q), strict=True):
            assert abs(float(np.dot(frame.wxyz, quat))) == pytest.approx(1.0, abs=1e-9)
    finally:
        server.stop()


def test_the_mode_selector_keeps_a_fresh_choice_and_follows_telemetry_after_the_grace() -> None:
    m = ModeShown("follower", grace=2.0)
    # the selector already reads "passive" (viser set it) but the callback has not been handled:
    # telemetry still saying follower must not revert it, since the panel never showed passive
    assert m.follow("follower", now=10.0) is None
    m.chosen("passive", now=10.0)
    assert m.follow("follower", now=11.0) is None  # the controller has not switched yet
    assert m.follow("passive", now=11.5) is None  # confirmed
    assert m.follow("passive", now=30.0) is None
    # changed elsewhere (the CLI): shown once the grace since the last choice is over
    assert m.follow("leader", now=31.0) == "leader"
    assert m.follow("leader", now=31.1) is None
    # a refused choice: telemetry keeps the old mode, and the selector goes back after the grace
    m.chosen("standalone", now=40.0)
    assert m.follow("leader", now=41.0) is None
    assert m.follow("leader", now=42.5) == "leader"
    m.shown("follower")  # a query's answer put into the selector
    assert m.follow("follower", now=50.0) is None


# -- the planar UI (issue 14): plots per axis, tick labels, paths, camera, the leader's forearm ----------


def _planar(t: float, fsm: tuple[str, ...] = ("0", "0"), axes: tuple[str, ...] = ("travel", "yaw"),
            psi: float = 0.0) -> ControllerTelemetry:
    return ControllerTelemetry(
        t=t, tick=int(t * 100), mode="follower", fsm=fsm[0], x=1.0, x_d=1.0, x_0=1.0, X=1.0, xdot=0.1, v_d=0.1,
        V=0.1, F=3.0, F_passive=-2.0, cycle_ms=0.5, planar=True, plane_x=(1.0, 2.0, psi), plane_x_d=(1.0, 2.0, psi),
        plane_x_0=(1.0, 2.0, psi), plane_X=(1.0, 2.0, psi), plane_xdot=(0.1, 0.2, 0.05), plane_v_d=(0.1, 0.2, 0.05),
        plane_V=(0.1, 0.2, 0.05), plane_F=(3.0, 4.0, 5.0), plane_fsm=fsm, plane_fsm_axes=axes)


def test_each_axis_plots_its_own_planar_signals_and_a_1dof_controller_fills_only_x() -> None:
    from web_ui.plots import fsm_of, signal

    one = _tel(1.0, "TV", x=0.4)
    assert signal(one, "x", "x") == 0.4 and signal(one, "F_passive", "x") == -1.0
    assert math.isnan(signal(one, "x", "y")) and math.isnan(signal(one, "F", "yaw"))
    assert fsm_of(one, "x") == "TV" and fsm_of(one, "y") is None
    tel = _planar(1.0, fsm=("V", "TV"), psi=math.pi / 2)
    assert signal(tel, "x_d", "y") == 2.0 and signal(tel, "F", "yaw") == 5.0
    assert signal(tel, "x", "yaw") == pytest.approx(90.0)  # shown in degrees
    assert signal(tel, "xdot", "yaw") == pytest.approx(math.degrees(0.05))
    assert signal(tel, "F_passive", "x") == -2.0 and math.isnan(signal(tel, "F_passive", "y"))
    # one FSM on the travel direction drives x and y; the yaw FSM its own axis
    assert (fsm_of(tel, "x"), fsm_of(tel, "y"), fsm_of(tel, "yaw")) == ("V", "V", "TV")
    per_axis = _planar(1.0, fsm=("0", "TV", "V"), axes=("x", "y", "yaw"))
    assert (fsm_of(per_axis, "x"), fsm_of(per_axis, "y"), fsm_of(per_axis, "yaw")) == ("0", "TV", "V")
    with pytest.raises(ValueError, match="axis 'z'"):
        signal(tel, "x", "z")


def test_the_history_keeps_every_axis_so_switching_needs_no_new_data() -> None:
    h = History(window=20.0, min_dt=0.02)
    for k in range(300):
        yaw_fsm = "0" if k < 100 else "TV" if k < 200 else "V"
        h.add(_planar(0.01 * k, fsm=("0", yaw_fsm), psi=0.001 * k))
    x, *signals = h.chart(FIGURES[0], axis="yaw")[:5]
    finite = ~np.isnan(signals[0])
    assert np.allclose(signals[0][finite][-1], math.degrees(0.001 * 299))
    assert [st for _, st in h.switches["yaw"]] == ["TV", "V"] and not h.switches["x"]
    assert np.allclose(h.chart(FIGURES[0], axis="y")[1][~np.isnan(h.chart(FIGURES[0], axis="y")[1])], 2.0)
    # the yaw moment is drawn, and no passive-force series without values (uPlot then draws nothing)
    forces = h.chart(FIGURES[2], axis="yaw")
    assert len(forces) == 1 + 1 + len(FSM_STATES) and np.nanmax(forces[1]) == 5.0


def test_axis_ticks_are_never_finer_than_the_labels_print() -> None:
    from web_ui.plots import TICK_INCREMENTS

    # uPlot prints a tick with at most 3 decimals (Intl.NumberFormat's default): a tick of a finer
    # increment (a standing robot's velocity noise spans ~1e-4 m/s) printed as "0" or "-0"
    assert min(TICK_INCREMENTS) >= 1e-3
    for incr in TICK_INCREMENTS:
        ticks = np.arange(-7, 8) * incr
        printed = [f"{v:.3f}" for v in ticks]
        assert all(abs(float(p) - v) < 1e-9 * max(1.0, abs(v)) for p, v in zip(printed, ticks, strict=True))
        assert len(set(printed)) == len(printed)  # no two ticks read the same
    # 1-2-5 steps, so that some increment gives 3 to 10 ticks on any span from 3 mm to 10 km
    for span in (0.003, 0.07, 4.0, 900.0, 1e4):
        assert any(3 <= span / incr <= 10 for incr in TICK_INCREMENTS)


def test_paths_are_bounded_spaced_and_cleared() -> None:
    from web_ui.paths import Footprint, FootprintTrail, Trail

    trail = Trail(capacity=50, min_step=0.02)
    for k in range(1000):
        trail.add((0.001 * k, 0.0, 0.0))  # 1 mm apart: one point in twenty is kept
    p = trail.points()
    assert len(p) == 50 and np.all(np.diff(p[:, 0]) >= 0.02 - 1e-12)
    assert p[-1, 0] == pytest.approx(0.98, abs=0.02)  # the newest kept, the oldest dropped
    assert not trail.add((float("nan"), 0.0, 0.0))
    trail.clear()
    assert len(trail) == 0
    feet = FootprintTrail(capacity=4)
    assert feet.add(Footprint(0.0, 0.1, 0.0, "left"))
    assert not feet.add(Footprint(0.005, 0.1, 0.01, "left"))  # the same support, seen again
    assert feet.add(Footprint(0.0, -0.1, 0.0, "right"))
    assert feet.add(Footprint(0.0, 0.1, 0.3, "left"))  # turned on the spot: a new footprint
    for k in range(5):
        feet.add(Footprint(0.2 * (k + 1), 0.1, 0.0, "left"))
    assert len(feet) == 4


def test_the_top_view_draws_both_paths_the_footprints_and_the_heading() -> None:
    import xml.etree.ElementTree as ET

    from web_ui.paths import Footprint, Paths, TopView, top_view_svg

    paths = Paths(capacity=100, min_step=0.02)
    for k in range(60):  # an L: 1.2 m along x, then along y
        s = min(k, 30) * 0.04
        paths.robot.add((s, max(k - 30, 0) * 0.04, 0.0))
        paths.leader.add((s + 1.8, max(k - 30, 0) * 0.04 + 0.1, 0.85))
    paths.feet.add(Footprint(1.2, 1.2, math.pi / 2, "left"))
    svg = top_view_svg(paths, TopView((1.2, 1.2), math.pi / 2, ((1.2, 1.5), (1.2, 3.3)), (1.2, 3.4)), px=300)
    root = ET.fromstring(svg)
    ns = "{http://www.w3.org/2000/svg}"
    lines = root.findall(f"{ns}polyline")
    assert len(lines) == 2
    for line in lines:
        pts = np.array([[float(v) for v in p.split(",")] for p in line.get("points", "").split()])
        assert np.all((pts >= 0) & (pts <= 300))  # everything inside the square
    robot = np.array([[float(v) for v in p.split(",")] for p in lines[1].get("points", "").split()])
    assert robot[-1, 1] < robot[0, 1]  # y up on the page: the path's second leg goes up
    heading = root.findall(f"{ns}polygon")[-1]  # the robot's triangle, tip first
    tip, *_ = [[float(v) for v in p.split(",")] for p in heading.get("points", "").split()]
    assert tip[1] < robot[-1, 1]  # facing +y: the tip is above the base


def test_the_camera_frames_the_pair_in_any_window_shape() -> None:
    from web_ui.camera import FOV_Y, frame, frame_points, project

    base, hand = (0.0, 0.0, 0.97), (2.15, 0.0, 0.85)
    for aspect in (0.4, 0.6725, 1.0, 1.7, 3.0):  # 1400x1600 with the docked panel is 0.67
        pos, look = frame(base, hand, aspect)
        ndc = project(frame_points(base, hand), pos, look, FOV_Y, aspect)
        assert np.all(ndc[:, 2] > 0) and np.all(np.abs(ndc[:, :2]) <= 1.0 + 1e-9)
        # tight: some point lies on the margin (a camera twice as far would also "frame" it)
        assert np.abs(ndc[:, :2]).max() == pytest.approx(1.0 - 0.06, abs=1e-6)
    # the pair turned any way about its middle (which the camera follows): the robot's feet and
    # head and the leader's hand stay in the view framed for heading 0
    pos, look = frame(base, hand, 0.6725)
    for yaw in np.linspace(0, 2 * math.pi, 9):
        u = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        robot, leader = np.array([1.075, 0, 0]) - 1.075 * u, np.array([1.075, 0, 0.85]) + 1.075 * u
        pts = np.array([robot + [0.3, 0.3, 0.0], robot + [-0.3, -0.3, 1.75], leader])
        assert np.all(np.abs(project(pts, pos, look, FOV_Y, 0.6725)[:, :2]) <= 1.0)


def test_the_camera_follows_the_filtered_displacement_and_jumps_on_a_reset() -> None:
    from web_ui.camera import Follow

    f = Follow(tau=0.5, min_step=0.01, jump=1.0)
    assert f.update((0.0, 0.0, 0.8), t=0.0) is None
    moved = np.zeros(3)
    for k in range(1, 301):  # walking at 0.2 m/s along y for 3 s, ticks of 10 ms
        d = f.update((0.0, 0.002 * k, 0.8), t=0.01 * k)
        if d is not None:
            assert np.linalg.norm(d) >= 0.01 and d[2] == 0.0
            moved += d
    # a first-order filter lags a ramp by v*tau = 0.1 m; the steps lag at most min_step more
    assert 0.6 - 0.1 - 0.01 - 0.01 <= moved[1] <= 0.6 - 0.1 + 0.01
    sway = [f.update((0.004 * (-1) ** k, 0.6, 0.8), t=3.0 + 0.5 * k) for k in range(8)]
    assert sum(np.linalg.norm(d) for d in sway if d is not None) < 0.2  # a step's sway barely moves it
    assert f.shown is not None
    before = float(f.shown[1])
    d = f.update((0.0, -1.0, 0.8), t=7.1)  # reset (1.6 m away): back at once, not over seconds
    assert d is not None and d[1] == pytest.approx(-1.0 - before)


def test_the_leaders_forearm_lies_on_its_side_of_the_handle_along_the_pull() -> None:
    from web_ui.scene import ELBOW_RISE, forearm_axis

    out = (1.0, 0.0, 0.0)  # the leader stands at +x of the robot
    a = forearm_axis((0.0, 0.0, 20.0), out)  # holding the beam up, no pull: straight back, elbow up
    assert np.allclose(a, [math.cos(ELBOW_RISE), 0.0, math.sin(ELBOW_RISE)])
    assert np.linalg.norm(a) == pytest.approx(1.0)
    pull = forearm_axis((0.0, 40.0, 20.0), out)  # a strong sideways pull turns it onto the pull
    assert pull[1] > 0.85 * math.cos(ELBOW_RISE) and pull[0] > 0.0
    push = forearm_axis((-30.0, 0.0, 20.0), out)  # a push still lies on the leader's side
    assert push[0] == pytest.approx(math.cos(ELBOW_RISE))

"""The web UI end to end: `cocarry up` (router, simulator, controller, UI) and one headless Chromium
page driving it as a person would: drag the leader's handle (along and across the beam), see the
robot and the beam in a tall window, switch the plots' axis and the mode in the panel, press
E-STOP and Release, survive bad payloads, stop leading when the tab closes.

Software WebGL is slow (a mouse step of a drag takes seconds on two cores), so the whole module
shares one set of services and one page, and a drag has few steps. Tests run in file order.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import threading
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import pytest
from playwright.sync_api import Error as PlaywrightError

from benchmarks.browser import CHROMIUM, drag_handle, open_page, project, wait_for_scene
from protocol.client import RigClient
from protocol.codec import ProtocolError, decode, encode
from protocol.messages import ErrorReport, LeaderHand
from protocol.session import ZenohCfg
from tests.conftest import cocarry, free_port, stop, wait_port

pytestmark = [pytest.mark.e2e, pytest.mark.browser]

DRAG = 0.15  # [m] along +x (the transport axis): slow and short enough for the follower to keep up
SIDE_DRAG = 0.1  # [m] along +y: the leader steps sideways
HOLD_RATE = 20.0  # [Hz] the UI must re-send a held target at least this often (sim staleness: 250 ms)


@dataclass
class Heard:
    """`leader/hand` and `errors/ui` messages, as a third party on the rig sees them."""

    hands: list[tuple[float, LeaderHand]] = field(default_factory=list)  # (arrival, message)
    ui_errors: list[ErrorReport] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def hands_between(self, t0: float, t1: float) -> list[LeaderHand]:
        with self.lock:
            return [m for t, m in self.hands if t0 <= t <= t1]


@dataclass
class Rig:
    rig: str
    endpoint: str
    url: str
    client: RigClient
    heard: Heard
    page: object
    artifacts: Path


def _wait(predicate, timeout: float, what: str, poll: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"{what}: not within {timeout} s")


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM}")
    artifacts = Path(__file__).resolve().parents[2] / "test-artifacts"
    artifacts.mkdir(exist_ok=True)
    name = f"ui{os.getpid()}"
    port, ui_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    log = open(artifacts / "test_ui_browser-services.log", "w")  # noqa: SIM115 (closed below)
    up = cocarry("up", "--rig", name, "--listen", endpoint, "--ui-port", str(ui_port),
                 stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_port(port, timeout=30)
        with RigClient(name, ZenohCfg(connect=(endpoint,))) as client:
            client.wait_alive(["sim", "controller", "ui"], timeout=120)
            heard = Heard()

            def on_hand(sample) -> None:
                try:
                    msg = decode(client.keys.leader_hand, LeaderHand, sample.payload.to_bytes())
                except ProtocolError:
                    return
                with heard.lock:
                    heard.hands.append((time.monotonic(), msg))

            def on_error(sample) -> None:
                try:
                    heard.ui_errors.append(decode(str(sample.key_expr), ErrorReport, sample.payload.to_bytes()))
                except ProtocolError:
                    pass

            subs = [client.session.declare_subscriber(client.keys.leader_hand, on_hand),
                    client.session.declare_subscriber(client.keys.errors("ui"), on_error)]
            url = f"http://127.0.0.1:{ui_port}"
            with open_page(url, width=1100, height=650) as page:
                wait_for_scene(page)
                yield Rig(name, endpoint, url, client, heard, page, artifacts)
            for s in subs:
                s.undeclare()
    finally:
        stop(up, timeout=30)
        log.close()


@pytest.fixture(autouse=True)
def upright(request: pytest.FixtureRequest) -> None:
    """Each test after the first starts from a robot on its feet and not stopped. In real time
    beside a rendering browser on two cores the robot sometimes falls in the drags: commands
    more than 50 ms apart freeze it mid-step (issue 13's open real-time item; CI at f87569f
    saw it fall 6 s after the first such gap, with 66 in 90 s). That is not what the panel's
    tests check; the fall is reported as a warning, the scene reset and the protective stop it
    latched released."""
    if request.node.name == "test_dragging_the_handle_leads_the_simulated_leader":
        return
    rig: Rig = request.getfixturevalue("rig")
    c = rig.client
    if not (c.wait_state().fallen or c.wait_telemetry().estop):
        return
    warnings.warn(f"before {request.node.name}: the robot had fallen or stopped in real time (issue 13); "
                  "scene reset", stacklevel=1)
    assert c.reset()
    c.estop(False)
    c.wait_telemetry(timeout=20.0, predicate=lambda t: not t.estop and not t.estop_causes)


def test_dragging_the_handle_leads_the_simulated_leader(rig: Rig) -> None:
    c = rig.client
    before = c.wait_state()
    t_press = time.monotonic()
    drag_handle(rig.page, DRAG, axis=0, steps=3)
    t_release = time.monotonic()

    sent = rig.heard.hands_between(t_press, t_release)
    assert sent, "no leader/hand published while the handle was dragged"
    x_sent = max(m.pos[0] for m in sent)
    assert x_sent - before.leader_target[0] > 0.5 * DRAG, f"targets sent reach only x = {x_sent:.3f} m"
    assert all(m.grip for m in sent)

    # the simulator's (smoothed) leader target and then the beam follow the drag's direction
    moved = c.wait_state(timeout=10.0,
                         predicate=lambda s: s.leader_target[0] - before.leader_target[0] > 0.5 * DRAG)
    assert abs(moved.leader_target[1] - before.leader_target[1]) < 0.25 * DRAG  # along x, not sideways
    beam = c.wait_state(timeout=15.0, predicate=lambda s: s.beam_pos[0] - before.beam_pos[0] > 0.2 * DRAG
                        and not s.fallen)
    assert beam.leader_stamp > 0.0

    # held still, the target keeps being re-sent fast enough for the simulator's staleness rule
    t0 = time.monotonic()
    time.sleep(2.0)
    held = rig.heard.hands_between(t0, t0 + 2.0)
    assert len(held) / 2.0 >= HOLD_RATE, f"held target re-sent at {len(held) / 2.0:.1f} Hz"
    assert abs(held[-1].pos[0] - x_sent) < 0.02, "the held target is the drag's last one"
    assert c.wait_state().leader_active
    rig.page.screenshot(path=str(rig.artifacts / "ui-after-drag.png"))


def test_a_drag_across_the_beam_moves_the_leader_sideways(rig: Rig) -> None:
    c = rig.client
    before = c.wait_state()
    drag_handle(rig.page, SIDE_DRAG, axis=1, steps=3)
    moved = c.wait_state(timeout=10.0,
                         predicate=lambda s: s.leader_target[1] - before.leader_target[1] > 0.5 * SIDE_DRAG)
    # sideways, at the same height: the person's hand moved across the beam, not up or along it
    # (the simulator's hand is critically damped towards the target, which the drag moves in y only)
    assert abs(moved.leader_target[2] - before.leader_target[2]) < 0.25 * SIDE_DRAG
    assert abs(moved.leader_target[0] - before.leader_target[0]) < 0.25 * SIDE_DRAG
    rig.page.screenshot(path=str(rig.artifacts / "ui-after-side-drag.png"))


CANVAS_JS = ("() => { const r = window.__viserMutable.canvas.getBoundingClientRect();"
             " return [r.left, r.top, r.right, r.bottom]; }")


def test_a_tall_window_shows_the_whole_robot_and_the_beam(rig: Rig) -> None:
    page = rig.page
    page.set_viewport_size({"width": 1400, "height": 1600})  # the robot was cut off at its left edge
    try:
        def in_view() -> bool:
            left, top, right, bottom = page.evaluate(CANVAS_JS)
            # the robot's feet and head (the base is at the pelvis, 0.97 m up), the beam's ends, the handle
            pts = project(page, "/robot", [[0.0, 0.0, -0.95], [0.0, 0.0, 0.8]])
            pts += project(page, "/beam", [[0.0, 0.0, 0.0]])
            pts += project(page, "/leader/handle", [[0.0, 0.0, 0.0]])
            return all(left <= x <= right and top <= y <= bottom for x, y in pts)
        _wait(in_view, 20.0, "the robot and the beam inside the 1400x1600 window's canvas", poll=0.5)
        page.screenshot(path=str(rig.artifacts / "ui-1400x1600.png"))
    finally:
        page.set_viewport_size({"width": 1100, "height": 650})


INPUT_VALUES_JS = "() => [...document.querySelectorAll('input')].map((i) => i.value)"


def test_the_plots_show_the_axis_chosen_in_the_panel(rig: Rig) -> None:
    page = rig.page
    page.get_by_label("axis", exact=True).click(force=True)
    page.get_by_role("option", name="yaw", exact=True).click(force=True)
    _wait(lambda: "Velocities (Fig. 6), yaw [deg/s]" in page.inner_text("body"), 20.0,
          "the velocity plot titled for yaw", poll=0.5)
    page.get_by_label("axis", exact=True).click(force=True)
    page.get_by_role("option", name="x", exact=True).click(force=True)
    _wait(lambda: "Velocities (Fig. 6), x [m/s]" in page.inner_text("body"), 20.0,
          "the velocity plot titled for x", poll=0.5)
    for _ in range(5):  # for the screenshot only: viser re-renders the panel, detaching the title now and then
        try:
            page.get_by_text("Velocities (Fig. 6), x [m/s]").scroll_into_view_if_needed(timeout=5000)
            break
        except PlaywrightError:
            time.sleep(0.5)
    page.screenshot(path=str(rig.artifacts / "ui-plots.png"))


def test_mode_is_switched_from_the_panel(rig: Rig) -> None:
    page, c = rig.page, rig.client
    # force: skip Playwright's wait for a still element, which takes frames, and frames are slow here
    page.get_by_label("mode", exact=True).click(force=True)
    page.get_by_role("option", name="passive", exact=True).click(force=True)
    tel = c.wait_telemetry(timeout=20.0, predicate=lambda t: t.mode == "passive")
    assert tel.mode == "passive"
    _wait(lambda: any(v.endswith("· passive") for v in page.evaluate(INPUT_VALUES_JS)), 20.0,
          "the FSM text showing the mode", poll=0.5)
    page.screenshot(path=str(rig.artifacts / "ui-mode.png"))
    # changed elsewhere (here: a client), the panel's selector follows the controller
    assert c.set_mode("follower") == "follower"
    _wait(lambda: "follower" in page.evaluate(INPUT_VALUES_JS), 20.0, "the mode selector showing follower",
          poll=0.5)


def test_the_estop_button_stops_the_robot_and_release_lets_it_follow(rig: Rig) -> None:
    page, c = rig.page, rig.client
    page.get_by_role("button", name="E-STOP").click(force=True)
    tel = c.wait_telemetry(timeout=20.0, predicate=lambda t: t.estop)
    assert tel.estop_causes == ("operator",)
    _wait(lambda: "STOPPED: e-stop pressed" in page.inner_text("body"), 20.0, "the panel showing the stop",
          poll=0.5)
    page.screenshot(path=str(rig.artifacts / "ui-estop.png"))
    page.get_by_role("button", name="Release").click(force=True)  # enabled with the STOPPED text
    tel = c.wait_telemetry(timeout=20.0, predicate=lambda t: "operator" not in (t.estop_causes or ()))
    if tel.estop:
        # the robot fell while stopped (real time beside a rendering browser on two cores: issue
        # 13's open real-time item), and a protective cause whose condition is present stays
        # through a release, as it must; once the scene is reset it is gone, and Release clears
        assert set(tel.estop_causes) <= {"fallen", "force", "beam_speed"}, tel.estop_causes
        assert c.reset()
        page.get_by_role("button", name="Release").click(force=True)
    assert not c.wait_telemetry(timeout=20.0, predicate=lambda t: not t.estop).estop_causes
    _wait(lambda: "following" in page.inner_text("body"), 20.0, "the panel showing the release", poll=0.5)


def test_bad_payloads_are_refused_and_the_ui_keeps_working(rig: Rig) -> None:
    c, page = rig.client, rig.page
    junk = [b"\xff\x00 not msgpack", msgpack.packb({"v": 1, "t": "yesterday"}),
            msgpack.packb([1, 2, 3]), encode(LeaderHand(t=1.0, pos=(0.0, 0.0, 0.0), grip=True))]
    for key in (c.keys.sim_state, c.keys.controller_telemetry):
        for payload in junk:
            c.session.put(key, payload)
    n_junk = 2 * len(junk)
    _wait(lambda: any(e.key.endswith(("sim/state", "controller/telemetry")) and "refused" in e.reason
                      for e in rig.heard.ui_errors), 10.0, "an errors/ui report of the refused payloads")

    def refused_shown() -> int:
        m = re.search(r"refused payloads (\d+)", page.inner_text("body"))
        return int(m.group(1)) if m else 0
    _wait(lambda: refused_shown() >= n_junk, 20.0, f"the health panel counting {n_junk} refused payloads",
          poll=0.5)
    assert "ui" in c.alive()
    # still live: the page's beam follows sim/state (its local position, under viser's z-up root, is in
    # world coordinates)
    def beam_matches() -> bool:
        st = c.wait_state()
        p = page.evaluate("() => window.__viserMutable.nodeRefFromName['/beam'].position.toArray()")
        # 2 cm, plus how far the beam moves in the 0.3 s a frame may take to reach the page here
        tolerance = 0.02 + 0.3 * math.hypot(*st.beam_vel[:3])
        return math.dist(p, st.beam_pos) < tolerance
    _wait(beam_matches, 20.0, "the page's beam at the simulator's beam pose", poll=0.5)
    page.screenshot(path=str(rig.artifacts / "ui-after-bad-payloads.png"))


def test_closing_the_tab_stops_leading(rig: Rig) -> None:
    assert rig.heard.hands_between(time.monotonic() - 1.0, time.monotonic()), "not leading before the close"
    rig.page.close()
    # the websocket closes and the UI's leader thread drops the hold: a gap of ten hold periods
    quiet = 10.0 / HOLD_RATE  # [s]
    _wait(lambda: not rig.heard.hands_between(time.monotonic() - quiet, time.monotonic()), 15.0,
          "leader/hand stopping after the tab closed")
    t0 = time.monotonic()
    time.sleep(1.0)
    assert not rig.heard.hands_between(t0, t0 + 1.0), "leader/hand still sent after the tab closed"
    st = rig.client.wait_state(predicate=lambda s: not s.leader_active, timeout=5.0)
    assert not st.leader_active  # the simulator's staleness rule: the leader's hand holds still

"""A recording watched in the web UI: `cocarry record` of a live simulator, then `cocarry replay`
onto a rig of its own with `cocarry ui` on that rig. The UI gets its `sim/model` from the replay
(the recording's) and follows the replayed states: first without a browser (the UI's loop runs
without one), then with a headless Chromium page watching a recorded lead."""

from __future__ import annotations

import re
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from benchmarks.browser import CHROMIUM, open_page, wait_for_scene
from protocol.client import RigClient
from protocol.codec import decode
from protocol.messages import SimModel, SimState
from protocol.session import ZenohCfg
from tests.conftest import cocarry, free_port, stop, wait_port
from tests.e2e.test_ui_restart import wait_stats
from tools.record import read_messages

pytestmark = pytest.mark.e2e


def test_the_web_ui_on_a_replay_rig_draws_the_recorded_robot(router: str, tmp_path: Path) -> None:
    out, stats = tmp_path / "run.mcap", tmp_path / "ui.json"
    sim = cocarry("sim", "--rig", "uirec", "--connect", router)
    client = RigClient("uirec", ZenohCfg(connect=(router,)))
    try:
        client.wait_alive(["sim"], timeout=120)
        live = client.model(timeout=30)
        rec = cocarry("record", str(out), "--rig", "uirec", "--connect", router, "--duration", "4", "--quiet")
        assert rec.wait(timeout=60) == 0
    finally:
        client.close()
        assert stop(sim) == 0
    models = [decode(r.key, SimModel, r.payload) for r in read_messages(out) if r.key == "cocarry/uirec/sim/model"]
    assert models and models[0].joint_names == live.joint_names

    ui = cocarry("ui", "--rig", "replay-ui", "--connect", router, "--port", str(free_port()),
                 "--stats-file", str(stats), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(ui.stdout.readline, "")), daemon=True).start()
    replay = None
    try:
        wait_stats(stats, lambda s: not s["model"], timeout=120)  # up, with no simulator on its rig
        replay = cocarry("replay", str(out), "--rig", "replay-ui", "--connect", router, "--speed", "0.5",
                         stderr=subprocess.PIPE, text=True)
        seen = wait_stats(stats, lambda s: s["model"] and s["sim_tick_hz"] > 50, timeout=30)
        assert "sim" not in seen["alive"]  # the replay holds no liveliness token: only its answers
        assert replay.wait(timeout=60) == 0
        answered = re.search(r"answered (\d+) sim/model queries", replay.stderr.read())
        assert answered and int(answered.group(1)) >= 1  # the UI's query reached the replay
        assert any(f"talos model: {len(live.joint_names)} joints" in ln for ln in list(lines)), lines[-20:]
    finally:
        if replay is not None and replay.poll() is None:
            stop(replay)
        assert stop(ui, timeout=30) == 0


LEAD = 0.15  # [m] the handle led forward (+x) while recording
# The position a scene node has in the page, in the server's (z-up) frame: that of its parent, here
# the identity frames "/" and "/leader" (three.js's own world is y-up, turned by viser's root).
NODE_POS_JS = "(name) => { const p = window.__viserMutable.nodeRefFromName[name].position; return [p.x, p.y, p.z]; }"


@pytest.mark.browser
def test_a_browser_on_a_replay_rig_shows_the_recorded_robot_and_leader(router: str, tmp_path: Path,
                                                                      artifacts: Path) -> None:
    """A person watching a recording in the browser: the recording holds a leader who moves the handle
    LEAD forward; replayed onto a rig of its own, the page's robot stands where the recording has
    it and the page's leader target follows the replayed one to its end."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM}")
    out = tmp_path / "led.mcap"
    sim = cocarry("sim", "--rig", "uirec2", "--connect", router)
    client = RigClient("uirec2", ZenohCfg(connect=(router,)))
    try:
        client.wait_alive(["sim"], timeout=120)
        p0 = np.array(client.model(timeout=30).leader_handle_pos)
        rec = cocarry("record", str(out), "--rig", "uirec2", "--connect", router, stderr=subprocess.PIPE, text=True)
        try:
            line = ""
            while "first message received" not in line:
                line = rec.stderr.readline()
                assert line, "cocarry record exited before receiving anything"
            t0 = time.monotonic()
            while (t := time.monotonic() - t0) < 5.0:  # still 1 s, LEAD over 3 s, still 1 s; at 50 Hz
                client.send_leader(p0 + np.array([LEAD * min(max(t - 1.0, 0.0), 3.0) / 3.0, 0.0, 0.0]))
                time.sleep(0.02)
        finally:
            assert stop(rec) == 0
    finally:
        client.close()
        assert stop(sim) == 0
    states = [decode(r.key, SimState, r.payload) for r in read_messages(out) if r.key == "cocarry/uirec2/sim/state"]
    assert states[-1].leader_target[0] - states[0].leader_target[0] > 0.9 * LEAD  # the recording holds the lead

    ui_port = free_port()
    ui = cocarry("ui", "--rig", "replay-ui2", "--connect", router, "--port", str(ui_port))
    viewer = RigClient("replay-ui2", ZenohCfg(connect=(router,)))
    assert viewer.latest_state() is None  # subscribed from here on
    replay = None
    try:
        wait_port(ui_port, timeout=120)
        with open_page(f"http://127.0.0.1:{ui_port}", width=800, height=500) as page:
            wait_for_scene(page)  # the robot's meshes, with no simulator on the rig
            replay = cocarry("replay", str(out), "--rig", "replay-ui2", "--connect", router, "--speed", "0.5",
                             stderr=subprocess.PIPE, text=True)
            shown: list[float] = []  # the page's leader target along x while the replay runs
            while replay.poll() is None:
                shown.append(page.evaluate(NODE_POS_JS, "/leader/target")[0])
                time.sleep(0.5)
            assert replay.returncode == 0, replay.stderr.read()
            last = viewer.latest_state()
            assert last is not None and last.t == pytest.approx(states[-1].t)  # the replay reached its end

            def on_page() -> tuple[np.ndarray, np.ndarray]:
                return (np.array(page.evaluate(NODE_POS_JS, "/leader/target")),
                        np.array(page.evaluate(NODE_POS_JS, "/robot")))

            deadline = time.monotonic() + 30.0
            while True:
                target, base = on_page()
                if np.linalg.norm(target - last.leader_target) < 5e-3 and np.linalg.norm(base - last.base_pos) < 5e-3:
                    break
                assert time.monotonic() < deadline, (
                    f"the page shows the leader target at {target}, the robot at {base}, 30 s after the replay's "
                    f"end at {last.leader_target}, {last.base_pos}")
                time.sleep(0.5)
            page.screenshot(path=str(artifacts / "ui-replay.png"))
        # the page followed the lead on its way, not only to its end
        x0 = states[0].leader_target[0]
        assert any(x0 + 0.1 * LEAD < x < x0 + 0.9 * LEAD for x in shown), shown
    finally:
        viewer.close()
        if replay is not None and replay.poll() is None:
            stop(replay)
        assert stop(ui, timeout=30) == 0

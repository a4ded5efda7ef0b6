"""A recording watched in the web UI: `cocarry record` of a live simulator, then `cocarry replay`
onto a rig of its own with `cocarry ui` on that rig. The UI gets its `sim/model` from the replay
(the recording's) and follows the replayed states (no browser needed: the UI's loop runs without
one)."""

from __future__ import annotations

import re
import subprocess
import threading
from pathlib import Path

import pytest

from protocol.client import RigClient
from protocol.codec import decode
from protocol.messages import SimModel
from protocol.session import ZenohCfg
from tests.conftest import cocarry, free_port, stop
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

"""The web UI survives a simulator restart: it keeps serving, re-reads sim/model and follows the
new simulator's states (no browser needed: the UI's loop runs without one)."""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import pytest

from protocol.client import RigClient
from protocol.session import ZenohCfg
from tests.conftest import cocarry, free_port, stop

pytestmark = pytest.mark.e2e


def wait_stats(path: Path, predicate, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    last: dict = {}
    while time.monotonic() < deadline:
        try:
            last = json.loads(path.read_text())
        except (OSError, ValueError):
            last = {}
        if last and predicate(last):
            return last
        time.sleep(0.2)
    raise AssertionError(f"UI stats never matched; last: {last}")


def test_ui_follows_a_restarted_simulator(router: str, tmp_path: Path) -> None:
    stats = tmp_path / "ui.json"
    sim = cocarry("sim", "--rig", "uirestart", "--connect", router)
    ui = cocarry("ui", "--rig", "uirestart", "--connect", router, "--port", str(free_port()),
                 "--stats-file", str(stats), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(ui.stdout.readline, "")), daemon=True).start()
    client = RigClient("uirestart", ZenohCfg(connect=(router,)))
    try:
        client.wait_alive(["sim", "ui"], timeout=120)
        wait_stats(stats, lambda s: s["model"] and s["sim_tick_hz"] > 50)
        assert stop(sim) == 0
        wait_stats(stats, lambda s: "sim" not in s["alive"] and s["sim_tick_hz"] < 1)
        sim = cocarry("sim", "--rig", "uirestart", "--connect", router)
        client.wait_alive(["sim"], timeout=120)
        wait_stats(stats, lambda s: "sim" in s["alive"] and s["sim_tick_hz"] > 50)
        assert ui.poll() is None and "ui" in client.alive()
        assert any("simulator restarted" in ln or "re-reading sim/model" in ln for ln in list(lines)), lines[-20:]
    finally:
        client.close()
        stop(sim)
        assert stop(ui, timeout=30) == 0

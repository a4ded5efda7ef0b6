"""Benchmark hook of the web UI: `measure()` runs the whole rig with the UI, drags the leader's
handle from a headless browser, and returns

- `ui_drag_to_sim_ms_p95` (and p50, n): from the UI's gizmo `on_update` event to the first
  `sim/state` whose `leader_stamp` equals the `t` the UI sent for it (the UI's own timestamps:
  `leader/hand` drag targets carry the event's wall time, which the simulator echoes);
- `ui_rss_mb`: resident memory of the UI process with one page connected, after the drags;
- `ui_scene_hz`: the UI's 3D scene update rate while the robot moves.

The figures come from the file `cocarry ui --stats-file` rewrites every second (`App.stats()`).
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

from benchmarks.browser import drag_handle, open_page, wait_for_scene
from protocol.client import RigClient
from protocol.session import ZenohCfg
from services.processes import cocarry_argv, free_port, interrupt, rss_mb, spawn, wait_port

REPO = Path(__file__).resolve().parents[1]


def _start(*args: str) -> subprocess.Popen:
    return spawn(cocarry_argv(*args), cwd=REPO, quiet=True)


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def measure(drags: int = 4, steps: int = 3, distance: float = 0.08, ready_timeout: float = 120.0) -> dict:
    """Start `cocarry up --headless` plus `cocarry ui --stats-file`, drag `drags` times back and
    forth by `distance` [m] in `steps` mouse moves each, and return the UI's figures."""
    rig = f"uibench{os.getpid()}"
    port, ui_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    stats = Path(f"/tmp/cocarry-ui-bench-{os.getpid()}.json")
    up = _start("up", "--headless", "--rig", rig, "--listen", endpoint)
    ui = None
    try:
        wait_port(port, timeout=30.0, alive=lambda: up.poll() is None)
        ui = _start("ui", "--rig", rig, "--connect", endpoint, "--port", str(ui_port), "--stats-file", str(stats))
        with RigClient(rig, ZenohCfg(connect=(endpoint,))) as client:
            client.wait_alive(["sim", "controller", "ui"], timeout=ready_timeout)
            with open_page(f"http://127.0.0.1:{ui_port}", width=1100, height=650) as page:
                wait_for_scene(page)
                for i in range(drags):
                    drag_handle(page, distance if i % 2 == 0 else -distance, axis=0, steps=steps)
                    time.sleep(1.0)
                time.sleep(1.5)  # one more stats write after the last echo
                figures = _read(stats)
                rss = rss_mb(ui.pid)
        lat = figures.get("drag_to_sim_ms", {})
        return {
            "ui_drag_to_sim_ms_p95": lat.get("p95"),
            "ui_drag_to_sim_ms_p50": lat.get("p50"),
            "ui_drag_samples": lat.get("n", 0),
            "ui_rss_mb": rss,
            "ui_scene_hz": figures.get("ui_scene_hz"),
        }
    finally:
        if ui is not None:
            interrupt(ui)
        interrupt(up)
        stats.unlink(missing_ok=True)


if __name__ == "__main__":
    print(json.dumps(measure(), indent=2))

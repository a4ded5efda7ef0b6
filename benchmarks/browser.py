"""Driving the UI from a real headless browser (Playwright + the system's Chromium): open the page,
wait for the scene, find the leader handle's gizmo on screen, drag it with the mouse.

Used by the browser tests and by `benchmarks.ui`. Playwright is imported only when a page is opened,
and never downloads a browser: it runs the Chromium at `CHROMIUM` (software WebGL, SwiftShader).
"""

from __future__ import annotations

import contextlib
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from web_ui.scene import GIZMO_NAME

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
    "--disable-quic",
)
GIZMO_SCALE = 0.35  # must match the scene's transform controls
GRAB_FRACTION = 0.85  # along an arrow of the gizmo, as a fraction of its scale: the arrow's grip


@contextlib.contextmanager
def open_page(url: str, width: int = 1280, height: int = 800, chromium: str = CHROMIUM,
              timeout_s: float = 60.0) -> Iterator:
    """A Playwright page on `url` in a fresh headless Chromium profile (closed on exit)."""
    from playwright.sync_api import sync_playwright

    if not Path(chromium).exists():
        raise FileNotFoundError(f"no Chromium at {chromium} (apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="cocarry-chromium-") as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile, executable_path=chromium, headless=True, args=list(CHROMIUM_ARGS),
            viewport={"width": width, "height": height},
        )
        try:
            page = ctx.pages[0] if ctx.pages else ctx.new_page()
            page.set_default_timeout(timeout_s * 1000.0)
            page.goto(url)
            yield page
        finally:
            ctx.close()


def wait_for_scene(page, timeout_s: float = 90.0) -> None:
    """Until the gizmo exists in the page's three.js scene and the robot's meshes arrived."""
    page.wait_for_function(
        """(name) => {
            const m = window.__viserMutable;
            if (!m || !m.camera || !m.canvas || !m.nodeRefFromName) return false;
            const g = m.nodeRefFromName[name];
            const beam = m.nodeRefFromName['/beam'];
            return !!(g && beam && m.nodeRefFromName['/robot'] && m.canvas.clientWidth > 0);
        }""",
        arg=GIZMO_NAME, timeout=timeout_s * 1000.0, polling=250,
    )
    # The docked panel settles its width after the first frames: wait until the canvas keeps its size.
    last = None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rect = page.evaluate("() => { const r = window.__viserMutable.canvas.getBoundingClientRect();"
                             " return [r.left, r.top, r.width, r.height]; }")
        if rect == last:
            return
        last = rect
        time.sleep(1.0)
    raise TimeoutError(f"the canvas kept resizing for {timeout_s} s")


_PROJECT_JS = """([name, local]) => {
    const m = window.__viserMutable;
    const obj = m.nodeRefFromName[name];
    obj.updateWorldMatrix(true, false);
    m.camera.updateMatrixWorld();
    const rect = m.canvas.getBoundingClientRect();
    return local.map((p) => {
        const v = obj.position.clone().set(p[0], p[1], p[2]).applyMatrix4(obj.matrixWorld).project(m.camera);
        return [rect.left + (v.x + 1) / 2 * rect.width, rect.top + (1 - v.y) / 2 * rect.height, v.z];
    });
}"""


def project(page, name: str, local_points) -> list[tuple[float, float]]:
    """Pixel coordinates of points given in the frame of scene node `name`."""
    out = page.evaluate(_PROJECT_JS, [name, [list(map(float, p)) for p in local_points]])
    return [(float(x), float(y)) for x, y, _z in out]


def drag_handle(page, dx: float, axis: int = 0, steps: int = 4, pause_s: float = 0.0) -> dict:
    """Drag the gizmo's arrow along world `axis` by about `dx` metres with the mouse (`steps`
    mouse moves). Returns the screen points used and the wall times of press and release."""
    grab = [0.0, 0.0, 0.0]
    grab[axis] = GRAB_FRACTION * GIZMO_SCALE
    far = list(grab)
    far[axis] += dx
    (x0, y0), (x1, y1) = project(page, GIZMO_NAME, [grab, far])
    page.mouse.move(x0, y0)
    t_press = time.time()
    page.mouse.down()
    for i in range(1, steps + 1):
        f = i / steps
        page.mouse.move(x0 + f * (x1 - x0), y0 + f * (y1 - y0))
        if pause_s:
            time.sleep(pause_s)
    page.mouse.up()
    return {"from": (x0, y0), "to": (x1, y1), "t_press": t_press, "t_release": time.time()}

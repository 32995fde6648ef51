"""Headless Chromium through Playwright, the way this machine allows it.

Debian's chromium at /usr/bin/chromium (never ``playwright install``), the flags of
shared/notes/meshcat.md, a fresh profile per launch (Playwright's own). Where Chromium
or Playwright is missing the browser tests skip with instructions — unless
QPIK_REQUIRE_BROWSER is set (.ci/run sets it), which turns the skip into a failure
(tests/optional.py).
"""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
import threading

import numpy as np
from optional import unavailable

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]
HOW = ("install Debian's chromium (apt-get update && apt-get install -y chromium) and "
       "pip install -e '.[test]' for Playwright")


def require_browser() -> None:
    missing = []
    if not os.path.exists(CHROMIUM):
        missing.append(CHROMIUM)
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("playwright")
    if missing:
        unavailable("QPIK_REQUIRE_BROWSER", f"browser tests need {', '.join(missing)}: {HOW}")


class Browser:
    def __init__(self) -> None:
        from playwright.sync_api import sync_playwright

        # Playwright gives every launch a fresh, empty profile of its own.
        self._pw = sync_playwright().start()
        self.browser = self._pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)

    def page(self, width: int = 900, height: int = 700):
        return self.browser.new_page(viewport={"width": width, "height": height})

    def close(self) -> None:
        self.browser.close()
        self._pw.stop()


def screenshot(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(float)


def region_diff(a: np.ndarray, b: np.ndarray, xy, half: int) -> float:
    x, y = round(xy[0]), round(xy[1])
    sl = (slice(max(y - half, 0), y + half), slice(max(x - half, 0), x + half))
    return float(np.abs(a[sl] - b[sl]).mean())


PROJECT_JS = """(path) => {
  let node = viewer.scene_tree;
  for (const part of path.split('/').filter(s => s)) {
    node = node.children[part];
    if (node === undefined) return null;
  }
  const obj = node.object; obj.updateMatrixWorld(true);
  const cam = viewer.camera; cam.updateMatrixWorld(true);
  const m = obj.matrixWorld.elements, V = cam.matrixWorldInverse.elements,
        P = cam.projectionMatrix.elements;
  const mul = (M, v) => [0, 1, 2, 3].map(i => M[i]*v[0] + M[i+4]*v[1] + M[i+8]*v[2] + M[i+12]*v[3]);
  const c = mul(P, mul(V, [m[12], m[13], m[14], 1]));
  const r = viewer.renderer.domElement.getBoundingClientRect();
  return [r.left + (c[0]/c[3] + 1) / 2 * r.width, r.top + (1 - c[1]/c[3]) / 2 * r.height];
}"""

HAS_NODE_JS = """(path) => {
  if (typeof viewer === 'undefined') return false;
  let node = viewer.scene_tree;
  for (const part of path.split('/').filter(s => s)) {
    node = node.children[part];
    if (node === undefined) return false;
  }
  return true;
}"""


def serve(*args, process=False):
    """Start ``qpik ARGS`` (a demo or ``run --viz``); yields the dashboard's URL (and the
    process, with ``process=True``)."""
    p = subprocess.Popen([sys.executable, "-m", "qpik.cli", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    line = p.stdout.readline()
    match = re.search(r"open (http://127\.0\.0\.1:\d+/)", line)
    assert match, line
    # keep reading its status lines: a full pipe would block the demo (and its exit)
    threading.Thread(target=lambda: [None for _ in p.stdout], daemon=True).start()
    yield (match.group(1), p) if process else match.group(1)
    p.terminate()
    p.wait(20)
    p.stdout.close()


def open_page(browser, url):
    page = browser.page(1400, 900)
    page.console_errors = []
    page.requests = []
    page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    page.on("request", lambda r: page.requests.append(r.url))
    # Software WebGL draws the 3-D view at a few frames a second on two cores, and
    # Playwright's actionability checks wait on frames: a fill took 7-14 s here.
    page.set_default_timeout(60000)
    page.goto(url)
    page.wait_for_function("() => window.qpikDashboard && qpikDashboard.received > 5",
                           timeout=60000)
    return page


#: Resolves after two animation frames: the frame that was pending is composited.
DRAWN_JS = "() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))"


def wait_drawn(page, timeout: float = 60000) -> None:
    """Wait until the renderer has drawn what the scene holds now: MeshCat clears
    ``needs_render`` when it draws the changed scene (the dashboard may hold a slow frame
    back: viz/app.js ``paceRenders``), then two animation frames composite it. Events, not
    a fixed wait; for a scene that nothing moves."""
    page.wait_for_function("() => !viewer.needs_render", timeout=timeout)
    page.evaluate(DRAWN_JS)


def wait_messages(page, n: int, timeout: float = 60000) -> None:
    """Wait for n more telemetry messages (the page's own count): an event, where a fixed
    wait would depend on the machine's load."""
    n0 = page.evaluate("() => qpikDashboard.received")
    page.wait_for_function(f"() => qpikDashboard.received >= {n0 + n}", timeout=timeout)


def state(page, key):
    return page.evaluate(f"() => qpikDashboard.last.{key}")

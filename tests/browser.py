"""Headless Chromium through Playwright, the way this machine allows it.

Debian's chromium at /usr/bin/chromium (never ``playwright install``), the flags of
shared/notes/meshcat.md, a fresh profile per launch (Playwright's own). Where Chromium
or Playwright is missing the browser tests skip with instructions — unless QPIK_REQUIRE_BROWSER=1
(set by .ci/run), which turns the skip into a failure.
"""

from __future__ import annotations

import io
import os

import numpy as np
import pytest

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
        msg = f"browser tests need {', '.join(missing)}: {HOW}"
        if os.environ.get("QPIK_REQUIRE_BROWSER") == "1":
            pytest.fail(msg + " (QPIK_REQUIRE_BROWSER=1: not skipping)")
        pytest.skip(msg)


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

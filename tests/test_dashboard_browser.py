"""Issue 7: the dashboard in a real browser (headless Chromium through Playwright), on the
Panda demo that all of this file's tests share (the other scenes: test_scenes_browser.py)."""

import math
import re
import time

import numpy as np
import pytest
from browser import open_page, serve, state, wait_messages

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def demo():
    yield from serve("demo")


@pytest.fixture
def page(browser, demo):
    page = open_page(browser, demo)
    yield page
    page.close()


def test_loads_clean_and_stays_on_loopback(page):
    page.wait_for_function("() => window.viewer !== undefined", timeout=60000)
    wait_messages(page, 20)  # 20 telemetry messages drawn without a console error
    assert page.console_errors == []
    hosts = {re.match(r"\w+://([^/]+)", u).group(1) for u in page.requests if "://" in u
             and not u.startswith("data:")}
    assert hosts and all(h.startswith("127.0.0.1:") for h in hosts), hosts
    # a kinematic tree: no closure panel (the four-bar's page has one: test_scenes_browser)
    assert not page.is_visible("#panel-closure")


REDRAWS_JS = "() => [qpikDashboard.plots.redraws, performance.now()]"


def test_plots_receive_data(page):
    step0 = int(page.inner_text("#step").split()[0])
    r0, t0 = page.evaluate(REDRAWS_JS)
    wait_messages(page, 20)
    r1, t1 = page.evaluate(REDRAWS_JS)
    assert int(page.inner_text("#step").split()[0]) > step0
    # redrawn, at most PLOT_HZ = 10 times a second (viz/app.js), not at every message
    assert 1 <= r1 - r0 <= 10 * (t1 - t0) / 1000 + 2, (r1 - r0, t1 - t0)
    # the plots hold data that changes: uPlot's canvases are drawn with new series
    qdot_now = state(page, "qdot")
    wait_messages(page, 5)
    assert state(page, "qdot") != qdot_now


VIEW_JS = "() => [performance.now(), {...qpikDashboard.view}, viewer.needs_render]"


#: Every WebGL render of the page at least 80 ms: a slow renderer on any machine (this
#: one's software WebGL is slow already; a GPU would not be).
SLOW_RENDERS_JS = """() => { const r = viewer.renderer, draw = r.render.bind(r);
  r.render = (scene, camera) => { const t = performance.now(); draw(scene, camera);
                                  while (performance.now() - t < 80) {} }; }"""


def test_a_slow_3d_view_takes_at_most_half_of_the_page(page):
    """With every frame made slow (over 50 ms), the page holds the next frame back for as
    long (viz/app.js paceRenders), so over a window of the moving demo the frames' cost
    is at most half of the time plus half of the frames at its two ends (the first may
    have started before it); frames were held back; the view is still drawn and the
    telemetry comes in meanwhile."""
    wait_messages(page, 20)
    page.evaluate(SLOW_RENDERS_JS)
    page.wait_for_function("() => qpikDashboard.view.cost_ms > 80", timeout=60000)
    page.evaluate("() => { qpikDashboard.view.max_ms = 0; }")  # this window's largest
    t0, v0, _ = page.evaluate(VIEW_JS)
    n0 = page.evaluate("() => qpikDashboard.received")
    page.wait_for_function(f"() => qpikDashboard.view.renders >= {v0['renders'] + 12}",
                           timeout=120000)
    t1, v1, _ = page.evaluate(VIEW_JS)
    busy, elapsed = v1["busy_ms"] - v0["busy_ms"], t1 - t0
    assert busy <= 0.5 * elapsed + v1["max_ms"] + 1.0, (busy, elapsed, v1)
    assert v1["paced"] > v0["paced"]  # slow frames were held back (the scene kept moving)
    assert page.evaluate("() => qpikDashboard.received") > n0
    # the held-back changes are drawn at later frames
    page.wait_for_function(f"() => qpikDashboard.view.renders > {v1['renders']}",
                           timeout=60000)


def test_swivel_slider_moves_the_elbow_and_not_the_hand(page):
    page.click("#pause")
    page.click("#reset")  # back to q0, paused: the swivel sits at its initial angle
    page.wait_for_function("() => qpikDashboard.last.paused && qpikDashboard.last.step === 0",
                           timeout=60000)
    elbow0, swivel0 = state(page, "elbow"), state(page, "swivel_deg")
    page.fill("#secondary", "60")  # fires 'input': the slider's command
    page.click("#resume")
    page.wait_for_function(f"() => Math.abs(qpikDashboard.last.swivel_deg - {swivel0 + 60.0})"
                           " < 2.0", timeout=60000)  # gain 10/s: within 2° after ~0.4 s
    elbow1, swivel1 = state(page, "elbow"), state(page, "swivel_deg")
    moved = sum((a - b) ** 2 for a, b in zip(elbow0, elbow1, strict=True)) ** 0.5
    assert moved > 0.05, (elbow0, elbow1)  # a 60° swing on a ~0.1 m circle
    assert abs(swivel1 - (swivel0 + 60.0)) < 2.0, (swivel0, swivel1)
    assert state(page, "hand_drift_max_m") <= 1e-6


def test_pause_stops_the_step_counter(page):
    page.click("#pause")
    page.wait_for_function("() => qpikDashboard.last.paused === true", timeout=60000)
    s0 = state(page, "step")
    wait_messages(page, 10)  # the telemetry goes on while paused; the steps do not
    assert state(page, "step") == s0
    page.click("#resume")
    page.wait_for_function(f"() => qpikDashboard.last.step > {s0}", timeout=60000)


def test_malformed_command_shows_an_error_and_changes_nothing(page):
    method = state(page, "method")
    page.evaluate("() => qpikDashboard.ws.send('{\"cmd\": \"set_method\", \"value\": 7}')")
    page.wait_for_function("() => qpikDashboard.errors.length > 0", timeout=60000)
    text = page.inner_text("#message")
    assert "set_method" in text and "not one of" in text
    assert page.eval_on_selector("#message", "e => e.className").endswith("error")
    page.evaluate("() => qpikDashboard.ws.send('garbage')")
    page.wait_for_function("() => qpikDashboard.errors.length > 1", timeout=60000)
    assert "not JSON" in page.inner_text("#message")
    wait_messages(page, 3)
    assert state(page, "method") == method
    assert state(page, "status") in ("optimal", "scaled", "least_squares", "singular")


# -- issue 12, items 3 and 4 -------------------------------------------------------------------
def slider(page, id_):
    return float(page.eval_on_selector(f"#{id_}", "e => e.value"))


def secondary_now(page):
    """(the slider's value, the controller's) read at once, from the same telemetry."""
    return page.evaluate("() => [Number(document.getElementById('secondary').value), "
                         "qpikDashboard.last.secondary_value]")


def test_reset_brings_the_page_back_in_step(page):
    """After reset the sliders show the controller's state (the sine again, no offset)
    and the plots one time axis from the reset on."""
    page.fill("#secondary", "40")
    page.fill("#off-x", "0.05")
    page.wait_for_function("() => Math.abs(qpikDashboard.last.secondary_value - 40) < 1e-6 &&"
                           " Math.abs(qpikDashboard.last.offset[0] - 0.05) < 1e-9",
                           timeout=60000)
    page.wait_for_function("() => qpikDashboard.t.length >= 40", timeout=60000)  # plots fill
    # reset while paused: the new epoch's clock stands at 0 until resumed, so what the plots
    # hold does not depend on how late a loaded machine delivers the first new message
    page.click("#pause")
    page.wait_for_function("() => qpikDashboard.last.paused", timeout=60000)
    epoch = state(page, "epoch")
    page.click("#reset")
    page.wait_for_function(f"() => qpikDashboard.last.epoch > {epoch} && "
                           "qpikDashboard.last.paused && qpikDashboard.last.step === 0",
                           timeout=60000)
    wait_messages(page, 2)
    assert set(page.evaluate("() => qpikDashboard.t")) == {0.0}  # the old samples are gone
    assert state(page, "offset") == [0.0, 0.0, 0.0] and slider(page, "off-x") == 0.0
    resumed = time.monotonic()
    page.click("#resume")
    wait_messages(page, 10)
    m = page.evaluate("() => qpikDashboard.last")
    # the clock restarted at the reset: no more run time than wall time since the resume
    assert not m["paused"] and 0.0 < m["t"] < time.monotonic() - resumed + 0.5
    # the demo's own ±60° sine (period 5 s) again, not the 40° the slider had set
    assert abs(m["secondary_value"] - 60.0 * math.sin(2 * math.pi * m["t"] / 5.0)) < 0.5
    assert slider(page, "off-x") == 0.0
    wait_messages(page, 2)  # a later telemetry message: on a fast machine the reads above
    shown, real = secondary_now(page)  # and this one could otherwise share one
    assert abs(shown - real) <= 0.5 and abs(real - m["secondary_value"]) > 0  # the sine, live
    t, kept = page.evaluate("() => [qpikDashboard.t, qpikDashboard.plot_points]")
    # one time axis from the reset on: from 0 unless the plots' window is full (a loaded
    # machine answers each of these reads seconds late, and the window is 10 s)
    assert t[-1] > 0.0 and bool(np.all(np.diff(t) >= 0)) and 0 < len(t) <= kept
    assert t[0] == 0.0 or (len(t) == kept and t[0] > 0.0), (t[0], len(t))


def test_a_fresh_page_shows_the_running_sine(browser, demo):
    page = open_page(browser, demo)
    try:
        page.wait_for_function("() => Math.abs(qpikDashboard.last.secondary_value) > 20",
                               timeout=60000)
        wait_messages(page, 2)  # the slider follows the telemetry it has just received
        shown, real = secondary_now(page)
        assert abs(shown - real) <= 0.5, (shown, real)  # the slider's step is 0.5°
        assert page.inner_text("#secondary-value") != ""
    finally:
        page.close()


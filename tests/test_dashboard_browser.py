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
    page.wait_for_function("() => window.viewer !== undefined", timeout=30000)
    wait_messages(page, 20)  # 20 telemetry messages drawn without a console error
    assert page.console_errors == []
    hosts = {re.match(r"\w+://([^/]+)", u).group(1) for u in page.requests if "://" in u
             and not u.startswith("data:")}
    assert hosts and all(h.startswith("127.0.0.1:") for h in hosts), hosts
    # a kinematic tree: no closure panel (the four-bar's page has one: test_scenes_browser)
    assert not page.is_visible("#panel-closure")


def test_plots_receive_data(page):
    step0 = int(page.inner_text("#step").split()[0])
    wait_messages(page, 20, timeout=5000)  # >= 4 Hz even on a loaded machine (20 Hz here)
    assert int(page.inner_text("#step").split()[0]) > step0
    # the plots hold data that changes: uPlot's canvases are drawn with new series
    qdot_now = state(page, "qdot")
    wait_messages(page, 5)
    assert state(page, "qdot") != qdot_now


def test_swivel_slider_moves_the_elbow_and_not_the_hand(page):
    page.click("#pause")
    page.click("#reset")  # back to q0, paused: the swivel sits at its initial angle
    page.wait_for_function("() => qpikDashboard.last.paused && qpikDashboard.last.step === 0",
                           timeout=5000)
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
    page.wait_for_function("() => qpikDashboard.last.paused === true", timeout=5000)
    s0 = state(page, "step")
    wait_messages(page, 10)  # the telemetry goes on while paused; the steps do not
    assert state(page, "step") == s0
    page.click("#resume")
    page.wait_for_function(f"() => qpikDashboard.last.step > {s0}", timeout=5000)


def test_malformed_command_shows_an_error_and_changes_nothing(page):
    method = state(page, "method")
    page.evaluate("() => qpikDashboard.ws.send('{\"cmd\": \"set_method\", \"value\": 7}')")
    page.wait_for_function("() => qpikDashboard.errors.length > 0", timeout=5000)
    text = page.inner_text("#message")
    assert "set_method" in text and "not one of" in text
    assert page.eval_on_selector("#message", "e => e.className").endswith("error")
    page.evaluate("() => qpikDashboard.ws.send('garbage')")
    page.wait_for_function("() => qpikDashboard.errors.length > 1", timeout=5000)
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
                           timeout=20000)
    page.wait_for_function("() => qpikDashboard.t.length >= 40", timeout=60000)  # plots fill
    # reset while paused: the new epoch's clock stands at 0 until resumed, so what the plots
    # hold does not depend on how late a loaded machine delivers the first new message
    page.click("#pause")
    page.wait_for_function("() => qpikDashboard.last.paused", timeout=20000)
    epoch = state(page, "epoch")
    page.click("#reset")
    page.wait_for_function(f"() => qpikDashboard.last.epoch > {epoch} && "
                           "qpikDashboard.last.paused && qpikDashboard.last.step === 0",
                           timeout=20000)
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
    shown, real = secondary_now(page)
    assert abs(shown - real) <= 0.5 and abs(real - m["secondary_value"]) > 0  # the sine, live
    t = page.evaluate("() => qpikDashboard.t")
    assert t[0] == 0.0 and t[-1] > 0.0 and bool(np.all(np.diff(t) >= 0))  # one time axis


def test_a_fresh_page_shows_the_running_sine(browser, demo):
    page = open_page(browser, demo)
    try:
        page.wait_for_function("() => Math.abs(qpikDashboard.last.secondary_value) > 20",
                               timeout=15000)
        wait_messages(page, 2)  # the slider follows the telemetry it has just received
        shown, real = secondary_now(page)
        assert abs(shown - real) <= 0.5, (shown, real)  # the slider's step is 0.5°
        assert page.inner_text("#secondary-value") != ""
    finally:
        page.close()


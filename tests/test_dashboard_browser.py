"""Issue 7: the dashboard in a real browser (headless Chromium through Playwright)."""

import re
import subprocess
import sys

import pytest

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def demo():
    p = subprocess.Popen([sys.executable, "-m", "qpik.cli", "demo"], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    line = p.stdout.readline()
    match = re.search(r"open (http://127\.0\.0\.1:\d+/)", line)
    assert match, line
    yield match.group(1)
    p.terminate()
    p.wait(20)
    p.stdout.close()


@pytest.fixture
def page(browser, demo):
    page = browser.page(1400, 900)
    page.console_errors = []
    page.requests = []
    page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    page.on("request", lambda r: page.requests.append(r.url))
    page.goto(demo)
    page.wait_for_function("() => window.qpikDashboard && qpikDashboard.received > 5",
                           timeout=60000)
    yield page
    page.close()


def state(page, key):
    return page.evaluate(f"() => qpikDashboard.last.{key}")


def test_loads_clean_and_stays_on_loopback(page):
    page.wait_for_function("() => window.viewer !== undefined", timeout=30000)
    page.wait_for_timeout(1000)
    assert page.console_errors == []
    hosts = {re.match(r"\w+://([^/]+)", u).group(1) for u in page.requests if "://" in u
             and not u.startswith("data:")}
    assert hosts and all(h.startswith("127.0.0.1:") for h in hosts), hosts


def test_plots_receive_data(page):
    n0 = page.evaluate("() => qpikDashboard.received")
    step0 = int(page.inner_text("#step").split()[0])
    page.wait_for_timeout(1000)
    n1 = page.evaluate("() => qpikDashboard.received")
    assert n1 - n0 >= 20  # >= 20 Hz
    assert int(page.inner_text("#step").split()[0]) > step0
    # the plots hold data that changes: uPlot's canvases are drawn with new series
    qdot_now = state(page, "qdot")
    page.wait_for_timeout(500)
    assert state(page, "qdot") != qdot_now


def test_swivel_slider_moves_the_elbow_and_not_the_hand(page):
    page.click("#pause")
    page.click("#reset")  # back to q0, paused: the swivel sits at its initial angle
    page.wait_for_function("() => qpikDashboard.last.paused && qpikDashboard.last.step === 0",
                           timeout=5000)
    elbow0, swivel0 = state(page, "elbow"), state(page, "swivel_deg")
    page.fill("#secondary", "60")  # fires 'input': the slider's command
    page.click("#resume")
    page.wait_for_timeout(2500)
    elbow1, swivel1 = state(page, "elbow"), state(page, "swivel_deg")
    moved = sum((a - b) ** 2 for a, b in zip(elbow0, elbow1, strict=True)) ** 0.5
    assert moved > 0.05, (elbow0, elbow1)  # a 60° swing on a ~0.1 m circle
    assert abs(swivel1 - (swivel0 + 60.0)) < 2.0, (swivel0, swivel1)
    assert state(page, "hand_drift_max_m") <= 1e-6


def test_pause_stops_the_step_counter(page):
    page.click("#pause")
    page.wait_for_function("() => qpikDashboard.last.paused === true", timeout=5000)
    s0 = state(page, "step")
    page.wait_for_timeout(800)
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
    page.wait_for_timeout(300)
    assert state(page, "method") == method
    assert state(page, "status") in ("optimal", "scaled", "least_squares")

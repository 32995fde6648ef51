"""Issue 7: the dashboard in a real browser (headless Chromium through Playwright)."""

import math
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytestmark = pytest.mark.browser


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


@pytest.fixture(scope="module")
def demo():
    yield from serve("demo")


def open_page(browser, url):
    page = browser.page(1400, 900)
    page.console_errors = []
    page.requests = []
    page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    page.on("request", lambda r: page.requests.append(r.url))
    page.goto(url)
    page.wait_for_function("() => window.qpikDashboard && qpikDashboard.received > 5",
                           timeout=60000)
    return page


@pytest.fixture
def page(browser, demo):
    page = open_page(browser, demo)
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
    page.wait_for_timeout(2000)  # the plots fill
    epoch = state(page, "epoch")
    clicked = time.monotonic()
    page.click("#reset")
    page.wait_for_function(f"() => qpikDashboard.last.epoch > {epoch}", timeout=20000)
    page.wait_for_timeout(1500)
    m = page.evaluate("() => qpikDashboard.last")
    # the clock restarted at the reset: no more run time than wall time since the click
    # (on a loaded machine the page may see the new epoch seconds late)
    assert m["offset"] == [0.0, 0.0, 0.0] and m["t"] < time.monotonic() - clicked + 0.5
    # the demo's own ±60° sine (period 5 s) again, not the 40° the slider had set
    assert abs(m["secondary_value"] - 60.0 * math.sin(2 * math.pi * m["t"] / 5.0)) < 0.5
    assert slider(page, "off-x") == 0.0
    shown, real = secondary_now(page)
    assert abs(shown - real) <= 0.5 and abs(real - m["secondary_value"]) > 0  # the sine, live
    t = page.evaluate("() => qpikDashboard.t")
    assert t and 0.0 <= t[0] < 1.0 and bool(np.all(np.diff(t) >= 0))


def test_a_fresh_page_shows_the_running_sine(browser, demo):
    page = open_page(browser, demo)
    try:
        page.wait_for_function("() => Math.abs(qpikDashboard.last.secondary_value) > 20",
                               timeout=15000)
        page.wait_for_timeout(200)
        shown, real = secondary_now(page)
        assert abs(shown - real) <= 0.5, (shown, real)  # the slider's step is 0.5°
        assert page.inner_text("#secondary-value") != ""
    finally:
        page.close()


@pytest.fixture(scope="module")
def no_secondary():
    yield from serve("run", "hand_circle", "--viz", "--steps", "10000000")


def test_no_secondary_control_without_a_secondary_task(browser, no_secondary):
    page = open_page(browser, no_secondary)
    try:
        assert not page.is_visible("#secondary")
        assert "no secondary task" in page.inner_text("#controls-note")
        assert all(page.is_visible(f"#off-{a}") for a in "xyz")  # the hand's pose: x, y, z
        page.evaluate("() => qpikDashboard.send({cmd: 'set_secondary', value: 10})")
        page.wait_for_function("() => qpikDashboard.errors.length > 0", timeout=20000)
        assert "no secondary task" in page.inner_text("#message")
        assert page.evaluate("() => qpikDashboard.acks") == 0
    finally:
        page.close()


@pytest.fixture(scope="module")
def planar():
    yield from serve("demo", "--robot", "planar2r")


def test_hand_offsets_only_along_the_axes_the_task_controls(browser, planar):
    page = open_page(browser, planar)
    try:
        assert page.is_visible("#off-x") and page.is_visible("#off-y")
        assert not page.is_visible("#off-z") and not page.is_visible("#secondary")
        page.evaluate("() => qpikDashboard.send({cmd: 'set_offset', axis: 'z', value: 0.1})")
        page.wait_for_function("() => qpikDashboard.errors.length > 0", timeout=20000)
        assert "does not control z" in page.inner_text("#message")
        page.fill("#off-x", "0.05")  # and the one that acts, acts
        page.wait_for_function("() => Math.abs(qpikDashboard.last.offset[0] - 0.05) < 1e-9",
                               timeout=20000)
    finally:
        page.close()


@pytest.fixture
def planar_process():
    yield from serve("demo", "--robot", "planar2r", process=True)


def meshcat_child(p) -> int:
    out = subprocess.run(["pgrep", "-P", str(p.pid), "-f", "qpik.viz.meshcat_server"],
                         capture_output=True, text=True).stdout.split()
    assert len(out) == 1, out
    return int(out[0])


def test_a_dead_3d_view_is_restarted_and_the_page_says_so(browser, planar_process):
    """Issue 13: the MeshCat child is killed; the page says the view is restarting,
    reconnects to the new server (on the same port) while the plots go on, and says the
    view is lost once the restarts are used up."""
    import os
    import signal

    from qpik.viz.viewer import RESTARTS

    url, p = planar_process
    page = open_page(browser, url)
    try:
        page.wait_for_function("() => window.viewer && viewer.connection.readyState === 1 "
                               "&& document.getElementById('view-status').textContent === ''",
                               timeout=60000)
        page.evaluate("""() => {
            window.seen = [];
            const el = document.getElementById('view-status');
            new MutationObserver(() => seen.push(el.textContent))
                .observe(el, {childList: true, characterData: true, subtree: true});
            window.firstConnection = viewer.connection;
        }""")
        os.kill(meshcat_child(p), signal.SIGKILL)
        page.wait_for_function("() => qpikDashboard.last.viewer_restarts === 1 && "
                               "qpikDashboard.last.viewer === 'ok'", timeout=60000)
        page.wait_for_function("() => viewer.connection !== firstConnection && "
                               "viewer.connection.readyState === 1", timeout=30000)
        assert any("restarting" in text for text in page.evaluate("() => seen")), \
            page.evaluate("() => seen")
        n0 = page.evaluate("() => qpikDashboard.received")
        page.wait_for_timeout(500)
        assert page.evaluate("() => qpikDashboard.received") > n0  # the plots went on
        for k in range(RESTARTS):
            os.kill(meshcat_child(p), signal.SIGKILL)
            if k < RESTARTS - 1:
                page.wait_for_function(f"() => qpikDashboard.last.viewer_restarts === {k + 2}"
                                       " && qpikDashboard.last.viewer === 'ok'",
                                       timeout=60000)
        page.wait_for_function("() => qpikDashboard.last.viewer === 'lost'", timeout=60000)
        assert "is lost" in page.inner_text("#view-status")
        n0 = page.evaluate("() => qpikDashboard.received")
        page.wait_for_timeout(500)
        assert page.evaluate("() => qpikDashboard.received") > n0  # the controller runs on
    finally:
        page.close()


@pytest.fixture(scope="module")
def collision_scene():
    yield from serve("run", "panda_table", "--viz", "--steps", "10000000")


def test_obstacles_pairs_and_the_distance_plot_are_shown_and_the_ball_can_be_moved(
        browser, collision_scene):
    """Issue 14: the obstacles are in the 3-D scene (the ball moving), the close pairs are
    drawn, the distance plot runs, the ball's sliders move it while every pair stays d_s
    apart, and the page offers no null-space method (it has no inequalities)."""
    from browser import HAS_NODE_JS

    page = open_page(browser, collision_scene)
    try:
        for node in ("meshcat/qpik/obstacles/ball", "meshcat/qpik/obstacles/table",
                     "meshcat/qpik/pairs"):
            page.wait_for_function(f"() => ({HAS_NODE_JS})('{node}')", timeout=60000)
        assert page.is_visible("#plot-distance") and page.is_visible("#obs-x")
        assert "ball" in page.inner_text("#row-obs-x")
        assert page.evaluate("() => [...document.getElementById('method').options]"
                             ".map(o => o.value)") == ["qp"]
        ball_y = """() => viewer.scene_tree.children.meshcat.children.qpik.children.obstacles
                    .children.ball.object.matrix.elements[13]"""
        y0 = page.evaluate(ball_y)
        page.wait_for_timeout(1000)
        assert page.evaluate(ball_y) < y0 - 0.02  # it moves at 0.1 m/s toward the arm
        page.wait_for_function("() => qpikDashboard.last.min_distance !== null", timeout=20000)
        page.fill("#obs-x", "0.3")
        page.wait_for_function("() => Math.abs(qpikDashboard.last.obstacle_offset[0] - 0.3)"
                               " < 1e-9", timeout=20000)
        seen = []
        for _ in range(20):
            page.wait_for_timeout(100)
            seen.append(page.evaluate("() => qpikDashboard.last.min_distance"))
        assert min(seen) >= 0.02 - 1e-6, seen
        assert page.inner_text("#closest-pair").count("–") == 1
        page.evaluate("() => qpikDashboard.send({cmd: 'set_method', value: 'nullspace'})")
        page.wait_for_function("() => qpikDashboard.errors.length > 0", timeout=20000)
        assert "only the 'qp' method has" in page.inner_text("#message")
        assert page.console_errors == []
    finally:
        page.close()



@pytest.fixture(scope="module")
def humanoid():
    yield from serve("run", "talos_reach", "--viz", "--steps", "10000000")


def test_humanoid_scene_runs_on_the_page_and_its_swivel_moves(browser, humanoid):
    """Issue 15: Talos (nq 35, nv 34) on the dashboard: one velocity plot series per
    velocity coordinate (the base's six by name), a bar per limited joint, the swivel
    slider moves the left arm's swivel while both feet stay (drift <= 1e-6 m), and only
    the QP method is offered (the support polygon is an inequality)."""
    page = open_page(browser, humanoid)
    try:
        cfg = page.evaluate("() => window.QPIK")
        assert len(cfg["joint_names"]) == 34 and cfg["joint_names"][0] == "root_joint.vx"
        assert cfg["v_max"][:6] == [None] * 6  # a free base: no speed limit
        assert len(cfg["bar_names"]) == 28 == page.locator("#bars .bar").count()
        assert len(state(page, "q")) == 35 and len(state(page, "qdot")) == 34
        assert page.evaluate("() => [...document.getElementById('method').options]"
                             ".map(o => o.value)") == ["qp"]
        page.wait_for_function("() => qpikDashboard.last.t > 4.5", timeout=60000)
        swivel0 = state(page, "swivel_deg")
        page.fill("#secondary", "30")
        page.wait_for_function(f"() => Math.abs(((qpikDashboard.last.swivel_deg - "
                               f"({swivel0} + 30)) % 360 + 540) % 360 - 180) < 2",
                               timeout=30000)  # (angles near ±180° wrap)
        assert state(page, "hand_drift_max_m") <= 1e-6  # the feet: the level-0 frames
        assert page.console_errors == []
    finally:
        page.close()


@pytest.fixture(scope="module")
def plant_scene():
    yield from serve("sim", "panda_circle", "--mode", "acceleration", "--viz", "--steps",
                     "10000000")


def test_the_plant_panel_shows_the_tracking_error_and_the_torques(browser, plant_scene):
    """Issue 17: ``qpik sim FILE --viz`` serves the dashboard on the MuJoCo plant: its
    panel plots the tracking error (under a millimetre on the Panda's circle at
    acceleration level) and the largest torque's share of its limit, and the 3-D view
    moves with the plant's configuration."""
    page = open_page(browser, plant_scene)
    try:
        assert page.is_visible("#plot-plant")
        assert page.inner_text("#plant-mode") == "acceleration"
        page.wait_for_function("() => qpikDashboard.last.t > 1.0", timeout=60000)
        plant = state(page, "plant")
        assert plant["mode"] == "acceleration"
        assert 0 < plant["tracking_error_max_m"] < 1e-3
        assert 0 < plant["torque_share"] < 1 and plant["limit_violations"] == 0
        q0 = state(page, "q")  # the circle runs: the view's configuration moves
        page.wait_for_function(f"() => qpikDashboard.last.q.some((v, j) => Math.abs(v - "
                               f"{q0}[j]) > 1e-3)", timeout=20000)
        assert "saturated 0" in page.inner_text("#plant-counts")
        assert page.console_errors == []
    finally:
        page.close()

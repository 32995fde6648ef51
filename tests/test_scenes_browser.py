"""The dashboard's other scenes in a real browser: one server per test.

Every server runs its controller in real time beside a MeshCat server. Module-scoped they
all lived until the module ended, five at once on two cores, and the page of the last
ones starved (a slider's fill timed out). Each fixture here ends with its test.
"""

import subprocess

import pytest
from browser import open_page, serve, state, wait_messages

pytestmark = pytest.mark.browser


@pytest.fixture
def no_secondary():
    yield from serve("run", "hand_circle", "--viz", "--steps", "10000000")


def test_no_secondary_control_without_a_secondary_task(browser, no_secondary):
    page = open_page(browser, no_secondary)
    try:
        assert not page.is_visible("#secondary")
        assert "no secondary task" in page.inner_text("#controls-note")
        assert all(page.is_visible(f"#off-{a}") for a in "xyz")  # the hand's pose: x, y, z
        page.evaluate("() => qpikDashboard.send({cmd: 'set_secondary', value: 10})")
        page.wait_for_function("() => qpikDashboard.errors.length > 0", timeout=60000)
        assert "no secondary task" in page.inner_text("#message")
        assert page.evaluate("() => qpikDashboard.acks") == 0
    finally:
        page.close()


@pytest.fixture
def planar():
    yield from serve("demo", "--robot", "planar2r")


def test_hand_offsets_only_along_the_axes_the_task_controls(browser, planar):
    page = open_page(browser, planar)
    try:
        assert page.is_visible("#off-x") and page.is_visible("#off-y")
        assert not page.is_visible("#off-z") and not page.is_visible("#secondary")
        page.evaluate("() => qpikDashboard.send({cmd: 'set_offset', axis: 'z', value: 0.1})")
        page.wait_for_function("() => qpikDashboard.errors.length > 0", timeout=60000)
        assert "does not control z" in page.inner_text("#message")
        page.fill("#off-x", "0.05")  # and the one that acts, acts
        page.wait_for_function("() => Math.abs(qpikDashboard.last.offset[0] - 0.05) < 1e-9",
                               timeout=60000)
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
                               "viewer.connection.readyState === 1", timeout=60000)
        assert any("restarting" in text for text in page.evaluate("() => seen")), \
            page.evaluate("() => seen")
        wait_messages(page, 3)  # the plots went on
        for k in range(RESTARTS):
            os.kill(meshcat_child(p), signal.SIGKILL)
            if k < RESTARTS - 1:
                page.wait_for_function(f"() => qpikDashboard.last.viewer_restarts === {k + 2}"
                                       " && qpikDashboard.last.viewer === 'ok'",
                                       timeout=60000)
        page.wait_for_function("() => qpikDashboard.last.viewer === 'lost'", timeout=60000)
        assert "is lost" in page.inner_text("#view-status")
        wait_messages(page, 3)  # the controller runs on
    finally:
        page.close()


@pytest.fixture
def collision_scene():
    yield from serve("run", "panda_table", "--viz", "--steps", "10000000")


def test_obstacles_pairs_and_the_distance_plot_are_shown_and_the_ball_can_be_moved(
        browser, collision_scene):
    """Issue 14: the obstacles are in the 3-D scene (the ball moving), the close pairs are
    drawn, the distance plot runs, the ball's sliders glide it while every pair stays d_s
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
        # it moves at 0.1 m/s toward the arm
        page.wait_for_function(f"() => ({ball_y})() < {y0 - 0.02}", timeout=60000)
        page.wait_for_function("() => qpikDashboard.last.min_distance !== null", timeout=60000)
        t_move = state(page, "t")
        page.fill("#obs-x", "0.3")
        # the ball glides there (session.OBSTACLE_SPEED)
        page.wait_for_function("() => Math.abs(qpikDashboard.last.obstacle_offset[0] - 0.3)"
                               " < 1e-9", timeout=60000)
        # the distance plot's samples from the move on, the glide's with them (read in
        # one call: each round trip waits for a frame of software WebGL, ~4 s here under
        # load)
        after = f"qpikDashboard.series.dist.filter((d, i) => qpikDashboard.series.t[i] > {t_move})"
        page.wait_for_function(f"() => {after}.length >= 20", timeout=60000)
        seen = page.evaluate(f"() => {after}")
        assert None not in seen and min(seen) >= 0.02 - 1e-6, seen
        assert page.inner_text("#closest-pair").count("–") == 1
        page.evaluate("() => qpikDashboard.send({cmd: 'set_method', value: 'nullspace'})")
        page.wait_for_function("() => qpikDashboard.errors.length > 0", timeout=60000)
        assert "only the 'qp' method has" in page.inner_text("#message")
        assert page.console_errors == []
    finally:
        page.close()



@pytest.fixture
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
                               timeout=60000)  # (angles near ±180° wrap)
        assert state(page, "hand_drift_max_m") <= 1e-6  # the feet: the level-0 frames
        assert page.console_errors == []
    finally:
        page.close()


@pytest.fixture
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
                               f"{q0}[j]) > 1e-3)", timeout=60000)
        assert "saturated 0" in page.inner_text("#plant-counts")
        assert page.console_errors == []
    finally:
        page.close()


@pytest.fixture
def box_scene():
    yield from serve("run", "baxter_box", "--viz", "--steps", "10000000")


def test_the_box_is_drawn_in_the_hands_and_carried(browser, box_scene):
    """Issue 27: Baxter's box is in the 3-D scene where the left gripper carries it, and
    rises and falls with it; the page's hand controls act on the box's task (all three
    axes of the left gripper's pose), not on the grasp."""
    from browser import HAS_NODE_JS

    page = open_page(browser, box_scene)
    try:
        # the page parses Baxter's Collada meshes before the scene's later nodes: 75 s
        # here with software WebGL on two cores
        page.wait_for_function(f"() => ({HAS_NODE_JS})('meshcat/qpik/carried/box')",
                               timeout=240000)
        wait_placed(page, "box")
        z = ("() => viewer.scene_tree.children.meshcat.children.qpik.children.carried"
             ".children.box.object.matrix.elements[14]")
        z0 = page.evaluate(z)
        page.wait_for_function(f"() => Math.abs(({z})() - {z0}) > 0.03", timeout=60000)
        assert all(page.is_visible(f"#off-{a}") for a in "xyz")
        assert page.console_errors == []
    finally:
        page.close()


def wait_placed(page, body: str) -> None:
    """Wait for the carried body's first transform: its node is made (set_object) one
    message before the transform that places it, and a loaded machine reads between
    the two the identity (the world's origin, 9 cm from the Allegro's ball)."""
    page.wait_for_function(
        "() => { const e = viewer.scene_tree.children.meshcat.children.qpik.children"
        f".carried.children.{body}.object.matrix.elements; "
        "return Math.hypot(e[12], e[13], e[14]) > 1e-6; }", timeout=60000)


@pytest.fixture
def ball_scene():
    yield from serve("run", "allegro_ball", "--viz", "--steps", "10000000")


def test_the_ball_is_drawn_where_the_fingertips_hold_it(browser, ball_scene):
    """Issue 27: the Allegro hand's ball is in the 3-D scene at the object pose its
    fingertips fit, turning with them (its drawn rotation changes, its centre stays)."""
    from browser import HAS_NODE_JS

    page = open_page(browser, ball_scene)
    try:
        page.wait_for_function(f"() => ({HAS_NODE_JS})('meshcat/qpik/carried/ball')",
                               timeout=240000)
        wait_placed(page, "ball")
        m = ("() => viewer.scene_tree.children.meshcat.children.qpik.children.carried"
             ".children.ball.object.matrix.elements")
        first = page.evaluate(m)
        # the x axis's y component: sin of the turn about z, ±10° on the sine
        page.wait_for_function(f"() => Math.abs(({m})()[1] - {first[1]}) > 0.05",
                               timeout=60000)
        now = page.evaluate(m)
        assert max(abs(a - b) for a, b in zip(now[12:15], first[12:15], strict=True)) < 1e-3
        assert page.console_errors == []
    finally:
        page.close()


@pytest.fixture
def mechanism():
    yield from serve("run", "fourbar_crank", "--viz", "--steps", "10000000")


MECHANISM_JS = """() => {
  const q = viewer.scene_tree.children.meshcat.children.qpik.children;
  const names = (k) => q[k] ? Object.keys(q[k].children).sort() : [];
  const at = (n) => { const e = n.object.matrix.elements; return [e[12], e[13], e[14]]; };
  const c = q.closures.children.coupler_rocker.children;
  return {motors: names("motors"), passive: names("passive"), closures: names("closures"),
          a: at(c.a), b: at(c.b)};
}"""


def test_a_mechanism_shows_its_closure_its_motor_and_its_residual(browser, mechanism):
    """Issue 26: the four-bar's page draws its closure's two ends together (the loop is
    shut) as the crank turns them around, its motor (the crank) apart from its passive
    joints, and plots the closure residual: at most 1e-8 in every sample."""
    from browser import HAS_NODE_JS

    page = open_page(browser, mechanism)
    try:
        page.wait_for_function(f"() => ({HAS_NODE_JS})('meshcat/qpik/passive/rocker')",
                               timeout=60000)
        first = page.evaluate(MECHANISM_JS)
        assert first["motors"] == ["crank"] and first["passive"] == ["coupler", "rocker"]
        assert first["closures"] == ["coupler_rocker"]
        # the two ends drawn together (each end's transform is a message of its own: a
        # read that falls between the two of one frame sees them a frame apart, 3e-4 m)
        closed = (f"() => {{ const m = ({MECHANISM_JS})(); "
                  "return m.a.every((x, i) => Math.abs(x - m.b[i]) < 1e-6); }")
        page.wait_for_function(closed, timeout=60000)
        page.wait_for_function(f"() => qpikDashboard.series.closure.length >= 20 && "
                               f"Math.abs(({MECHANISM_JS})().a[0] - {first['a'][0]}) > 0.01",
                               timeout=60000)
        page.wait_for_function(closed, timeout=60000)  # there too, the crank turned
        residuals = page.evaluate("() => qpikDashboard.series.closure")
        assert len(residuals) >= 20 and max(residuals) <= 1e-8, residuals
        assert page.is_visible("#plot-closure")
        assert "coupler_rocker; motors crank" in page.inner_text("#closure-names")
        assert page.console_errors == []
    finally:
        page.close()

"""Issue 12, item 2: the dashboard's 3-D view frames every shipped robot.

The camera once stood where it framed the srs7 and looked at the world origin: the Panda
was small and off to one side, a planar arm lay edge-on. Every robot's demo view is
checked here by projecting the robot's visual geometry (its mesh vertices, a primitive's
box) through a model of MeshCat's perspective camera; one browser test checks that model
against the page (the page's own projection of the same points, and the pixels the robot
covers on it).
"""

import numpy as np
import pinocchio as pin
import pytest
from browser import HAS_NODE_JS, screenshot, wait_drawn
from matplotlib.path import Path
from scipy.spatial import ConvexHull

from qpik.dashboard.server import bind
from qpik.demo import DEMO_FILES, LiveRun, demo_scenario, start_dashboard, swept_configurations
from qpik.viz import Viewer
from qpik.viz.camera import frame_robot
from qpik.viz.viewer import load_visuals

#: The 3-D pane of a 1400 x 900 window (pixels); the browser test reads it off the page.
PANE = (940, 900)
#: MeshCat's perspective camera: vertical field of view (three.js's default there).
FOV_DEG = 75.0


def pixels(view, points, size=PANE):
    """Pixel coordinates (from the pane's top left) of ``points`` (N x 3, base axes) seen
    by a perspective camera at view.target + view.offset looking at view.target, up +z,
    and their depth in front of it."""
    eye = view.target + view.offset
    f = (view.target - eye) / np.linalg.norm(view.offset)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(points) - eye
    depth = d @ f
    t = np.tan(np.radians(FOV_DEG) / 2)
    w, h = size
    x = (d @ r) / (depth * t * w / h)
    y = (d @ u) / (depth * t)
    return np.column_stack([(x + 1) / 2 * w, (1 - y) / 2 * h]), depth


class Visuals:
    """A robot's visual geometry as point sets: a mesh's vertices, a primitive's
    bounding box corners (in each geometry's own frame)."""

    def __init__(self, robot) -> None:
        self.model, self.geom = load_visuals(robot)
        self.data, self.gdata = self.model.createData(), self.geom.createData()
        self.local = []
        for go in self.geom.geometryObjects:
            shape = go.geometry
            if hasattr(shape, "vertices"):
                self.local.append(np.asarray(shape.vertices()))
            else:
                shape.computeLocalAABB()
                lo, hi = shape.aabb_local.min_, shape.aabb_local.max_
                self.local.append(np.array([[(lo, hi)[i >> a & 1][a] for a in range(3)]
                                            for i in range(8)]))

    def points(self, q) -> list[np.ndarray]:
        """Each geometry's points in base coordinates at q."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata)
        return [p @ M.rotation.T + M.translation
                for p, M in zip(self.local, self.gdata.oMg, strict=True)]


def covered_share(view, parts, size=PANE, cell=5) -> float:
    """The share of the pane that the parts' projected convex hulls cover (on a grid of
    ``cell`` pixels)."""
    w, h = size
    gx, gy = np.meshgrid(np.arange(cell / 2, w, cell), np.arange(cell / 2, h, cell))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    hit = np.zeros(len(grid), dtype=bool)
    for pts in parts:
        px, _ = pixels(view, pts[::max(1, len(pts) // 3000)], size)
        hull = ConvexHull(px)
        hit |= Path(px[hull.vertices]).contains_points(grid)
    return float(hit.mean())


@pytest.mark.parametrize("name", list(DEMO_FILES))
def test_the_view_frames_the_robot(name):
    """The demo's view (Viewer.frame over the scenario's own motion): the robot at its
    start spans at least a third of the pane one way and covers at least 1 % of it (the
    convex hulls of its parts), and at every fifth configuration of the motion none of
    it leaves the pane or comes behind the camera."""
    sc = demo_scenario(name)
    swept = swept_configurations(sc)
    view = frame_robot(sc.robot, swept)  # what Viewer.frame(swept) sets
    w, h = PANE
    visuals = Visuals(sc.robot)
    for k, q in enumerate([sc.q0, *swept[::5]]):
        parts = visuals.points(q)
        px, depth = pixels(view, np.vstack(parts))
        assert depth.min() > 0.05, (k, depth.min())
        lo, hi = px.min(axis=0), px.max(axis=0)
        assert lo.min() > 2 and hi[0] < w - 3 and hi[1] < h - 3, (k, lo, hi)
        if k == 0:
            extent = (hi - lo) / np.array([w, h])
            assert extent.max() >= 0.33, extent
            assert covered_share(view, parts) >= 0.01


PAGE_PIXELS_JS = """(pts) => {
  const node = viewer.scene_tree.children.meshcat.object; node.updateMatrixWorld(true);
  const cam = viewer.camera; cam.updateMatrixWorld(true);
  const m = node.matrixWorld.elements, V = cam.matrixWorldInverse.elements,
        P = cam.projectionMatrix.elements;
  const mul = (M, v) => [0, 1, 2, 3].map(i => M[i]*v[0] + M[i+4]*v[1] + M[i+8]*v[2] + M[i+12]*v[3]);
  const r = viewer.renderer.domElement.getBoundingClientRect();
  return {size: [r.width, r.height], px: pts.map(p => {
    const c = mul(P, mul(V, mul(m, [p[0], p[1], p[2], 1])));
    return [(c[0]/c[3] + 1) / 2 * r.width, (1 - c[1]/c[3]) / 2 * r.height]; })};
}"""


def wait_ready(page, viewer) -> None:
    page.wait_for_function(HAS_NODE_JS, arg=f"meshcat/qpik/ready/{viewer.mark_ready()}",
                           timeout=90000)
    wait_drawn(page)  # the frame that has it is drawn


@pytest.mark.browser
def test_the_page_shows_the_view_the_camera_model_computes(browser):
    """The Panda's demo on the page: the page's camera projects the robot's points where
    the model of test_the_view_frames_the_robot does (to 1e-6 pixel: the same arithmetic),
    on a pane of the size it assumes, and the pixels the drawn robot covers span a third
    of the pane and stay off its edges."""
    sc = demo_scenario("panda")
    sockets = bind(0)  # the dashboard's port first: MeshCat accepts only its page
    viewer = Viewer(sc.robot, allow_ports=[sockets[0].getsockname()[1]])
    session = server = None
    try:
        live = LiveRun(sc, viewer, realtime=False)
        view = viewer.frame(swept_configurations(sc))
        viewer.show(live.q)
        session, server = start_dashboard(live, viewer, sockets=sockets)
        page = browser.page(1400, 900)
        page.goto(server.url)
        wait_ready(page, viewer)
        assert page.inner_text("#view-status") == ""  # the loading note is gone
        points = np.vstack([p[::200] for p in Visuals(sc.robot).points(live.q)])
        seen = page.evaluate(PAGE_PIXELS_JS, points.tolist())
        assert tuple(round(v) for v in seen["size"]) == PANE
        expected, _ = pixels(view, points)
        assert np.abs(np.array(seen["px"]) - expected).max() < 1e-6  # pixels
        box = page.evaluate("() => { const r = document.getElementById('meshcat-pane')"
                            ".getBoundingClientRect(); return [r.left, r.top, r.width, "
                            "r.height]; }")
        x0, y0, w, h = (round(v) for v in box)
        shown = screenshot(page)[y0:y0 + h, x0:x0 + w]
        viewer.vis["robot"].set_property("visible", False)
        wait_ready(page, viewer)
        hidden = screenshot(page)[y0:y0 + h, x0:x0 + w]
        page.close()
        arm = np.abs(shown - hidden).sum(axis=2) > 30
        rows, cols = np.flatnonzero(arm.any(axis=1)), np.flatnonzero(arm.any(axis=0))
        assert rows.size and cols.size, "the robot is not drawn"
        assert max((rows[-1] - rows[0]) / h, (cols[-1] - cols[0]) / w) >= 0.33
        assert arm.mean() >= 0.01, arm.mean()
        assert rows[0] > 2 and cols[0] > 2 and rows[-1] < h - 3 and cols[-1] < w - 3
    finally:
        if session is not None:
            session.stop()
            server.stop()
        viewer.close()

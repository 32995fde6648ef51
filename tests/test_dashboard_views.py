"""Issue 12, item 2: the dashboard's 3-D view frames every shipped robot.

The camera once stood where it framed the srs7 and looked at the world origin: the Panda
was small and off to one side, a planar arm lay edge-on. Each robot's demo is opened in
the dashboard, the robot is shown and hidden, and the pixels it covers are measured.
"""

import numpy as np
import pytest
from browser import HAS_NODE_JS, screenshot, wait_drawn

from qpik.dashboard.server import bind
from qpik.demo import DEMO_FILES, LiveRun, demo_scenario, start_dashboard, swept_configurations
from qpik.viz import Viewer

pytestmark = pytest.mark.browser


def wait_ready(page, viewer) -> None:
    page.wait_for_function(HAS_NODE_JS, arg=f"meshcat/qpik/ready/{viewer.mark_ready()}",
                           timeout=90000)
    wait_drawn(page)  # the frame that has it is drawn


@pytest.mark.parametrize("name", list(DEMO_FILES))
def test_the_view_frames_the_robot(browser, name):
    sc = demo_scenario(name)
    sockets = bind(0)  # the dashboard's port first: MeshCat accepts only its page
    viewer = Viewer(sc.robot, allow_ports=[sockets[0].getsockname()[1]])
    session = server = None
    try:
        live = LiveRun(sc, viewer, realtime=False)
        viewer.frame(swept_configurations(sc))
        viewer.show(live.q)
        session, server = start_dashboard(live, viewer, sockets=sockets)
        page = browser.page(1400, 900)
        page.goto(server.url)
        wait_ready(page, viewer)
        assert page.inner_text("#view-status") == ""  # the loading note is gone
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
        height, width = (rows[-1] - rows[0]) / h, (cols[-1] - cols[0]) / w
        # a reasonable part of the view: the arm spans at least a third of it one way...
        assert max(height, width) >= 0.33, (height, width)
        assert arm.mean() >= 0.01, arm.mean()
        # ... and none of it is cut off by the edges of the view
        assert rows[0] > 2 and cols[0] > 2 and rows[-1] < h - 3 and cols[-1] < w - 3, (
            rows[0], rows[-1], cols[0], cols[-1], h, w)
    finally:
        if session is not None:
            session.stop()
            server.stop()
        viewer.close()

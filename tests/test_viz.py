"""Issue 5: the MeshCat server qpik owns, and the live view in a real browser."""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from browser import HAS_NODE_JS, PROJECT_JS, region_diff, screenshot, wait_drawn
from conftest import robot

from qpik.demo import LiveRun, demo_scenario
from qpik.viz import MeshcatServer, Viewer

pytestmark = pytest.mark.meshcat


def listening_addresses(port: int) -> set[str]:
    """Local addresses of LISTEN sockets on ``port``, from /proc/net/tcp{,6}."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if int(p, 16) == port and state == "0A":
                out.add(addr)
    return out


def test_server_listens_on_loopback_only():
    with MeshcatServer() as server:
        web = server.web_port
        zmq_port = int(server.zmq_url.rsplit(":", 1)[1])
        for port in (web, zmq_port):
            assert listening_addresses(port) == {"0100007F"}  # 127.0.0.1, nothing else
            socket.create_connection(("127.0.0.1", port), timeout=2).close()
            # Another address of this machine (still loopback): refused, as would be
            # every external interface.
            with pytest.raises(OSError):
                socket.create_connection(("127.0.0.2", port), timeout=2).close()


def children_of(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(d.name))
    return kids


def gone(pid: int, timeout: float = 10.0) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            if state == "Z":
                return True
        except FileNotFoundError:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("how", ["sigint", "sigterm", "sigkill", "normal"])
def test_server_dies_with_the_demo(how):
    steps = "2000" if how == "normal" else "100000000"
    # (SIGINT at its default in the demo: a pytest started in the background of a shell
    # without job control ignores SIGINT, and a child inherits an ignored signal)
    p = subprocess.Popen([sys.executable, "-m", "qpik.cli", "demo", "--steps", steps],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = p.stdout.readline()
        assert "http://127.0.0.1:" in line, line
        servers = children_of(p.pid)
        assert servers, "no MeshCat server child"
        if how == "sigint":
            p.send_signal(signal.SIGINT)
        elif how == "sigterm":
            p.send_signal(signal.SIGTERM)
        elif how == "sigkill":
            p.kill()
        p.wait(30)
        for pid in servers:
            assert gone(pid), f"MeshCat server {pid} survived {how}"
        if how in ("sigint", "sigterm", "normal"):
            assert p.returncode == 0
    finally:
        if p.poll() is None:
            p.kill()
        p.stdout.close()


@pytest.mark.parametrize("name", ["panda", "baxter"])
def test_the_elbow_demos_track_what_they_ask(name):
    """`qpik demo --robot panda|baxter` asks the self-motion for what it can give (the
    swivel angle): every level's residual stays ~0 over the whole run, not only at the
    final instant, and the elbow does travel."""
    out = subprocess.run([sys.executable, "-m", "qpik.cli", "demo", "--robot", name,
                          "--no-viz", "--steps", "1500", "--json"], capture_output=True,
                         text=True, check=True).stdout
    m = json.loads(out.strip().splitlines()[-1])
    assert m["steps"] == 1500 and m["status_counts"] == {"optimal": 1500}
    assert all(r["max"] <= 1e-6 for r in m["level_residuals"]), m["level_residuals"]
    assert m["elbow_travel_m"] >= 0.05 and m["joint_limit_violations"] == 0


def test_display_does_not_slow_the_controller():
    """push() only hands the state over: with the display blocked (a stalled browser or
    server), the control loop's pushes still all return, and frames are dropped."""
    r = robot("srs7")
    viewer = Viewer(r, fps=60)
    release = threading.Event()
    entered = threading.Event()
    real_show = viewer.show

    def stalled_show(q, info=None):
        entered.set()
        release.wait(30)
        real_show(q, info)

    viewer.show = stalled_show
    try:
        viewer.start()
        viewer.push(r.home)
        assert entered.wait(10)  # the display thread is now stuck inside show()
        for k in range(2000):  # the controller keeps stepping and pushing
            viewer.push(r.home + 1e-4 * k)
        assert not release.is_set() and viewer.frames_shown == 0
        release.set()
        assert viewer.flush()
        assert 1 <= viewer.frames_shown < 10  # only the latest state was shown after the stall
    finally:
        release.set()
        viewer.close()


def wait_token(page, token: str, timeout_ms: int = 60000) -> None:
    page.wait_for_function(HAS_NODE_JS, arg=f"meshcat/qpik/ready/{token}", timeout=timeout_ms)
    wait_drawn(page)  # the frame that has it is drawn


@pytest.mark.browser
def test_live_view_draws_the_arm_and_the_elbow_moves(browser):
    scenario = demo_scenario("srs7")
    r = scenario.robot
    viewer = Viewer(r)
    try:
        live = LiveRun(scenario, None, realtime=False)
        viewer.show(live.q)
        page = browser.page()
        page.goto(viewer.url)
        wait_token(page, viewer.mark_ready())
        before = screenshot(page)
        hand = page.evaluate(PROJECT_JS, "meshcat/qpik/markers/hand")
        elbow0 = page.evaluate(PROJECT_JS, "meshcat/qpik/markers/elbow")
        assert hand and elbow0
        # The arm is drawn: hiding it changes the pixels where it stands.
        viewer.vis["robot"].set_property("visible", False)
        viewer.vis["qpik"].set_property("visible", False)
        wait_token(page, viewer.mark_ready())
        empty = screenshot(page)
        assert region_diff(before, empty, elbow0, 12) > 20
        assert region_diff(before, empty, hand, 6) > 20
        viewer.vis["robot"].set_property("visible", True)
        viewer.vis["qpik"].set_property("visible", True)
        # Advance the demo to the crest of the swivel sine (t = 1.25 s, +60 deg).
        for _ in range(1250):
            live.step()
        viewer.show(live.q)
        wait_token(page, viewer.mark_ready())
        after = screenshot(page)
        elbow1 = page.evaluate(PROJECT_JS, "meshcat/qpik/markers/elbow")
        assert np.hypot(elbow1[0] - elbow0[0], elbow1[1] - elbow0[1]) > 20
        assert region_diff(before, after, elbow0, 12) > 20   # the elbow left its old place
        assert region_diff(before, after, elbow1, 12) > 20   # and is drawn at the new one
        assert region_diff(before, after, hand, 4) < 3       # the hand did not move
        assert live.monitor.pos_drift < 1e-6
    finally:
        viewer.close()


def recorded_frames(html: Path) -> int:
    """How many frames the HTML file's MeshCat animation holds (its set_animation
    command, msgpack in a data URL)."""
    import base64
    import re

    import msgpack

    for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html.read_text()):
        command = msgpack.unpackb(base64.b64decode(blob), strict_map_key=False)
        if command.get("type") == "set_animation":
            return len(command["animations"][0]["clip"]["tracks"][0]["keys"])
    raise AssertionError(f"no animation in {html}")


@pytest.mark.browser
def test_recording_plays_offline(browser, tmp_path):
    html = tmp_path / "demo.html"
    # headless, faster than real time: the frames are taken on the run's own clock
    subprocess.run([sys.executable, "-m", "qpik.cli", "demo", "--no-viz", "--steps", "2500",
                    "--record", str(html)], check=True, capture_output=True, timeout=300)
    assert html.stat().st_size > 100_000
    assert recorded_frames(html) == 75  # 2.5 s at 30 frames a second
    page = browser.page()
    requests = []
    page.on("request", lambda req: requests.append(req.url))
    page.route("**/*", lambda route: route.continue_() if route.request.url.startswith("file:")
               else route.abort())
    page.goto(html.as_uri())
    page.wait_for_function(HAS_NODE_JS, arg="meshcat/robot", timeout=60000)
    page.wait_for_function("() => viewer.animator && viewer.animator.playing !== undefined",
                           timeout=60000)
    # Several moments, not two: the recorded swing is symmetric about its crest, so two
    # fixed moments can show the same pose.
    shots = []
    for _ in range(5):
        # 0.3 s of the animation's own time (MeshCat's Animator.time), then its frame
        # drawn: an event of the player, not a fixed wait that a loaded machine stretches
        t0 = page.evaluate("() => viewer.animator.time")
        page.wait_for_function("t0 => Math.abs(viewer.animator.time - t0) >= 0.3", arg=t0,
                               timeout=60000)
        wait_drawn(page)
        shots.append(screenshot(page))
    moved = max(np.abs(a - b).mean() for i, a in enumerate(shots) for b in shots[i + 1:])
    assert moved > 0.05  # the arm moved between the moments
    assert all(u.startswith("file:") or u.startswith("data:") or u.startswith("blob:")
               for u in requests), [u for u in requests if not u.startswith("file:")]
    assert os.path.exists(html)


def test_a_dead_meshcat_server_is_restarted_and_said_so(capfd):
    """Issue 13: the MeshCat child dies (killed); the display thread restarts it on the
    same port with the whole scene, says so on the terminal, and gives up after
    RESTARTS tries while the caller runs on."""
    import http.client

    from qpik.viz.viewer import RESTARTS

    scenario = demo_scenario("planar2r")
    viewer = Viewer(scenario.robot)
    try:
        viewer.start()
        port = viewer.server.web_port
        for k in range(1, RESTARTS + 2):
            old = viewer.server.pid
            os.kill(old, signal.SIGKILL)
            end = time.time() + 10
            while viewer.server.alive and time.time() < end:  # reaped by poll()
                time.sleep(0.05)
            viewer.push(scenario.q0)
            assert viewer.flush(30)
            if k <= RESTARTS:
                assert viewer.state == "ok" and viewer.restarts == k
                assert viewer.server.alive and viewer.server.web_port == port
                c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
                c.request("GET", "/static/")
                assert c.getresponse().status == 200
                c.close()
            else:
                assert viewer.state == "lost" and viewer.restarts == RESTARTS
        err = capfd.readouterr().err
        assert err.count("died; restarting it on port") == RESTARTS
        assert "the 3-D view is gone; the controller runs on" in err
        viewer.push(scenario.q0)  # a lost view: pushing goes on, nothing raises
        assert viewer.flush(10)
    finally:
        viewer.close()


def test_mechanism_markers_span_their_segment_and_lie_along_their_axis(rng):
    """The closure's gap line (the unit segment moved onto a–b) and a motor's cylinder
    (MeshCat's +y turned onto the joint's axis): each transform a rotation times a scale
    along x, the only forms that survive MeshCat's decomposition into translation,
    rotation and scale."""
    from qpik.viz.viewer import GAP_MIN, axis_rotation, segment_matrix

    def rotation_and_scale(M):
        L = np.linalg.norm(M[:3, 0])
        R = M[:3, :3] / np.array([L, 1.0, 1.0])
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        return L

    axes = [np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -2.0])]
    for _ in range(50):
        a, b = rng.standard_normal(3), rng.standard_normal(3)
        M = segment_matrix(a, b)
        np.testing.assert_allclose(M @ [0, 0, 0, 1], [*a, 1], atol=1e-15)
        np.testing.assert_allclose(M @ [1, 0, 0, 1], [*b, 1], atol=1e-14)
        assert rotation_and_scale(M) == pytest.approx(np.linalg.norm(b - a))
        axes.append(rng.standard_normal(3))
    a = rng.standard_normal(3)
    assert rotation_and_scale(segment_matrix(a, a)) == GAP_MIN  # closed: a point
    for axis in axes:
        R = axis_rotation(axis)
        np.testing.assert_allclose(R[:3, 1], axis / np.linalg.norm(axis), atol=1e-12)
        assert rotation_and_scale(R) == pytest.approx(1.0)


def _recorded(anim, node: str, prop: str = "position") -> np.ndarray:
    """A node's recorded values, frame by frame (``node`` under the scene's root)."""
    clips = {path.lower(): clip for path, clip in anim.clips.items()}
    track = clips[f"/meshcat/{node}"].tracks[prop]
    assert track.frames == list(range(len(track.frames)))
    return np.array(track.values)


def _record_headless(name: str, steps: int, then=None):
    """Run a shipped scene headless for ``steps`` with a recording viewer (the frames come
    from push, as in ``qpik run --record``), then ``then(live)`` if given: (its LiveRun,
    the animation, the frames)."""
    from qpik.taskfile import load_task_file

    sc = load_task_file(name)
    viewer = Viewer(sc.robot)
    try:
        live = LiveRun(sc, viewer, realtime=False)
        viewer.start_recording()
        for _ in range(steps):
            live.step()
        if then is not None:
            then(live)
        return live, viewer.animation(), list(viewer._recording)
    finally:
        viewer.close()


def test_a_recording_moves_what_the_live_view_moves():
    """A recording holds, frame by frame, what moves in the live view beside the links:
    the Allegro's ball where its fingertips hold it (each fingertip keeps its distance to
    the centre while the ball turns); panda_table's ball at position + t·velocity of the
    task file at each frame's time, the hand's marker at the hand (forward kinematics),
    the moving target's triad where the run drew it and each halo shown only within the
    warning margin of its limit; the four-bar's closure gap at its length. It once held
    the links only: the ball hung where the run ended."""
    from qpik.viz.viewer import GAP_MIN, WARN_MARGIN

    live, anim, frames = _record_headless("allegro_ball", 2000)  # half the turn's period
    r = live.scenario.robot
    centre = _recorded(anim, "qpik/carried/ball")
    turn = _recorded(anim, "qpik/carried/ball", "quaternion")
    assert len(centre) == len(frames) == 60  # 2 s at 30 frames a second
    grasp = live._grasps()["ball"]
    tips = np.array([[r.frame_pose(q, r.model.frames[f].name).translation for f in grasp.fids]
                     for q, _, _ in frames])
    reach = np.linalg.norm(tips - centre[:, None, :], axis=2)  # frames × fingertips
    assert np.abs(reach - reach[0]).max() < 1e-4
    assert np.abs(centre - centre[0]).max() < 1e-3
    angle = 2 * np.degrees(np.arccos(np.clip(np.abs(turn @ turn[0]), 0.0, 1.0)))
    assert 5.0 < angle.max() < 25.0, angle  # the ball turned with the fingers

    def at_a_limit(live):  # 0.1 s more, from the elbow 0.05 rad inside its limit
        r = live.scenario.robot
        live.q[r.tangent_index[3]] = r.tangent_q_max[3] - 0.05
        for _ in range(100):
            live.step()

    live, anim, frames = _record_headless("panda_table", 1500, at_a_limit)
    r = live.scenario.robot
    times = np.array([t for _, t, _ in frames])
    expected = np.array([-0.17, 0.6, 0.62]) + np.outer(times, [0.0, -0.1, 0.0])
    np.testing.assert_allclose(_recorded(anim, "qpik/obstacles/ball"), expected, atol=1e-12)
    hands = [r.frame_pose(q).translation for q, _, _ in frames]
    np.testing.assert_allclose(_recorded(anim, "qpik/markers/hand"), hands, atol=1e-12)
    drawn = np.array([T[0][:3, 3] for _, _, T in frames])  # the circling pose target
    assert np.ptp(drawn, axis=0)[:2].min() > 0.05
    np.testing.assert_allclose(_recorded(anim, "qpik/targets/0"), drawn, atol=1e-12)
    qt = np.array([q[r.tangent_index] for q, _, _ in frames])
    near = np.minimum(qt - r.tangent_q_min, r.tangent_q_max - qt) < WARN_MARGIN
    shown = np.array([_recorded(anim, f"qpik/joints/{j}", "visible") for j in r.limited]).T
    assert (shown == near[:, r.limited]).all() and near[:, 3].sum() >= 2 and not near[0].any()

    live, anim, frames = _record_headless("fourbar_crank", 300)
    ends = [[r.frame_pose(q, f).translation for f in (c.frame_a, c.frame_b)]
            for q, _, _ in frames for r in [live.scenario.robot]
            for c in live.scenario.robot.closures]
    lengths = [max(float(np.linalg.norm(b - a)), GAP_MIN) for a, b in ends]
    scale = _recorded(anim, "qpik/closures/coupler_rocker/gap", "scale")
    np.testing.assert_allclose(scale[:, 0], lengths, rtol=1e-9, atol=1e-15)


def test_frames_are_recorded_on_the_runs_clock(monkeypatch):
    from types import SimpleNamespace

    import qpik.viz.viewer as viewer_module

    """push records a frame every 1/fps of the run's time (its info's "time"), at
    multiples of it, however fast the run steps, and at once after a reset's clock went
    back; without a time, by the wall clock."""
    viewer = Viewer(robot("planar2r"), fps=30)
    try:
        q = viewer.robot.home
        viewer.start_recording()
        for k in range(1, 2501):  # 2.5 s in steps of 1 ms, pushed as fast as it can
            viewer.push(q, {"time": k * 1e-3})
        times = [t for _, t, _ in viewer._recording]
        assert len(times) == 75 and times[0] == 1e-3
        # frame k the first step at or after k/30 s from the first: no drift, however long
        late = np.array(times) - times[0] - np.arange(75) / 30
        assert late.min() > -1e-9 and late.max() < 1e-3 + 1e-9, late
        viewer.push(q, {"time": 1e-3})  # reset: t = 0 again
        assert len(viewer._recording) == 76
        clock = [100.0]  # without a time: by the wall clock (a fake one, 3 ms a push)
        monkeypatch.setattr(viewer_module, "time", SimpleNamespace(perf_counter=lambda: clock[0]))
        viewer.start_recording()
        for _ in range(50):
            viewer.push(q)
            clock[0] += 0.003
        assert len(viewer._recording) == 5  # 0.147 s: frames at 0, 1/30, ..., 4/30 s
    finally:
        viewer.close()

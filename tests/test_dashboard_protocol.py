"""Issue 7: the dashboard's command protocol and telemetry, every rejection path."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpik.dashboard.protocol import Command, CommandError, parse_command, telemetry

SOLVERS = ["daqp", "osqp"]


def ok(text, secondary="swivel"):
    return parse_command(text, secondary, SOLVERS)


def test_valid_commands():
    assert ok('{"cmd": "pause"}') == Command("pause")
    assert ok('{"cmd": "resume"}') == Command("resume")
    assert ok('{"cmd": "reset"}') == Command("reset")
    assert ok('{"cmd": "set_secondary", "value": 45}').value == 45.0
    assert ok('{"cmd": "set_secondary", "value": -0.2}', "elbow").value == -0.2
    c = ok('{"cmd": "set_offset", "axis": "y", "value": 0.05}')
    assert (c.axis, c.value) == ("y", 0.05)
    assert ok('{"cmd": "set_solver", "value": "osqp"}').value == "osqp"
    assert ok('{"cmd": "set_method", "value": "nullspace"}').value == "nullspace"
    assert ok(b'{"cmd": "pause"}') == Command("pause")


@pytest.mark.parametrize("text, match", [
    ("not json", "not JSON"),
    ("[1, 2]", "JSON object"),
    ('"pause"', "JSON object"),
    ('{"cmd": "fly"}', "unknown command"),
    ('{"command": "pause"}', "unknown command"),
    ('{"cmd": 3}', "unknown command"),
    ('{"cmd": "pause", "now": true}', "unexpected"),
    ('{"cmd": "set_secondary"}', "missing"),
    ('{"cmd": "set_secondary", "value": "45"}', "must be a number"),
    ('{"cmd": "set_secondary", "value": true}', "must be a number"),
    ('{"cmd": "set_secondary", "value": 120}', "out of range"),
    ('{"cmd": "set_secondary", "value": NaN}', "out of range"),
    ('{"cmd": "set_offset", "axis": "w", "value": 0.0}', "axis"),
    ('{"cmd": "set_offset", "axis": "x", "value": 0.5}', "out of range"),
    ('{"cmd": "set_offset", "value": 0.1}', "missing"),
    ('{"cmd": "set_solver", "value": "gurobi"}', "not one of"),
    ('{"cmd": "set_method", "value": "pinv"}', "not one of"),
    ("x" * 5000, "longer than"),
])
def test_rejections(text, match):
    with pytest.raises(CommandError, match=match):
        ok(text)


def test_elbow_range_and_bad_utf8():
    with pytest.raises(CommandError, match="out of range"):
        ok('{"cmd": "set_secondary", "value": 0.5}', "elbow")
    with pytest.raises(CommandError, match="UTF-8"):
        ok(b"\xff\xfe")


def test_telemetry_is_json_without_nan():
    msg = json.loads(telemetry({"t": 1.0, "q": [0.1, float("nan")], "x": float("inf")}))
    assert msg == {"type": "telemetry", "t": 1.0, "q": [0.1, None], "x": None}


def test_session_rejects_without_touching_the_controller():
    from qpik.dashboard.session import DashboardSession
    from qpik.demo import LiveRun, demo_scenario

    live = LiveRun(demo_scenario("srs7"), None, realtime=False)
    for _ in range(5):
        live.step()
    session = DashboardSession(live)
    before = (live.controller.method, live.controller.solver, live.q.copy())
    reply = session.handle_message('{"cmd": "set_method", "value": "pinv"}')
    assert reply["type"] == "error" and "pinv" in reply["message"]
    session.apply_pending()
    assert session.commands.empty()
    assert (live.controller.method, live.controller.solver) == before[:2]
    assert (live.q == before[2]).all()
    reply = session.handle_message('{"cmd": "set_method", "value": "nullspace"}')
    assert reply["type"] == "ack"
    session.apply_pending()
    assert live.controller.method == "nullspace"
    session.handle_message('{"cmd": "pause"}')
    session.apply_pending()
    assert live.paused


# -- issue 13, servers: what a hostile page or a rebound DNS name gets ------------------------
@pytest.mark.parametrize("text, match", [
    ('{"cmd": "set_offset", "axis": "x", "value": ' + "9" * 400 + "}", "out of range"),
    ("[" * 2040 + "]" * 2040, "nested 2040 deep"),
    ('{"cmd": {"a": {"b": {"c": {"d": 1}}}}}', "nested"),
])
def test_hostile_messages_get_an_error(text, match):
    with pytest.raises(CommandError, match=match):
        ok(text)


@given(st.text(max_size=300) | st.binary(max_size=300) | st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=10),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
    max_leaves=30).map(json.dumps))
@settings(max_examples=300, deadline=None)
def test_any_message_is_a_command_or_a_command_error(text):
    try:
        cmd = ok(text)
    except CommandError:
        return
    assert cmd.name in ("pause", "resume", "reset", "set_secondary", "set_offset",
                        "set_solver", "set_method")


def _upgrade(port, origin, host=None, path="/ws"):
    """The status of a WebSocket handshake on ``path`` (101: accepted)."""
    import http.client

    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.request("GET", path, headers={
        "Host": host or f"127.0.0.1:{port}", "Origin": origin, "Connection": "Upgrade",
        "Upgrade": "websocket", "Sec-WebSocket-Version": "13",
        "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="})
    status = c.getresponse().status
    c.close()
    return status


def _get(port, path, host):
    import http.client

    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.request("GET", path, headers={"Host": host})
    status = c.getresponse().status
    c.close()
    return status


@pytest.mark.meshcat
def test_servers_accept_only_their_own_pages():
    from qpik.dashboard.server import DashboardServer, bind
    from qpik.viz.server import MeshcatServer

    class Session:
        def handle_message(self, text):
            return {"type": "ack", "message": "ok"}

    sockets = bind(0)
    port = sockets[0].getsockname()[1]
    dash = DashboardServer(Session(), {"robot": "x"}, sockets=sockets)
    mc = MeshcatServer(allow_ports=[port])
    try:
        own = f"http://127.0.0.1:{port}"
        assert _upgrade(port, own) == 101
        assert _upgrade(port, f"http://localhost:{port}", f"localhost:{port}") == 101
        # (https://127.0.0.1:PORT would pass tornado's own same-host check: nothing can
        # serve such a page on the port this plain-http server holds)
        for bad in ("http://127.0.0.1:1", "http://evil.example", "http://localhost:9",
                    "null"):
            assert _upgrade(port, bad) == 403, bad
        assert _get(port, "/", f"127.0.0.1:{port}") == 200
        assert _get(port, "/config.js", f"localhost:{port}") == 200
        for host in ("evil.example", f"evil.example:{port}", "127.0.0.1:1"):
            assert _get(port, "/", host) == 403, host
            assert _get(port, "/config.js", host) == 403, host
        mport = mc.web_port
        assert _upgrade(mport, own, path="/") == 101  # the dashboard's page
        assert _upgrade(mport, f"http://127.0.0.1:{mport}", path="/") == 101  # its own view
        assert _upgrade(mport, "http://localhost:9", path="/") == 403
        assert _upgrade(mport, own, host="evil.example", path="/") == 403
        assert _get(mport, "/static/", f"127.0.0.1:{mport}") == 200
        assert _get(mport, "/static/", "evil.example") == 403
    finally:
        mc.stop()
        dash.stop()


def test_a_run_without_a_top_level_frame_sends_no_hand_drift():
    """The Allegro hand's top level holds the grasp's shape, not a frame: the page gets
    no hand drift (it showed 0 m, a drift nobody measured); the srs7's held hand gets its."""
    from qpik.dashboard.session import DashboardSession
    from qpik.demo import LiveRun, demo_scenario

    for name, held in (("allegro", False), ("srs7", True)):
        live = LiveRun(demo_scenario(name), None, realtime=False)
        for _ in range(5):
            live.step()
        session = DashboardSession(live)
        session.snapshot(force=True)
        snap = session._snap
        assert (snap["hand_drift_max_m"] is not None) == held, name
        if held:
            assert 0 <= snap["hand_drift_max_m"] < 1e-6


def test_a_mechanism_sends_its_closure_residual():
    """Issue 26: the page plots the closure residual that the controller holds at zero:
    the telemetry carries the norm of the last solve's, which is the robot's own
    closure_residual at the configuration it solved at, ≤ 1e-8 as at the one its step
    left, and None for a kinematic tree."""
    from qpik.dashboard.session import DashboardSession
    from qpik.demo import LiveRun, demo_scenario

    for name in ("fourbar", "delta", "srs7"):
        live = LiveRun(demo_scenario(name), None, realtime=False)
        for _ in range(200):
            q_solved = live.q.copy()  # where the step's solve was
            live.step()
        session = DashboardSession(live)
        session.snapshot(force=True)
        sent = session._snap["closure_residual"]
        robot = live.controller.robot
        if not robot.closures:
            assert sent is None
            continue
        expected = np.linalg.norm(robot.closure_residual(q_solved))
        assert sent == pytest.approx(expected, rel=1e-6, abs=1e-15), name
        assert sent <= 1e-8 and np.linalg.norm(robot.closure_residual(live.q)) <= 1e-8, name


def test_the_obstacle_slider_glides_the_ball_and_every_pair_keeps_d_s():
    """The page's obstacle slider on panda_table, 5 s in (the ball against the arm): the
    ball glides to the slider's offset at OBSTACLE_SPEED, its glide counted by the
    velocity damper, so every pair stays d_s apart on its way; put there at once, it
    would be 3 cm inside the arm (the distances at the configuration of the move)."""
    from qpik.dashboard.session import OBSTACLE_SPEED, DashboardSession
    from qpik.demo import LiveRun
    from qpik.taskfile import load_task_file

    live = LiveRun(load_task_file("panda_table"), None, realtime=False)
    session, c = DashboardSession(live), live.controller
    d_s = live.scenario.collisions["d_s"]
    for _ in range(5000):
        session.apply_pending()
        live.step()
    q_move, t_move = live.q.copy(), c.time
    ball = session.obstacle
    reply = session.handle_message('{"cmd": "move_obstacle", "axis": "x", "value": 0.3}')
    assert reply["type"] == "ack"
    session.apply_pending()
    live.step()
    session.snapshot(force=True)  # the page's sliders show where it goes, not where it is
    snap = session._snap
    assert snap["obstacle_goal"] == [0.3, 0.0, 0.0] and 0 < snap["obstacle_offset"][0] < 0.01
    seen, steps = [c.last.min_distance], 1
    glide_steps = int(np.ceil(0.3 / (OBSTACLE_SPEED * c.dt)))
    for _ in range(glide_steps + 500):
        session.apply_pending()
        live.step()
        seen.append(c.last.min_distance)
        steps += session.obstacle_offset[0] < 0.3 - 1e-12
    assert steps == glide_steps - 1  # (the last glide step lands on it)
    assert min(seen) >= d_s - 1e-6 and min(seen) <= d_s + 1e-3
    group = c.collision_groups[0]
    _, moved = group.obstacle("ball")
    np.testing.assert_allclose(moved.placement(c.time).translation,
                               ball.placement(c.time).translation + np.array([0.3, 0.0, 0.0]),
                               atol=1e-12)
    np.testing.assert_array_equal(moved.velocity, ball.velocity)  # the glide is over
    c.robot.update(q_move)
    assert min(d.distance for d in group.distances(t_move)) < -0.02

"""Issue 7: the dashboard's command protocol and telemetry, every rejection path."""

import json

import pytest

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

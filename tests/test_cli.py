"""Issue 12, items 5-8: what a new user meets on the command line and in the API."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers import run_cli

import qpik
from qpik.cli import main
from qpik.demo import DEMO_FILES, demo_scenario
from qpik.errors import RobotLoadError, TaskFileError
from qpik.plots import plot_run
from qpik.runner import run_scenario
from qpik.taskfile import load_task_file, shipped_task_files
from qpik.tasks import PoseTask, PositionTask
from qpik.viz.origins import allowed_host, allowed_origin

ROOT = Path(__file__).resolve().parent.parent


cli = run_cli  # ``qpik ARGS`` as a user's shell would run it, in this process


# -- item 5: shipped task files by name -----------------------------------------------------
def test_qpik_tasks_lists_every_shipped_file_with_its_description(capsys):
    assert main(["tasks"]) == 0
    lines = capsys.readouterr().out.splitlines()
    listed = {line.split()[0]: line for line in lines}
    assert set(listed) == {p.stem for p in (ROOT / "tasks").glob("*.toml")}
    for name, path in shipped_task_files().items():
        assert load_task_file(path).description in listed[name]


def test_qpik_run_takes_a_shipped_name_from_any_folder(tmp_path):
    for arg in ("elbow_swing", "elbow_swing.toml"):
        p = cli("run", arg, "--steps", "5", "--json", cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        assert json.loads(p.stdout)["scenario"] == str(shipped_task_files()["elbow_swing"])
    p = cli("run", "elbow_swng", cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "did you mean 'elbow_swing'" in p.stderr and "qpik tasks" in p.stderr
    (tmp_path / "elbow_swing.toml").write_text("not toml = = =")
    p = cli("run", "elbow_swing.toml", cwd=tmp_path)  # a file of that name wins
    assert p.returncode == 2 and "not valid TOML" in p.stderr


# -- item 6: each task's final error and the statuses ------------------------------------------
def test_run_reports_each_tasks_final_error_by_name(tmp_path):
    report = run_scenario(load_task_file("elbow_swing"), steps=300, record=False)
    m = report.metrics
    assert set(m["final_errors"]) == {"hand", "elbow"}  # the levels' names
    assert m["final_errors"]["hand"]["position_m"] < 1e-6
    assert m["final_status"] == "optimal" and m["status_counts"] == {"optimal": 300}
    # a failed reach does not look like success: the error is the distance left
    f = tmp_path / "far.toml"
    f.write_text('robot = "panda"\ndt = 0.001\nduration = 1.5\n[[levels]]\n[[levels.tasks]]\n'
                 'type = "position"\nname = "reach"\ngain = 10.0\n'
                 'target = { position = [3.0, 0.0, 0.5] }\n')
    sc = load_task_file(f)
    m = run_scenario(sc, record=False).metrics
    c = sc.controller()
    q = sc.q0.copy()
    for _ in range(sc.steps):
        q = c.step(q)
    left = np.linalg.norm(np.array([3.0, 0.0, 0.5]) - sc.robot.frame_pose(q).translation)
    assert m["final_errors"]["reach"]["position_m"] == pytest.approx(left, rel=1e-9)
    assert m["final_errors"]["reach"]["error"] == pytest.approx(left, rel=1e-9)
    assert "rotation_rad" not in m["final_errors"]["reach"]
    assert m["final_status"] == "stalled"
    p = cli("run", str(f))
    assert p.returncode == 0
    assert re.search(r"final errors: reach 2\.\d+ m", p.stdout), p.stdout
    assert "statuses {" in p.stdout and "final stalled" in p.stdout


def test_task_names_in_task_files(tmp_path):
    base = ('robot = "srs7"\ndt = 0.001\nduration = 1.0\n[[levels]]\nname = "hand"\n'
            '[[levels.tasks]]\ntype = "pose"\n[[levels.tasks]]\ntype = "posture"\n'
            '[[levels]]\n[[levels.tasks]]\ntype = "posture"\n')
    f = tmp_path / "n.toml"
    f.write_text(base)
    names = [t.name for lv in load_task_file(f).controller().levels for t in lv]
    assert names == ["hand.pose", "hand.posture", "posture"]
    f.write_text('robot = "srs7"\ndt = 0.001\nduration = 1.0\n'
                 '[[levels]]\n[[levels.tasks]]\ntype = "pose"\nname = "x"\n'
                 '[[levels]]\n[[levels.tasks]]\ntype = "posture"\nname = "x"\n')
    with pytest.raises(TaskFileError, match=r"levels\[1\]\.tasks\[0\]\.name.*already"):
        load_task_file(f)


# -- item 7: targets of every documented form, a named error for the rest ---------------------
def test_frame_targets_accept_the_task_file_form():
    r = qpik.load_robot("panda")
    T = PoseTask(target={"position": [0.4, 0.1, 0.5], "rpy_deg": [180.0, 0.0, 90.0]}).target
    np.testing.assert_allclose(T.translation, [0.4, 0.1, 0.5])
    np.testing.assert_allclose(T.rotation, pin.rpy.rpyToMatrix(*np.radians([180, 0, 90])),
                               atol=1e-15)
    assert np.allclose(PositionTask(target={"position": [1, 2, 3]}).target.translation,
                       [1, 2, 3])
    task = PoseTask()
    task.set_target({"rpy_deg": [0, 90, 0]})
    assert np.allclose(task.target.translation, 0)
    c = qpik.Controller(r, 1e-3)
    c.add_task(PositionTask(target={"position": [0.5, 0.0, 0.5]}, gain=10.0))
    q = r.home
    for _ in range(1000):
        q = c.step(q)
    assert np.linalg.norm(r.frame_pose(q).translation - [0.5, 0, 0.5]) < 1e-3


@pytest.mark.parametrize("target, error, match", [
    ("0.4 0 0.5", TypeError, "target must be a pinocchio.SE3.*got str"),
    (3.0, TypeError, "got float"),
    ({"pos": [1, 2, 3]}, ValueError, "'position' and/or 'rpy_deg', got \\['pos'\\]"),
    ({"position": [1, 2]}, ValueError, r"target\['position'\] must be 3 finite numbers"),
    ({"position": [1, "a", 2]}, TypeError, r"target\['position'\] must be 3 numbers"),
    ({"rpy_deg": [0, 0, np.nan]}, ValueError, r"target\['rpy_deg'\] must be 3 finite"),
    ([1.0, 2.0], ValueError, "shape \\(2,\\)"),
    (np.full((4, 4), np.nan), ValueError, "non-finite"),
])
def test_bad_targets_get_a_named_error(target, error, match):
    with pytest.raises(error, match=match):
        PoseTask(target=target)


def test_step_last_and_limits_are_documented():
    readme = (ROOT / "README.md").read_text()
    for words in ("`ctrl.last`", "`robot.q_min`", "`robot.q_max`", "`robot.v_max`",
                  "`step(q)`"):
        assert words in readme, words
    assert "Solution" in qpik.Controller.step.__doc__ and "last" in qpik.Controller.step.__doc__
    for attr in ("q_min", "q_max", "v_max"):
        assert attr in qpik.Robot.__doc__


# -- item 8: command-line polish -------------------------------------------------------------
def test_version():
    p = cli("--version")
    assert p.returncode == 0 and p.stdout.strip() == f"qpik {qpik.__version__}"


def test_help_describes_every_argument():
    for cmd in ("solve", "jacobian", "run", "demo", "tasks"):
        out = cli(cmd, "--help").stdout
        body = out.split("positional arguments:")[-1] if "positional" in out else out
        for line in body.splitlines():
            m = re.match(r"^  (-[-\w]+|[a-z]\w*)\b(.*)$", line)
            if m and not m.group(1).startswith("-h"):
                rest = m.group(2).strip()
                nxt = out.split(line, 1)[1].splitlines()[1] if not rest else rest
                assert nxt.strip() and not nxt.strip().startswith("-"), (cmd, line)


def test_urdf_from_the_command_line_names_the_flag():
    urdf = str(ROOT / "robots" / "srs7" / "srs7.urdf")
    p = cli("jacobian", urdf)
    assert p.returncode == 2 and "--frame" in p.stderr
    q = ["--q", "0.1", "0.5", "0.1", "-1.0", "0.2", "0.6", "0.1"]  # away from q = 0, straight
    p = cli("jacobian", urdf, "--frame", "flange", *q)
    assert p.returncode == 0 and "rank 6 of 6" in p.stdout
    p = cli("solve", urdf, "--frame", "flange", *q, "--pdot", "0.1", "0", "0", "0", "0", "0")
    assert p.returncode == 0 and "status optimal" in p.stdout


def test_a_closed_pipe_is_not_an_error():
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the first line (`| head -0`)
    p = subprocess.run([sys.executable, "-m", "qpik.cli", "robots"], stdout=w,
                       stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(w)
    assert p.returncode == 0 and p.stderr == ""


def test_robots_are_listed_as_in_the_readme(capsys):
    main(["robots"])
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()[1:]]
    readme = (ROOT / "README.md").read_text()
    table = re.findall(r"^\| `(\w+)` \|", readme, re.M)
    assert listed == table == list(DEMO_FILES)


def test_manipulability_of_a_tall_jacobian_is_explained():
    p = cli("jacobian", "polar", "--q", "0.3", "0.7", "0.5")
    assert "rank 3 of 3" in p.stdout
    J = qpik.load_robot("polar").jacobian([0.3, 0.7, 0.5])
    volume = np.sqrt(np.linalg.det(J.T @ J))
    m = re.search(r"√det\(Jᵀ J\) = ([\d.e+-]+)", p.stdout)
    assert m and float(m.group(1)) == pytest.approx(volume, rel=1e-5)
    assert "more task rows than joints" in p.stdout


def test_plot_legend_uses_the_level_names(tmp_path):
    sc = load_task_file("elbow_swing")
    rep = run_scenario(sc, steps=50)
    labels = plot_run(rep.log, sc.robot, str(tmp_path / "p.png"), "", sc.level_names)
    assert labels["residuals"] == ["level 0: hand", "level 1: elbow"]
    assert (tmp_path / "p.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", list(DEMO_FILES))
def test_every_robot_has_a_demo(name):
    sc = demo_scenario(name)
    assert sc.robot.name == name
    m = run_scenario(sc, steps=1500, record=False).metrics
    assert m["joint_limit_violations"] == 0 and m["warnings"] == []
    assert m["status_counts"] == {"optimal": 1500}
    if m["held_frames"]:
        assert m["ee_position_drift_max_m"] < 1e-4
    else:  # no frame at the top level (TIAGo's base speed, the hand's grasp shape)
        assert m["ee_position_drift_max_m"] is None
        assert m["level_residuals"][0]["max"] < 1e-9


def test_a_run_reports_only_what_it_has(tmp_path):
    """The Allegro hand's run has no level-0 frame and no elbow: the report says neither
    (it printed 'hand drift max 0 m' and 'elbow travel 0.000 m'); Baxter's box names the
    level-0 frame it measures, the grasp."""
    hand = cli("run", "allegro_ball", "--steps", "20")
    assert hand.returncode == 0, hand.stderr
    assert "drift" not in hand.stdout and "elbow" not in hand.stdout
    assert "joint-limit violations 0" in hand.stdout
    box = json.loads(cli("run", "baxter_box", "--steps", "20", "--json").stdout)
    assert box["held_frames"] == ["grasp"] and box["ee_position_drift_max_m"] < 1e-6
    assert box["elbow_travel_m"] > 0


def test_did_you_mean_a_robot():
    with pytest.raises(RobotLoadError, match="did you mean 'panda'"):
        qpik.load_robot("pnada")
    p = cli("jacobian", "ur")
    assert p.returncode == 2 and "did you mean 'ur5'" in p.stderr


def test_origins_on_loopback_and_beyond():
    own = (8000,)
    assert allowed_origin("http://127.0.0.1:8000", "127.0.0.1", "127.0.0.1:8000", own)
    assert allowed_origin("http://localhost:8000", "127.0.0.1", "localhost:8000", own)
    assert allowed_origin("http://127.0.0.1:8000", "127.0.0.1", "127.0.0.1:7000", (7000, 8000))
    # issue 13: another local web app (another port) cannot drive the robot
    assert not allowed_origin("http://127.0.0.1:1", "127.0.0.1", "127.0.0.1:8000", own)
    assert not allowed_origin("http://localhost:9", "127.0.0.1", "127.0.0.1:7000", (7000,))
    assert not allowed_origin("https://127.0.0.1:8000", "127.0.0.1", "127.0.0.1:8000", own)
    assert not allowed_origin("http://127.0.0.1", "127.0.0.1", "127.0.0.1:8000", own)
    assert not allowed_origin("http://127.0.0.1:x", "127.0.0.1", "127.0.0.1:8000", own)
    assert not allowed_origin("http://evil.example:8000", "127.0.0.1", "127.0.0.1:8000", own)
    assert not allowed_origin("http://192.168.1.5:8000", "127.0.0.1", "192.168.1.5:8000", own)
    # bound to every interface: the page must come from the name the browser used for us
    assert allowed_origin("http://192.168.1.5:8000", "0.0.0.0", "192.168.1.5:8000", own)
    assert allowed_origin("http://robot-pc:8000", "0.0.0.0", "robot-pc:7000", (7000, 8000))
    assert not allowed_origin("http://evil.example:8000", "0.0.0.0", "192.168.1.5:8000", own)
    assert not allowed_origin("null", "0.0.0.0", "192.168.1.5:8000", own)


def test_host_header_names_this_server():
    assert allowed_host("127.0.0.1:8000", "127.0.0.1", 8000)
    assert allowed_host("localhost:8000", "127.0.0.1", 8000)
    assert allowed_host("[::1]:8000", "127.0.0.1", 8000)
    assert not allowed_host("evil.example:8000", "127.0.0.1", 8000)  # DNS rebinding
    assert not allowed_host("evil.example", "127.0.0.1", 8000)
    assert not allowed_host("127.0.0.1:8001", "127.0.0.1", 8000)
    assert not allowed_host(None, "127.0.0.1", 8000)
    assert not allowed_host("127.0.0.1:abc", "127.0.0.1", 8000)
    assert allowed_host("robot-pc:8000", "0.0.0.0", 8000)


@pytest.mark.meshcat
def test_demo_honours_host_and_port_and_run_viz_its_duration(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    f = tmp_path / "short.toml"
    f.write_text((ROOT / "tasks" / "elbow_swing.toml").read_text().replace(
        "duration = 5.0", "duration = 0.3"))
    p = subprocess.Popen([sys.executable, "-m", "qpik.cli", "run", str(f), "--viz",
                          "--port", str(port)], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        first = p.stdout.readline()
        assert f"open http://127.0.0.1:{port}/" in first, first
        out = p.communicate(timeout=60)[0]  # ends by itself after its 0.3 s
    finally:
        p.kill()
    assert p.returncode == 0 and "300 steps" in out, out

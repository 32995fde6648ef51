"""Issue 4: task files — every shipped file runs, every broken one gets a TaskFileError."""

from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli

import qpik
from qpik.runner import run_scenario
from qpik.taskfile import load_task_file

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "tasks").glob("*.toml"))

GOOD = """
robot = "srs7"
dt = 0.001
duration = 0.05
[[levels]]
[[levels.tasks]]
type = "pose"
gain = 100.0
[[levels]]
[[levels.tasks]]
type = "swivel"
gain = 5.0
trajectory = { type = "sine", component = 0, amplitude_deg = 10.0, period = 1.0 }
"""


def test_shipped_files_exist():
    names = {p.stem for p in SHIPPED}
    assert {"elbow_swing", "panda_elbow", "planar3r_redundant", "welding_5dof"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_file_validates_and_runs(path):
    s = load_task_file(path)
    rep = run_scenario(s, steps=200)
    m = rep.metrics
    assert m["steps"] == 200 and m["joint_limit_violations"] == 0
    if m["held_frames"]:  # the frame tasks at level 0 hold (None where there are none)
        # at dt 10 ms the mechanisms' effectors lag their circles by 1.6e-5-6.3e-5 m: the
        # integrated step cuts the curve's chord, O(a·dt²), and the gain (30) closes k·dt
        # of the error per step (a·dt/(2k) = 5.9e-5 m for the Delta's circle)
        assert m["ee_position_drift_max_m"] < (1e-4 if s.dt >= 1e-2 else 1e-5)
    else:
        assert m["ee_position_drift_max_m"] is None
    assert set(m["status_counts"]) <= {"optimal", "scaled", "least_squares"}


def test_good_file_parses(tmp_path):
    f = tmp_path / "ok.toml"
    f.write_text(GOOD)
    s = load_task_file(f)
    assert s.robot.name == "srs7" and len(s.levels) == 2 and s.steps == 50


def test_welding_task_leaves_the_tool_axis_free():
    s = load_task_file(ROOT / "tasks" / "welding_5dof.toml")
    c = s.controller()
    (pose,) = c.levels[0]
    assert pose.dim == 5 and pose.mask_axes == "local"


BROKEN = [
    # (replace this, with that) in GOOD, and the key the error must name
    ('robot = "srs7"', 'robot = "nosuch"', "robot"),
    ('robot = "srs7"\n', "", "robot"),
    ("dt = 0.001", "dt = -1.0", "dt"),
    ("dt = 0.001", 'dt = "fast"', "dt"),
    ("duration = 0.05", "duration = 0", "duration"),
    ("dt = 0.001", "dt = 0.001\nspeed = 3", "speed"),
    ("dt = 0.001", 'dt = 0.001\nmethod = "pinv"', "method"),
    ("dt = 0.001", 'dt = 0.001\nsolver = "nosuch"', "solver"),
    ("dt = 0.001", "dt = 0.001\nq0 = [0.0, 0.0]", "q0"),
    ("dt = 0.001", 'dt = 0.001\nq0 = [0, 0, 0, 0, 0, 0, "a"]', "q0"),
    ("dt = 0.001", "dt = 0.001\nweights = { diagonal = [1.0, 2.0] }", "weights.diagonal"),
    ("dt = 0.001", "dt = 0.001\nweights = { diagonal = [1, 1, 1, -1, 1, 1, 1] }",
     "weights.diagonal"),
    ("dt = 0.001", "dt = 0.001\nweights = { full = [[1.0]] }", "weights.full"),
    ("dt = 0.001", "dt = 0.001\nweights = { cholesky = [1.0] }", "weights.cholesky"),
    ("dt = 0.001", "dt = 0.001\nlimits = { gain = 2.0 }", "limits.gain"),
    ("dt = 0.001", "dt = 0.001\nlimits = { enabled = 1 }", "limits.enabled"),
    ("dt = 0.001", "dt = 0.001\nlimits = { margin = -0.1 }", "limits.margin"),
    ('type = "pose"', 'type = "teleport"', "levels[0].tasks[0].type"),
    ('type = "pose"', 'type = "pose"\nframe = "flang"', "levels[0].tasks[0].frame"),
    ('type = "pose"', 'type = "pose"\nframe = 7', "levels[0].tasks[0].frame"),
    ('type = "pose"', 'type = "pose"\nerror = "quat"', "levels[0].tasks[0].error"),
    ('type = "pose"', 'type = "pose"\nmask = [0, 9]', "levels[0].tasks[0].mask"),
    ('type = "pose"', 'type = "pose"\nmask = [0, 0]', "levels[0].tasks[0].mask"),
    ('type = "pose"', 'type = "pose"\nmask_axes = "tool"', "levels[0].tasks[0].mask_axes"),
    ('type = "pose"', 'type = "pose"\nweight = 0.0', "levels[0].tasks[0].weight"),
    ('type = "pose"', 'type = "pose"\ncolour = "red"', "levels[0].tasks[0].colour"),
    ("gain = 100.0", "gain = -3.0", "levels[0].tasks[0].gain"),
    ('type = "pose"', 'type = "pose"\ntarget = { position = [1.0, 2.0] }',
     "levels[0].tasks[0].target.position"),
    ('type = "pose"', 'type = "pose"\ntarget = { quaternion = [1, 0, 0, 0] }',
     "levels[0].tasks[0].target.quaternion"),
    ('type = "swivel"', 'type = "swivel"\nframe = "elbow"', "levels[1].tasks[0].frame"),
    ('type = "sine"', 'type = "zigzag"', "levels[1].tasks[0].trajectory.type"),
    ("component = 0", "component = 3", "levels[1].tasks[0].trajectory.component"),
    ("period = 1.0", "period = 0.0", "levels[1].tasks[0].trajectory.period"),
    ("amplitude_deg = 10.0", "amplitude_deg = 10.0, amplitude = 0.1",
     "levels[1].tasks[0].trajectory.amplitude"),
    ("amplitude_deg = 10.0, ", "", "levels[1].tasks[0].trajectory.amplitude"),
    ("[[levels]]\n[[levels.tasks]]\ntype = \"swivel\"",
     "[[levels]]\ntasks = []\n[[levels]]\n[[levels.tasks]]\ntype = \"swivel\"",
     "levels[1].tasks"),
    ('robot = "srs7"', 'robot = "polar"', "levels[1].tasks[0]"),  # polar has no shoulder/wrist
    ('type = "pose"', 'type = "posture"\nq_ref = [0.0, 1.0]', "levels[0].tasks[0].q_ref"),
    ('type = "pose"', 'type = "position"\ntarget = { rpy_deg = [0, 0, 0] }',
     "levels[0].tasks[0].target.rpy_deg"),
    ("gain = 5.0", 'gain = 5.0\nweight = "heavy"', "levels[1].tasks[0].weight"),
    ('[[levels]]\n[[levels.tasks]]\ntype = "pose"', '[[levles]]\n[[levles.tasks]]\ntype = "pose"',
     "levles"),
    ("dt = 0.001", "dt = 0.001 0.002", ""),  # not TOML at all
]


@pytest.mark.parametrize("old, new, key", BROKEN)
def test_broken_file_names_file_and_key(tmp_path, old, new, key):
    assert old in GOOD
    f = tmp_path / "broken.toml"
    f.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(qpik.TaskFileError) as err:
        load_task_file(f)
    msg = str(err.value)
    assert str(f) in msg
    assert err.value.key == key or (key and msg.split(": ")[1].startswith(key)), msg


def test_at_least_thirty_broken_files():
    assert len(BROKEN) >= 30


def test_missing_file():
    with pytest.raises(qpik.TaskFileError, match="does not exist"):
        load_task_file("/nonexistent/x.toml")


def test_cli_reports_task_file_errors_without_traceback(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text(GOOD.replace('type = "pose"', 'type = "pose"\nframe = "flang"'))
    p = run_cli("run", str(f))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "levels[0].tasks[0].frame" in p.stderr and "'flange'" in p.stderr


def test_q0_and_weights_are_used(tmp_path):
    f = tmp_path / "w.toml"
    f.write_text(GOOD.replace("dt = 0.001", "dt = 0.001\nq0 = [0, 0.5, 0, -1.2, 0, 0.7, 0]\n"
                              "weights = { diagonal = [5, 5, 5, 1, 1, 1, 1] }"))
    s = load_task_file(f)
    np.testing.assert_allclose(s.q0, [0, 0.5, 0, -1.2, 0, 0.7, 0])
    np.testing.assert_allclose(s.W, [5, 5, 5, 1, 1, 1, 1])

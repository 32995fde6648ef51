"""Issue 13 (part): bad task files get a TaskFileError naming the key, never a traceback;
what is legal but doubtful gets a warning."""

import subprocess
import sys

import numpy as np
import pytest

from qpik.errors import TaskFileError
from qpik.taskfile import load_task_file

BASE = """description = "srs7: hand held"
robot = "srs7"
dt = 0.001
duration = 1.0

[[levels]]
name = "hand"
[[levels.tasks]]
type = "pose"
gain = 100.0
"""


def write(tmp_path, text, name="t.toml", encoding="utf-8"):
    f = tmp_path / name
    f.write_text(text, encoding=encoding)
    return f


@pytest.mark.parametrize("change, key, match", [
    (("duration = 1.0", "duration = 1.0\nq0 = " + "[" * 3000 + "]" * 3000), "",
     "nested too deeply"),
    (("dt = 0.001", "dt = 1e-320"), "dt", "steps; at most"),
    (("dt = 0.001\nduration = 1.0", "dt = 1e-300\nduration = 1e300"), "dt", "steps"),
    (("dt = 0.001", "dt = 1e300"), "duration", "shorter than one control period"),
    (("duration = 1.0", "duration = 1.0\n[limits]\nmargin = 100"), "limits.margin",
     "below half of every joint's range"),
    (("gain = 100.0", "gain = 1e308"), "levels[0].tasks[0].gain", "diverge"),
    (("gain = 100.0", "gain = 2001.0"), "levels[0].tasks[0].gain", "at most 2000"),
    (("gain = 100.0\n", 'gain = 100.0\n[[levels]]\nname = "hand"\n[[levels.tasks]]\n'
      'type = "posture"\n'), "levels[1].name", r"already the name of levels\[0\]"),
])
def test_bad_files_name_the_key(tmp_path, change, key, match):
    f = write(tmp_path, BASE.replace(*change))
    with pytest.raises(TaskFileError, match=match) as info:
        load_task_file(f)
    assert info.value.key == key
    p = subprocess.run([sys.executable, "-m", "qpik.cli", "run", str(f)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr and match.split()[0] in p.stderr


def test_a_byte_order_mark_is_read(tmp_path):
    f = write(tmp_path, BASE, encoding="utf-8-sig")
    assert f.read_bytes()[:3] == b"\xef\xbb\xbf"
    assert load_task_file(f).description == "srs7: hand held"


def test_q0_outside_the_limits_is_a_warning_and_is_brought_back(tmp_path):
    f = write(tmp_path, BASE.replace("duration = 1.0", "duration = 1.0\n"
                                     "q0 = [0.0, 0.3, 0.0, -3.5, 0.0, 0.5, 0.0]"))
    sc = load_task_file(f)
    assert len(sc.notes) == 1 and "q0 is outside the joint limits of" in sc.notes[0]
    p = subprocess.run([sys.executable, "-m", "qpik.cli", "run", str(f), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "warning:" in p.stderr and "bring it back" in p.stderr
    c = sc.controller()
    q = sc.q0.copy()
    j = 3
    assert q[j] < sc.robot.q_min[j]
    for _ in range(sc.steps):
        q = c.step(q)
    assert sc.robot.q_min[j] <= q[j] <= sc.robot.q_max[j]


def test_misspelt_options_are_rejected_with_what_is_accepted():
    import qpik

    r = qpik.load_robot("panda")
    with pytest.raises(TypeError, match=r"'enigne' \(did you mean 'engine'\?\), 'max_iter'"
                       ) as info:
        qpik.Controller(r, 1e-3, solver="daqp", enigne="compiled", max_iter=3)
    assert "iter_limit" in str(info.value) and "'daqp'" in str(info.value)
    c = qpik.Controller(r, 1e-3, solver="daqp", iter_limit=500, tikhonov=0.0)  # real ones
    assert c.options == {"iter_limit": 500, "tikhonov": 0.0}
    with pytest.raises(TypeError, match=r"set_solver.*'iter_limit'.*'quadprog': none"):
        c.set_solver("quadprog")  # daqp's setting means nothing to quadprog
    J = r.jacobian(r.home)
    with pytest.raises(TypeError, match=r"'eps_abss' \(did you mean 'eps_abs'\?\)"):
        qpik.solve_hierarchy([(J, np.zeros(6))], solver="osqp", eps_abss=1e-3)
    res = qpik.solve_hierarchy([(J, np.full(6, 0.01))], solver="osqp", eps_abs=1e-9)
    assert res.status == "optimal"

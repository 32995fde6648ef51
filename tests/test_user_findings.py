"""Issue 28: what users hit in the new features. Each test failed before its fix."""

import subprocess
import sys
import textwrap

import pytest

# The tiago start of issue 28 whose compiled QP never returned (eiquadprog 1.3.2 cycling
# on a linearly dependent row).
TIAGO_Q0 = [0, 0, 1, 0, 0.17499049, 2.04544478, -1.09908483, -1.31287126, -0.21980605,
            0.94616755, -1.16555884, -0.43943882]


def run_python(code: str, timeout: float) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter; a hang is a failure after ``timeout`` s, not a
    hung test run."""
    try:
        return subprocess.run([sys.executable, "-c", textwrap.dedent(code)],
                              capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        pytest.fail(f"did not return within {timeout} s")


def test_the_tiago_ik_that_hung_returns_within_its_budget():
    out = run_python(f"""
        import numpy as np, pinocchio as pin, qpik
        robot = qpik.load_robot("tiago"); h = robot.frame_pose(robot.home)
        q0 = np.array({TIAGO_Q0})
        res = qpik.ik(robot, pin.SE3(h.rotation, h.translation + [40, 0, 0]), q0=q0)
        print(res.status, res.time, res.engine)
        """, timeout=120)
    assert out.returncode == 0, out.stderr
    _, seconds, engine = out.stdout.split()
    assert engine == "compiled"
    assert float(seconds) < 0.05  # its 5 ms budget, and one step past it at most

"""Issue 28: what users hit in the new features. Each test failed before its fix."""

import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

import qpik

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


@pytest.mark.parametrize("processes", ["1", "2"])
def test_ctrl_c_stops_qpik_reach_within_a_second(processes):
    """SIGINT once the map is being computed (the command has used 1.5 s of CPU): the
    command ends within a second, exit status 130, its workers with it."""
    import psutil

    cmd = [sys.executable, "-m", "qpik.cli", "reach", "tiago", "--out", "/dev/null",
           "--resolution", "0.2", "--orientations", "2", "--processes", processes]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    proc = psutil.Process(p.pid)
    try:
        busy = time.monotonic() + 60
        while sum(proc.cpu_times()[:2]) < 1.5 and time.monotonic() < busy:
            assert p.poll() is None, p.communicate()
            time.sleep(0.05)
        children = proc.children(recursive=True)
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        p.wait(timeout=30)
        elapsed = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert elapsed < 1.0, elapsed
    assert p.returncode == 130, p.communicate()
    _, alive = psutil.wait_procs(children, timeout=1.0)
    assert not alive


#: The arms and the mobile and humanoid robots: every shipped robot whose end effector
#: moves in 3-D (the chapter's planar robots have no 6-D pose to track).
ARMS = ["srs7", "kinova", "ur5", "panda", "baxter", "tiago", "talos"]


def lissajous(T0: pin.SE3, k: int) -> pin.SE3:
    t = 1e-2 * k
    return pin.SE3(T0.rotation, T0.translation + 0.06 * np.array(
        [np.sin(1.3 * t), 0.5 * np.sin(2.6 * t), 0.3 * np.sin(0.9 * t)]))


def weighted_lissajous(name: str, engine: str, curvature: float | None, steps: int):
    """pink's, mink's and PlaCo's formulation: PoseTask(gain=10) and PostureTask(gain=1)
    at one priority, the posture at weight 1e-3, the hand on a 6 cm Lissajous streamed
    at dt 1e-2. Returns (q before each step, solve statuses, loop statuses, hand errors)."""
    from qpik.tasks import PoseTask, PostureTask

    r = robot(name)
    c = qpik.Controller(r, 1e-2, engine=engine, curvature=curvature)
    hand = c.add_task(PoseTask(gain=10.0), 0)
    c.add_task(PostureTask(gain=1.0), 0, weight=1e-3)
    T0 = r.frame_pose(r.home)
    q, qs, solve, loop, errors = r.home.copy(), [], [], [], []
    for k in range(steps):
        T = lissajous(T0, k)
        hand.set_target(T)
        qs.append(q.copy())
        q = c.step(q)
        solve.append(c.last.solve_status)
        loop.append(c.last.status)
        errors.append(float(np.linalg.norm(r.frame_pose(q).translation - T.translation)))
    assert c.engine == engine
    return np.array(qs), solve, loop, np.array(errors)


def strict_statuses(name: str, qs) -> list[str]:
    """The pose's status at the same states and targets with strict priorities (the pose
    a hard level 0, the posture below): the hard level's damping reads the pose rows
    alone, by the same rule (σ_min < 2√(h‖ṗ‖))."""
    from qpik.tasks import PoseTask, PostureTask

    r = robot(name)
    c = qpik.Controller(r, 1e-2)
    hand = c.add_task(PoseTask(gain=10.0), 0)
    c.add_task(PostureTask(gain=1.0), 1)
    T0 = r.frame_pose(r.home)
    out = []
    for k, q in enumerate(qs):
        hand.set_target(lissajous(T0, k))
        out.append(c.solve(q).level_status[0])
    return out


@pytest.mark.parametrize("name", ARMS)
def test_the_weighted_formulation_is_not_singular_nor_stalled(name):
    """The small-weight posture's √w singular value is not a singular direction of the
    pose task: a step is "singular" exactly where the pose rows themselves are in the
    damping band (the strict formulation's level 0 at the same state says so too), which
    near home is never but on Baxter (σ_min(J) = 0.08 at home, 0.005 on the path); the
    loop is never "stalled" (it tracks, with a steady lag); where no step is damped the
    path is the undamped one (curvature 0). Both engines."""
    steps = {"talos": 150, "baxter": 300, "tiago": 300}.get(name, 600)
    paths = {}
    for engine in ("compiled", "reference"):
        qs, solve, loop, errors = weighted_lissajous(name, engine, None, steps)
        assert solve == strict_statuses(name, qs), engine
        assert set(solve) == ({"optimal", "singular"} if name == "baxter" else {"optimal"})
        assert "stalled" not in loop
        assert errors[steps // 3:].max() < 0.03  # tracking: a lag, not a loss
        paths[engine] = qs
    np.testing.assert_allclose(paths["compiled"], paths["reference"], rtol=0, atol=1e-8)
    if name != "baxter":
        undamped, *_ = weighted_lissajous(name, "compiled", 0.0, steps)
        np.testing.assert_allclose(paths["compiled"], undamped, rtol=0, atol=1e-12)

"""Issue 25.2: a user's own task (a Task subclass written in Python) and a user's own
Trajectory run inside the compiled step, called back for their rows only; kinematics,
the built-in tasks, bounds and the hierarchy stay compiled. Held to the reference
engine, which runs the same Python code the way it always has."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

import qpik
from qpik.examples.height import Height
from qpik.tasks import PoseTask, PositionTask, PostureTask
from qpik.tasks.base import Task
from qpik.trajectory import Sine, Trajectory

DT = 1e-2
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class Wave(Trajectory):
    """A user's trajectory: a figure-of-eight offset of the first two components."""

    def __call__(self, t):
        w = 2 * np.pi / 1.5
        o = np.zeros(self.dim)
        v = np.zeros(self.dim)
        o[0], o[1] = 0.04 * np.sin(w * t), 0.02 * np.sin(2 * w * t)
        v[0], v[1] = 0.04 * w * np.cos(w * t), 0.04 * w * np.cos(2 * w * t)
        return o, v

    def acceleration(self, t):
        w = 2 * np.pi / 1.5
        a = np.zeros(self.dim)
        a[0], a[1] = -0.04 * w * w * np.sin(w * t), -0.08 * w * w * np.sin(2 * w * t)
        return a


def loop(make, engine: str, level: str, steps: int = 300):
    r = robot("panda")
    c = qpik.Controller(r, DT, engine=engine, level=level)
    make(c)
    q, v, out = r.home.copy(), np.zeros(r.nv), []
    for _ in range(steps):
        if level == "acceleration":
            q, v = c.step(q, v)
            out.append(np.concatenate([q, v, c.last.tau]))
        else:
            q = c.step(q)
            out.append(q.copy())
    return c, np.array(out)


def with_height(c, trajectory=None):
    c.add_task(PoseTask(gain=5.0, mask=[0, 1, 3, 4, 5]), 0)
    h = c.add_task(Height(gain=5.0), 0)
    if trajectory is not None:
        h.follow(trajectory)
    c.add_task(PostureTask(gain=1.0), 1)


def with_wave(c):
    c.add_task(PositionTask(gain=8.0).follow(Wave()), 0)
    c.add_task(PostureTask(gain=1.0), 1)


@pytest.mark.parametrize("level", ["velocity", "acceleration"])
@pytest.mark.parametrize("case", ["user task", "user task with a trajectory",
                                  "user trajectory"])
def test_called_back_code_runs_compiled_as_the_reference(case, level):
    make = {"user task": with_height,
            "user task with a trajectory": lambda c: with_height(
                c, Sine(amplitude=0.03, component=0, period=1.0)),
            "user trajectory": with_wave}[case]
    comp, a = loop(make, "compiled", level)
    ref, b = loop(make, "reference", level)
    assert comp.engine == "compiled" and ref.engine == "reference"
    assert "called back to Python" in comp.engine_reason
    assert ("height" if case != "user trajectory" else "Wave") in comp.engine_reason
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert np.abs(a - a[0]).max() > 1e-2  # the loop moved


class SineSum(Task):
    """A user's task on q and v themselves (no kinematics): f(q) = Σ sin q_i held at
    f(home) + 0.3, J = cos q, J̇ q̇ = −Σ sin q_i v_i². It reads the q and v it is
    called with, so a stale or wrong buffer from the compiled step changes its rows."""

    name = "sine sum"
    full_dim = 1
    seen_read_only = True

    def _setup(self, robot):
        self.goal = float(np.sin(robot.home).sum()) + 0.3

    def _evaluate(self, q):
        SineSum.seen_read_only &= not q.flags.writeable
        self._J[0] = np.cos(q)
        self._e[0] = self.goal - np.sin(q).sum()

    def _evaluate_drift(self, q, v):
        self._drift[0] = -(np.sin(q) * v * v).sum()


@pytest.mark.parametrize("level", ["velocity", "acceleration"])
def test_a_user_task_on_q_and_v_runs_compiled_as_the_reference(level):
    """The compiled step hands the task its configuration and velocity in arrays it
    fills in place (no array made per call): each call sees the step's own q and v,
    read-only, and the loop equals the reference engine's, which passes its own."""

    def make(c):
        c.add_task(PoseTask(gain=5.0, mask=[0, 1, 2]), 0)
        c.add_task(SineSum(gain=5.0), 0)
        c.add_task(PostureTask(gain=1.0), 1)

    SineSum.seen_read_only = True
    comp, a = loop(make, "compiled", level)
    assert SineSum.seen_read_only  # (the reference engine passes its own array)
    _, b = loop(make, "reference", level)
    assert "sine sum" in comp.engine_reason
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    q = a[-1, :comp.robot.nq]
    assert abs(np.sin(q).sum() - np.sin(comp.robot.home).sum() - 0.3) < 1e-3


def test_the_height_task_holds_its_height():
    """The called-back task does its job: the hand ends 5 cm higher."""
    c, qs = loop(with_height, "compiled", "velocity", 600)
    r = c.robot
    z0, z = (r.frame_pose(q).translation[2] for q in (r.home, qs[-1]))
    assert abs(z - z0 - 0.05) < 1e-4


def test_a_user_tasks_error_reaches_the_caller():
    class Broken(Height):
        def _evaluate(self, q):
            raise ArithmeticError("the user's own bug")

    r = robot("panda")
    c = qpik.Controller(r, DT, engine="compiled")
    c.add_task(PoseTask(), 0)
    c.add_task(Broken(), 1)
    with pytest.raises(ArithmeticError, match="the user's own bug"):
        c.step(r.home)


def test_the_step_gives_its_kinematics_to_the_python_robot():
    """With a called-back task the compiled step writes its kinematics into robot.data
    (one copy of joint and frame placements and joint Jacobians per update), which the
    task reads: they are Pinocchio's own at that q."""
    r = robot("panda")
    c = qpik.Controller(r, DT, engine="compiled")
    c.add_task(Height(), 0)
    q = r.random_configuration(np.random.default_rng(2))
    r.update(r.home)  # stale on purpose
    c.solve(q)
    other = qpik.load_robot("panda")
    other.update(q)
    fid = r.frame_id()
    np.testing.assert_allclose(r.data.oMf[fid].homogeneous, other.data.oMf[fid].homogeneous,
                               atol=1e-15)
    np.testing.assert_allclose(pin.getFrameJacobian(r.model, r.data, fid, LWA),
                               pin.getFrameJacobian(other.model, other.data, fid, LWA),
                               atol=1e-15)


class Recorded(Height):
    """The height task, keeping a copy of every configuration it is called with."""

    def _setup(self, robot):
        super()._setup(robot)
        self.seen = []

    def _evaluate(self, q):
        self.seen.append(q.copy())
        super()._evaluate(q)


@pytest.mark.parametrize("name", ["kinova", "tiago"])
def test_a_user_task_gets_the_whole_configuration_where_nq_exceeds_nv(name):
    """Continuous joints (Kinova: nq 9, nv 6) and a mobile base (Tiago: nq 12, nv 11): the
    array the compiled step fills for the user's task has nq entries, each call the
    configuration of that step, and the loop equals the reference engine's."""
    r = robot(name)
    paths, tasks = [], []
    for engine in ("compiled", "reference"):
        c = qpik.Controller(r, DT, engine=engine)
        c.add_task(PoseTask(gain=5.0, mask=[0, 1, 3, 4, 5]), 0)
        h = c.add_task(Recorded(gain=5.0), 0)
        c.add_task(PostureTask(gain=1.0), 1)
        q, path = r.home.copy(), []
        for _ in range(100):
            path.append(q)
            q = c.step(q)
        paths.append(np.array(path))
        tasks.append(h)
    assert r.nq > r.nv and tasks[0].seen[0].shape == (r.nq,)
    np.testing.assert_array_equal(np.array(tasks[0].seen[-100:]), paths[0])
    np.testing.assert_allclose(paths[0], paths[1], rtol=0, atol=1e-9)
    assert np.abs(paths[0] - paths[0][0]).max() > 1e-2

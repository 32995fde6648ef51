"""Issue 25.3: a streamed target with its velocity and acceleration (Task.set_target's
feedforward), against a built-in Trajectory's feedforward on the same path: the same
reference, the same velocity and acceleration, so the same command at every state, on
both engines and both levels."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

import qpik
from qpik.tasks import CenterOfMassTask, PoseTask, PositionTask, PostureTask, SwivelTask
from qpik.trajectory import Circle, Sine

DT = 1e-3


def offset_pose(T0: pin.SE3, off: np.ndarray, rows: slice) -> pin.SE3:
    """A frame task's target moved by a trajectory offset (as current_target does)."""
    full = np.zeros(6)
    full[rows] = off
    return pin.SE3(pin.exp3(full[3:]) @ T0.rotation, T0.translation + full[:3])


CASES = {
    # name: (task factory, trajectory, how a streamed target is made from the offset)
    "pose": (lambda: PoseTask(gain=20.0),
             Circle(radius=0.05, comps=(0, 2), period=1.0, ramp=0.2), "pose"),
    "pose, rotating": (lambda: PoseTask(gain=20.0),
                       Sine(amplitude=0.3, component=5, period=1.3), "pose"),
    "pose, local axes": (lambda: PoseTask(gain=20.0, mask=[0, 1, 2, 3, 4],
                                          mask_axes="local"),
                         Circle(radius=0.04, comps=(1, 2), period=0.9), "pose"),
    "pose, log error": (lambda: PoseTask(gain=20.0, error="log"),
                        Circle(radius=0.04, comps=(0, 1), period=0.9), "pose"),
    "position": (lambda: PositionTask(gain=15.0),
                 Circle(radius=0.05, comps=(1, 2), period=0.8), "pose"),
    "posture": (lambda: PostureTask(gain=5.0),
                Sine(amplitude=0.4, component=3, period=0.7), "posture"),
    "com": (lambda: CenterOfMassTask(gain=5.0),
            Circle(radius=0.02, comps=(0, 1), period=1.1), "vector"),
    "swivel": (lambda: SwivelTask(gain=6.0),
               Sine(amplitude=0.3, component=0, period=0.9), "angle"),
}


def streamed_target(kind: str, task, base, off: np.ndarray):
    if kind == "pose":
        return offset_pose(base, off, task.rows)
    if kind == "posture":
        return pin.integrate(task.robot.model, base, off)
    if kind == "vector":
        return base + off
    return base + float(off[0])


# error='log' has no acceleration-level form (add_task refuses it)
COMBINATIONS = [(case, level) for case in CASES for level in ("velocity", "acceleration")
                if not (case == "pose, log error" and level == "acceleration")]


@pytest.mark.parametrize("engine", ["compiled", "reference"])
@pytest.mark.parametrize("case, level", COMBINATIONS)
def test_a_streamed_target_equals_the_trajectory_feedforward(case, level, engine):
    make, traj, kind = CASES[case]
    r = robot("srs7")
    ctrl = {}
    for how in ("trajectory", "stream"):
        c = qpik.Controller(r, DT, engine=engine, level=level)
        task = c.add_task(make(), 0)
        if not isinstance(task, PoseTask):
            c.add_task(PoseTask(gain=20.0) if kind != "pose" else PostureTask(gain=1.0), 1)
        if how == "trajectory":
            task.follow(traj)
        ctrl[how] = (c, task)
    c_t, task_t = ctrl["trajectory"]
    c_s, task_s = ctrl["stream"]
    q, v = r.home.copy(), np.zeros(r.nv)
    args = (q, v) if level == "acceleration" else (q,)
    c_t.solve(*args)  # the trajectory's task holds its first target: the stream's base
    c_s.solve(*args)
    base = task_t.target
    assert base is not None
    worst = 0.0
    for k in range(1, 400):
        t = k * DT
        off, vel = traj(t)
        acc = traj.acceleration(t)
        task_s.set_target(streamed_target(kind, task_s, base, off), vel,
                          acc if level == "acceleration" else None)
        c_t.time = c_s.time = t
        a, b = c_t.solve(*args), c_s.solve(*args)
        x, y = (a.qddot, b.qddot) if level == "acceleration" else (a.qdot, b.qdot)
        np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-10)
        worst = max(worst, float(np.abs(x).max()))
        q = r.integrate(q, a.qdot, DT)  # both at the same states, which move
        if level == "acceleration":
            v = a.qdot
            args = (q, v)
        else:
            args = (q,)
    assert worst > 1e-3  # the feedforward moved the arm: the comparison is not vacuous


def test_a_target_without_its_velocity_clears_the_stream():
    """set_target(T, v) then set_target(T): the second has no feedforward."""
    r = robot("panda")
    for engine in ("compiled", "reference"):
        c = qpik.Controller(r, DT, engine=engine)
        hand = c.add_task(PoseTask(gain=10.0), 0)
        T = r.frame_pose(r.home)
        c.solve(r.home)
        hand.set_target(T, np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]))
        moving = c.solve(r.home).qdot.copy()
        hand.set_target(T)
        still = c.solve(r.home).qdot
        assert np.abs(moving).max() > 1e-3 and np.abs(still).max() < 1e-12, engine


def hand_and_posture(r, engine: str):
    """The streaming tests' controller: the hand (gain 20) above a posture, dt 1e-2."""
    c = qpik.Controller(r, 1e-2, engine=engine)
    hand = c.add_task(PoseTask(gain=20.0), 0)
    c.add_task(PostureTask(gain=1.0), 1)
    return c, hand


def circle_goal(T0: pin.SE3, phi: float) -> pin.SE3:
    """T0 moved to angle phi of a 5 cm circle in the base's xy plane through T0."""
    return pin.SE3(T0.rotation, T0.translation + 0.05 * np.array(
        [np.cos(phi) - 1.0, np.sin(phi), 0.0]))


def test_a_streamed_se3_goes_straight_to_the_twin_and_stays_the_tasks_own():
    """set_target(SE3) on a compiled frame task (its one-call path): the same loop as the
    reference engine's, the task's target a copy of what was given, a NaN refused."""
    r = robot("panda")
    T0 = r.frame_pose(r.home)
    paths = []
    for engine in ("compiled", "reference"):
        c, hand = hand_and_posture(r, engine)
        q, path = r.home.copy(), []
        for k in range(200):
            goal = circle_goal(T0, 2 * np.pi * k / 200)
            hand.set_target(goal)
            q = c.step(q)
            path.append(q.copy())
        paths.append(np.array(path))
        assert hand.target == goal and hand.target is not goal
        goal.translation = np.zeros(3)  # the caller's object changes; the task's does not
        assert hand.target != goal
        bad = pin.SE3(T0.rotation, np.array([np.nan, 0.0, 0.0]))
        with pytest.raises(ValueError, match="NaN"):
            hand.set_target(bad)
    assert np.abs(paths[0] - paths[1]).max() < 1e-9
    assert np.abs(paths[0][-1] - r.home).max() > 1e-3


def test_a_streamed_se3_with_its_feedforward_in_one_call():
    """set_target(SE3, v, a) on a compiled frame task (one C++ call, the arrays read in
    place): the same loop as the reference engine's under a moving feedforward; the task
    keeps copies (the caller's arrays change afterwards, the twin rebuilt from the task
    still steps alike); a list or a float32 array takes the checked path and agrees too."""
    r = robot("panda")
    T0 = r.frame_pose(r.home)
    paths = []
    for engine in ("compiled", "reference"):
        c, hand = hand_and_posture(r, engine)
        q, path = r.home.copy(), []
        v, a = np.zeros(6), np.zeros(6)
        for k in range(120):
            phi = 2 * np.pi * k / 120
            goal = circle_goal(T0, phi)
            v[:3] = 0.05 * 2 * np.pi / 1.2 * np.array([-np.sin(phi), np.cos(phi), 0.0])
            a[:3] = -0.05 * (2 * np.pi / 1.2) ** 2 * np.array([np.cos(phi), np.sin(phi), 0])
            given = (v, a) if k % 3 else (list(v), a.astype(np.float32))
            hand.set_target(goal, *given)
            q = c.step(q)
            path.append(q.copy())
        kept = hand._stream_v.copy()
        v[:] = 7.0  # the caller's buffer changes: the task's stream does not
        assert np.array_equal(hand._stream_v, kept)
        c.add_task(PostureTask(gain=0.5), 2)  # the twin is rebuilt from the task's state
        c.remove_task(c.levels[2][0])
        for _ in range(5):
            q = c.step(q)
            path.append(q.copy())
        paths.append(np.array(path))
    assert np.abs(paths[0] - paths[1]).max() < 1e-9
    assert np.abs(paths[0][119] - paths[0][0]).max() > 1e-3


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_bad_streams_are_named_errors(engine):
    r = robot("panda")
    c = qpik.Controller(r, DT, engine=engine)
    hand = c.add_task(PoseTask(gain=10.0), 0)
    c.solve(r.home)
    T = r.frame_pose(r.home)
    with pytest.raises(ValueError, match=r"velocity must have shape \(6,\)"):
        hand.set_target(T, np.zeros(3))
    with pytest.raises(ValueError, match="acceleration contains NaN or inf"):
        hand.set_target(T, np.zeros(6), np.full(6, np.nan))
    with pytest.raises(TypeError, match="has no target"):
        c2 = qpik.Controller(r, DT, engine=engine)
        jl = c2.add_task(qpik.JointLimitAvoidance(), 0)
        jl.set_target(np.zeros(7))


def test_a_compiled_solution_answers_for_its_own_step():
    """solve() returns a lazy Solution: one still held when the next solve runs keeps
    its own step's outcome (a C++ copy taken then); one dropped at once is reused, so a
    loop of ctrl.solve(q).qdot creates no object. Its fields equal the reference
    engine's at the same states."""
    r = robot("panda")
    c = qpik.Controller(r, DT)
    hand = c.add_task(PoseTask(gain=10.0), 0)
    ref = qpik.Controller(r, DT, engine="reference")
    hand_ref = ref.add_task(PoseTask(gain=10.0), 0)
    q = r.home.copy()
    T = r.frame_pose(q)
    first = None
    for k, dx in enumerate((0.05, -0.05, 0.02)):
        goal = pin.SE3(T.rotation, T.translation + np.array([dx, 0.0, 0.0]))
        hand.set_target(goal)
        hand_ref.set_target(goal)
        s, s_ref = c.solve(q), ref.solve(q)
        if k == 0:
            first, first_ref = s, s_ref
    assert first is not c.solve(q)  # held: a new solution for the next step
    for name in ("status", "alpha", "residuals", "level_status", "solver", "stalled"):
        a, b = getattr(first, name), getattr(first_ref, name)
        assert (np.allclose(a, b, atol=1e-12) if name == "residuals" else a == b), name
    np.testing.assert_allclose(first.qdot, first_ref.qdot, atol=1e-12)
    np.testing.assert_allclose(first.hierarchy.qdot, first.qdot)
    dropped = id(c.solve(q))
    assert id(c.solve(q)) == dropped  # nothing held it: reused


def test_step_into_a_buffer():
    r = robot("panda")
    c = qpik.Controller(r, DT)
    c.add_task(PoseTask(gain=10.0).follow(Circle(radius=0.05, comps=(0, 1), period=1.0)), 0)
    c2 = qpik.Controller(r, DT)
    c2.add_task(PoseTask(gain=10.0).follow(Circle(radius=0.05, comps=(0, 1), period=1.0)), 0)
    bufs = (np.empty(r.nq), np.empty(r.nq))
    q, p = r.home.copy(), r.home.copy()
    for k in range(50):
        out = c.step(q, out=bufs[k % 2])
        assert out is bufs[k % 2]
        q = out
        p = c2.step(p)
    np.testing.assert_array_equal(q, p)
    with pytest.raises(ValueError, match="out must not be q itself"):
        c.step(q, out=q)
    with pytest.raises(ValueError, match=r"out must be .* shape \(7,\)"):
        c.step(q, out=np.empty(3))


def test_the_fast_paths_follow_a_changed_controller():
    """After set_engine, add_task or set_method the next step and solve (into a buffer
    too) run what the controller now is, not the twin built before."""
    r = robot("panda")
    c = qpik.Controller(r, 1e-2)
    c.add_task(PostureTask(gain=1.0), 1)
    q, buf = r.home.copy(), np.empty(r.nq)
    c.step(q, out=buf)
    assert c.last.engine == "compiled"
    c.set_engine("reference")
    c.step(q, out=buf)
    assert c.last.engine == "reference" and c.solve(q).engine == "reference"
    c.set_engine("auto")
    c.step(q, out=buf)
    goal = r.frame_pose(q).translation + np.array([0.05, 0.0, 0.0])
    c.add_task(PositionTask(target=goal, gain=5.0), 0)
    moved = c.step(q, out=buf).copy()
    hand = r.frame_pose(moved).translation - r.frame_pose(q).translation
    assert c.last.engine == "compiled" and hand[0] > 1e-3  # the new task acts
    with pytest.raises(TypeError, match="level='velocity'"):
        c.step(q, np.zeros(r.nv))


def test_a_streamed_feedforward_tracks_on_the_plant():
    """The hand on an 8 cm Lissajous at 2.1 rad/s, acceleration level, gain 100, on the
    MuJoCo plant: streamed with its velocity and acceleration it tracks within 0.5 mm rms
    (issue 25); without them it lags by about 2v/gain, millimetres."""
    from helpers import require_peers

    from qpik.bench.streaming import plant_tracking

    require_peers()  # MuJoCo comes with the bench extra
    with_ff, without = plant_tracking(True, steps=2000), plant_tracking(False, steps=2000)
    assert with_ff["rms_m"] <= 5e-4
    assert without["rms_m"] > 2e-3

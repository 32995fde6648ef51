"""Issue 4: every task's Jacobian and error against finite differences."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

import qpik
from qpik.tasks import (
    ElbowTask,
    JointLimitAvoidance,
    LinearTask,
    Manipulability,
    OrientationTask,
    PoseTask,
    PositionTask,
    PostureTask,
    SwivelTask,
)
from qpik.tasks.elbow import swivel_angle


def evaluate(task, r, q):
    r.update(q)
    J, p = task.compute(q)
    return J.copy(), p.copy()


def fd(fun, q, h=1e-6):
    cols = []
    for i in range(len(q)):
        dq = np.zeros(len(q))
        dq[i] = h
        cols.append((fun(q + dq) - fun(q - dq)) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("name", ["srs7", "panda"])
def test_swivel_jacobian_matches_finite_differences(name, rng):
    r = robot(name)
    task = SwivelTask(gain=1.0)
    task.bind(r)
    for _ in range(50):
        q = r.random_configuration(rng, margin=0.2)
        J, _ = evaluate(task, r, q)
        ref = task.ref

        def psi(qq, ref=ref):
            pts = [r.frame_pose(qq, f).translation for f in task.frames]
            return np.array([swivel_angle(*pts, ref)])

        np.testing.assert_allclose(J, fd(psi, q), atol=1e-6)
        task.ref = None  # fresh reference for the next configuration


def test_swivel_is_a_self_motion_of_the_hand(rng):
    """Moving along the swivel Jacobian projected into N(J_hand) changes ψ, not the hand."""
    r = robot("srs7")
    task = SwivelTask()
    task.bind(r)
    q = r.home
    J_hand = r.jacobian(q)
    N = qpik.nullspace_projector(J_hand)
    Jpsi, _ = evaluate(task, r, q)
    direction = N @ Jpsi[0]
    assert abs(Jpsi[0] @ direction) > 1e-3
    np.testing.assert_allclose(J_hand @ direction, 0, atol=1e-10)


def test_pose_log_convention_jacobian_is_derivative_of_log_error(rng):
    r = robot("srs7")
    target = pin.SE3(pin.exp3(np.array([0.2, -0.1, 0.3])), np.array([0.3, 0.2, 0.8]))
    task = PoseTask(target=target, error="log")
    task.bind(r)
    for _ in range(30):
        q = r.random_configuration(rng)
        J, p = evaluate(task, r, q)

        def residual(qq):  # −e = log6(T_t⁻¹ T), which J differentiates
            return pin.log6(target.actInv(r.frame_pose(qq))).vector

        np.testing.assert_allclose(J, fd(residual, q), atol=1e-6)
        np.testing.assert_allclose(p, -residual(q), atol=1e-12)


def test_pose_split_convention_is_the_chapters(rng):
    r = robot("srs7")
    q = r.home
    T = r.frame_pose(q)
    target = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.1])) @ T.rotation, T.translation + 0.01)
    task = PoseTask(target=target, gain=2.0)
    task.bind(r)
    J, p = evaluate(task, r, q)
    np.testing.assert_allclose(J, r.jacobian(q), atol=1e-14)
    np.testing.assert_allclose(p[:3], 2.0 * 0.01 * np.ones(3), atol=1e-12)
    np.testing.assert_allclose(p[3:], 2.0 * np.array([0, 0, 0.1]), atol=1e-12)


def test_masks_in_local_axes_free_the_tool_axis_rotation(rng):
    r = robot("panda")
    task = PoseTask(mask=[0, 1, 2, 3, 4], mask_axes="local")
    task.bind(r)
    q = r.home
    J, _ = evaluate(task, r, q)
    assert J.shape == (5, 7)
    # Spinning about the tool's own z axis is invisible to the task.
    Jfull = r.jacobian(q)
    R = r.frame_pose(q).rotation
    spin = np.linalg.lstsq(Jfull, np.concatenate([np.zeros(3), R[:, 2]]), rcond=None)[0]
    np.testing.assert_allclose(J @ spin, 0, atol=1e-9)
    for t, rows in ((PositionTask(), slice(0, 3)), (OrientationTask(), slice(3, 6))):
        t.bind(r)
        np.testing.assert_allclose(evaluate(t, r, q)[0], Jfull[rows], atol=1e-14)


def test_posture_elbow_linear_tasks():
    r = robot("srs7")
    q = r.home + 0.1
    t = PostureTask(r.home, gain=3.0)
    t.bind(r)
    J, p = evaluate(t, r, q)
    np.testing.assert_allclose(J, np.eye(7))
    np.testing.assert_allclose(p, -0.3 * np.ones(7), atol=1e-12)
    e = ElbowTask()
    e.bind(r)
    np.testing.assert_allclose(evaluate(e, r, q)[0], r.jacobian(q, "elbow")[:3], atol=1e-14)
    lin = LinearTask(np.ones((2, 7)), [1.0, 2.0])
    lin.bind(r)
    np.testing.assert_allclose(evaluate(lin, r, q)[1], [1.0, 2.0])
    with pytest.raises(qpik.QpikError, match="elbow"):
        ElbowTask().bind(robot("polar"))


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_posture_target_and_q_ref_set_the_reference_on_both_engines(engine):
    """``posture.target = q`` (as on every other task) and ``posture.q_ref = q`` move the
    reference, before and after binding, on both engines: the step is gain·(q_ref − q).
    (Assigning ``target`` used to add a plain attribute that nothing read.)"""
    r = robot("srs7")
    t = PostureTask(gain=2.0)
    t.target = r.home + 0.2  # before binding: checked when bound
    c = qpik.Controller(r, 0.01, engine=engine)
    c.add_task(t)
    np.testing.assert_allclose(c.solve(r.home).qdot, 2.0 * 0.2 * np.ones(7), atol=1e-9)
    t.target = r.home - 0.1
    np.testing.assert_allclose(c.solve(r.home).qdot, -2.0 * 0.1 * np.ones(7), atol=1e-9)
    t.q_ref = r.home + 0.05
    assert t.target is t.q_ref
    np.testing.assert_allclose(c.solve(r.home).qdot, 2.0 * 0.05 * np.ones(7), atol=1e-9)
    with pytest.raises(ValueError, match="q_ref"):
        t.target = np.zeros(3)
    with pytest.raises(ValueError, match="read-only"):
        t.q_ref[0] = 1.0


def test_joint_limit_avoidance_gradient(rng):
    r = robot("panda")
    t = JointLimitAvoidance(gain=1.0)
    t.bind(r)
    q = r.random_configuration(rng)
    grad_fd = fd(lambda qq: np.array([t.cost(qq)]), q)[0]
    np.testing.assert_allclose(t.gradient(q), grad_fd, atol=1e-8)
    _, p = evaluate(t, r, q)
    np.testing.assert_allclose(p, -grad_fd, atol=1e-8)


@pytest.mark.parametrize("name, rows", [("srs7", "all"), ("panda", "linear"), ("polar", "linear"),
                                        ("baxter", "all")])
def test_manipulability_gradient_matches_finite_differences(name, rows, rng):
    r = robot(name)
    t = Manipulability(gain=1.0, rows=rows)
    t.bind(r)
    sel = {"all": slice(0, 6), "linear": slice(0, 3)}[rows]

    def w(qq):
        J = r.jacobian(qq)[sel]
        return np.array([np.sqrt(max(np.linalg.det(J @ J.T), 0.0))])

    checked = 0
    for _ in range(20):
        q = r.random_configuration(rng, margin=0.1)
        r.update(q)
        value, grad = t.value_and_gradient(q)
        if value < 1e-4:  # near a singularity the square root's derivative is unbounded
            continue
        assert value == pytest.approx(w(q)[0], rel=1e-10)
        np.testing.assert_allclose(grad, fd(w, q)[0], atol=1e-6)
        checked += 1
    assert checked >= 15  # random configurations are rarely that near a singularity


def test_bad_task_arguments():
    r = robot("srs7")
    with pytest.raises(ValueError, match="gain"):
        PoseTask(gain=-1.0)
    with pytest.raises(ValueError, match="mask"):
        PoseTask(mask=[0, 7]).bind(r)
    with pytest.raises(ValueError, match="error"):
        PoseTask(error="quaternion")
    with pytest.raises(qpik.FrameNotFoundError):
        PoseTask("no_frame").bind(r)
    with pytest.raises(ValueError, match="q_ref"):
        PostureTask(np.zeros(3)).bind(r)
    with pytest.raises(ValueError, match=r"6 Jacobian rows need at least 6 joints, polar"):
        Manipulability(rows="all").bind(robot("polar"))

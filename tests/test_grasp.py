"""Issue 27: an object held at the fingertips (GraspTask, GraspShapeTask) and the Allegro
hand turning a held ball. Checked against the rigid motion of the contacts computed here
(Pinocchio's placements, the object's pose moved by hand), finite differences, and the
compiled twins against the reference engine."""

import textwrap

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

import qpik
from qpik.taskfile import load_task_file
from qpik.tasks.grasp import grasp_matrix, rigid_fit, shape_pairs

BALL = np.array([0.0894, 0.0117, 0.0146])  # tasks/allegro_ball.toml's object


def tips(r, q, names=None):
    r.update(q)
    return np.array([r.data.oMf[r.frame_id(f)].translation for f in names or r.fingertips])


def turn(deg):
    return pin.SE3(pin.exp3(np.array([0.0, 0.0, np.radians(deg)])), BALL)


def allegro(engine, contact="point", level="velocity", dt=0.002):
    r = robot("allegro")
    c = qpik.Controller(r, dt, engine=engine, level=level)
    c.add_task(qpik.GraspShapeTask(gain=0.4 / dt), 0)
    g = c.add_task(qpik.GraspTask(object_pose=turn(0.0), contact=contact, gain=0.4 / dt), 1)
    c.add_task(qpik.PostureTask(r.home, gain=1.0), 2)
    return c, g


def test_the_rows_are_the_contacts_of_the_moved_object():
    """e_i = T c_i − p_i with c_i the fingertips in the object's first frame; the twist
    rows are Gᵀ ν, the contacts' velocity under the rigid motion (central differences of
    exp(t ν) acting on them)."""
    r = robot("allegro")
    c, g = allegro("reference")
    q = r.home.copy()
    c.solve(q)  # takes the contacts
    p0 = tips(r, q)
    np.testing.assert_allclose(g.contacts, p0 - BALL, atol=1e-15)
    T = turn(7.0) * pin.SE3(np.eye(3), np.array([0.002, -0.001, 0.003]))
    g.set_target(T)
    r.update(q)
    g._evaluate(q)
    np.testing.assert_allclose(g._e, ((p0 - BALL) @ T.rotation.T + T.translation - p0).ravel(),
                               atol=1e-15)
    rng = np.random.default_rng(3)
    nu = rng.standard_normal(6)
    h = 1e-6
    # the contacts under the object's motion by s·ν about its origin (base axes)
    rot = [pin.exp3(s * nu[3:]) for s in (h, -h)]
    fd = [(g.contacts @ T.rotation.T) @ R.T + s * nu[:3] for R, s in zip(rot, (h, -h),
                                                                          strict=True)]
    fd_rows = ((fd[0] - fd[1]) / (2 * h)).ravel()
    np.testing.assert_allclose(g._twist_rows(nu, T), fd_rows, atol=1e-8)
    np.testing.assert_allclose(g.grasp_matrix().T @ nu, fd_rows, atol=1e-8)


def test_the_grasp_matrix_has_rank_six_and_the_fit_recovers_a_rigid_motion():
    rng = np.random.default_rng(5)
    pts = rng.standard_normal((4, 3)) * 0.03
    assert np.linalg.matrix_rank(grasp_matrix(pts, pts.mean(0))) == 6
    T = pin.SE3(pin.exp3(rng.standard_normal(3)), rng.standard_normal(3))
    fit = rigid_fit(pts, pts @ T.rotation.T + T.translation)
    assert np.abs(pin.log6(fit.actInv(T)).vector).max() < 1e-12
    # two soft contacts: the torques about the normals give the turn about their line
    two = pts[:2]
    n = (two.mean(0) - two) / np.linalg.norm(two.mean(0) - two, axis=1)[:, None]
    assert np.linalg.matrix_rank(grasp_matrix(two, two.mean(0))) == 5
    assert np.linalg.matrix_rank(grasp_matrix(two, two.mean(0), n)) == 6


@pytest.mark.parametrize("contact", ["point", "soft"])
def test_the_drift_is_the_jacobian_derivative_along_qdot(contact):
    r = robot("allegro")
    rng = np.random.default_rng(9)
    c, g = allegro("reference", contact)
    shape = c.levels[0][0]
    c.solve(r.home)
    for task in (g, shape):
        for _ in range(3):
            q = r.random_configuration(rng, margin=0.1)
            v = rng.uniform(-1, 1, r.nv)

            def J(qq, task=task):
                r.update(qq)
                return task.compute(qq)[0].copy()

            h = 1e-6
            fd = (J(q + h * v) - J(q - h * v)) @ v / (2 * h)
            r.update_motion(q, v)
            task._evaluate(q)
            task._evaluate_drift(q, v)
            assert np.abs(fd).max() > 1e-2
            np.testing.assert_allclose(task._drift[task.mask], fd, atol=2e-6, rtol=1e-5)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_ten_degree_turn_of_the_held_ball(engine):
    """Issue 27's Allegro goal: the object turned 10° about its own z axis: each fingertip
    ends within 1 mm of where the rigid turn puts it, and the object pose fitted from the
    fingertips is within 0.5° of the target."""
    r = robot("allegro")
    c, g = allegro(engine)
    q = r.home.copy()
    c.solve(q)
    p0 = tips(r, q)
    g.set_target(turn(10.0))
    for _ in range(1000):
        q = c.step(q)
    assert c.engine == engine and c.last.status == "optimal"
    want = (p0 - BALL) @ turn(10.0).rotation.T + BALL
    assert np.linalg.norm(tips(r, q) - want, axis=1).max() < 1e-3
    fit = rigid_fit(p0 - BALL, tips(r, q))
    assert np.degrees(np.linalg.norm(pin.log3(turn(10.0).rotation.T @ fit.rotation))) < 0.5
    assert np.abs(fit.translation - BALL).max() < 1e-4
    r.update(q)
    np.testing.assert_allclose(g.object_pose().homogeneous, fit.homogeneous, atol=1e-12)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_beyond_reach_the_grasp_stalls_and_the_fingers_stay_on_the_ball(engine):
    """A 90° turn: the hand cannot; the grasp's level stalls with that status, the shape
    held above it keeps every fingertip on the one rigid body (its distance from where the
    fitted object pose puts its contact ≤ 1e-6 m), and the joint velocities decay. The
    grasp asks for at most 3 mm of error at once (Task.error_limit, a far target
    approached at a bounded rate: the ball turns 63° before the hand runs out of reach;
    asked all at once, the step damping of the near-singular request holds it at 1°)."""
    r = robot("allegro")
    c, g = allegro(engine)
    g.error_limit = 0.003
    q = r.home.copy()
    c.solve(q)
    p0 = tips(r, q)
    g.set_target(turn(90.0))
    peak = []
    for k in range(2500):
        q = c.step(q)
        if k % 250 == 249:
            peak.append(float(np.abs(c.last.qdot).max()))
    assert c.last.status == "stalled" and "grasp" in c.last.stalled
    fit = rigid_fit(p0 - BALL, tips(r, q))
    off = np.linalg.norm(tips(r, q) - ((p0 - BALL) @ fit.rotation.T + fit.translation), axis=1)
    assert off.max() <= 1e-6, off
    turned = np.degrees(np.arctan2(fit.rotation[1, 0], fit.rotation[0, 0]))
    assert 45.0 < turned < 89.0  # (as far as it goes)
    assert peak[-1] < 0.2 * max(peak), peak  # no chatter: settling, not shaking


@pytest.mark.parametrize("level", ["velocity", "acceleration"])
def test_compiled_equals_reference_with_a_streamed_object(level):
    """The object on a sine about z streamed with its twist (and its rate at acceleration
    level): both engines, point and soft contacts, to 1e-9; at velocity level the streamed
    path is the one the same sine as a trajectory gives."""
    dt = 0.002
    w = 2 * np.pi / 2.0
    paths = {}
    for contact in ("point", "soft"):
        for engine in ("reference", "compiled"):
            r = robot("allegro")
            c, g = allegro(engine, contact, level, dt)
            q, v, path = r.home.copy(), np.zeros(r.nv), []
            for k in range(200):
                t = k * dt
                a = np.radians(8.0)
                g.set_target(turn(np.degrees(a * np.sin(w * t))),
                             np.array([0, 0, 0, 0, 0, a * w * np.cos(w * t)]),
                             np.array([0, 0, 0, 0, 0, -a * w * w * np.sin(w * t)]))
                if level == "velocity":
                    q = c.step(q)
                else:
                    q, v = c.step(q, v)
                path.append(q.copy())
            paths[contact, engine] = np.array(path)
        diff = np.abs(paths[contact, "compiled"] - paths[contact, "reference"]).max()
        assert diff < 1e-9, (contact, diff)
    if level == "velocity":
        from qpik.trajectory import Sine

        r = robot("allegro")
        c, g = allegro("compiled", "point", level, dt)
        g.follow(Sine(np.radians(8.0), 5, 2.0))
        q, path = r.home.copy(), []
        for _ in range(200):
            q = c.step(q)
            path.append(q.copy())
        assert np.abs(np.array(path) - paths["point", "compiled"]).max() < 1e-9


def test_the_allegro_file_turns_the_ball_back_and_forth():
    sc = load_task_file("allegro_ball")
    r = sc.robot
    c = sc.controller()
    q = sc.q0.copy()
    c.solve(q)
    p0 = tips(r, q)
    angles = []
    for _ in range(4000):  # one period of the ±10° sine
        q = c.step(q)
        fit = rigid_fit(p0 - BALL, tips(r, q))
        angles.append(np.degrees(np.arctan2(fit.rotation[1, 0], fit.rotation[0, 0])))
    assert c.engine == "compiled" and c.last.status == "optimal"
    assert max(angles) == pytest.approx(10.0, abs=0.1)
    assert min(angles) == pytest.approx(-10.0, abs=0.1)
    assert [b.task for b in sc.carried] == ["ball"]


def test_shape_pairs_fix_the_shape():
    """3k − 6 distances, rigid: the rigidity matrix of random points has that rank."""
    rng = np.random.default_rng(1)
    for k in (3, 4, 5, 6):
        pairs = shape_pairs(k)
        assert len(pairs) == 3 * k - 6 and len(set(pairs)) == len(pairs)
        p = rng.standard_normal((k, 3))
        R = np.zeros((len(pairs), 3 * k))
        for row, (i, j) in enumerate(pairs):
            R[row, 3 * i:3 * i + 3], R[row, 3 * j:3 * j + 3] = p[i] - p[j], p[j] - p[i]
        assert np.linalg.matrix_rank(R) == 3 * k - 6
    assert shape_pairs(2) == [(0, 1)]


# -- bad input -------------------------------------------------------------------------------
def test_bad_grasps_are_named(tmp_path):
    r = robot("allegro")
    with pytest.raises(qpik.FrameNotFoundError, match=r"'link_3_tip'.*'link_3.0_tip'"):
        qpik.Controller(r, 0.01).add_task(qpik.GraspTask(["link_3_tip", "link_7.0_tip"]))
    with pytest.raises(ValueError, match=r"at least two fingertips, got \['link_3.0_tip'\]"):
        qpik.GraspTask(["link_3.0_tip"])
    with pytest.raises(ValueError, match=r"panda's fingertips.*at least two"):
        qpik.Controller(robot("panda"), 0.01).add_task(qpik.GraspTask())
    c = qpik.Controller(r, 0.01)
    c.add_task(qpik.GraspTask(["link_3.0_tip", "link_15.0_tip"]))  # two points: one line
    with pytest.raises(ValueError, match=r"one line \(axis \[.*\] in the object's frame\).*"
                       "cannot be turned about that axis.*contact='soft'"):
        c.solve(r.home)
    c = qpik.Controller(r, 0.01)
    c.add_task(qpik.GraspTask(["link_3.0_tip", "link_15.0_tip"], contact="soft"))
    assert c.solve(r.home).status == "optimal"  # soft contacts turn it about the line
    path = tmp_path / "g.toml"
    path.write_text(textwrap.dedent("""
        robot = "allegro"
        dt = 0.01
        duration = 0.1
        [[levels]]
        tasks = [{ type = "grasp", name = "ball" }]
        [[carried]]
        name = "ball"
        shape = "sphere"
        size = 0.03
        task = "bal"
        """))
    with pytest.raises(qpik.TaskFileError, match=r"carried\[0\].task.*\['ball'\].*'bal'"):
        load_task_file(path)


def test_a_manifest_fingertip_that_is_not_a_frame_is_named(tmp_path):
    src = qpik.list_robots()["allegro"].read_text()
    path = tmp_path / "robot.toml"
    path.write_text(src.replace('"link_15.0_tip"]', '"link_15_tip"]'))
    with pytest.raises(qpik.RobotLoadError, match=r"fingertips.*'link_15_tip'.*'link_15.0_tip'"):
        qpik.load_robot(path)

"""Issue 27: relative frame tasks (the pose of one frame in another's) and Baxter carrying a
box in both hands. Checked against finite differences of the relative pose computed here
from Pinocchio's placements, against the frame tasks (a relative task whose root is the
world is one), against pink's RelativeFrameTask, and the compiled twin against the
reference engine."""

import textwrap

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot
from helpers import require_peers

import qpik
from qpik.taskfile import load_task_file
from qpik.trajectory import Sine

L, R = "left_gripper", "right_gripper"


def relative_pose(r, q, frame=R, root=L):
    r.update(q)
    oMf = r.data.oMf
    return oMf[r.frame_id(root)].actInv(oMf[r.frame_id(frame)])


def box_q0():
    return load_task_file("baxter_box").q0.copy()


def bound(task, r):
    c = qpik.Controller(r, 0.01, engine="reference")
    c.add_task(task)
    return task


def rows(task, r, q):
    r.update(q)
    J, p = task.compute(q)
    return J.copy(), p.copy()


@pytest.mark.parametrize("error", ["split", "log"])
def test_the_jacobian_is_the_rate_of_the_relative_pose(error):
    """J v against central differences of T(q) = T_root⁻¹ T_frame along random v: the
    position difference and rotation log in root's axes (split), the derivative of
    r = log6(T_t⁻¹ T) (log), at configurations away from the target."""
    r = robot("baxter")
    rng = np.random.default_rng(4)
    Tt = pin.SE3(pin.exp3(np.array([0.2, -0.1, 0.3])), np.array([0.05, 0.3, -0.1]))
    task = bound(qpik.RelativePoseTask(R, L, Tt, error=error), r)
    h = 1e-6
    for _ in range(4):
        q = r.random_configuration(rng, margin=0.1)
        v = rng.standard_normal(r.nv)
        J, _ = rows(task, r, q)
        Tp, Tm = (relative_pose(r, r.integrate(q, v, s)) for s in (h, -h))
        if error == "split":
            fd = np.concatenate([Tp.translation - Tm.translation,
                                 pin.log3(Tp.rotation @ Tm.rotation.T)]) / (2 * h)
        else:
            fd = (pin.log6(Tt.actInv(Tp)).vector - pin.log6(Tt.actInv(Tm)).vector) / (2 * h)
        assert np.abs(fd).max() > 0.1
        np.testing.assert_allclose(J @ v, fd, atol=1e-7)
        # and the error is the one of its convention, from the placements
        T = relative_pose(r, q)
        e = task._e
        if error == "split":
            np.testing.assert_allclose(e[:3], Tt.translation - T.translation, atol=1e-12)
            np.testing.assert_allclose(e[3:], pin.log3(Tt.rotation @ T.rotation.T),
                                       atol=1e-12)
        else:
            np.testing.assert_allclose(e, pin.log6(T.actInv(Tt)).vector, atol=1e-12)


def test_the_drift_is_the_jacobian_derivative_along_qdot():
    """J̇ q̇ of the split rows (acceleration level) against central differences of
    J(q + t v) v, for the pose and for the position."""
    r = robot("baxter")
    rng = np.random.default_rng(8)
    for task in (qpik.RelativePoseTask(R, L), qpik.RelativePositionTask(R, L)):
        bound(task, r)
        for _ in range(3):
            q = r.random_configuration(rng, margin=0.1)
            v = rng.uniform(-1, 1, r.nv)
            r.update(q)
            task.compute(q)  # (holds its first relative pose)
            r.update_motion(q, v)
            task._evaluate(q)
            task._evaluate_drift(q, v)
            h = 1e-6
            fd = (rows(task, r, q + h * v)[0] - rows(task, r, q - h * v)[0]) @ v / (2 * h)
            assert np.abs(fd).max() > 0.1
            np.testing.assert_allclose(task._drift[task.mask], fd, atol=2e-6, rtol=1e-5)


@pytest.mark.parametrize("error", ["split", "log"])
def test_with_the_world_as_root_it_is_the_frame_task(error):
    """Root "universe" (the base frame): the same rows as PoseTask / PositionTask, and at
    acceleration level the same drift."""
    r = robot("baxter")
    rng = np.random.default_rng(2)
    Tt = pin.SE3(pin.exp3(np.array([0.1, 0.2, -0.3])), np.array([0.6, 0.3, 0.2]))
    pairs = [(qpik.RelativePoseTask(L, "universe", Tt, mask=[0, 2, 3, 5], error=error),
              qpik.PoseTask(L, Tt, mask=[0, 2, 3, 5], error=error))]
    if error == "split":
        pairs.append((qpik.RelativePositionTask(L, "universe", Tt.translation),
                      qpik.PositionTask(L, Tt.translation)))
    for a, b in pairs:
        bound(a, r), bound(b, r)
        for _ in range(3):
            q = r.random_configuration(rng, margin=0.1)
            (Ja, pa), (Jb, pb) = rows(a, r, q), rows(b, r, q)
            np.testing.assert_allclose(Ja, Jb, atol=1e-14)
            np.testing.assert_allclose(pa, pb, atol=1e-14)
            if error == "split":
                v = rng.uniform(-1, 1, r.nv)
                r.update_motion(q, v)
                xa, xb = a.compute_acceleration(q, v)[1], b.compute_acceleration(q, v)[1]
                np.testing.assert_allclose(xa, xb, atol=1e-12)


def _carry(engine, level="velocity", error="split", stream=False, steps=300):
    """Baxter's box scene built in Python: the grasp (priority 0), the left gripper on a
    sine (priority 1, by its trajectory or streamed with its velocity), a posture."""
    r = robot("baxter")
    dt = 0.002
    c = qpik.Controller(r, dt, engine=engine, level=level)
    gain = 1 / dt if level == "velocity" else 0.4 / dt  # (the stable PD at dt)
    c.add_task(qpik.RelativePoseTask(R, L, gain=gain, error=error), 0)
    hand = qpik.PoseTask(L, gain=50.0)
    if not stream:
        hand.follow(Sine(0.1, 2, 2.0))
    c.add_task(hand, 1)
    c.add_task(qpik.PostureTask(box_q0(), gain=1.0), 2)
    q, path = box_q0(), []
    T0 = r.frame_pose(q, L)
    v = np.zeros(r.nv) if level == "acceleration" else None
    for k in range(steps):
        if stream:
            t = k * dt
            w = 2 * np.pi / 2.0
            lift = np.array([0.0, 0.0, 0.1 * np.sin(w * t)])
            target = pin.SE3(T0.rotation, T0.translation + lift)
            hand.set_target(target, np.array([0.0, 0.0, 0.1 * w * np.cos(w * t), 0, 0, 0]))
        if level == "acceleration":
            q, v = c.step(q, v)
        else:
            q = c.step(q)
        assert c.last.status == "optimal", (k, c.last.status)
        path.append(q.copy())
    return np.array(path)


@pytest.mark.parametrize("level,error,stream", [
    ("velocity", "split", False), ("velocity", "log", False), ("velocity", "split", True),
    ("acceleration", "split", False), ("acceleration", "split", True)],
    ids=["split", "log", "streamed", "acceleration", "acceleration-streamed"])
def test_compiled_equals_reference_and_the_grasp_holds(level, error, stream):
    """Both engines along the carry, to 1e-9; the grippers' relative pose holds (its
    drift from the first one ≤ 1e-6 m and rad at velocity level) while the left one moves
    ≥ 4 cm. At acceleration level the step q⁺ = q ⊕ dt·q̇⁺ errs by O(dt²) (3.6e-5 at
    dt = 2 ms, 9e-6 at 1 ms, the PD taking it back), and 5.3e-5 with J̇ q̇ left out: the
    bound 4e-5 holds only with the drift term."""
    tol = 1e-6 if level == "velocity" else 4e-5
    paths = {}
    for engine in ("reference", "compiled"):
        paths[engine] = _carry(engine, level, error, stream)
        r = robot("baxter")
        T0 = relative_pose(r, box_q0())
        drift = max(np.abs(pin.log6(T0.actInv(relative_pose(r, q))).vector).max()
                    for q in paths[engine])
        assert drift <= tol, (engine, drift)
        z = [r.frame_pose(q, L).translation[2] for q in paths[engine]]
        assert max(z) - z[0] > 0.04
    assert np.abs(paths["compiled"] - paths["reference"]).max() < 1e-9


def test_the_log_error_is_refused_at_acceleration_level():
    c = qpik.Controller(robot("baxter"), 0.01, level="acceleration")
    with pytest.raises(ValueError, match="error='log' has no acceleration-level form"):
        c.add_task(qpik.RelativePoseTask(R, L, error="log"))


def test_the_baxter_box_file_carries_the_box_10_cm_and_holds_the_grasp():
    """Issue 27's Baxter goal, on the shipped task file: while the left gripper (and the
    box) rises 10 cm, the grippers' relative pose drifts ≤ 1e-6, on both engines, the
    compiled path equal to the reference's to 1e-9; the box is drawn at the left
    gripper, between the two."""
    sc = load_task_file("baxter_box")
    r = sc.robot
    T0 = relative_pose(r, sc.q0)
    paths = {}
    for engine in ("reference", "compiled"):
        c = sc.controller(engine=engine)
        q, path = sc.q0.copy(), []
        for _ in range(1000):  # 1 s: the sine's crest, +10 cm
            q = c.step(q)
            path.append(q)
        assert c.engine == engine
        paths[engine] = np.array(path)
        drift = max(np.abs(pin.log6(T0.actInv(relative_pose(r, q))).vector).max()
                    for q in path)
        assert drift <= 1e-6, (engine, drift)
        rise = r.frame_pose(q, L).translation[2] - r.frame_pose(sc.q0, L).translation[2]
        assert rise == pytest.approx(0.1, abs=1e-3)
    assert np.abs(paths["compiled"] - paths["reference"]).max() < 1e-9
    (box,) = sc.carried
    centre = box.placement_on(r.frame_pose(sc.q0, L)).translation
    mid = (r.frame_pose(sc.q0, L).translation + r.frame_pose(sc.q0, R).translation) / 2
    assert np.linalg.norm(centre - mid) < 0.01


def test_pink_equivalence_on_baxter():
    """Baxter, one level as pink weighs it (qpik.bench.demos.pink_box): the grippers'
    relative pose (log error, pink's RelativeFrameTask, cost 1), the left gripper's pose
    (cost 1) rising 10 cm, a posture (cost 1e-2), configuration limits (gain 0.5),
    velocity limits, damping 1e-12: the same joint velocities (<= 1e-6) at every step, on
    qpik's compiled engine and its reference (<= 1e-9 apart)."""
    require_peers()
    from qpik.bench.demos import pink_box

    ours, pink = pink_box(steps=100, warmup=0, reference=True)
    assert pink["failed_steps"] == 0 and pink["max_velocity_difference"] <= 1e-6
    assert ours["max_reference_difference"] <= 1e-9
    assert pink["rise_m"] > 0.09  # (100 steps of 10 ms: the sine's crest)


# -- task files and bad input --------------------------------------------------------------
def _file(tmp_path, task: str, extra: str = "") -> str:
    path = tmp_path / "rel.toml"
    path.write_text(textwrap.dedent(f"""
        robot = "baxter"
        dt = 0.01
        duration = 0.1
        [[levels]]
        tasks = [{task}]
        """) + textwrap.dedent(extra))
    return str(path)


def test_a_task_file_table_builds_the_task(tmp_path):
    sc = load_task_file(_file(tmp_path, '{ type = "relative_pose", frame = "right_gripper", '
                              'root = "left_gripper", error = "log", mask = [0, 1, 2], '
                              'target = { position = [0.0, 0.0, 0.34] } }'))
    (task,) = sc.levels[0]
    c = sc.controller()
    (built,) = c.levels[0]
    assert type(built) is qpik.RelativePoseTask and built.convention == "log"
    assert (built.frame, built.root, built.mask.tolist()) == (R, L, [0, 1, 2])
    np.testing.assert_allclose(built.target.translation, [0.0, 0.0, 0.34])
    assert task["type"] == "relative_pose"


def test_bad_input_is_named(tmp_path):
    with pytest.raises(qpik.TaskFileError, match=r"levels\[0\].tasks\[0\].*root"):
        load_task_file(_file(tmp_path, '{ type = "relative_pose", frame = "right_gripper" }'))
    with pytest.raises(qpik.TaskFileError,
                       match=r"levels\[0\].tasks\[0\].root.*'left_griper'.*'left_gripper'"):
        load_task_file(_file(tmp_path, '{ type = "relative_position", root = "left_griper" }'))
    with pytest.raises(qpik.TaskFileError, match=r"rpy_deg.*no orientation"):
        load_task_file(_file(tmp_path, '{ type = "relative_position", root = "right_gripper",'
                                       ' target = { rpy_deg = [0, 0, 1] } }'))
    with pytest.raises(qpik.TaskFileError, match=r"carried\[0\].frame.*'left_gripper'"):
        load_task_file(_file(tmp_path, '{ type = "posture" }', """
            [[carried]]
            name = "box"
            shape = "box"
            size = [0.1, 0.1, 0.1]
            frame = "left_griper"
            """))
    with pytest.raises(ValueError, match="frame and root are both 'left_gripper'"):
        qpik.RelativePoseTask(L, L)
    with pytest.raises(ValueError, match="frame and root are both 'left_gripper'"):
        qpik.Controller(robot("baxter"), 0.01).add_task(qpik.RelativePoseTask(None, L))
    with pytest.raises(TypeError, match="root must be a frame name"):
        qpik.RelativePositionTask(R, None)
    with pytest.raises(qpik.FrameNotFoundError, match=r"'right_griper'.*'right_gripper'"):
        qpik.Controller(robot("baxter"), 0.01).add_task(qpik.RelativePoseTask(L, "right_griper"))

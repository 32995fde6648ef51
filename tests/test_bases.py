"""Issue 15: every joint Pinocchio knows (nq != nv), mobile and floating bases.

Each property is checked against an independent computation: the textbook's closed form
(eq. 3-49), finite differences on the configuration manifold, scipy's convex hull,
pink's solution of the same problem, or plain trigonometry for continuous joints.
"""

import re

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot
from helpers import require_peers
from scipy.spatial import ConvexHull

import qpik
from qpik.cli import main
from qpik.taskfile import load_task_file
from qpik.trajectory import Line

FEET = ("left_sole_link", "right_sole_link")
HAND = "gripper_left_base_link"


@pytest.mark.parametrize("name, nq, nv, base", [
    ("kinova", 9, 6, "fixed"), ("tiago", 12, 11, "planar"), ("talos", 35, 34, "floating"),
    ("panda", 7, 7, "fixed")])
def test_sizes_and_base_types(name, nq, nv, base, capsys):
    r = robot(name)
    assert (r.nq, r.nv, r.base) == (nq, nv, base)
    assert r.home.shape == (nq,) and len(r.velocity_names) == nv
    main(["robots"])
    row = next(line.split() for line in capsys.readouterr().out.splitlines()
               if line.startswith(name + " "))
    assert row[:4] == [name, str(nq), str(nv), base]


def test_srdf_reference_posture_is_the_home():
    """Talos's home is the SRDF's half_sitting state, read by Pinocchio (root pose too)."""
    r = robot("talos")
    text = (r.collision.get("srdf") or qpik.robot.resolve_urdf(
        "package://example-robot-data/robots/talos_data/srdf/talos.srdf", r.urdf_path)[0])
    import xml.etree.ElementTree as ET

    state = next(s for s in ET.parse(text).getroot().iter("group_state")
                 if s.get("name") == "half_sitting")
    values = {j.get("name"): [float(v) for v in j.get("value").split()]
              for j in state.iter("joint")}
    np.testing.assert_allclose(r.home[:7], values["root_joint"])
    for name in ("leg_left_4_joint", "arm_right_2_joint", "torso_2_joint"):
        idx = r.model.joints[r.model.getJointId(name)].idx_q
        assert r.home[idx] == pytest.approx(values[name][0])


def test_continuous_joints_are_unbounded_and_bounded_joints_keep_their_limits(rng):
    r = robot("kinova")
    continuous = [r.model.joints[j].idx_v for j in range(1, r.model.njoints)
                  if r.model.joints[j].nq == 2]
    assert continuous == [0, 3, 5]
    for _ in range(20):
        q = r.random_configuration(rng)
        lo, up = qpik.joint_velocity_bounds(r, q, 0.01, gain=0.5)
        np.testing.assert_array_equal(lo[continuous], -r.v_max[continuous])
        np.testing.assert_array_equal(up[continuous], r.v_max[continuous])
        for j in range(1, r.model.njoints):  # the revolute joints: eq. of qpik.limits
            joint = r.model.joints[j]
            if joint.nq == 1:
                i, k = joint.idx_v, joint.idx_q
                want = 0.5 / 0.01 * (r.model.upperPositionLimit[k] - q[k])
                assert up[i] == pytest.approx(min(want, r.v_max[i]))


def _angle(q, robot_, joint):
    k = robot_.model.joints[robot_.model.getJointId(joint)].idx_q
    return float(np.arctan2(q[k + 1], q[k]))


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_posture_error_passes_pi_without_a_jump(engine):
    """A continuous joint swept across ±π: the posture error is the shortest angle to the
    reference (here ref = 3.0 rad), continuous, where the naive angle difference of the
    (cos, sin) configuration jumps by 2π."""
    r = robot("kinova")
    joint = "j2s6s200_joint_6"
    ref = pin.integrate(r.model, pin.neutral(r.model), np.array([0, 2.9, 1.0, 0, 1.4, 3.0]))
    c = qpik.Controller(r, 0.01, engine=engine)
    posture = c.add_task(qpik.PostureTask(ref, gain=1.0))
    errors, naive = [], []
    for theta in np.linspace(2.9, 3.5, 61):  # through π = 3.14159...
        q = pin.integrate(r.model, pin.neutral(r.model),
                          np.array([0, 2.9, 1.0, 0, 1.4, theta]))
        c.solve(q)
        e = c.last.qdot[5] if engine == "compiled" else posture.error(q)[5]
        errors.append(e)
        naive.append(3.0 - _angle(q, r, joint))
    errors = np.array(errors)
    np.testing.assert_allclose(errors, 3.0 - np.linspace(2.9, 3.5, 61), atol=1e-12)
    assert np.abs(np.diff(errors)).max() < 0.011
    assert np.abs(np.diff(naive)).max() > 6.0  # the seam the tangent space removes


def test_wrist_turns_a_full_revolution():
    """kinova_wrist_turn (compiled): the continuous wrist joint turns 2π, through ±π, the
    hand stays put, and the posture error (here by trigonometry: the reference angle
    θ0 + 2π·t/T against the joint's atan2(sin, cos)) stays small and continuous."""
    sc = load_task_file("kinova_wrist_turn")
    r = sc.robot
    c = sc.controller()
    assert c.engine == "compiled"
    q = sc.q0.copy()
    p0 = r.frame_pose(q).translation.copy()
    theta0 = _angle(q, r, "j2s6s200_joint_6")
    angles, errs = [], []
    for k in range(1, sc.steps + 1):
        q = c.step(q)
        theta = _angle(q, r, "j2s6s200_joint_6")
        ref = theta0 + 2 * np.pi * min(k * sc.dt / sc.duration, 1.0)
        angles.append(theta)
        errs.append(float(np.angle(np.exp(1j * (ref - theta)))))
    turned = np.unwrap(angles)
    assert turned[-1] - turned[0] == pytest.approx(2 * np.pi, abs=2e-3)
    assert np.abs(np.diff(angles)).max() > 6.0  # the atan2 angle wrapped: ±π was passed
    assert np.abs(errs).max() < 0.1 and np.abs(np.diff(errs)).max() < 1e-3
    assert np.linalg.norm(r.frame_pose(q).translation - p0) < 1e-6


def test_base_weight_is_the_w_of_the_closed_form():
    """One level on TIAGo, bounds far: qdot = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ṗ with W = the manifest's
    base weight on the base's velocities (eq. 3-49)."""
    r = robot("tiago")
    c = qpik.Controller(r, 0.01, limits=False)
    np.testing.assert_array_equal(c.W, [20.0] * 3 + [1.0] * 8)
    task = c.add_task(qpik.PositionTask(target=r.frame_pose(r.home).translation
                                        + np.array([0.01, 0.0, 0.0]), gain=1.0))
    sol = c.solve(r.home)
    r.update(r.home)  # (the compiled step keeps its kinematics to itself)
    J, pdot = task.compute(r.home)
    np.testing.assert_allclose(sol.qdot, qpik.weighted_min_norm(J, pdot, c.W), atol=1e-12)


def test_mobile_base_drives_in_only_where_the_arm_cannot_reach():
    """tiago_reach on both engines: vy = 0 at every step (differential drive); while the
    arm can follow the hand's target, the base stays (< 1 cm in 3 s while the hand moves
    0.6 m); then it drives in and the hand reaches the point 1.2 m ahead."""
    sc = load_task_file("tiago_reach")
    for engine in ("compiled", "reference"):
        c = sc.controller(engine=engine)
        goal = sc.robot.frame_pose(sc.q0).translation + np.array([1.2, 0.0, 0.2])
        q = sc.q0.copy()
        base_x, vy = [], []
        for _ in range(sc.steps):
            q = c.step(q)
            base_x.append(q[0])
            vy.append(abs(c.last.qdot[1]))
        assert max(vy) < 1e-12
        assert abs(base_x[round(3.0 / sc.dt)] - base_x[0]) < 0.01
        assert base_x[-1] - base_x[0] > 0.4
        assert np.linalg.norm(sc.robot.frame_pose(q).translation - goal) < 1e-6
        assert np.all(np.abs(c.last.qdot[:3]) <= sc.robot.base_v_max + 1e-12)


def test_base_velocity_limit_holds():
    """A target 3 m away at a high gain: the base runs at its limit, never above."""
    r = robot("tiago")
    c = qpik.Controller(r, 0.01)
    far = r.frame_pose(r.home).translation + np.array([3.0, 1.0, 0.0])
    c.add_task(qpik.PositionTask(target=far, gain=50.0))
    q, peak = r.home.copy(), np.zeros(3)
    for _ in range(100):
        q = c.step(q)
        peak = np.maximum(peak, np.abs(c.last.qdot[:3]))
    assert np.all(peak <= r.base_v_max + 1e-12)
    assert peak[0] == pytest.approx(r.base_v_max[0], rel=1e-6)


def test_com_jacobian_against_finite_differences(rng):
    r = robot("talos")
    task = qpik.CenterOfMassTask()
    c = qpik.Controller(r, 0.01, engine="reference")
    c.add_task(task)
    for _ in range(3):
        q = r.random_configuration(rng)
        r.update(q)
        J, _ = task.compute(q)
        fd = np.zeros((3, r.nv))
        for i in range(r.nv):
            dq = np.zeros(r.nv)
            dq[i] = 1e-6
            fd[:, i] = (pin.centerOfMass(r.model, r.data, pin.integrate(r.model, q, dq))
                        - pin.centerOfMass(r.model, r.data, pin.integrate(r.model, q, -dq))
                        ) / 2e-6
        np.testing.assert_allclose(J, fd, atol=1e-7)


def test_support_polygon_is_the_hull_of_the_soles():
    r = robot("talos")
    sp = qpik.SupportPolygon(r, 0.01, FEET, half_size=(0.1, 0.065))
    pin.framesForwardKinematics(r.model, r.data, r.home)
    sp.resolve()
    corners = []
    for f in FEET:
        T = r.data.oMf[r.model.getFrameId(f)]
        for sx in (1, -1):
            for sy in (1, -1):
                corners.append((T.act(np.array([0.1 * sx, 0.065 * sy, 0.0])))[:2])
    hull = ConvexHull(np.array(corners))
    assert len(sp.b) == len(hull.vertices)
    for p in np.array(corners)[hull.vertices]:  # every hull vertex on two edges
        assert np.sum(np.abs(sp.A @ p - sp.b) < 1e-12) == 2
    assert sp.inside(np.r_[np.mean(corners, axis=0), 0.9])
    assert not sp.inside(np.r_[np.max(np.array(corners)[:, 0]) + 0.01, 0.0, 0.9])


def _run_humanoid(support: bool, engine: str = "compiled"):
    sc = load_task_file("talos_reach")
    if not support:
        sc.support = None
    c = sc.controller(engine=engine)
    r = sc.robot
    polygon = qpik.SupportPolygon(r, sc.dt, FEET, half_size=(0.1, 0.065))
    q = sc.q0.copy()
    pin.framesForwardKinematics(r.model, r.data, q)
    polygon.resolve()
    feet0 = [r.frame_pose(q, f) for f in FEET]
    drift, margins = [], []
    for _ in range(sc.steps):
        q = c.step(q)
        drift.append(max(np.linalg.norm(pin.log6(T.actInv(r.frame_pose(q, f))).vector)
                         for T, f in zip(feet0, FEET, strict=True)))
        com = pin.centerOfMass(r.model, r.data, q)
        margins.append(float(np.min(polygon.b - polygon.A @ com[:2])))
    return np.array(drift), np.array(margins), c, q


def test_humanoid_keeps_its_feet_and_its_balance():
    """talos_reach: feet drift <= 1e-6 at every step, the CoM inside the support polygon
    at every step, the inequality active (the CoM reaches the 2 cm margin and stays);
    without it the same reach carries the CoM past the margin."""
    drift, margins, c, q = _run_humanoid(True)
    assert drift.max() <= 1e-6
    assert margins.min() >= 0.02 - 1e-6
    assert margins.min() < 0.02 + 1e-4  # the inequality bound the CoM
    r = c.robot
    goal = r.frame_pose(r.home, HAND).translation + np.array([0.45, 0.0, 0.05])
    assert np.linalg.norm(r.frame_pose(q, HAND).translation - goal) < 1e-3
    _, free, _, _ = _run_humanoid(False)
    assert free.min() < 0.02 - 5e-3


def test_pink_equivalence_on_a_floating_base():
    """Talos, one level as pink weighs it: both feet and the hand (log pose error, cost 1),
    the actuated joints' posture (cost 1e-2), configuration limits (gain 0.5), velocity
    limits, damping 1e-12: the same joint velocities (<= 1e-6) at every step of a reach,
    on qpik's reference and compiled engines."""
    require_peers()
    import pink
    from pink.limits import ConfigurationLimit, VelocityLimit

    r = robot("talos")
    dt, q0, cost = 0.01, r.home.copy(), 1e-2
    T0 = r.frame_pose(q0, HAND)

    def target(k):
        return pin.SE3(T0.rotation, T0.translation + np.array([0.002, 0.0, 0.001]) * k)

    def qpik_controller(engine):
        c = qpik.Controller(r, dt, solver="daqp" if engine == "reference" else None,
                            limit_gain=0.5, tikhonov=1e-12, engine=engine)
        hand = c.add_task(qpik.PoseTask(HAND, target(0), gain=1 / dt, error="log"), 0, 1.0)
        for f in FEET:
            c.add_task(qpik.PoseTask(f, r.frame_pose(q0, f), gain=1 / dt, error="log"), 0, 1.0)
        c.add_task(qpik.PostureTask(q0, gain=1 / dt, mask=list(range(6, r.nv))), 0, cost**2)
        return c, hand

    (ref, hand_r), (comp, hand_c) = qpik_controller("reference"), qpik_controller("compiled")
    conf = pink.Configuration(r.model, r.model.createData(), q0)
    hand_p = pink.tasks.FrameTask(HAND, position_cost=1.0, orientation_cost=1.0)
    tasks = [hand_p]
    for f in FEET:
        foot = pink.tasks.FrameTask(f, position_cost=1.0, orientation_cost=1.0)
        foot.set_target(r.frame_pose(q0, f))
        tasks.append(foot)
    posture = pink.tasks.PostureTask(cost=cost)
    posture.set_target(q0)
    tasks.append(posture)
    limits = [ConfigurationLimit(r.model, config_limit_gain=0.5), VelocityLimit(r.model)]
    q, worst, worst_c = q0.copy(), 0.0, 0.0
    for k in range(150):
        for t in (hand_r, hand_c, hand_p):
            t.set_target(target(k))
        a = ref.solve(q).qdot
        conf.update(q)
        b = pink.solve_ik(conf, tasks, dt, solver="daqp", limits=limits, damping=1e-12)
        worst = max(worst, float(np.abs(a - b).max()))
        worst_c = max(worst_c, float(np.abs(comp.solve(q).qdot - a).max()))
        q = r.integrate(q, a, dt)
    assert worst <= 1e-6 and worst_c <= 1e-9
    assert np.linalg.norm(q[:3] - q0[:3]) > 1e-3  # the base moved: a floating-base scene


# -- bad input ---------------------------------------------------------------------------
def test_a_task_on_a_frame_of_a_locked_joint_is_a_named_error():
    r = robot("talos")
    with pytest.raises(qpik.LockedFrameError, match=r"head_2_link.*"
                       r"head_2_joint.*locked_joints"):
        qpik.Controller(r, 0.01).add_task(qpik.PositionTask("head_2_link"))
    with pytest.raises(qpik.LockedFrameError, match="panda_leftfinger"):
        qpik.Controller(robot("panda"), 0.01).add_task(qpik.PoseTask("panda_leftfinger"))


def test_a_base_limit_on_a_fixed_base_is_a_named_error():
    with pytest.raises(qpik.RobotLoadError, match=r"base_v_max.*fixed base"):
        qpik.load_robot("panda", base_v_max=[1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="base_velocity: panda has a fixed base"):
        qpik.Controller(robot("panda"), 0.01).add_task(qpik.BaseVelocityTask())
    with pytest.raises(qpik.RobotLoadError, match=r"base_v_max.*shape \(3,\)"):
        qpik.load_robot("tiago", base_v_max=[1.0, 1.0])


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_velocity_sized_configuration_is_a_named_error(engine):
    r = robot("talos")
    c = qpik.Controller(r, 0.01, engine=engine)
    c.add_task(qpik.PositionTask(HAND))
    with pytest.raises(ValueError, match="nq = 35 entries, got 34: that is nv"):
        c.step(np.zeros(34))
    bad = r.home.copy()
    bad[3:7] = [0.0, 0.0, 0.0, 2.0]  # a quaternion of norm 2
    with pytest.raises(ValueError, match="norm 1"):
        c.step(bad)
    with pytest.raises(ValueError, match="nq = 35 entries, got 34"):
        r.frame_pose(np.zeros(34))
    with pytest.raises(ValueError, match="nq = 9 entries, got 6"):
        qpik.PostureTask(np.zeros(6)).bind(robot("kinova"))


def test_inequalities_and_gradients_refuse_what_they_cannot_do():
    r = robot("talos")
    c = qpik.Controller(r, 0.01, method="nullspace")
    with pytest.raises(ValueError, match="support polygon is an inequality"):
        c.add_support_polygon(FEET)
    with pytest.raises(ValueError, match=r"manipulability.*1-DoF joints"):
        qpik.Controller(r, 0.01).add_task(qpik.Manipulability())
    with pytest.raises(ValueError, match="half_size must be 2 positive numbers"):
        qpik.Controller(r, 0.01).add_support_polygon(FEET, half_size=(0.1, -0.1))


def test_task_files_name_the_key(tmp_path):
    base = (load_task_file("talos_reach").path).read_text()
    cases = {
        'frame = "left_sole_link"': ('frame = "rgbd_link"',
                                     "levels[0].tasks[0]", "locked"),
        'frames = ["left_sole_link", "right_sole_link"]': ('frames = ["left_sole_link", '
                                                           '"no_such"]', "support.frames",
                                                           "no_such"),
        "margin = 0.02": ("margin = 0.5", "support", "no room"),
    }
    for old, (new, key, text) in cases.items():
        f = tmp_path / "bad.toml"
        f.write_text(base.replace(old, new, 1))
        with pytest.raises(qpik.TaskFileError, match=f"{re.escape(key)}.*{text}"):
            load_task_file(f)
    f.write_text(base.replace('robot = "talos"', 'robot = "talos"\nq0 = ' + str([0.0] * 34)))
    with pytest.raises(qpik.TaskFileError, match="q0"):
        load_task_file(f)


def test_posture_trajectory_moves_the_reference_on_the_manifold():
    """A posture's trajectory offset o(t) makes the reference q_ref ⊕ o(t): on a
    continuous joint an offset of 2π is the same configuration (error 0), on a revolute
    one it is q_ref + o."""
    r = robot("kinova")
    task = qpik.PostureTask(gain=1.0)
    task.follow(Line(delta=[2 * np.pi, 0.5], comps=[5, 4], duration=1.0))
    c = qpik.Controller(r, 0.01, engine="reference")
    c.add_task(task)
    task.set_time(2.0)
    r.update(r.home)
    task.compute(r.home)
    np.testing.assert_allclose(task.error(r.home)[[5, 4]], [0.0, 0.5], atol=1e-12)

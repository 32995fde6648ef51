"""Issue 17: the hierarchy at acceleration level, its torques and the plant.

Every property is checked against an independent computation: J̇ q̇ against finite
differences of the Jacobian along q̇, q̈ against the closed form of eq. 3-49 one
derivative up, τ against Pinocchio's RNEA called afresh, the bounds against the limits
they protect, and the plant runs against the issue's goals.
"""

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot
from helpers import require_peers

import qpik
from qpik.acceleration import braking_speed, joint_acceleration_bounds
from qpik.plant import PlantError
from qpik.trajectory import Circle, Sine


def state(r, seed=0, speed=1.0):
    rng = np.random.default_rng(seed)
    return r.random_configuration(rng, margin=0.3), speed * rng.uniform(-1, 1, r.nv)


def jdot_v(r, task, q, v, eps=1e-6):
    """d/dt [J(q + t v) v] at t = 0, by central differences of the task's Jacobian."""
    def J(qq):
        r.update(qq)
        return task.compute(qq)[0].copy()
    return (J(q + eps * v) - J(q - eps * v)) @ v / (2 * eps)


def drift(r, task, q, v):
    r.update_motion(q, v)
    task._evaluate(q)
    task._evaluate_drift(q, v)
    return task._drift[task.mask].copy()


@pytest.mark.parametrize("make", [
    lambda: qpik.PoseTask(),
    lambda: qpik.PositionTask("panda_link4"),
    lambda: qpik.OrientationTask(),
    lambda: qpik.CenterOfMassTask(),
    lambda: qpik.SwivelTask(),
    lambda: qpik.PostureTask(),
], ids=["pose", "position", "orientation", "com", "swivel", "posture"])
def test_the_drift_is_the_jacobian_derivative_along_qdot(make):
    r = robot("panda")
    task = make()
    task.bind(r)
    for seed in range(3):
        q, v = state(r, seed)
        r.update(q)
        task.compute(q)  # holds its target, fixes the swivel's reference
        np.testing.assert_allclose(drift(r, task, q, v), jdot_v(r, task, q, v),
                                   atol=2e-6, rtol=1e-5)


def test_local_axes_rotate_the_drift_and_the_reference_into_the_frame():
    r = robot("panda")
    base, local = qpik.PoseTask(), qpik.PoseTask(mask_axes="local")
    for t in (base, local):
        t.bind(r)
    q, v = state(r, 1)
    r.update_motion(q, v)
    for t in (base, local):
        t.target = pin.SE3(pin.exp3(np.array([0.1, 0.0, 0.2])), np.array([0.4, 0.1, 0.5]))
    Jb, ab = (x.copy() for x in base.compute_acceleration(q, v))
    Jl, al = local.compute_acceleration(q, v)
    Rt = r.data.oMf[base.fid].rotation.T
    R6 = np.kron(np.eye(2), Rt)
    np.testing.assert_allclose(Jl, R6 @ Jb, atol=1e-12)
    np.testing.assert_allclose(al, R6 @ ab, atol=1e-10)


def test_the_reference_is_the_pd_with_feedforward():
    """ẍ = ö + K_d (ȯ − J q̇) + K_p e − J̇ q̇, term by term, for a task on a circle."""
    r = robot("panda")
    task = qpik.PositionTask(gain=3.0)
    task.kp, task.kd = 40.0, 9.0
    task.follow(Circle(radius=0.05, comps=(1, 2), period=2.0))
    task.bind(r)
    q, v = state(r, 2)
    r.update(q)
    task.compute(q)
    task.set_time(0.3)
    r.update_motion(q, v)
    J, xdd = task.compute_acceleration(q, v)
    o, od = task.trajectory(0.3)
    odd = task.trajectory.acceleration(0.3)
    p = r.data.oMf[task.fid].translation
    e = task.target.translation + o - p
    expect = odd + 9.0 * (od - J @ v) + 40.0 * e - jdot_v(r, task, q, v)
    np.testing.assert_allclose(xdd, expect, atol=1e-5)


@pytest.mark.parametrize("traj", [Circle(radius=0.07, comps=(0, 1), period=1.3, ramp=0.4),
                                  Sine(amplitude=0.2, component=0, period=0.9)],
                         ids=["circle_ramp", "sine"])
def test_trajectory_rates_are_derivatives(traj):
    traj.resize(3)
    h = 1e-6
    for t in (0.0, 0.1, 0.25, 0.399, 0.4, 0.41, 1.0):
        o1, v1 = traj(t + h)
        o0, v0 = traj(t - h) if t >= h else traj(t)
        dt = 2 * h if t >= h else h
        np.testing.assert_allclose((o1 - o0) / dt, traj(t)[1], atol=1e-5)
        np.testing.assert_allclose((v1 - v0) / dt, traj.acceleration(t), atol=1e-4)
    if isinstance(traj, Circle):  # starts at rest, reaches 2πr/period
        assert np.allclose(traj(0.0)[1], 0.0)
        assert np.linalg.norm(traj(0.5)[1]) == pytest.approx(2 * np.pi * 0.07 / 1.3)


def closed_form(J, xdd, W):
    Wi = np.linalg.inv(W)
    return Wi @ J.T @ np.linalg.solve(J @ Wi @ J.T, xdd)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize("W", [None, "inertia"])
def test_one_level_is_the_weighted_minimum_norm_acceleration(W, engine):
    """Eq. 3-49 one derivative up: q̈ = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ẍ; with W = M the q̈ of least
    kinetic energy; τ equals RNEA(q, q̇, q̈). (No step damping, no null-space braking:
    the plain least-norm acceleration.)"""
    r = robot("panda")
    c = qpik.Controller(r, 1e-3, W=W, level="acceleration", limits=False, null_damping=0.0,
                        curvature=0.0, engine=engine)
    hand = c.add_task(qpik.PoseTask(gain=5.0))
    q, v = state(r, 3, speed=0.3)
    sol = c.solve(q, v)
    r.update_motion(q, v)
    J, xdd = hand.compute_acceleration(q, v)
    M = pin.crba(r.model, r.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    Wm = np.eye(r.nv) if W is None else M
    np.testing.assert_allclose(sol.qddot, closed_form(J, xdd, Wm), atol=1e-8)
    np.testing.assert_allclose(sol.tau, pin.rnea(r.model, r.model.createData(), q, v,
                                                 sol.qddot), atol=1e-8)
    np.testing.assert_allclose(sol.qdot, v + 1e-3 * sol.qddot)


@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_strict_priorities_at_acceleration_level(method):
    """Level 1 acts only in level 0's null space: q̈ = J₁⁺ẍ₁ + N₁(J₂N₁)⁺(ẍ₂ − J₂J₁⁺ẍ₁)
    (eq. 3-42's projector), on both methods, without step damping (curvature 0)."""
    r = robot("panda")
    c = qpik.Controller(r, 1e-3, level="acceleration", limits=False, method=method,
                        curvature=0.0, null_damping=0.0)
    hand = c.add_task(qpik.PoseTask(gain=5.0))
    elbow = c.add_task(qpik.SwivelTask(gain=4.0), 1)
    q, v = state(r, 4, speed=0.3)
    r.update(q)
    elbow.compute(q)
    elbow.target = elbow.angle + 0.3
    sol = c.solve(q, v)
    r.update_motion(q, v)
    J1, x1 = (a.copy() for a in hand.compute_acceleration(q, v))
    J2, x2 = (a.copy() for a in elbow.compute_acceleration(q, v))
    P1 = np.linalg.pinv(J1)
    N1 = np.eye(r.nv) - P1 @ J1
    expect = P1 @ x1 + N1 @ np.linalg.pinv(J2 @ N1) @ (x2 - J2 @ P1 @ x1)
    np.testing.assert_allclose(sol.qddot, expect, atol=1e-7)
    assert np.linalg.norm(J1 @ sol.qddot - x1) < 1e-8


def test_null_space_braking_is_eq_3_42_with_z_the_braking_acceleration():
    """q̈ = J⁺ẍ + (I − J⁺J)(−K_n q̇): the task's acceleration unchanged, the free joint
    velocities braked at the rate K_n."""
    r = robot("panda")
    c = qpik.Controller(r, 1e-3, level="acceleration", limits=False, null_damping=7.0,
                        curvature=0.0)
    hand = c.add_task(qpik.PoseTask(gain=5.0))
    q, v = state(r, 6, speed=0.5)
    sol = c.solve(q, v)
    r.update_motion(q, v)
    J, xdd = hand.compute_acceleration(q, v)
    P = np.linalg.pinv(J)
    expect = P @ xdd + (np.eye(r.nv) - P @ J) @ (-7.0 * v)
    np.testing.assert_allclose(sol.qddot, expect, atol=1e-8)


def test_an_unreachable_target_brings_the_arm_to_rest():
    """The hand pulled 2 m away: the arm stretches toward it and stops, on both engines
    (without the null-space braking and the step damping it wanders at joint speeds of
    2 rad/s for ever); the limits hold on every step and the status says why."""
    r = robot("panda")
    for engine in ("compiled", "reference"):
        c = qpik.Controller(r, 1e-3, level="acceleration", accel_max=np.full(r.nv, 10.0),
                            engine=engine)
        hand = c.add_task(qpik.PositionTask(gain=5.0))
        c.add_task(qpik.PostureTask(gain=2.0), 1)
        hand.target = np.array([2.0, 0.0, 0.5])
        q, v = r.home.copy(), np.zeros(r.nv)
        statuses = set()
        for _ in range(6000):
            q, v = c.step(q, v)
            statuses.add(c.last.status)
            assert np.all(q <= r.q_max + 1e-12) and np.all(q >= r.q_min - 1e-12)
            assert np.all(np.abs(c.last.qddot) <= 10.0 + 1e-9)
        assert np.abs(v).max() < 1e-3, (engine, v)
        assert statuses & {"stalled", "singular", "least_squares", "scaled"}
        assert np.linalg.norm(r.frame_pose(q).translation - hand.target.translation) > 1.0


def test_bounds_keep_position_velocity_and_acceleration_limits_in_the_loop():
    """A posture target beyond a joint's limit: the joint brakes within accel_max and
    stops at its limit; no step leaves the position or velocity limits."""
    r = robot("panda")
    a_max = np.full(r.nv, 10.0)
    c = qpik.Controller(r, 1e-3, level="acceleration", accel_max=a_max)
    target = r.home.copy()
    target[3] = r.q_max[3] + 0.5  # beyond the upper limit (−0.07 rad)
    target[0] = r.q_min[0] - 1.0
    c.add_task(qpik.PostureTask(target, gain=8.0))
    q, v = r.home.copy(), np.zeros(r.nv)
    qdd = []
    for _ in range(3000):
        q, v = c.step(q, v)
        qdd.append(c.last.qddot)
        assert np.all(q <= r.q_max + 1e-12) and np.all(q >= r.q_min - 1e-12)
        assert np.all(np.abs(v) <= r.v_max + 1e-12)
    qdd = np.array(qdd)
    assert np.abs(qdd).max() <= 10.0 + 1e-9
    assert r.q_max[3] - q[3] < 1e-3 and q[0] - r.q_min[0] < 1e-3  # it got there
    assert np.abs(v).max() < 1e-2


def test_acceleration_bounds_formula():
    r = robot("panda")
    q, v = state(r, 5)
    lo, up = joint_acceleration_bounds(r, q, v, 1e-3, accel_max=5.0)
    vn_lo, vn_up = v + 1e-3 * lo, v + 1e-3 * up
    assert np.all(vn_up <= r.v_max + 1e-12) and np.all(vn_lo >= -r.v_max - 1e-12)
    # from the bounded next velocity, braking at 5 rad/s² stops before the limit
    assert np.all(vn_up <= braking_speed(r.q_max - q, np.full(r.nv, 5.0), 1e-3) + 1e-12)
    for d in (0.3, 1e-3, 2e-6):  # the discrete brake from that speed stops within d
        speed = braking_speed(np.array([d]), np.array([5.0]), 1e-3)[0]
        x, w = 0.0, speed
        while w > 0:
            x += w * 1e-3
            w -= 5.0 * 1e-3
        assert d - 1e-9 <= x <= d + 1e-12


def test_torque_limits_hold_and_are_a_status_when_asked_too_much():
    r = robot("panda")
    q, v = r.home.copy(), np.zeros(r.nv)
    out = {}
    for limited in (True, False):
        c = qpik.Controller(r, 1e-3, level="acceleration", torque_limits=limited)
        hand = c.add_task(qpik.PositionTask(gain=1.0))
        hand.kp, hand.kd = 4e5, 0.0  # 4e5 · 0.3 m: a violent pull
        hand.target = r.frame_pose(q).translation + np.array([0.3, 0.0, 0.0])
        out[limited] = c.solve(q, v)
    tau_max = np.array(r.model.effortLimit)
    assert np.any(np.abs(out[False].tau) > tau_max)  # the pull needs more than the motors
    assert np.all(np.abs(out[True].tau) <= tau_max * (1 + 1e-9))
    assert out[True].status in ("scaled", "least_squares", "singular")


def test_bad_input_at_acceleration_level():
    r = robot("panda")
    with pytest.raises(ValueError, match="level must be one of"):
        qpik.Controller(r, 1e-3, level="jerk")
    c = qpik.Controller(r, 1e-3, level="acceleration")
    with pytest.raises(ValueError, match="error='log'"):
        c.add_task(qpik.PoseTask(error="log"))
    c.add_task(qpik.PoseTask())
    with pytest.raises(TypeError, match=r"\(q, v\)"):
        c.solve(r.home)
    with pytest.raises(ValueError, match="v must"):
        c.solve(r.home, np.zeros(3))
    with pytest.raises(PlantError, match="link1"):
        qpik.Controller(robot("planar3r"), 1e-3, level="acceleration")
    with pytest.raises(ValueError, match="unstable"):
        c2 = qpik.Controller(r, 1e-3, level="acceleration")
        c2.add_task(qpik.PoseTask(gain=1000.0))
        c2.solve(r.home, np.zeros(r.nv))
    with pytest.raises(ValueError, match="unstable"):  # the compiled step checks them too
        c5 = qpik.Controller(r, 1e-3, level="acceleration", engine="compiled")
        c5.add_task(qpik.PoseTask(gain=1000.0))
        c5.solve(r.home, np.zeros(r.nv))
    with pytest.raises(TypeError, match="level='velocity'"):
        c4 = qpik.Controller(r, 1e-3)
        c4.add_task(qpik.PoseTask())
        c4.solve(r.home, np.zeros(r.nv))


@pytest.mark.parametrize("mode", ["velocity", "acceleration"])
def test_the_panda_circle_on_the_plant(mode):
    """Issue 17's goals: the hand on a circle at 0.5 m/s with a 1 ms period, RMS ≤ 1 mm,
    no limit or torque violation, the swivel within 1°."""
    require_peers()
    from qpik.sim import simulate
    from qpik.taskfile import load_task_file

    m = simulate(load_task_file("panda_circle"), mode=mode)
    assert m["tracking_error_rms"] <= 1e-3
    assert m["limit_violations"] == 0
    assert m["torque_saturation_fraction"] == 0.0
    assert m["task_errors_max"]["elbow swivel"] < np.radians(1.0)


def _loop(c, q, v, steps):
    out = []
    for _ in range(steps):
        q, v = c.step(q, v)
        sol = c.last
        out.append(np.concatenate([q, v, sol.qddot, sol.tau]))
    return np.array(out), sol


@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_the_compiled_acceleration_step_equals_the_reference(method):
    """Every task type at acceleration level, bounds and torque rows binding on some
    steps: the compiled step's q, v, q̈ and τ equal the reference's along the loop."""
    r = robot("panda")
    runs = {}
    for engine in ("compiled", "reference"):
        c = qpik.Controller(r, 1e-3, level="acceleration", method=method, engine=engine,
                            accel_max=np.full(r.nv, 30.0))
        hand = c.add_task(qpik.PoseTask(mask=[0, 1, 2, 3, 4], mask_axes="local", gain=12.0))
        hand.follow(Circle(radius=0.15, comps=(1, 2), period=0.8, ramp=0.2))
        c.add_task(qpik.CenterOfMassTask(gain=2.0, mask=[0]), 0, weight=0.5)
        c.add_task(qpik.SwivelTask(gain=6.0), 1)
        posture = c.add_task(qpik.PostureTask(gain=3.0), 2)
        posture.follow(Sine(amplitude=0.3, component=6, period=0.7))
        c.add_task(qpik.JointLimitAvoidance(gain=1.0), 2, weight=0.1)
        runs[engine] = _loop(c, r.home.copy(), np.zeros(r.nv), 600)
        assert c.engine == engine
    (a, sol_c), (b, sol_r) = runs["compiled"], runs["reference"]
    # the QPs of steps with active bounds are solved by different backends (the compiled
    # Goldfarb–Idnani solver, the reference's own): they agree to ~1e-7 relative, not to
    # the last digit
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    assert sol_c.status == sol_r.status


@pytest.mark.parametrize("method", ["qp", "nullspace"])
@pytest.mark.parametrize("level", ["velocity", "acceleration"])
def test_the_compiled_step_weighs_by_the_inertia_as_the_reference(level, method):
    """W="inertia" on the compiled step: W = M(q) set at every step (the kinetic-energy
    metric), the hand on a circle, the swivel below it and one joint's posture last (the
    W-norm decides the two directions they leave), bounds binding on some steps: q (and at
    acceleration level v, q̈, τ) equal the reference's along the loop, and differ from
    W = I's."""
    r = robot("panda")
    runs = {}
    for engine, W in (("compiled", "inertia"), ("reference", "inertia"), ("compiled", None)):
        c = qpik.Controller(r, 1e-3, level=level, method=method, engine=engine, W=W,
                            accel_max=np.full(r.nv, 30.0))
        hand = c.add_task(qpik.PositionTask(gain=12.0))
        hand.follow(Circle(radius=0.15, comps=(1, 2), period=0.8, ramp=0.2))
        c.add_task(qpik.SwivelTask(gain=6.0), 1)
        posture = c.add_task(qpik.PostureTask(gain=1.0, mask=[6]), 2, weight=1e-2)
        posture.follow(Sine(amplitude=0.3, component=6, period=0.7))
        assert c.engine == engine
        q, v, out = r.home.copy(), np.zeros(r.nv), []
        for _ in range(400):
            if level == "acceleration":
                q, v = c.step(q, v)
                out.append(np.concatenate([q, v, c.last.qddot, c.last.tau]))
            else:
                q = c.step(q)
                out.append(q.copy())
        runs[engine, W] = np.array(out)
    np.testing.assert_allclose(runs["compiled", "inertia"], runs["reference", "inertia"],
                               rtol=1e-6, atol=1e-8)
    assert np.abs(runs["compiled", "inertia"] - runs["compiled", None]).max() > 1e-4


def test_compiled_torque_rows_bind_as_the_reference():
    r = robot("panda")
    taus = {}
    for engine in ("compiled", "reference"):
        c = qpik.Controller(r, 1e-3, level="acceleration", engine=engine)
        hand = c.add_task(qpik.PositionTask(gain=1.0))
        hand.kp, hand.kd = 4e5, 0.0
        hand.target = r.frame_pose(r.home).translation + np.array([0.3, 0.0, 0.0])
        sol = c.solve(r.home, np.zeros(r.nv))
        taus[engine] = (sol.tau, sol.status, sol.qddot)
    np.testing.assert_allclose(taus["compiled"][0], taus["reference"][0], atol=1e-7)
    np.testing.assert_allclose(taus["compiled"][2], taus["reference"][2], atol=1e-7)
    assert taus["compiled"][1] == taus["reference"][1]
    assert np.all(np.abs(taus["compiled"][0]) <= np.array(r.model.effortLimit) * (1 + 1e-9))


def test_a_stiff_lower_level_tracks_and_does_not_stall():
    """The elbow swing with a stiff swivel (K_p 400, K_d 40): the step damping, scaled by
    the tasks' K_d, leaves it free to follow its ±60° sine (with h = dt·κ it was damped
    to a standstill 0.88 rad behind)."""
    sc = qpik.load_task_file("elbow_swing")
    sc.levels[1][0]["kp"], sc.levels[1][0]["kd"] = 400.0, 40.0
    c = sc.controller(level="acceleration")
    swivel = c.levels[1][0]
    q, v = sc.q0.copy(), np.zeros(sc.robot.nv)
    late = []
    for k in range(3000):
        q, v = c.step(q, v)
        if k >= 500:
            late.append(abs(float(swivel.error(q)[0])))
    assert max(late) < 1e-2
    assert c.last.level_status[0] == "optimal"


def test_the_weighted_level_is_exact_away_from_singularities_and_damped_near_one():
    """The bench's weighted level (the flange's pose and a posture at 1e-3, pink's and
    mink's formulation), issue 28: the stacked level has a singular value √w in the
    hand's null space, carried only by the posture rows, which once read as a singular
    direction of the task (a third of the replayed steps "singular", the path changed).
    The damping reads the pose rows only: every replayed step is optimal on both engines
    and q̈ is the undamped one (curvature 0) to 1e-12. With the target 1 m beyond the
    arm's reach, stretching it, the pose rows enter the damping band: both engines
    agree there, on each step's status (decided by factorisations in C++, off the SVD in
    the reference) and on q̈ to 1e-9."""
    from qpik.bench import dynamics as bench

    r = robot("panda")
    qs, vs, targets = bench._record(r, 300)

    def replay(engine, states, goals, curvature=None):
        c = bench.controller(r, "acceleration", engine=engine)
        if curvature is not None:
            c.curvature = curvature  # (read when the step is built, at the first solve)
        pose, out = c.levels[0][0], []
        for k, ((q, v), T) in enumerate(zip(states, goals, strict=True)):
            pose.target = T
            c.time = k * bench.DT
            s = c.solve(q, v)
            out.append((s.level_status[0], s.qddot.copy()))
        return out

    far = [pin.SE3(T.rotation, T.translation + np.array([1.0, 0.0, 0.0])) for T in targets]
    c = bench.controller(r, "acceleration")
    q, v, stretching = r.home.copy(), np.zeros(r.nv), []
    for T in far:  # the states of the loop stretching toward the far targets
        stretching.append((q.copy(), v.copy()))
        c.levels[0][0].target = T
        q, v = c.step(q, v)
    for case, states, goals in (("reachable", list(zip(qs, vs, strict=True)), targets),
                                ("beyond reach", stretching, far)):
        comp, ref = replay("compiled", states, goals), replay("reference", states, goals)
        statuses = [s for s, _ in ref]
        assert statuses == [s for s, _ in comp]
        for (_, a), (_, b) in zip(comp, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
        if case == "reachable":
            assert set(statuses) == {"optimal"}
            undamped = np.array([a for _, a in replay("compiled", states, goals, 0.0)])
            damped = np.array([a for _, a in comp])
            assert np.abs(damped - undamped).max() <= 1e-12 * np.abs(undamped).max()
        else:
            assert statuses.count("singular") > 30

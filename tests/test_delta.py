"""The Delta robot (robots/delta) against R. L. Williams II's closed forms ("The Delta
Parallel Robot: Kinematics Solutions"), written here from the paper's equations,
independently of the model: its inverse kinematics (each arm's motor angle from the
effector's position) and its forward kinematics (three spheres intersected)."""

import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

import qpik
from qpik.tasks import PositionTask

SQ3 = math.sqrt(3.0)
#: Arms 1, 2, 3 turned by 0, +120°, −120° about z.
PHIS = (0.0, 2 * math.pi / 3, -2 * math.pi / 3)


def geometry(r) -> tuple[float, float, float, float]:
    p = r.parameters
    return p["f"], p["e"], p["rf"], p["re"]


def arm_angle(x0: float, y0: float, z0: float, f, e, rf, re) -> float:
    """Williams' inverse kinematics of arm 1 (its motor in the plane x = 0)."""
    y1 = -f / (2 * SQ3)
    y0 -= e / (2 * SQ3)  # the effector's centre moved to the forearm's wrist
    a = (x0 * x0 + y0 * y0 + z0 * z0 + rf * rf - re * re - y1 * y1) / (2 * z0)
    b = (y1 - y0) / z0
    d = -(a + b * y1) ** 2 + rf * (b * b * rf + rf)
    assert d >= 0, "a point outside the workspace"
    yj = (y1 - a * b - math.sqrt(d)) / (b * b + 1)
    zj = a + b * yj
    return math.atan2(-zj, y1 - yj)


def inverse(p: np.ndarray, geo) -> np.ndarray:
    """The three motor angles of the effector at p (each arm's frame turned by −φ)."""
    x, y, z = p
    return np.array([arm_angle(x * math.cos(phi) + y * math.sin(phi),
                               y * math.cos(phi) - x * math.sin(phi), z, *geo)
                     for phi in PHIS])


def forward(theta: np.ndarray, geo) -> np.ndarray:
    """Williams' forward kinematics: the point at distance re from the three elbows,
    each moved inward by the effector's e/(2√3), below the base."""
    f, e, rf, re = geo
    centres = []
    for phi, th in zip(PHIS, theta, strict=True):
        y = -f / (2 * SQ3) - rf * math.cos(th) + e / (2 * SQ3)
        local = np.array([0.0, y, -rf * math.sin(th)])
        c, s = math.cos(phi), math.sin(phi)
        centres.append(np.array([c * local[0] - s * local[1], s * local[0] + c * local[1],
                                 local[2]]))
    p1, p2, p3 = centres
    # trilateration in the frame of the three centres
    ex = (p2 - p1) / np.linalg.norm(p2 - p1)
    i = ex @ (p3 - p1)
    ey = p3 - p1 - i * ex
    ey /= np.linalg.norm(ey)
    ez = np.cross(ex, ey)
    d, j = np.linalg.norm(p2 - p1), ey @ (p3 - p1)
    x = d / 2
    y = (i * i + j * j - 2 * i * x) / (2 * j)
    z = math.sqrt(re * re - x * x - y * y)
    a, b = p1 + x * ex + y * ey + z * ez, p1 + x * ex + y * ey - z * ez
    return a if a[2] < b[2] else b


def motors(r, q: np.ndarray) -> np.ndarray:
    return q[r.actuated_q]


def test_the_homes_motors_are_williams_inverse_of_its_effector():
    r = robot("delta")
    p = r.frame_pose(r.home, "effector").translation
    np.testing.assert_allclose(p, [0.0, 0.0, -0.4], atol=1e-12)
    np.testing.assert_allclose(motors(r, r.home), inverse(p, geometry(r)), atol=1e-12)
    assert list(r.actuated_q) == list(r.actuated_index) == [0, 3, 6]


@pytest.mark.parametrize("seed", range(6))
def test_close_loops_is_williams_forward_kinematics(seed):
    """Random motor angles: close_loops closes the loops, the effector is where Williams'
    forward kinematics puts it, his inverse gives the motors back, and it has not
    turned (a Delta only translates)."""
    r = robot("delta")
    geo = geometry(r)
    rng = np.random.default_rng(seed)
    q = r.home.copy()
    q[r.actuated_q] += rng.uniform(-0.35, 0.35, 3)
    res = qpik.close_loops(r, q)
    assert res.status == "solved" and res.residual <= 1e-10
    np.testing.assert_array_equal(motors(r, res.q), motors(r, q))
    T = r.frame_pose(res.q, "effector")
    assert np.abs(T.translation - forward(motors(r, q), geo)).max() < 1e-9
    assert np.abs(inverse(T.translation, geo) - motors(r, q)).max() < 1e-6
    assert np.abs(T.rotation - np.eye(3)).max() < 1e-6


def circle(p0: np.ndarray, k: int, n: int = 300, radius: float = 0.08,
           dt: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """The point k of an n-step circle through p0 and its velocity."""
    phi, w = 2 * math.pi * k / n, 2 * math.pi / (n * dt)
    return (p0 + radius * np.array([math.cos(phi) - 1.0, math.sin(phi), 0.0]),
            radius * w * np.array([-math.sin(phi), math.cos(phi), 0.0]))


def test_the_effector_on_a_circle_keeps_the_loops_closed():
    """The effector tracks an 8 cm circle streamed with its velocity (compiled and
    reference alike to 1e-9): at
    every step the loops are closed to 1e-8, the motors are Williams' inverse of the
    effector's position and the motors' command is their velocity."""
    r = robot("delta")
    geo = geometry(r)
    p0 = r.frame_pose(r.home, "effector").translation.copy()
    paths = []
    for engine in ("compiled", "reference"):
        c = qpik.Controller(r, 1e-2, engine=engine)
        hand = c.add_task(PositionTask("effector", gain=30.0), 0)
        q, path = r.home.copy(), []
        for k in range(450):
            hand.set_target(*circle(p0, k))
            q_next = c.step(q)
            sol = c.last
            assert sol.status == "optimal", (engine, k, sol.status)
            assert np.abs(sol.closure_residual).max() <= 1e-8
            assert np.abs(r.closure_residual(q_next)).max() <= 1e-8
            np.testing.assert_allclose(sol.qdot_actuated, sol.qdot[r.actuated_index])
            assert np.abs(motors(r, q_next) - motors(r, q) - sol.qdot_actuated * c.dt
                          ).max() < 1e-12
            p = r.frame_pose(q_next, "effector").translation
            assert np.abs(inverse(p, geo) - motors(r, q_next)).max() < 1e-9
            q = q_next
            path.append(q.copy())
        assert c.engine == engine
        lag = r.frame_pose(q, "effector").translation - circle(p0, 450)[0]
        assert np.abs(lag).max() < 1e-3  # the streamed velocity feeds forward
        paths.append(np.array(path))
    assert np.abs(paths[0] - paths[1]).max() < 1e-9


def test_at_acceleration_level_the_loops_stay_closed():
    """The same circle at acceleration level, streamed with its velocity and
    acceleration: the loops closed to 1e-8 and J_c v = 0 to 1e-8 at every step, the
    effector within 0.5 mm of the circle, both engines alike to 1e-9."""
    r = robot("delta")
    p0 = r.frame_pose(r.home, "effector").translation.copy()
    paths = []
    for engine in ("compiled", "reference"):
        c = qpik.Controller(r, 1e-2, engine=engine, level="acceleration")
        hand = c.add_task(PositionTask("effector", gain=30.0), 0)
        q, v, path = r.home.copy(), np.zeros(r.nv), []
        for k in range(450):
            p, pd = circle(p0, k)
            w = 2 * math.pi / 3.0
            hand.set_target(p, pd, -w * w * (p - p0 + np.array([0.08, 0.0, 0.0])))
            q, v = c.step(q, v)
            assert c.last.status == "optimal"
            assert np.abs(r.closure_residual(q)).max() <= 1e-8
            Jc = np.vstack([t.compute(q)[0] for t in r._closures_at(q)])
            assert np.abs(Jc @ v).max() <= 1e-8
            path.append(np.concatenate([q, v]))
        assert c.engine == engine
        assert np.abs(r.frame_pose(q, "effector").translation - circle(p0, 450)[0]).max() \
            < 5e-4
        paths.append(np.array(path))
    assert np.abs(paths[0] - paths[1]).max() < 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_position_ik_keeps_the_loops_closed(seed):
    """qpik.ik on the Delta (every joint kept: its loops run through them all) to a point
    of Williams' forward kinematics: solved with the loops closed, the effector within
    tolerance, the motors his inverse's."""
    r = robot("delta")
    geo = geometry(r)
    rng = np.random.default_rng(10 + seed)
    theta = r.home[r.actuated_q] + rng.uniform(-0.35, 0.35, 3)
    p = forward(theta, geo)
    res = qpik.ik(r, pin.SE3(np.eye(3), p), max_iterations=3000, seed=seed)
    assert res.status == "solved"
    assert np.abs(r.closure_residual(res.q)).max() < 1e-9
    assert np.abs(r.frame_pose(res.q, "effector").translation - p).max() <= 1e-6
    assert np.abs(res.q[r.actuated_q] - theta).max() < 1e-5


def workspace_floor(geo) -> float:
    """The lowest point of the workspace on the axis, where Williams' inverse kinematics
    stops existing (every arm stretched), by bisection."""
    lo, hi = -0.4, -1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        try:
            inverse(np.array([0.0, 0.0, mid]), geo)
            lo = mid
        except AssertionError:
            hi = mid
    return lo


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_beyond_the_workspace_edge_it_comes_to_rest_with_a_status(engine):
    """A target 0.5 m below home, out of reach: the effector descends to the workspace's
    floor (Williams: every arm stretched) and rests there, the loops closed, the motors'
    command decaying without a sign flip, the status 'stalled'."""
    r = robot("delta")
    c = qpik.Controller(r, 1e-2, engine=engine)
    hand = c.add_task(PositionTask("effector", gain=5.0), 0)
    q = r.home.copy()
    hand.set_target(r.frame_pose(q, "effector").translation + np.array([0.0, 0.0, -0.5]))
    rates = []
    for _ in range(800):
        q = c.step(q)
        rates.append(c.last.qdot_actuated.copy())
        assert np.abs(r.closure_residual(q)).max() < 1e-10
    rates = np.array(rates)
    moving = np.abs(rates[:-1]) > 1e-6
    assert not (moving & (np.sign(rates[1:]) != np.sign(rates[:-1]))).any()  # no flip
    assert np.abs(rates[-50:]).max() < 1e-9 and c.last.status == "stalled"
    floor = workspace_floor(geometry(r))
    assert abs(r.frame_pose(q, "effector").translation[2] - floor) < 1e-9


def test_motors_that_do_not_determine_it_are_a_load_error(tmp_path):
    src = (robot("delta").urdf_path.parent / "robot.toml").read_text()
    src = src.replace('urdf = "delta.urdf"', f'urdf = "{robot("delta").urdf_path}"')
    src = src.replace('actuated = ["motor_1", "motor_2", "motor_3"]',
                      'actuated = ["motor_1", "motor_2"]')
    (tmp_path / "robot.toml").write_text(src)
    with pytest.raises(qpik.RobotLoadError,
                       match=r"do not determine the mechanism.* 1 direction"):
        qpik.load_robot(str(tmp_path / "robot.toml"))


def test_an_open_home_is_a_warning_and_close_loops_closes_it(tmp_path):
    r0 = robot("delta")
    src = (r0.urdf_path.parent / "robot.toml").read_text()
    src = src.replace('urdf = "delta.urdf"', f'urdf = "{r0.urdf_path}"')
    src = src.replace("0.0, 0.0, -0.4]", "0.0, 0.0, -0.38]")
    (tmp_path / "robot.toml").write_text(src)
    with pytest.warns(UserWarning, match=r"home violates its loop closures by 0\.01"):
        r = qpik.load_robot(str(tmp_path / "robot.toml"))
    res = qpik.close_loops(r, r.home)
    assert res.status == "solved"
    np.testing.assert_allclose(res.q, r0.home, atol=1e-9)

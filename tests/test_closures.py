"""Issue 26 (first slice): loop closures as model data, held above every task on both
engines; the four-bar linkage against Freudenstein's closed form."""

import math
import textwrap

import numpy as np
import pytest
from conftest import CLOSED_ROBOTS, robot

import qpik
from qpik.closure import CLOSE_TOL, closure_rows
from qpik.tasks import ClosureTask, LinearTask

# robots/fourbar/robot.toml's [parameters]: ground d, crank a, coupler b, rocker c (m)
D, A, B, C = 0.25, 0.1, 0.3, 0.2


def freudenstein(theta2: float) -> float:
    """The rocker's angle θ4 of the open branch at crank angle θ2, by the half-angle
    form of Freudenstein's equation K1 cos θ4 − K2 cos θ2 + K3 = cos(θ2 − θ4)."""
    k1, k2, k3 = D / A, D / C, (A * A - B * B + C * C + D * D) / (2 * A * C)
    a = math.cos(theta2) - k1 - k2 * math.cos(theta2) + k3
    b = -2.0 * math.sin(theta2)
    c = k1 - (k2 + 1.0) * math.cos(theta2) + k3
    return 2.0 * math.atan((-b - math.sqrt(b * b - 4 * a * c)) / (2 * a))


@pytest.mark.parametrize("name", CLOSED_ROBOTS)
def test_every_closed_robot_starts_closed(name):
    """A shipped closed mechanism's home satisfies each of its closures."""
    r = robot(name)
    assert r.closures
    for closure in r.closures:
        task = ClosureTask(closure)
        task.bind(r)
        r.update(r.home)
        assert np.abs(task.residual()).max() < 1e-9, closure.name


def test_the_fourbars_home_is_closed_on_freudensteins_branch():
    r = robot("fourbar")
    task = ClosureTask()
    task.bind(r)
    r.update(r.home)
    assert np.abs(task.residual()).max() < 1e-12
    assert r.home[2] == pytest.approx(freudenstein(r.home[0]), abs=1e-12)
    np.testing.assert_array_equal(r.actuated_index, [0])


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_driven_crank_moves_the_rocker_as_freudenstein_says(engine):
    """The crank asked to turn at 0.5 rad/s (a task on the motor's velocity only); the
    closure, held above it, makes the passive joints follow: at every step the loop is
    closed and the rocker at Freudenstein's angle, within the drift of one step (the
    user integrates q̇ here; Controller.step closes the loop itself: the next test)."""
    r = robot("fourbar")
    c = qpik.Controller(r, 1e-2, engine=engine)
    J = np.zeros((1, r.nv))
    J[0, 0] = 1.0
    c.add_task(LinearTask(J, [0.5]), 0)
    hold = ClosureTask()
    hold.bind(r)
    q, worst_loop, worst_rocker = r.home.copy(), 0.0, 0.0
    for _ in range(400):  # 2 rad of crank
        sol = c.solve(q)
        np.testing.assert_array_equal(sol.qdot_actuated, sol.qdot[[0]])
        assert sol.qdot[0] == pytest.approx(0.5, abs=1e-9) and sol.status == "optimal"
        q = r.integrate(q, sol.qdot, 1e-2)
        c.time += 1e-2
        r.update(q)
        worst_loop = max(worst_loop, float(np.abs(hold.residual()).max()))
        worst_rocker = max(worst_rocker, abs(q[2] - freudenstein(q[0])))
    assert c.engine == engine
    assert q[0] == pytest.approx(1.0 + 2.0, abs=1e-9)
    # (the drift of first-order integration, halved at each step: 1.4e-6 m, 8.4e-6 rad)
    assert worst_loop < 1e-5 and worst_rocker < 1e-4


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_full_crank_turn_by_step_is_freudenstein_to_1e_9(engine):
    """Controller.step turns the crank once at 1 rad/s: its closing step leaves the loop
    closed to CLOSE_TOL and the rocker at Freudenstein's angle to 1e-9 at every step."""
    r = robot("fourbar")
    c = qpik.Controller(r, 1e-2, engine=engine)
    J = np.zeros((1, r.nv))
    J[0, 0] = 1.0
    c.add_task(LinearTask(J, [1.0]), 0)
    q, worst_loop, worst_rocker = r.home.copy(), 0.0, 0.0
    for _ in range(629):  # 2π of crank
        q = c.step(q)
        assert c.last.status == "optimal" and c.last.qdot[0] == pytest.approx(1.0, abs=1e-9)
        worst_loop = max(worst_loop, float(np.abs(r.closure_residual(q)).max()))
        worst_rocker = max(worst_rocker, abs(q[2] - freudenstein(q[0])))
    assert c.engine == engine and q[0] > 1.0 + 2 * math.pi
    assert worst_loop <= CLOSE_TOL and worst_rocker < 1e-9


def test_both_engines_agree_on_a_closed_mechanism():
    r = robot("fourbar")
    paths = []
    for engine in ("reference", "compiled"):
        c = qpik.Controller(r, 1e-2, engine=engine)
        c.add_task(qpik.PositionTask(target=r.frame_pose(r.home).translation
                                     + np.array([0.01, 0.02, 0.0]), gain=2.0, mask=[0, 1]), 0)
        q, path = r.home.copy(), []
        for _ in range(100):
            q = c.step(q)
            path.append(q.copy())
        assert c.engine == engine and c.last.level_status[0] == "optimal"
        paths.append(np.array(path))
    assert np.abs(paths[1] - paths[0]).max() < 1e-9
    assert np.abs(paths[0][-1] - r.home).max() > 1e-3


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_rocker_driven_into_its_dead_point_comes_to_rest_there(engine):
    """The four-bar driven by its rocker (a task on the rocker's rate, 0.5 rad/s, more
    than its swing can give). Toward the rocker's extreme, crank and coupler fold onto
    one line, a dead point: the crank's rate per rocker rate grows without bound. The
    rocker tracks its rate, then comes to rest at its extreme, θ4 = π − acos((c² + d² −
    (b − a)²)/(2cd)) (the triangle of the folded crank and coupler, the rocker and the
    ground), the loop closed, no joint's rate changing sign, the status 'stalled'.
    (While the step damping took a joint-space row for a flat map, the crank and the
    coupler flipped between ±v_max at 364 of these 600 steps, every status 'optimal'.)"""
    r = robot("fourbar")
    c = qpik.Controller(r, 1e-2, engine=engine)
    J = np.zeros((1, r.nv))
    J[0, 2] = 1.0
    c.add_task(LinearTask(J, [0.5]), 0)
    q, rates = r.home.copy(), []
    for _ in range(600):
        q = c.step(q)
        rates.append(c.last.qdot.copy())
        assert np.abs(r.closure_residual(q)).max() < 1e-10
    rates = np.array(rates)
    assert np.allclose(rates[:100, 2], 0.5, atol=1e-9)  # the rocker's rate, while it can
    moving = np.abs(rates[:-1]) > 1e-6
    assert not (moving & (np.sign(rates[1:]) != np.sign(rates[:-1]))).any()  # no flip
    assert np.abs(rates[-50:]).max() < 1e-9 and c.last.status == "stalled"
    extreme = math.pi - math.acos((C * C + D * D - (B - A) ** 2) / (2 * C * D))
    assert q[2] == pytest.approx(extreme, abs=1e-5)
    assert abs(abs(math.remainder(q[1], 2 * math.pi)) - math.pi) < 1e-4  # folded


def test_a_hand_held_at_a_dead_point_by_a_target_beyond_stays_there_on_both_engines():
    """The four-bar's hand asked to a point beyond its path (priority 0), a posture below:
    the hand comes to the nearest point of its path, where crank and coupler lie in one
    line (a dead point: turning the crank moves the hand at second order only). There
    the posture must not turn the crank: it would push the mechanism through the dead
    point for a step and be pulled back, at each return (the compiled step kicked so,
    0.36 rad/s from rest, where the reference's rank test kept a σ of 1e-17 and froze
    the posture: subspace.singular_point). Both engines in lockstep, and the compiled
    one's own loop at rest too."""
    r = robot("fourbar")
    target = np.array([0.47622457, 0.20551555, 0.0])

    def make(engine):
        c = qpik.Controller(r, 1e-2, engine=engine)
        c.add_task(qpik.PositionTask(target=target, gain=10.0, mask=[0, 1]), 0)
        c.add_task(qpik.PostureTask(gain=0.5), 1)
        return c

    ref, comp, alone = make("reference"), make("compiled"), make("compiled")
    q = q_alone = r.home.copy()
    rates, rates_alone = [], []
    for _ in range(600):
        a, b = ref.step(q), comp.step(q)
        assert np.abs(a - b).max() <= 1e-9
        q_alone = alone.step(q_alone)
        rates.append(ref.last.qdot.copy())
        rates_alone.append(alone.last.qdot.copy())
        q = a
    assert abs(math.remainder(q[1], 2 * math.pi)) < 1e-6  # crank and coupler in line
    for c, qd in ((ref, rates), (alone, rates_alone)):
        assert np.abs(np.array(qd[300:])).max() < 1e-9
        assert c.last.status == "stalled" and c.last.level_status[1] == "singular"


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_the_closure_drift_is_taken_back(engine):
    """Off the loop (the rocker 0.05 rad off), the joint velocity corrects the drift as
    the closure rows ask, J_c q̇ = −K_c r with K_c dt = 0.5 (the crank held, the other
    rows free); the step then closes the integrated configuration itself, to CLOSE_TOL,
    its motor coordinate exactly q + q̇ dt."""
    r = robot("fourbar")
    c = qpik.Controller(r, 1e-2, engine=engine)
    c.add_task(qpik.PostureTask(r.home, gain=1.0, mask=[0]), 0)
    q = r.home.copy()
    q[2] += 0.05
    hold = ClosureTask()
    hold.bind(r)
    r.update(q)
    J, _ = hold.compute(q)
    residual = hold.residual()
    sol = c.solve(q)
    assert np.linalg.norm(residual) > 5e-3
    np.testing.assert_allclose(J @ sol.qdot, -0.5 / c.dt * residual, atol=1e-9)
    np.testing.assert_allclose(sol.closure_residual, residual, atol=1e-15)
    q_next = c.step(q)
    assert np.abs(r.closure_residual(q_next)).max() <= CLOSE_TOL
    assert q_next[0] == q[0] + c.last.qdot[0] * c.dt


def test_closure_rows_of_each_type():
    z = [0.0, 0.0, 1.0]
    assert closure_rows("point").shape == (3, 6)
    S = closure_rows("revolute", z)
    assert S.shape == (5, 6) and np.abs(S[3:, 3:] @ z).max() < 1e-15
    S = closure_rows("planar", z)
    assert S.shape == (2, 6) and np.abs(S[:, :3] @ z).max() < 1e-15
    assert closure_rows("frame").shape == (6, 6)
    np.testing.assert_array_equal(closure_rows("mask", mask=[0, 2]), np.eye(6)[[0, 2]])
    with pytest.raises(ValueError, match="type must be one of"):
        closure_rows("ball")


@pytest.mark.parametrize("table, message", [
    ('type = "ball"', r"closures\[0\]: type must be one of"),
    ('frame_b = "nowhere"', "frame_b: frame 'nowhere' not found in fourbar; closest frame "
                            "names: .*'rocker_tip'"),
    ('colour = "red"', r"closures\[0\]: unknown key 'colour'"),
])
def test_bad_closures_are_named_errors(tmp_path, table, message):
    src = (robot("fourbar").urdf_path.parent / "robot.toml").read_text()
    src = src.replace('urdf = "fourbar.urdf"',
                      f'urdf = "{robot("fourbar").urdf_path}"')
    key = table.split(" =")[0]
    lines = [ln for ln in src.splitlines() if not ln.startswith(f"{key} =")]
    path = tmp_path / "robot.toml"
    path.write_text("\n".join(lines) + "\n" + textwrap.dedent(table) + "\n")
    with pytest.raises(qpik.RobotLoadError, match=message):
        qpik.load_robot(str(path))


def _fourbar_angles(theta2: float) -> np.ndarray:
    """(crank, coupler relative to the crank, rocker) of the open branch."""
    ax, ay = A * math.cos(theta2), A * math.sin(theta2)
    t4 = freudenstein(theta2)
    bx, by = D + C * math.cos(t4), C * math.sin(t4)
    return np.array([theta2, math.atan2(by - ay, bx - ax) - theta2, t4])


@pytest.mark.parametrize("theta2", [0.0, 1.0, 2.2, 3.5, 5.0])
def test_close_loops_solves_the_passive_joints(theta2):
    """From the open branch's angles perturbed by 0.1-0.2 rad, Newton on the closure
    closes the loop at Freudenstein's configuration; the crank is not touched."""
    r = robot("fourbar")
    exact = _fourbar_angles(theta2)
    exact[1] = (exact[1] + math.pi) % (2 * math.pi) - math.pi
    start = exact + np.array([0.0, 0.15, -0.2])
    out = qpik.close_loops(r, start)
    assert out.status == "solved" and out.residual <= 1e-10 and out.iterations <= 20
    assert out.q[0] == theta2
    np.testing.assert_allclose(out.q, exact, atol=1e-8)


def test_close_loops_says_unreachable_where_the_loop_cannot_close(tmp_path):
    """A coupler of 0.1 m (rocker 0.2 m): the loop closes only where the crank pin is
    within 0.1..0.3 m of the rocker's pivot; at a crank angle of π it is 0.35 m away."""
    src = robot("fourbar").urdf_path
    urdf = src.read_text().replace(
        '<parent link="coupler_link"/><child link="coupler_tip"/>\n    <origin xyz="0.3 0 0.0"/>',
        '<parent link="coupler_link"/><child link="coupler_tip"/>\n    <origin xyz="0.1 0 0.0"/>')
    assert urdf != src.read_text()
    (tmp_path / "short.urdf").write_text(urdf)
    manifest = (src.parent / "robot.toml").read_text().replace(
        'urdf = "fourbar.urdf"', 'urdf = "short.urdf"').replace('name = "fourbar"',
                                                                 'name = "short"')
    (tmp_path / "robot.toml").write_text(manifest)
    with pytest.warns(UserWarning, match="short: home violates its loop closures by 0.2"):
        r = qpik.load_robot(str(tmp_path / "robot.toml"))
    far = qpik.close_loops(r, [math.pi, 0.2, 2.9])  # (not the collinear saddle)
    assert far.status == "unreachable"
    assert far.residual == pytest.approx(0.05, abs=1e-3)  # 0.35 − (0.1 + 0.2), stretched
    assert far.q[0] == math.pi
    near = qpik.close_loops(r, [0.3, 1.0, 1.5])
    assert near.status == "solved" and near.residual <= 1e-10


def test_close_loops_refuses_bad_input():
    with pytest.raises(ValueError, match="no loop closure"):
        qpik.close_loops(robot("panda"), robot("panda").home)
    with pytest.raises(ValueError, match="tol"):
        qpik.close_loops(robot("fourbar"), robot("fourbar").home, tol=0.0)
    with pytest.raises(ValueError, match="q"):
        qpik.close_loops(robot("fourbar"), [0.0, 1.0])


def _fourbar_cut_as(tmp_path, kind: str):
    """The four-bar with its cut closed by a closure of type ``kind``; a weld ("frame")
    joins coupler_tip to a frame on the rocker's tip turned to coupler_tip's orientation
    at home (the two tips are 0.79 rad apart there), so that home is welded."""
    r0 = robot("fourbar")
    src = (r0.urdf_path.parent / "robot.toml").read_text()
    urdf = r0.urdf_path.read_text()
    if kind == "frame":
        turn = float(r0.home[0] + r0.home[1] - r0.home[2])
        urdf = urdf.replace("</robot>", f"""
  <link name="rocker_weld"><inertial><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6"
    izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="rocker_weld_joint" type="fixed"><parent link="rocker_link"/>
    <child link="rocker_weld"/><origin xyz="0.2 0 0" rpy="0 0 {turn!r}"/></joint>
</robot>""")
        src = src.replace('frame_b = "rocker_tip"', 'frame_b = "rocker_weld"')
    (tmp_path / f"{kind}.urdf").write_text(urdf)
    src = src.replace('urdf = "fourbar.urdf"', f'urdf = "{kind}.urdf"')
    (tmp_path / f"{kind}.toml").write_text(src.replace('type = "planar"', f'type = "{kind}"'))
    return qpik.load_robot(str(tmp_path / f"{kind}.toml"))


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_revolute_cut_leaves_one_freedom_a_weld_locks_it(tmp_path, engine):
    """A revolute closure at the coupler–rocker pin (5 rows, 3 of them identically zero
    for a planar mechanism: dependent rows, handled) lets the crank turn as asked with
    the rocker at Freudenstein's angle; a frame weld (6 rows) also fixes the pin's
    rotation: the loop stays welded and the crank does not turn though asked to (its
    level's residual is all of its request)."""
    for kind in ("revolute", "frame"):
        r = _fourbar_cut_as(tmp_path, kind)
        J = np.zeros((1, r.nv))
        J[0, 0] = 1.0
        c = qpik.Controller(r, 1e-2, engine=engine)
        c.add_task(LinearTask(J, [0.5]), 0)
        q = r.home.copy()
        for _ in range(100):
            q = c.step(q)
            assert np.abs(r.closure_residual(q)).max() < 1e-9
            if kind == "revolute":
                assert c.last.status == "optimal" and abs(q[2] - freudenstein(q[0])) < 1e-9
        if kind == "revolute":
            assert q[0] == pytest.approx(r.home[0] + 0.5, abs=1e-9)
        else:  # welded: none of the crank's request is met
            assert np.abs(q - r.home).max() < 1e-9
            assert c.last.residuals[1] == pytest.approx(0.5, abs=1e-9)


def second_difference(r, task, q0, v, h: float):
    """The second derivative of the closure task's S r along q0 + t v at t = 0, by
    central differences of step h (every joint here is revolute or prismatic)."""
    def residual(s):
        r.update(q0 + s * v)
        return task.residual()

    return (residual(h) - 2 * residual(0.0) + residual(-h)) / h**2


@pytest.mark.parametrize("name", ["fourbar", "delta", "fivebar"])
def test_the_closure_drift_is_the_residuals_second_derivative(name):
    """J̇ q̇ of a closure's (position) rows at (q, v): the second derivative of S r along
    q + v t at t = 0 (every joint of these robots is revolute or prismatic), by central
    differences."""
    r = robot(name)
    rng = np.random.default_rng(7)
    q0 = r.home.copy()
    v = 0.8 * rng.standard_normal(r.nv)
    for task in r.closure_tasks():
        r.update_motion(q0, v)
        task.compute_acceleration(q0, v)
        drift = task._drift.copy()

        fd = second_difference(r, task, q0, v, 1e-4)
        assert np.abs(drift).max() > 1e-2
        np.testing.assert_allclose(drift, fd, atol=1e-6)


@pytest.mark.parametrize("kind", ["frame", "revolute"])
def test_the_drift_of_rotation_rows_is_the_residuals_second_derivative(kind):
    """J̇ q̇ of a closure with rotation rows between two links of the Panda, whose relative
    rotation is three-dimensional (log3's second derivative, Pinocchio's Hlog3, takes
    part): the second derivative of S r along q + v t at t = 0, by central differences,
    on both engines' tasks."""
    from qpik.closure import Closure

    r = robot("panda")
    rng = np.random.default_rng(11)
    closure = Closure("link3_link7", "panda_link3", "panda_link7", kind, (0.3, -0.5, 0.8),
                      S=closure_rows(kind, (0.3, -0.5, 0.8)))
    task = ClosureTask(closure)
    task.bind(r)
    for _ in range(5):
        q0, v = r.random_configuration(rng), 0.8 * rng.standard_normal(r.nv)
        r.update_motion(q0, v)
        task.compute_acceleration(q0, v)
        drift = task._drift.copy()

        # (h = 1e-3: log3's rounding near θ = π, which random configurations reach,
        # is amplified by 1/h² below it; the truncation error is 2e-7 here)
        fd = second_difference(r, task, q0, v, 1e-3)
        assert np.abs(drift[-2:]).max() > 1e-2  # rotation rows that move
        np.testing.assert_allclose(drift, fd, atol=1e-6)


def test_the_drift_of_a_closed_weld_is_its_second_derivative(tmp_path):
    """At a closed weld the relative rotation is the identity (θ = 0), where Pinocchio's
    Hlog3 divides by zero: the drift takes its series there (closure.SMALL_ANGLE) and is
    still the residual's second derivative along q + v t, for any v."""
    r = _fourbar_cut_as(tmp_path, "frame")
    (task,) = r.closure_tasks()
    rng = np.random.default_rng(3)
    q0 = r.home.copy()
    for _ in range(3):
        v = rng.standard_normal(r.nv)
        r.update_motion(q0, v)
        task.compute_acceleration(q0, v)
        assert np.abs(task._r[3:]).max() < 1e-12  # closed
        drift = task._drift.copy()

        fd = second_difference(r, task, q0, v, 1e-4)
        assert np.isfinite(drift).all() and np.abs(drift).max() > 1e-2
        np.testing.assert_allclose(drift, fd, atol=1e-6)


@pytest.mark.parametrize("kind", ["frame", "revolute"])
def test_the_engines_agree_on_rotation_rows_at_acceleration_level(kind):
    """The Panda holding a closure with rotation rows (link7's pose in link3's, driven
    toward coincidence, at priority 0, a posture below) at acceleration level: the
    compiled step's q̈ equals the reference's to 1e-9 at every step of the reference's
    own motion, the rotation rows' drift (Hlog3) included."""
    from qpik.closure import Closure

    r = robot("panda")
    closure = Closure("link3_link7", "panda_link3", "panda_link7", kind, (0.3, -0.5, 0.8),
                      S=closure_rows(kind, (0.3, -0.5, 0.8)))
    cs = []
    for engine in ("reference", "compiled"):
        c = qpik.Controller(r, 1e-2, engine=engine, level="acceleration")
        c.add_task(ClosureTask(closure, gain=2.0), 0)
        c.add_task(qpik.PostureTask(r.home, gain=1.0), 1)
        cs.append(c)
    _, v = acceleration_lockstep(cs, r.home.copy(), 0.3 * np.ones(r.nv), 100)
    assert cs[1].engine == "compiled" and np.abs(v).max() > 1e-2


def acceleration_lockstep(cs, q, v, steps: int, check=None):
    """The reference and the compiled controller ``cs`` at acceleration level, both
    solving at the reference's state (semi-implicit Euler, dt 10 ms), their q̈ equal to
    1e-9 at every step; ``check(q)`` after each. Returns the final (q, v)."""
    r = cs[0].robot
    for _ in range(steps):
        a, b = (c.solve(q, v) for c in cs)
        assert a.status == b.status and a.status != "failed", (a.status, a.message)
        assert np.abs(a.qddot - b.qddot).max() < 1e-9
        for c in cs:
            c.time += 1e-2
        v = v + 1e-2 * a.qddot
        q = r.integrate(q, v, 1e-2)
        if check is not None:
            check(q)
    return q, v


@pytest.mark.parametrize("kind", ["revolute", "frame"])
def test_a_closure_with_rotation_rows_holds_at_acceleration_level(tmp_path, kind):
    """The four-bar cut as a revolute joint (and welded) at acceleration level, the crank
    asked to turn: the loop stays closed on both engines, which agree to 1e-9 at every
    step; the hinge turns the crank, the weld keeps it still."""
    r = _fourbar_cut_as(tmp_path, kind)
    J = np.zeros((1, r.nv))
    J[0, 0] = 1.0
    cs = [qpik.Controller(r, 1e-2, engine=e, level="acceleration")
          for e in ("reference", "compiled")]
    for c in cs:
        c.add_task(LinearTask(J, [0.5]), 0)

    def closed(q):
        # (the Euler step leaves O(dt²) off the loop at each step, which the closure's
        # K_p and K_d take back: 1e-6 at dt = 10 ms)
        assert np.abs(r.closure_residual(q)).max() < 5e-6

    q, v = acceleration_lockstep(cs, r.home.copy(), np.zeros(r.nv), 200, closed)
    assert cs[1].engine == "compiled"
    if kind == "revolute":  # the crank's rate rising toward 0.5 rad/s (K_d's lag)
        assert 0.45 < v[0] <= 0.5 + 1e-9 and q[0] - r.home[0] > 0.5
    else:
        assert np.abs(q - r.home).max() < 1e-6


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize("level", ["velocity", "acceleration"])
def test_a_solution_carries_the_closure_residual_at_its_q(engine, level):
    r = robot("fourbar")
    c = qpik.Controller(r, 1e-2, engine=engine, level=level)
    c.add_task(qpik.PostureTask(r.home, gain=1.0, mask=[0]), 0)
    q = r.home.copy()
    q[2] += 0.05  # off the loop
    sol = c.solve(q) if level == "velocity" else c.solve(q, np.zeros(r.nv))
    expected = r.closure_residual(q)
    assert np.abs(expected).max() > 5e-3 and c.engine == engine
    np.testing.assert_allclose(sol.closure_residual, expected, atol=1e-15)

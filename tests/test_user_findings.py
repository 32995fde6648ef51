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
from helpers import run_cli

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
    """SIGINT once the map is being computed (the command said it starts, then it and its
    workers used 0.5 s of CPU more): the command ends within a second, exit status 130,
    its workers with it."""
    import psutil

    cmd = [sys.executable, "-m", "qpik.cli", "reach", "tiago", "--out", "/dev/null",
           "--resolution", "0.2", "--orientations", "2", "--processes", processes]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    proc = psutil.Process(p.pid)

    def cpu() -> float:
        tree = [proc, *proc.children(recursive=True)]
        return sum(sum(x.cpu_times()[:2]) for x in tree if x.is_running())

    try:
        line = p.stderr.readline()  # printed before the map's first IK problem
        assert "computing the map" in line, (line, p.communicate())
        start, busy = cpu(), time.monotonic() + 60
        while cpu() < start + 0.5 and time.monotonic() < busy:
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


# -- 3. errors that blocked what should work ---------------------------------------------
def test_ik_of_a_frame_upstream_of_the_wrist():
    """The chain to panda_link4 locks the joints past it, the manifest's wrist frame with
    them: IK of that frame solves (it raised LockedFrameError)."""
    r = qpik.load_robot("panda", end_effector="panda_link4")
    q = r.random_configuration(np.random.default_rng(4))
    target = r.frame_pose(q)
    res = qpik.ik(r, target, time_budget=1.0)
    assert res.status == "solved"
    P = r.frame_pose(res.q)
    assert np.linalg.norm(P.translation - target.translation) <= 1e-6
    assert np.abs(res.q[4:] - r.home[4:]).max() == 0.0  # the joints past it keep q0's
    p = target.translation
    rpy = np.degrees(pin.rpy.matrixToRpy(target.rotation))
    out = run_cli("ik", "panda", "--frame", "panda_link4", "--position", *map(str, p),
                  "--rpy-deg", *map(str, rpy), "--time-budget", "1")
    assert out.returncode == 0, out.stderr
    assert "solved" in out.stdout


def mujoco_needed():
    from helpers import require_peers

    require_peers()  # MuJoCo comes with the bench extra


def test_the_plant_maps_mujocos_joint_order():
    """Baxter's joints in MuJoCo's tree order start with the right arm: the plant maps
    them (it refused). Gravity compensation in the robot's order holds it still, and the
    plant's mass matrix, mapped back, is Pinocchio's."""
    import mujoco

    mujoco_needed()
    r = robot("baxter")
    plant = qpik.MujocoPlant(r, 1e-3)
    q0 = r.random_configuration(np.random.default_rng(3), margin=0.2)
    plant.reset(q0, np.zeros(r.nv))
    data = r.model.createData()
    M = np.zeros((r.nv, r.nv))
    mujoco.mj_fullM(plant.model, plant.data, M)
    order = [plant.model.joint(i).name for i in range(plant.model.njnt)]
    assert order != r.velocity_names  # the case this is about
    idx = [order.index(n) for n in r.velocity_names]
    M_pin = pin.crba(r.model, data, q0)
    M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
    np.testing.assert_allclose(M[np.ix_(idx, idx)], M_pin, atol=1e-6)
    for _ in range(300):
        q, _ = plant.state()
        plant.apply(pin.computeGeneralizedGravity(r.model, data, q))
        plant.step()
    q, v = plant.state()
    assert np.abs(q - q0).max() < 1e-6 and np.abs(v).max() < 1e-4


def test_qpik_sim_runs_baxter_and_says_its_motors_cannot_hold_it():
    """baxter_elbow on the plant: at home its shoulders' gravity torque (50.2 N·m) exceeds
    the URDF's effort (50 N·m; the real arm has springs), which the report says at start;
    without torque limits it tracks (MuJoCo's own force limit from the URDF's effort is
    lifted too, or --no-torque-limits changed nothing)."""
    from qpik.sim import simulate

    mujoco_needed()
    sc = qpik.load_task_file("baxter_elbow")
    on = simulate(sc, steps=20)
    assert any("cannot hold the robot against gravity" in w and "left_s1" in w
               for w in on["warnings"])
    off = simulate(sc, torque_limits=False, steps=1500)
    assert off["warnings"] == [] and off["limit_violations"] == 0
    assert off["tracking_error_max"] < 5e-3


# -- 4. the plant inside its limits --------------------------------------------------------
def test_a_jumping_reference_keeps_the_plant_inside_its_limits(tmp_path):
    """panda_table with the ball thrown at the elbow at 1 m/s: the collision damper makes
    q̇_r jump. The joint PD once asked 20× the effort and drove the joints to 1.9× v_max
    (850 steps over a limit); it now aims within the velocity bounds and scales its
    torque to the limits, its direction kept: no step over a limit, no torque over one."""
    from qpik.sim import LIMIT_TOLERANCE, PlantLoop

    mujoco_needed()
    text = qpik.paths.data_dir("tasks").joinpath("panda_table.toml").read_text()
    text = text.replace("position = [-0.17, 0.6, 0.62]", "position = [0.0, 0.8, 0.66]")
    text = text.replace("velocity = [0.0, -0.1, 0.0]", "velocity = [0.0, -1.0, 0.0]")
    f = tmp_path / "ball.toml"
    f.write_text(text)
    loop = PlantLoop(qpik.load_task_file(f))
    r, tau_max = loop.robot, loop.plant.tau_max
    for _ in range(1500):
        loop.step()
        assert np.all(np.abs(loop.tau) <= tau_max * (1 + 1e-12))
        assert np.all(np.abs(loop.v) <= r.v_max * (1 + LIMIT_TOLERANCE["velocity_share"]))
    m = loop.report()
    assert m["limit_violations"] == 0 and m["pd_scaled_steps"] > 0
    assert m["limit_excess_max"]["velocity"]["excess"] <= LIMIT_TOLERANCE["velocity_share"]


def test_the_delayed_loops_stability_is_what_stepping_it_shows():
    """delayed_spectral_radius against the delayed loop itself, stepped: an error that
    grows over 20 s iff the radius is >= 1; panda_circle's hand gains (2500, 100) at 1 ms
    hold up to 12 steps of latency, as the issue measured (10 fine, 15 unstable)."""
    from qpik.acceleration import delayed_spectral_radius, max_stable_latency

    dt, kp, kd = 1e-3, 2500.0, 100.0
    for k in (0, 5, 12, 13, 20):
        e, v, flight = 1.0, 0.0, [0.0] * k
        peak = []
        for n in range(20000):
            flight.append(-kp * e - kd * v)
            v += dt * flight.pop(0)
            e += dt * v
            if n >= 19000:
                peak.append(abs(e))
        grows = max(peak) > 1.0
        assert grows == (delayed_spectral_radius(kp, kd, dt, k) >= 1.0), k
    assert max_stable_latency(kp, kd, dt) == 12


def test_the_plant_loop_warns_of_what_it_cannot_do():
    """A latency the gains cannot be stable with, and an acceleration bound that caps a
    joint's torque below its friction (panda_circle's a_max: M₇₇·20 = 0.134 < 0.5 N·m),
    are named at start; a plant of another period is refused."""
    from qpik.sim import PlantLoop

    mujoco_needed()
    sc = qpik.load_task_file("panda_circle")
    assert PlantLoop(sc, "acceleration", latency_steps=10).warnings == []
    (w,) = PlantLoop(sc, "acceleration", latency_steps=15).warnings
    assert "hand" in w and "latency of 15" in w and "at most 12" in w
    (w,) = PlantLoop(sc, "acceleration", friction=0.5).warnings
    assert "panda_joint7" in w and "friction" in w and "panda_joint6" not in w
    with pytest.raises(ValueError, match=r"plant: its period dt = 0.01 s .* 0.001 s"):
        PlantLoop(sc, "acceleration", plant=qpik.MujocoPlant(sc.robot, 1e-2))


# -- 5. IK answers that say how good they are ----------------------------------------------
def test_a_far_lower_task_gets_as_close_as_it_can_and_says_how_close():
    """The Panda's elbow asked sideways below its hand's pose: beyond 0.30 m it cannot go
    (the hand's null space is one self-motion); asked 0.5, 1, 2 or 5 m it ends at that
    same closest point (asked 1 m and more it once stayed where it started, 0.009), and
    task_errors gives its distance, checked by forward kinematics."""
    from qpik.position_ik import IKSolver
    from qpik.tasks import ElbowTask

    r = robot("panda")
    T = r.frame_pose(r.home)
    reached = []
    for y in (0.5, 1.0, 2.0, 5.0):
        res = IKSolver(r, tasks=[(ElbowTask(target=[0, y, 0], mask=[1]), 1)]).solve(
            T, max_iterations=2000)
        assert res.status == "solved"
        elbow = r.frame_pose(res.q, r.elbow).translation[1]
        assert res.task_errors["elbow"]["error"] == pytest.approx(y - elbow, abs=1e-9)
        reached.append(elbow)
    assert min(reached) > 0.25 and max(reached) - min(reached) < 1e-3


def test_contacts_above_the_target_hold_the_feet():
    """Talos with its soles as contacts above the target (IKSolver(above=...)): a target
    10 cm off is solved with the feet where they were; one 2 m off is unreachable, the
    feet still where they were (plain IK 'solved' it by walking them 1.7 m)."""
    from qpik.tasks import ContactTask

    r = robot("talos")
    h = r.frame_pose(r.home)
    feet = ("left_sole_link", "right_sole_link")

    def moved(q):
        return max(np.linalg.norm(r.frame_pose(q, f).translation
                                  - r.frame_pose(r.home, f).translation) for f in feet)

    for dx, status in ((0.1, "solved"), (2.0, "unreachable")):
        T = pin.SE3(h.rotation, h.translation + np.array([dx, 0.0, 0.0]))
        res = qpik.ik(r, T, above=[ContactTask(f) for f in feet], max_iterations=3000)
        assert res.status == status
        assert moved(res.q) < 1e-5
        assert set(res.task_errors) == {"contact", "contact_2"}
    far = pin.SE3(h.rotation, h.translation + np.array([2.0, 0.0, 0.0]))
    plain = qpik.ik(r, far, max_iterations=3000)
    assert plain.status == "solved" and moved(plain.q) > 1.0  # what contacts are for


def test_a_mobile_base_drives_to_a_far_target():
    """tiago, targets 30-45 m ahead: the base drives there at BASE_STEP per iteration and
    the search solves them (30 m was 'unreachable at 18.4 m': the progress rule counted
    the base's steady travel as a stall); a budget that runs out on the way is a timeout,
    never unreachable."""
    r = robot("tiago")
    h = r.frame_pose(r.home)
    for x in (30.0, 35.0, 45.0):
        T = pin.SE3(h.rotation, np.array([x, 0.0, 0.6]))
        res = qpik.ik(r, T, max_iterations=2000)
        assert res.status == "solved", (x, res.status)
        short = qpik.ik(r, T, max_iterations=20)
        assert short.status == "timeout" and short.budget == "iterations"
        assert short.iterations == 20


def test_an_iteration_budget_is_reproducible_and_named():
    """max_iterations alone: the clock is not read, the same seed gives the same answer
    whatever the machine's load, in one process or several; the result says which
    budget ended the search."""
    r = robot("panda")
    rng = np.random.default_rng(7)
    targets = [r.frame_pose(r.random_configuration(rng)) for _ in range(40)]
    targets.append(pin.SE3(np.eye(3), np.array([2.0, 0.0, 0.5])))  # beyond reach
    one = qpik.ik_batch(r, targets, processes=1, max_iterations=400)
    two = qpik.ik_batch(r, targets, processes=2, max_iterations=400)
    for a, b in zip(one, two, strict=True):
        assert (a.status, a.iterations, a.restarts) == (b.status, b.iterations, b.restarts)
        np.testing.assert_array_equal(a.q, b.q)
    assert one[-1].status == "unreachable" and one[-1].budget in ("iterations", None)
    assert all(res.budget != "time" for res in one)


@pytest.mark.parametrize("bad, key", [
    (pin.SE3(np.eye(3), np.array([1e300, 0.0, 0.0])), "beyond any robot's reach"),
    (np.vstack([np.eye(4)[:3], [np.nan, 0.0, 0.0, 1.0]]), "NaN or inf"),
])
def test_targets_beyond_any_size_or_with_nan_are_named(bad, key):
    with pytest.raises(ValueError, match=key):
        qpik.ik(robot("panda"), bad)


@pytest.mark.parametrize("budget", [True, "0.005"])
def test_a_budget_must_be_a_number(budget):
    with pytest.raises(ValueError, match="time_budget must be a number"):
        qpik.ik(robot("panda"), robot("panda").frame_pose(robot("panda").home),
                time_budget=budget)


# -- 6. small things a user notices ----------------------------------------------------------
def sphere_file(tmp_path, size: str):
    f = tmp_path / "sphere.toml"
    f.write_text('robot = "panda"\ndt = 0.01\nduration = 0.05\nmethod = "qp"\n'
                 '[[levels]]\n[[levels.tasks]]\ntype = "pose"\n'
                 f'[[obstacles]]\nname = "ball"\nshape = "sphere"\nsize = {size}\n'
                 'position = [0.5, 0.5, 0.5]\n[collisions]\nself = false\n')
    return f


def test_a_spheres_radius_is_a_number_in_both_and_never_a_string(tmp_path):
    from qpik.errors import ObstacleError, TaskFileError

    assert qpik.Obstacle("b", "sphere", size=0.06).size.tolist() == [0.06]
    assert qpik.load_task_file(sphere_file(tmp_path, "0.06")).obstacles[0].size[0] == 0.06
    for bad in ("0.06", ["0.06"], True):
        with pytest.raises(ObstacleError, match="size must be a radius"):
            qpik.Obstacle("b", "sphere", size=bad)
    with pytest.raises(TaskFileError, match=r"obstacles\[0\].size"):
        qpik.load_task_file(sphere_file(tmp_path, '"0.06"'))


def test_mesh_mistakes_are_named_plainly(tmp_path):
    from qpik.errors import ObstacleError

    with pytest.raises(ObstacleError, match="is a directory"):
        qpik.Obstacle("m", "mesh", mesh=str(tmp_path))
    bad = tmp_path / "bad.stl"
    bad.write_text("solid x\n garbage\nendsolid\n")
    with pytest.raises(ObstacleError, match="cannot be read") as err:
        qpik.Obstacle("m", "mesh", mesh=str(bad))
    assert "assimp.cpp" not in str(err.value) and "line:" not in str(err.value)
    with pytest.raises(ObstacleError, match="shape 'mesh' needs `mesh`"):
        qpik.Obstacle("m", "mesh")
    with pytest.raises(ObstacleError, match="this obstacle is a box"):
        qpik.Obstacle("m", "box", size=[0.1, 0.1, 0.1], mesh=str(bad))


def test_qpik_run_prints_the_minimum_distance(tmp_path):
    out = run_cli("run", str(sphere_file(tmp_path, "0.06")))
    assert out.returncode == 0, out.stderr
    line = next(s for s in out.stdout.splitlines() if "minimum distance" in s)
    assert "mm (" in line and "ball" in line


def test_a_support_polygon_is_checked_when_it_is_added():
    c = qpik.Controller(robot("talos"), 1e-3)
    with pytest.raises(ValueError, match=r"margin 0\.2 m leaves no room"):
        c.add_support_polygon(["left_sole_link", "right_sole_link"], margin=0.2)
    with pytest.raises(ValueError, match="'panda' has a fixed base"):
        qpik.Controller(robot("panda"), 1e-3).add_support_polygon(["panda_link0"])


def test_an_obstacle_inside_the_robot_is_a_warning():
    r = robot("panda")
    c = qpik.Controller(r, 1e-3)
    c.add_task(qpik.PoseTask(gain=10.0))
    inside = r.frame_pose(r.home, "panda_link4").translation
    c.add_collision_avoidance([qpik.Obstacle("ball", "sphere", size=0.05, position=inside)])
    with pytest.warns(UserWarning, match=r"ball start .* mm inside each other"):
        c.step(r.home)


def test_baxter_reach_across_says_what_the_right_arm_does():
    """Its header: the right arm, held only by the posture, gives way about 0.18 rad."""
    sc = qpik.load_task_file("baxter_reach_across")
    header = " ".join(sc.path.read_text().replace("#", " ").split())
    assert "right_s0 turns about 0.18 rad" in header
    c, q = sc.controller(), sc.q0.copy()
    i = sc.robot.velocity_names.index("right_s0")
    for _ in range(sc.steps):
        q = c.step(q)
    assert 0.1 < abs(q[i] - sc.q0[i]) < 0.25

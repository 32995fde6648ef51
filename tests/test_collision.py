"""Issue 14 (reference engine): collision avoidance as inequality rows of the cascade."""

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
import qpsolvers

import qpik
from qpik.collision import CollisionAvoidance
from qpik.engine import EngineError
from qpik.errors import ObstacleError, TaskFileError
from qpik.hierarchy import Hierarchy
from qpik.taskfile import load_task_file, shipped_task_files

ROBOTS = ["planar2r", "planar3r", "polar", "srs7", "panda", "ur5", "baxter"]


def ball(position, radius=0.1, velocity=(0.0, 0.0, 0.0)):
    return qpik.Obstacle("ball", "sphere", [radius], position, velocity=velocity)


@pytest.mark.parametrize("name", ROBOTS)
def test_distance_rate_matches_finite_differences_of_coal(name):
    """ḋ = nᵀ(J_b − J_a) qdot from the witness points against central differences of
    Coal's distances, for every pair (self and obstacle) at random configurations."""
    r = qpik.load_robot(name)
    ca = CollisionAvoidance(r, 1e-3, [ball([0.5, 0.3, 0.4])])
    assert ca.pairs, "no pair to check"
    # convex hulls of meshes are polytopes whose witness features switch between the
    # finite-difference points: a looser tolerance (a wrong Jacobian errs by O(1))
    tol = 1e-3 if r.source == "example-robot-data" else 1e-6
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(5):
        q = np.clip(r.home + rng.uniform(-0.5, 0.5, r.nq), r.q_min, r.q_max)
        v = rng.standard_normal(r.nv)
        r.update(q)
        base = ca.distances()
        rates = []
        for p, d in zip(ca.pairs, base, strict=True):
            row = d.normal @ ca.point_jacobian(p.a, d.point_a)
            if p.b is not None:
                row = row - d.normal @ ca.point_jacobian(p.b, d.point_b)
            rates.append(-row @ v)
        eps = 1e-5
        r.update(q + eps * v)
        plus = ca.distances()
        r.update(q - eps * v)
        minus = ca.distances()
        for rate, b, pl, mi in zip(rates, base, plus, minus, strict=True):
            if b.distance > 1e-3:
                fd = (pl.distance - mi.distance) / (2 * eps)
                assert abs(fd - rate) <= tol * max(1.0, abs(fd)), (b.names, fd, rate)
                checked += 1
    assert checked >= 5


def test_an_inequality_level_is_the_qp_with_those_rows():
    """Level 0 with rows G qdot <= h at priority 0 is min ‖qdot‖² s.t. J qdot = ṗ, the box
    and the rows (quadprog on the whole problem), and the rows hold."""
    rng = np.random.default_rng(0)
    compared = 0
    for _ in range(200):
        n = 7
        J, p = rng.standard_normal((3, n)), 0.3 * rng.standard_normal(3)
        G, h = rng.standard_normal((2, n)), rng.uniform(-0.05, 0.3, 2)
        lo, up = -np.ones(n), np.ones(n)
        r = Hierarchy(n, [3]).solve([(J, p)], lo, up, [(0, G, h)])
        assert r.inequality_status == ["optimal"] or r.inequality_status == ["relaxed"]
        if r.inequality_status == ["optimal"]:
            assert (G @ r.qdot <= h + 1e-8).all()
        x = qpsolvers.solve_qp(np.eye(n), np.zeros(n), G, h, J, p, lo, up, solver="quadprog")
        if x is not None and r.status == "optimal":
            assert np.abs(r.qdot - x).max() < 1e-7
            compared += 1
        assert (r.qdot >= lo - 1e-12).all() and (r.qdot <= up + 1e-12).all()
    assert compared > 50


def test_rows_below_a_level_do_not_disturb_it():
    """Rows at priority 1 hold below level 0: level 0 stays exact, the rows hold where the
    null space of level 0 lets them, else they are relaxed (never level 0)."""
    rng = np.random.default_rng(1)
    for _ in range(100):
        n = 7
        J, p = rng.standard_normal((3, n)), 0.3 * rng.standard_normal(3)
        J2, p2 = rng.standard_normal((3, n)), rng.standard_normal(3)
        G, h = rng.standard_normal((2, n)), rng.uniform(-0.3, 0.3, 2)
        r = Hierarchy(n, [3, 3]).solve([(J, p), (J2, p2)], -np.ones(n), np.ones(n),
                                       [(1, G, h)])
        if r.status == "optimal":
            assert np.linalg.norm(J @ r.qdot - p) < 1e-8
        if r.inequality_status == ["optimal"]:
            assert (G @ r.qdot <= h + 1e-8).all()


def run_loop(controller, q, steps, watch, targets=None, every=500):
    """Step the controller; the smallest distance over the run measured by ``watch`` (an
    independent CollisionAvoidance: all pairs, no broad phase) at every configuration."""
    r = controller.robot
    dmin, worst_excess = np.inf, 0.0
    for k in range(steps):
        if targets is not None and k % every == 0:
            targets(k // every)
        q = controller.step(q)
        sol = controller.last
        lo, up = sol.hierarchy._lo, sol.hierarchy._up
        worst_excess = max(worst_excess, float(np.max(sol.qdot - up)),
                           float(np.max(lo - sol.qdot)))
        r.update(q)
        dmin = min(dmin, min(d.distance for d in watch.distances(controller.time)))
    assert worst_excess <= 1e-9  # the joint velocity bounds hold throughout
    return q, dmin


def test_planar3r_middle_link_keeps_off_the_disc_while_the_tip_holds():
    sc = load_task_file("planar3r_disc")
    watch = CollisionAvoidance(sc.robot, sc.dt, sc.obstacles, True)
    # without avoidance the sweep passes through the disc: the scene means something
    c = qpik.Controller(sc.robot, sc.dt, engine="reference")
    for k, level in enumerate(sc.levels):
        for spec in level:
            from qpik.taskfile import _make_task

            c.add_task(_make_task(spec), k)
    _, d_free = run_loop(c, sc.q0.copy(), 2500, watch)
    assert d_free < -0.05
    c = sc.controller(engine="reference")
    tip0 = sc.robot.frame_pose(sc.q0).translation.copy()
    q, d_min = run_loop(c, sc.q0.copy(), sc.steps, watch)
    assert d_min >= sc.collisions["d_s"] - 1e-6
    assert np.linalg.norm(sc.robot.frame_pose(q).translation[:2] - tip0[:2]) < 1e-6


def test_random_targets_around_the_disc_never_penetrate():
    """10⁴ steps, a new random tip target every 0.5 s around the disc."""
    sc = load_task_file("planar3r_disc")
    c = sc.controller(engine="reference")
    tip = c.levels[0][0]
    watch = CollisionAvoidance(sc.robot, sc.dt, sc.obstacles, True)
    rng = np.random.default_rng(7)
    disc = sc.obstacles[0].position

    def targets(_):
        angle, radius = rng.uniform(0, 2 * np.pi), rng.uniform(0.1, 0.6)
        tip.target = pin.SE3(np.eye(3), np.array([disc[0] + radius * np.cos(angle),
                                                  disc[1] + radius * np.sin(angle), 0.0]))

    _, d_min = run_loop(c, sc.q0.copy(), 10_000, watch, targets)
    assert d_min >= sc.collisions["d_s"] - 1e-6


def test_panda_elbow_swings_away_from_the_ball_and_the_hand_tracks():
    sc = load_task_file("panda_table")
    c = sc.controller(engine="reference")
    watch = CollisionAvoidance(sc.robot, sc.dt, sc.obstacles, True)
    q, d_min = run_loop(c, sc.q0.copy(), sc.steps, watch)
    assert d_min >= sc.collisions["d_s"] - 1e-6
    # the ball moved 0.8 m, through where the elbow was at the start
    ball = next(o for o in sc.obstacles if o.name == "ball")
    assert np.linalg.norm(ball.placement(c.time).translation - ball.position) \
        == pytest.approx(0.8)
    elbow0 = sc.robot.frame_pose(sc.q0, "panda_link4").translation
    assert abs(ball.position[0] - elbow0[0]) < 0.01 and abs(ball.position[2] - elbow0[2]) < 0.01
    assert np.linalg.norm(sc.robot.frame_pose(q, "panda_link4").translation - elbow0) > 0.05
    rep = c.last
    assert rep.solve_status == "optimal" and rep.residuals[0] < 1e-6, rep.status


def test_run_json_reports_the_minimum_distance_and_its_pair():
    p = subprocess.run([sys.executable, "-m", "qpik.cli", "run", "planar3r_disc", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert 0.02 - 1e-6 <= out["min_distance"] < 0.03
    assert set(out["min_distance_pair"]) <= {"link1", "link2", "link3", "disc"}
    assert "disc" in out["min_distance_pair"]


# -- bad input ------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"shape": "cone", "size": [1]}, "shape must be one of"),
    ({"shape": "sphere", "size": [-1]}, "size must be positive"),
    ({"shape": "box", "size": [1, 2]}, r"size must be \[half-extent"),
    ({"shape": "halfspace", "size": [0, 0, 0]}, "normal must not be zero"),
    ({"shape": "sphere", "size": [1], "position": [0, np.nan, 0]}, "position must be"),
    ({"shape": "mesh", "mesh": "/nonexistent.stl"}, "does not exist"),
])
def test_bad_obstacles_are_named_errors(kwargs, match):
    with pytest.raises(ObstacleError, match=match):
        qpik.Obstacle("thing", **kwargs)


def test_bad_collision_settings_are_named_errors():
    r = qpik.load_robot("planar3r")
    c = qpik.Controller(r, 1e-3, method="nullspace", engine="reference")
    with pytest.raises(ObstacleError, match="use method='qp'"):
        c.add_collision_avoidance([ball([1, 1, 0])])
    c = qpik.Controller(r, 1e-3, engine="reference")
    with pytest.raises(ObstacleError, match="xi·dt"):
        c.add_collision_avoidance([ball([1, 1, 0])], xi=1000.0)
    with pytest.raises(ObstacleError, match="d_s < d_i"):
        c.add_collision_avoidance([ball([1, 1, 0])], d_i=0.01, d_s=0.02)
    with pytest.raises(ObstacleError, match="'link9' is neither a link"):
        c.add_collision_avoidance([ball([1, 1, 0])], pairs=[["link9", "ball"]])
    with pytest.raises(EngineError, match="collision avoidance"):
        qpik.Controller(r, 1e-3, engine="compiled").add_collision_avoidance()
    auto = qpik.Controller(r, 1e-3)
    auto.add_task(qpik.PositionTask(mask=[0, 1]))
    auto.add_collision_avoidance([ball([1, 1, 0])])
    assert auto.engine == "reference" and "collision" in auto.engine_reason


def test_task_file_collision_keys_are_validated(tmp_path):
    base = shipped_task_files()["planar3r_disc"].read_text()
    cases = [
        (base.replace('shape = "capsule"', 'shape = "cone"'), r"obstacles\[0\]: .*shape"),
        (base.replace("xi = 0.5", "xi = 500.0"), r"collisions: .*xi·dt"),
        (base.replace("priority = 0", "priority = 7"), r"collisions\.priority"),
        (base.replace("self = true", "self = 1"), r"collisions\.self: expected"),
        (base.replace('method = "qp"', 'method = "nullspace"'), "method = 'nullspace' has none"),
        (base[:base.rindex("[collisions]")], r"collisions: \[\[obstacles\]\] are given"),
    ]
    for text, match in cases:
        f = tmp_path / "t.toml"
        f.write_text(text)
        with pytest.raises(TaskFileError, match=match):
            load_task_file(f)

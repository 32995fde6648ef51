"""Issue 14 (reference engine): collision avoidance as inequality rows of the cascade."""

import json
from collections import Counter

import numpy as np
import pytest
import qpsolvers
from helpers import run_cli

import qpik
from qpik.collision import CollisionAvoidance
from qpik.errors import ObstacleError, TaskFileError
from qpik.hierarchy import Hierarchy
from qpik.taskfile import load_task_file, make_task, shipped_task_files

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


def smallest_violation(J, p, G, h, lo, up):
    """min ‖w‖² s.t. J x = p, G x − w <= h, lo <= x <= up (quadprog, x regularized by
    1e-9): the least violation of the rows that level 0 and the box allow."""
    n, m = J.shape[1], h.size
    P = np.diag(np.concatenate([np.full(n, 1e-9), np.ones(m)]))
    x = qpsolvers.solve_qp(P, np.zeros(n + m), np.hstack([G, -np.eye(m)]), h,
                           np.hstack([J, np.zeros((J.shape[0], m))]), p,
                           np.concatenate([lo, np.full(m, -np.inf)]),
                           np.concatenate([up, np.full(m, np.inf)]), solver="quadprog")
    return float(np.linalg.norm(x[n:]))


@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_rows_below_a_level_do_not_disturb_it(method):
    """Rows at priority 1 hold below level 0: level 0 stays exact; the rows hold exactly
    where level 0 and the box let them (an independent quadprog feasibility check), else
    they are "relaxed" with no more violation than the least those allow."""
    rng = np.random.default_rng(1)
    n, lo, up = 7, -np.ones(7), np.ones(7)
    held = relaxed = 0
    for _ in range(100):
        J, p = rng.standard_normal((3, n)), 0.3 * rng.standard_normal(3)
        J2, p2 = rng.standard_normal((3, n)), rng.standard_normal(3)
        G, h = rng.standard_normal((6, n)), rng.uniform(-0.6, 0.1, 6)
        r = Hierarchy(n, [3, 3], method=method).solve([(J, p), (J2, p2)], lo, up,
                                                      [(1, G, h)])
        assert r.status == "optimal" and np.linalg.norm(J @ r.qdot - p) < 1e-8
        feasible = qpsolvers.solve_qp(np.eye(n), np.zeros(n), G, h, J, p, lo, up,
                                      solver="quadprog") is not None
        if feasible:
            assert r.inequality_status == ["optimal"]
            assert (G @ r.qdot <= h + 1e-9).all()
            held += 1
        else:
            assert r.inequality_status == ["relaxed"]
            excess = np.linalg.norm(np.maximum(G @ r.qdot - h, 0.0))
            assert excess <= smallest_violation(J, p, G, h, lo, up) + 1e-6
            relaxed += 1
    assert held >= 40 and relaxed >= 40  # both kinds of case are checked


#: Steps the reference engine runs beside the compiled one (1.8 ms a step against 0.24):
#: the compiled closed loop runs the whole scene with its distance check.
COMPARED = 2000


def lockstep(scenario, steps, targets=None, every=500, compared=COMPARED):
    """The reference and the compiled controller of a scenario side by side for the
    first ``compared`` steps, both solving at the reference's configuration every step
    (as tests/test_engine.py), and a second compiled controller running its own closed
    loop for all ``steps``; the same targets, set by ``targets(k, controllers)`` every
    ``every`` steps. Returns the largest difference of the two engines' joint velocities,
    the smallest distance of any pair over the reference's and over the compiled loop's
    run (measured by an independent CollisionAvoidance, exactly for every pair that may be
    nearer than d_s + 2 cm), the controllers and the final configurations. The joint
    velocity bounds hold at every step."""
    ref = scenario.controller(engine="reference", solver="daqp")
    comp = scenario.controller(engine="compiled")
    loop = scenario.controller(engine="compiled")
    assert comp.engine == "compiled" and loop.engine == "compiled", comp.engine_reason
    r = scenario.robot
    watch = CollisionAvoidance(r, scenario.dt, scenario.obstacles, True)
    # pairs whose bounding spheres are farther apart than d_s + 2 cm cannot be below d_s:
    # the watch computes the others exactly
    within = watch.d_s + 0.02
    qa, qb = scenario.q0.copy(), scenario.q0.copy()
    worst, d_ref, d_comp = 0.0, np.inf, np.inf
    for k in range(steps):
        side_by_side = k < compared
        if targets is not None and k % every == 0:
            targets(k // every, (ref, comp, loop) if side_by_side else (loop,))
        if side_by_side:
            a, b = ref.solve(qa), comp.solve(qa)
            worst = max(worst, float(np.abs(a.qdot - b.qdot).max()))
            assert a.status == b.status, (k, a.status, b.status, a.message, b.message)
            assert a.min_distance == pytest.approx(b.min_distance, abs=1e-9)
            assert a.min_distance_pair == b.min_distance_pair
            qa = r.integrate(qa, a.qdot, ref.dt)
            ref.time += ref.dt
            comp.time += comp.dt
            within_velocity_bounds(a)
            r.update(qa)
            d_ref = min(d_ref, min(x.distance for x in watch.distances(ref.time, within)))
        qb = loop.step(qb)
        within_velocity_bounds(loop.last)
        r.update(qb)
        d_comp = min(d_comp, min(x.distance for x in watch.distances(loop.time, within)))
    return worst, d_ref, d_comp, (ref, loop), (qa, qb)


def within_velocity_bounds(sol):
    lo, up = sol.hierarchy._lo, sol.hierarchy._up
    assert (sol.qdot >= lo - 1e-9).all() and (sol.qdot <= up + 1e-9).all()


def kept_d_s_and_came_close(scenario, d_ref, d_comp, close=1e-3):
    """No pair below d_s on either engine, and the scene did drive one to within
    ``close`` of d_s: a damper that pushed the pair away early (the sign of its
    right-hand side flipped) would never come that near."""
    d_s = scenario.collisions["d_s"]
    assert min(d_ref, d_comp) >= d_s - 1e-6
    assert d_comp <= d_s + close, d_comp


def aim(controllers, target):
    """A fixed target for every controller's level-0 task (its trajectory dropped)."""
    for c in controllers:
        task = c.levels[0][0]
        task.trajectory = None
        task.target = target


def test_planar3r_middle_link_keeps_off_the_disc_while_the_tip_keeps_to_its_line():
    sc = load_task_file("planar3r_disc")
    watch = CollisionAvoidance(sc.robot, sc.dt, sc.obstacles, True)
    # without avoidance the sweep passes through the disc: the scene means something
    c = qpik.Controller(sc.robot, sc.dt)
    for k, level in enumerate(sc.levels):
        for spec in level:
            c.add_task(make_task(spec), k)
    q = sc.q0.copy()
    d_free = np.inf
    for _ in range(sc.steps):
        q = c.step(q)
        sc.robot.update(q)
        d_free = min(d_free, min(d.distance for d in watch.distances()))
    assert d_free < -0.05
    worst, d_ref, d_comp, (_, loop), (_, qb) = lockstep(sc, sc.steps)
    assert worst <= 1e-9
    kept_d_s_and_came_close(sc, d_ref, d_comp)
    assert loop.last.min_distance_pair == ("link2", "disc")  # the middle link
    end = sc.robot.frame_pose(sc.q0).translation[:2] + np.array([-0.3, 0.0])  # line end
    assert np.linalg.norm(sc.robot.frame_pose(qb).translation[:2] - end) < 1e-6
    assert max(loop.last.residuals) < 1e-6 or loop.last.residuals[0] < 1e-6


def test_random_targets_around_the_disc_never_penetrate():
    """10⁴ steps, a new random tip target every 0.5 s around the disc, on both engines."""
    sc = load_task_file("planar3r_disc")
    rng = np.random.default_rng(7)
    disc = sc.obstacles[0].position

    def targets(_, controllers):
        angle, radius = rng.uniform(0, 2 * np.pi), rng.uniform(0.1, 0.6)
        aim(controllers, [disc[0] + radius * np.cos(angle), disc[1] + radius * np.sin(angle),
                          0.0])

    worst, d_ref, d_comp, _, _ = lockstep(sc, 10_000, targets)
    assert worst <= 1e-9
    kept_d_s_and_came_close(sc, d_ref, d_comp)


def test_panda_elbow_swings_away_from_the_ball_and_the_hand_tracks():
    sc = load_task_file("panda_table")
    worst, d_ref, d_comp, (_, loop), (_, qb) = lockstep(sc, sc.steps)
    assert worst <= 1e-9
    kept_d_s_and_came_close(sc, d_ref, d_comp)
    # the ball moved 0.8 m, through where the elbow was at the start
    ball = next(o for o in sc.obstacles if o.name == "ball")
    assert np.linalg.norm(ball.placement(loop.time).translation - ball.position) \
        == pytest.approx(0.8)
    elbow0 = sc.robot.frame_pose(sc.q0, "panda_link4").translation
    assert abs(ball.position[0] - elbow0[0]) < 0.01 and abs(ball.position[2] - elbow0[2]) < 0.01
    assert np.linalg.norm(sc.robot.frame_pose(qb, "panda_link4").translation - elbow0) > 0.05
    assert loop.last.solve_status == "optimal" and loop.last.residuals[0] < 1e-6


def test_a_hand_pushed_into_the_table_stops_d_s_short_on_both_engines():
    """Face against face: the fingers' boxes meet the table's top. The nearest point of
    a face is one point of it; without the rows of the face's vertices, the hand turned
    a little and a corner went 0.15 mm below d_s."""
    from qpik.bench.collision import static_variant

    sc = static_variant(load_task_file("panda_table"))
    worst, d_ref, d_comp, (_, loop), _ = lockstep(sc, 4000)
    assert worst <= 1e-9
    kept_d_s_and_came_close(sc, d_ref, d_comp)
    assert loop.last.min_distance_pair[1] == "table"


def test_panda_random_hand_targets_around_the_table_and_the_ball_never_penetrate():
    """10⁴ steps, a new random hand position every 0.5 s over and into the table and
    around the ball's path, on both engines."""
    sc = load_task_file("panda_table")
    rng = np.random.default_rng(11)

    def targets(_, controllers):
        T = sc.robot.frame_pose(sc.q0)
        T.translation = rng.uniform([0.15, -0.45, 0.3], [0.65, 0.45, 0.75])
        aim(controllers, T)

    worst, d_ref, d_comp, _, _ = lockstep(sc, 10_000, targets)
    assert worst <= 1e-9
    kept_d_s_and_came_close(sc, d_ref, d_comp)


def test_baxter_left_hand_reaches_across_without_touching_the_right_arm():
    """Self-collision: without avoidance the left fingers pass 5 cm into the right
    forearm; with it every pair stays d_s apart, on both engines, while the left hand
    still reaches its target (a position task: the arm routes around)."""
    sc = load_task_file("baxter_reach_across")
    watch = CollisionAvoidance(sc.robot, sc.dt, [], True)
    free = qpik.Controller(sc.robot, sc.dt)
    for k, level in enumerate(sc.levels):
        for spec in level:
            free.add_task(make_task(spec), k)
    q, d_free = sc.q0.copy(), np.inf
    for _ in range(sc.steps):
        q = free.step(q)
        sc.robot.update(q)
        d_free = min(d_free, min(d.distance for d in watch.distances(0.0, 0.05)))
    assert d_free < -0.02
    worst, d_ref, d_comp, (_, loop), _ = lockstep(sc, sc.steps)
    assert worst <= 1e-9
    kept_d_s_and_came_close(sc, d_ref, d_comp)
    assert loop.last.residuals[0] < 1e-6


def test_baxter_random_left_hand_targets_around_the_right_arm_never_touch_it():
    sc = load_task_file("baxter_reach_across")
    rng = np.random.default_rng(13)

    def targets(_, controllers):
        aim(controllers, rng.uniform([0.3, -0.9, 0.0], [0.8, -0.3, 0.7]))

    worst, d_ref, d_comp, _, _ = lockstep(sc, 10_000, targets)
    assert worst <= 1e-9
    # these targets bring the hand to ~30 mm of the forearm, well inside d_i = 80 mm
    kept_d_s_and_came_close(sc, d_ref, d_comp, close=0.012)


def test_compiled_cascade_with_inequality_rows_equals_the_reference():
    """The compiled Hierarchy with rows at every priority against the Python one."""
    from qpik.engine import core

    rng = np.random.default_rng(5)
    mod = core()
    kinds = Counter()
    for trial in range(200):
        n = 7
        levels = [(rng.standard_normal((3, n)), 0.3 * rng.standard_normal(3)),
                  (rng.standard_normal((2, n)), rng.standard_normal(2))]
        k = int(rng.integers(0, 3))
        G, h = rng.standard_normal((3, n)), rng.uniform(-0.2, 0.3, 3)
        lo, up = -np.ones(n), np.ones(n)
        ref = Hierarchy(n, [3, 2]).solve(levels, lo, up, [(k, G, h)])
        twin = mod.Hierarchy(n, [3, 2], np.eye(n), mod.HierarchyParams())
        out = twin.solve([J for J, _ in levels], [p for _, p in levels], [], lo, up, [k],
                         [G], [h])
        assert np.abs(out["qdot"] - ref.qdot).max() <= 1e-9, (trial, ref.status)
        assert out["inequality_status"] == ref.inequality_status
        assert out["level_status"] == ref.level_status
        kinds[ref.inequality_status[0]] += 1
    # rows held (the least motion) and rows relaxed (the smallest violation) both compared
    assert kinds["optimal"] >= 50 and kinds["relaxed"] >= 10, kinds


def test_run_json_reports_the_minimum_distance_and_its_pair():
    p = run_cli("run", "planar3r_disc", "--json")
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
    auto = qpik.Controller(r, 1e-3)
    auto.add_task(qpik.PositionTask(mask=[0, 1]))
    auto.add_collision_avoidance([ball([1, 1, 0])])
    assert auto.engine == "compiled", auto.engine_reason


def test_task_file_collision_keys_are_validated(tmp_path):
    base = shipped_task_files()["planar3r_disc"].read_text()
    cases = [
        (base.replace('shape = "capsule"', 'shape = "cone"'), r"obstacles\[0\]: .*shape"),
        (base.replace("xi = 0.5", "xi = 500.0"), r"collisions: .*xi·dt"),
        (base.replace("xi = 0.5", "xi = 0"), r"collisions: .*xi must be a finite number > 0"),
        (base.replace("xi = 0.5", "xi = -1"), r"collisions: .*xi must be"),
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


def test_a_mesh_obstacle_gives_the_same_rows_in_both_engines():
    """A mesh obstacle (an STL of example-robot-data, as its convex hull) near the srs7's
    hand: the compiled group's rows equal the reference's at random configurations, and
    its distance matches Coal's on the hull directly."""
    import coal

    from qpik.engine import compiled_collision_group, compiled_robot
    from qpik.paths import example_robot_data_share

    stl = example_robot_data_share() / "robots/panda_description/meshes/collision/link0.stl"
    r = qpik.load_robot("srs7")
    hand = r.frame_pose(r.home).translation
    mesh = qpik.Obstacle("block", "mesh", position=hand + np.array([0.12, 0.0, 0.0]),
                         mesh=str(stl))
    ref = CollisionAvoidance(r, 1e-3, [mesh], False, d_i=0.2)
    twin = compiled_collision_group(ref, 0)
    rng = np.random.default_rng(2)
    rows = 0
    for _ in range(20):
        q = np.clip(r.home + rng.uniform(-0.2, 0.2, r.nq), r.q_min, r.q_max)
        r.update(q)
        G, h = ref.rows(0.0)
        G2, h2 = twin.compute(compiled_robot(r), q, 0.0)
        assert G.shape == G2.shape and np.abs(G - G2).max(initial=0) < 1e-12
        assert np.abs(h - h2).max(initial=0) < 1e-12
        rows += h.size
    assert rows > 20
    near = ref.closest()
    hull = coal.MeshLoader().load(str(stl), np.ones(3))
    hull.buildConvexHull(True, "Qt")
    oMg = ref.gdata.oMg[ref.pairs[near.pair].a]
    res = coal.DistanceResult()
    d = coal.distance(ref.geom.geometryObjects[ref.pairs[near.pair].a].geometry,
                      coal.Transform3s(oMg.rotation, oMg.translation), hull.convex,
                      coal.Transform3s(np.eye(3), mesh.position), coal.DistanceRequest(), res)
    assert d == pytest.approx(near.distance, abs=1e-6)

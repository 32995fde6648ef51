"""Issue 16: position-level IK on the compiled step, batches, reachability maps.

Every answer is checked against an independent forward kinematics (Pinocchio's, at the
returned q) and against the joint limits; the compiled loop against the reference one.
"""

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

import qpik
from qpik.cli import main
from qpik.position_ik import IKSolver
from qpik.reach import ReachabilityMap, plot_slice, reachability_map, voxel_meshes
from qpik.tasks import ElbowTask

BIG = 10.0  # a budget that does not run out: results are then reproducible
#: An iteration budget (control steps over all attempts): the same on every CPU; these
#: targets need at most ~150.
ITERATIONS = 2000


def fk_errors(r, q, T):
    P = r.frame_pose(q)
    return (float(np.linalg.norm(P.translation - T.translation)),
            float(np.linalg.norm(pin.log3(T.rotation.T @ P.rotation))))


def inside_limits(r, q):
    qt = q[r.tangent_index]
    return bool(np.all(qt >= r.tangent_q_min) and np.all(qt <= r.tangent_q_max)
                and r.normalized(q))


def random_targets(r, n, seed):
    rng = np.random.default_rng(seed)
    return [r.frame_pose(r.random_configuration(rng)) for _ in range(n)]


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova", "baxter", "tiago"])
def test_random_reachable_targets_are_solved_within_limits(name):
    r = robot(name)
    for k, T in enumerate(random_targets(r, 25, 1)):
        res = qpik.ik(r, T, seed=k, max_iterations=ITERATIONS)
        assert res.status == "solved", (k, res)
        ep, eo = fk_errors(r, res.q, T)  # independent of the solver's own bookkeeping
        assert ep <= 1e-6 and eo <= 1e-5
        assert res.position_error == pytest.approx(ep, abs=1e-12)
        assert res.orientation_error == pytest.approx(eo, abs=1e-9)
        assert inside_limits(r, res.q)
        assert 1 <= res.iterations <= ITERATIONS and res.restarts >= 0 and res.time > 0


@pytest.mark.parametrize("name", ["panda", "ur5", "srs7"])
def test_the_orientation_tolerance_decides_when_position_is_met_first(name):
    """A loose position tolerance and a tight orientation one: the search goes on until
    the orientation is met (with tol_orientation = 1e3 the same runs stop at ~0.02 rad),
    checked by forward kinematics."""
    r = robot(name)
    for k, T in enumerate(random_targets(r, 10, 2)):
        res = qpik.ik(r, T, seed=k, tol_position=1e-2, tol_orientation=1e-6,
                      max_iterations=ITERATIONS)
        assert res.status == "solved", (k, res)
        ep, eo = fk_errors(r, res.q, T)
        assert ep <= 1e-2 and eo <= 1e-6
        assert res.orientation_error == pytest.approx(eo, abs=1e-9)


def test_other_joints_keep_q0_and_the_base_moves_when_it_must():
    """Baxter's right arm and head do not move its left hand: they keep q0's values."""
    r = robot("baxter")
    rng = np.random.default_rng(2)
    q0 = r.random_configuration(rng)
    T = r.frame_pose(r.random_configuration(rng))
    res = qpik.ik(r, T, q0=q0, time_budget=BIG)
    assert res.success
    others = [i for i, n in enumerate(r.joint_names) if not n.startswith("left_")]
    assert np.array_equal(res.q[others], q0[others])


@pytest.mark.parametrize("name", ["panda", "baxter", "kinova"])
def test_compiled_loop_equals_the_reference(name):
    r = robot(name)
    compiled, reference = IKSolver(r), IKSolver(r, engine="reference")
    assert (compiled.engine, reference.engine) == ("compiled", "reference")
    for k, T in enumerate(random_targets(r, 6, 3)):
        a = compiled.solve(T, seed=k, time_budget=BIG)
        b = reference.solve(T, seed=k, time_budget=BIG)
        assert (a.status, a.iterations, a.restarts) == (b.status, b.iterations, b.restarts)
        assert np.abs(a.q - b.q).max() < 1e-8


def test_same_seed_same_answer():
    r = robot("panda")
    T = random_targets(r, 1, 4)[0]
    far = np.where(r.home > 0, r.q_min, r.q_max) * 0.9  # far from the target: restarts
    a, b = (qpik.ik(r, T, q0=far, seed=7, time_budget=BIG) for _ in range(2))
    assert a.success and np.array_equal(a.q, b.q)
    assert (a.iterations, a.restarts) == (b.iterations, b.restarts)


def test_unreachable_target_gives_the_closest_pose_found():
    r = robot("panda")
    T = pin.SE3(np.eye(3), np.array([2.0, 0.0, 0.5]))  # 2 m: beyond the Panda's reach
    # an iteration budget, not the default 5 ms: the same search on any machine at any load
    # (the CI of a848330 got through fewer restarts in 5 ms and stopped 1.48 m away)
    res = qpik.ik(r, T, max_iterations=400)
    assert res.status == "unreachable" and res.budget == "iterations"
    assert inside_limits(r, res.q)
    ep, eo = fk_errors(r, res.q, T)
    assert res.position_error == pytest.approx(ep, abs=1e-12)
    assert res.distance == pytest.approx(np.hypot(ep, eo))
    # The closest point of the workspace is no nearer than the target's distance from the
    # first joint minus the chain's stretched length (a bound from the joint offsets) ...
    solver = r._ik_solver
    origin, length = solver._root
    assert ep >= np.linalg.norm(T.translation - origin) - length - 1e-9
    # ... and the search found a pose far nearer than home's (the arm stretches toward it).
    assert ep < 0.8 * fk_errors(r, r.home, T)[0]
    assert res.pose.translation[0] > 0.7


def test_a_tiny_budget_is_a_timeout_not_an_error():
    r = robot("srs7")
    T = random_targets(r, 1, 5)[0]
    res = qpik.ik(r, T, time_budget=1e-7)
    # A random target is never met in the one iteration that 0.1 µs allows.
    assert res.status == "timeout" and res.budget == "time"
    assert inside_limits(r, res.q) and np.isfinite(res.q).all()


def test_q0_outside_the_limits_starts_inside_them():
    r = robot("panda")
    q0 = r.q_max + 0.5
    res = qpik.ik(r, r.frame_pose(r.home), q0=q0, time_budget=BIG)
    assert res.success and inside_limits(r, res.q)


@pytest.mark.parametrize("bad, key", [
    (pin.SE3(np.eye(3), np.array([np.nan, 0.0, 0.0])), "target contains NaN"),
    (np.eye(3), "4x4"),
    ("pose", "pinocchio.SE3 or a 4x4"),
    (np.diag([1.0, 1.0, 2.0, 1.0]), "orthonormal"),
    (np.diag([1.0, 1.0, -1.0, 1.0]), "determinant"),
    (np.vstack([np.eye(4)[:3], [1.0, 0.0, 0.0, 1.0]]), "last row"),
])
def test_bad_targets_are_named_errors(bad, key):
    with pytest.raises((ValueError, TypeError), match=key):
        qpik.ik(robot("panda"), bad)


@pytest.mark.parametrize("kw, key", [
    ({"time_budget": 0.0}, "time_budget"), ({"time_budget": -1.0}, "time_budget"),
    ({"time_budget": float("nan")}, "time_budget"), ({"time_budget": float("inf")}, "time_budget"),
    ({"tol_position": 0.0}, "tol_position"), ({"tol_orientation": -1e-5}, "tol_orientation"),
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"q0": np.zeros(3)}, "q0"),
])
def test_bad_options_are_named_errors(kw, key):
    r = robot("panda")
    with pytest.raises(ValueError, match=key):
        qpik.ik(r, r.frame_pose(r.home), **kw)


def test_a_task_file_swings_the_elbow(tmp_path):
    """'Reach this pose with the elbow to the left' as a task file: the file's hand pose
    task takes the target, the elbow's side is asked for below it (and the other side
    from Python objects): the hand is on target in both, the elbows where they were
    asked to go."""
    r = robot("panda")
    f = tmp_path / "elbow_left.toml"
    f.write_text('robot = "panda"\ndt = 0.001\nduration = 1.0\n'
                 '[[levels]]\n[[levels.tasks]]\ntype = "pose"\ngain = 1000.0\n'
                 '[[levels]]\n[[levels.tasks]]\ntype = "elbow"\ngain = 10.0\nmask = [1]\n'
                 'target = { position = [0.0, 0.5, 0.0] }\n')
    elbow = r.task_frame_id(r.elbow)

    def elbow_y(q):
        r.update(q)
        return r.data.oMf[elbow].translation[1]

    for k, p in enumerate(([0.5, 0.0, 0.5], [0.4, 0.2, 0.3], [0.6, 0.1, 0.2])):
        T = pin.SE3(pin.rpy.rpyToMatrix(np.pi, 0.0, 0.0), np.array(p))
        left = IKSolver(r, tasks=f).solve(T, time_budget=BIG)
        right = qpik.ik(r, T, tasks=[ElbowTask(target=[0.0, -0.5, 0.0], mask=[1])],
                        time_budget=BIG)
        plain = qpik.ik(r, T, time_budget=BIG)
        for res in (left, right):
            assert res.success and inside_limits(r, res.q), k
            ep, eo = fk_errors(r, res.q, T)
            assert ep <= 1e-6 and eo <= 1e-5
        assert elbow_y(left.q) > elbow_y(plain.q) + 0.05 > elbow_y(right.q) + 0.1, k


def test_task_errors_name_the_task():
    r = robot("panda")
    from qpik.tasks import PositionTask

    with pytest.raises(ValueError, match="end effector"):
        qpik.ik(r, r.frame_pose(r.home), tasks=[PositionTask()])
    with pytest.raises(ValueError, match="priority"):
        qpik.ik(r, r.frame_pose(r.home), tasks=[(ElbowTask(), 0)])
    with pytest.raises(ValueError, match="is for robot 'srs7'"):
        qpik.ik(r, r.frame_pose(r.home), tasks="elbow_swing")
    with pytest.raises(ValueError, match=r"panda_table.toml has \[\[obstacles\]\]"):
        qpik.ik(r, r.frame_pose(r.home), tasks="panda_table")


def test_ik_batch_in_processes_equals_ik_in_order():
    r = robot("panda")
    targets = random_targets(r, 24, 6)
    batch = qpik.ik_batch(r, targets, processes=2, time_budget=BIG, seed=100)
    alone = [qpik.ik(r, T, seed=100 + k, time_budget=BIG) for k, T in enumerate(targets)]
    assert [b.status for b in batch] == ["solved"] * len(targets)
    for b, a, T in zip(batch, alone, targets, strict=True):
        assert np.array_equal(b.q, a.q)
        assert fk_errors(r, b.q, T)[0] <= 1e-6
    one = qpik.ik_batch(r, targets[:5], processes=1, time_budget=BIG, seed=100)
    assert all(np.array_equal(o.q, a.q) for o, a in zip(one, alone, strict=False))
    assert qpik.ik_batch(r, []) == []


def test_ik_batch_bad_input():
    r = robot("panda")
    T = r.frame_pose(r.home)
    with pytest.raises(ValueError, match=r"targets\[1\] contains NaN"):
        qpik.ik_batch(r, [T, np.full((4, 4), np.nan)])
    with pytest.raises(ValueError, match="processes"):
        qpik.ik_batch(r, [T], processes=0)
    with pytest.raises(TypeError, match="unknown options"):
        qpik.ik_batch(r, [T], budget=1.0)
    with pytest.raises(TypeError, match="task file"):
        qpik.ik_batch(r, [T], processes=2, tasks=[ElbowTask()])


def test_a_workers_error_reaches_the_caller_as_itself():
    """A task file that does not exist, found in the worker processes: the caller gets
    the TaskFileError naming it (qpik's errors survive pickling with their attributes;
    their own constructors once made the worker's answer unreadable)."""
    import pickle

    from qpik.errors import FrameNotFoundError, TaskFileError

    r = robot("panda")
    with pytest.raises(TaskFileError, match="no_such_tasks: file does not exist") as info:
        qpik.ik_batch(r, [r.frame_pose(r.home)] * 4, processes=2, tasks="no_such_tasks")
    assert info.value.path == "no_such_tasks"
    for error in (TaskFileError("a.toml", "levels[0].gain", "expected a number"),
                  FrameNotFoundError("hnad", ["hand", "elbow"], "panda")):
        back = pickle.loads(pickle.dumps(error))
        assert type(back) is type(error) and str(back) == str(error)
        assert back.__dict__ == error.__dict__


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ik_batch_on_a_local_ray_cluster(tmp_path):
    """A Ray head started here (token authentication, as Ray requires by default), the
    batch run on it by address, the cluster stopped after."""
    ray_cli = shutil.which("ray", path=os.path.dirname(sys.executable))
    if ray_cli is None:
        pytest.fail("Ray is not installed: pip install -e '.[cluster]' (the README's test "
                    "command installs it)")
    short = tempfile.mkdtemp(prefix="qray", dir="/tmp")  # Ray's sockets: < 108 bytes
    token = tmp_path / "token"
    token.write_text(secrets.token_hex(32))
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_TMPDIR": short}
    port = _free_port()
    start = [ray_cli, "start", "--head", "--num-cpus", "2", "--port", str(port),
             "--disable-usage-stats", "--include-dashboard", "false"]
    started = subprocess.run(start, env=env, capture_output=True, text=True, timeout=120)
    assert started.returncode == 0, started.stdout[-2000:] + started.stderr[-2000:]
    import ray

    old = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    try:
        r = robot("panda")
        targets = random_targets(r, 12, 7)
        res = qpik.ik_batch(r, targets, address=f"127.0.0.1:{port}", time_budget=BIG)
        alone = [qpik.ik(r, T, seed=k, time_budget=BIG) for k, T in enumerate(targets)]
        assert all(np.array_equal(a.q, b.q) for a, b in zip(res, alone, strict=True))
        assert all(x.success for x in res)
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = old
        subprocess.run([ray_cli, "stop", "--force"], env=env, capture_output=True,
                       timeout=120)
        shutil.rmtree(short, ignore_errors=True)


def test_ray_address_without_a_cluster_is_a_named_error():
    r = robot("panda")
    with pytest.raises(qpik.ClusterError, match="no Ray cluster"):
        qpik.ik_batch(r, [r.frame_pose(r.home)], address=f"127.0.0.1:{_free_port()}")


def test_reachability_map(tmp_path):
    r = robot("panda")
    rmap = reachability_map(r, resolution=0.4, orientations=4, processes=2,
                            max_iterations=300)
    origin, length = IKSolver(r)._root
    dist = np.linalg.norm(rmap.centres() - origin, axis=-1)
    assert not rmap.solved[dist > length].any()  # beyond the chain's stretch: never
    assert rmap.index[dist < 0.5].mean() > 0.8  # around the shoulder: mostly reached
    assert np.array_equal(rmap.index, rmap.solved.mean(axis=-1))
    assert not rmap.solved[~rmap.asked].any()
    out = tmp_path / "map.npz"
    rmap.save(out)
    back = ReachabilityMap.load(out)
    assert np.array_equal(back.solved, rmap.solved) and back.robot == "panda"
    with np.load(out) as f:
        assert np.array_equal(f["index"], rmap.index)
    z = plot_slice(rmap, tmp_path / "slice.png")
    assert (tmp_path / "slice.png").stat().st_size > 1000 and z in rmap.z
    reached = int((rmap.index > 0).sum())
    meshes = voxel_meshes(rmap)
    assert reached > 0
    assert sum(v.shape[0] for v, _, _ in meshes) == 8 * reached
    assert sum(f.shape[0] for _, f, _ in meshes) == 12 * reached


def test_cli_ik_json_and_text(capsys):
    assert main(["ik", "panda", "--position", "0.4", "0.1", "0.5", "--rpy-deg", "180", "0",
                 "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    r = robot("panda")
    T = pin.SE3(pin.rpy.rpyToMatrix(np.pi, 0.0, 0.0), np.array([0.4, 0.1, 0.5]))
    assert out["status"] == "solved"
    ep, eo = fk_errors(r, np.array(out["q"]), T)
    assert ep <= 1e-6 and eo <= 1e-5
    assert main(["ik", "panda", "--position", "3", "0", "0.5"]) == 1
    text = capsys.readouterr().out
    assert "status unreachable" in text and "closest pose found" in text
    assert main(["ik", "panda", "--position", "0.4", "0", "0.5", "--time-budget", "0"]) == 2
    assert "--time-budget must be" in capsys.readouterr().err  # the flag, not the argument


def test_cli_reach(tmp_path, capsys):
    out = tmp_path / "map.npz"
    assert main(["reach", "planar3r", "--out", str(out), "--resolution", "1.0",
                 "--orientations", "2", "--processes", "1", "--time-budget", "0.001", "--plot",
                 str(tmp_path / "s.png")]) == 0
    assert "IK problems" in capsys.readouterr().out
    assert ReachabilityMap.load(out).solved.shape[-1] == 2


def synthetic_map(r) -> ReachabilityMap:
    """A map of known content (no IK): cells within 0.5 m of the shoulder reached in
    every orientation, a shell out to 0.8 m in half of them."""
    axis = np.arange(-1.0, 1.01, 0.2)
    rmap = ReachabilityMap(r.name, r.end_effector, 0.2, axis, axis, axis + 0.4,
                           np.stack([np.eye(3)] * 2), np.zeros((11, 11, 11, 2), dtype=bool),
                           np.ones((11, 11, 11), dtype=bool))
    d = np.linalg.norm(rmap.centres() - [0.0, 0.0, 0.333], axis=-1)
    rmap.solved[d < 0.8, 0] = True
    rmap.solved[d < 0.5, 1] = True
    return rmap


@pytest.mark.browser
def test_reachability_voxels_are_drawn_in_meshcat(browser):
    from browser import screenshot
    from test_viz import wait_token

    from qpik.reach import show_voxels

    r = robot("panda")
    viewer = show_voxels(synthetic_map(r), r)
    try:
        page = browser.page()
        page.goto(viewer.url)
        wait_token(page, viewer.mark_ready())
        bands = page.evaluate("""() => Object.keys(viewer.scene_tree.children.meshcat
                                     .children.qpik.children.reachability.children)""")
        assert sorted(bands) == ["index_0.6", "index_1.0"]  # the 0.5 band and the full one
        shown = screenshot(page)
        viewer.vis["qpik/reachability"].set_property("visible", False)
        wait_token(page, viewer.mark_ready())
        hidden = screenshot(page)
        changed = np.abs(shown - hidden).max(axis=2) > 30
        assert changed.mean() > 0.05  # the voxels cover a good part of the view
    finally:
        viewer.close()

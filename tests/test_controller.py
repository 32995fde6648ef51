"""Issue 4: the controller — the chapter's problem, elbow self-motion, statuses, limits."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import robot
from helpers import run_cli

import qpik
from qpik.controller import Controller
from qpik.tasks import ElbowTask, PoseTask, PostureTask, SwivelTask
from qpik.trajectory import Sine

ROOT = Path(__file__).resolve().parent.parent


def test_priority_zero_is_the_chapters_problem(rng):
    r = robot("srs7")
    W = np.diag(rng.uniform(0.5, 3.0, 7))
    c = Controller(r, 1e-3, W=W, limits=False, solver="quadprog")
    target = r.frame_pose(r.home)
    target.translation += np.array([0.01, -0.02, 0.01])
    task = c.add_task(PoseTask(target=target, gain=5.0), priority=0)
    sol = c.solve(r.home)
    r.update(r.home)  # the task's own (J, ṗ) from the Python kinematics
    J, pdot = task.compute(r.home)
    np.testing.assert_allclose(sol.qdot, qpik.weighted_min_norm(J, pdot, W), atol=1e-9)
    assert sol.status == "optimal" and sol.residuals[0] < 1e-9


@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_elbow_swings_while_the_hand_holds(method):
    r = robot("srs7")
    c = Controller(r, 1e-3, method=method, solver="daqp")
    hand = c.add_task(PoseTask(gain=1000.0), 0)
    swivel = c.add_task(SwivelTask(gain=10.0).follow(Sine(np.radians(40), 0, 2.0)), 1)
    q = r.home.copy()
    T0 = r.frame_pose(q)
    angles = []
    for _ in range(1500):  # t = 0.5 s: +40 deg, t = 1.5 s: -40 deg
        q = c.step(q)
        T = r.frame_pose(q)
        assert np.linalg.norm(T.translation - T0.translation) < 1e-6
        angles.append(swivel.angle)
    assert np.ptp(angles) > np.radians(75)  # 80 deg asked, lag of the 10/s gain
    assert hand.target is not None and c.last.status == "optimal"


def test_both_methods_agree_step_by_step():
    """The QP path (every level through daqp: closed_form=False) against the null-space
    projections along a loop, on the reference engine."""
    r = robot("panda")
    qs = {}
    for method, options in (("qp", {"closed_form": False}), ("nullspace", {})):
        c = Controller(r, 1e-3, method=method, solver="daqp", engine="reference", **options)
        c.add_task(PoseTask(gain=100.0), 0)
        c.add_task(ElbowTask(gain=5.0).follow(Sine(0.1, 1, 1.0)), 1)
        q = r.home.copy()
        out = []
        for _ in range(300):
            sol = c.solve(q)
            if method == "qp":
                assert sol.solver == "daqp", sol.solver
            out.append(sol.qdot.copy())
            q = r.integrate(q, sol.qdot, c.dt)
            c.time += c.dt
        qs[method] = np.array(out)
    np.testing.assert_allclose(qs["qp"], qs["nullspace"], atol=1e-8)


def test_closed_form_off_is_a_reference_engine_check():
    c = Controller(robot("panda"), 1e-3, closed_form=False)
    c.add_task(PoseTask(gain=1.0), 0)
    assert c.engine == "reference" and "closed_form=False" in c.engine_reason
    with pytest.raises(ValueError, match="closed_form must be True or False"):
        qpik.solve_hierarchy([(np.eye(6, 7), np.zeros(6))], closed_form="no")


def test_unreachable_target_gives_a_status_and_bounded_velocity():
    r = robot("srs7")
    c = Controller(r, 1e-3, solver="daqp")
    far = r.frame_pose(r.home)
    far.translation += np.array([3.0, 0.0, 0.0])  # outside the workspace
    c.add_task(PoseTask(target=far, gain=50.0), 0)
    c.add_task(PostureTask(gain=1.0), 1)
    q = r.home.copy()
    statuses = set()
    for _ in range(2000):
        sol = c.solve(q)
        lo, up = qpik.joint_velocity_bounds(r, q, c.dt)
        assert np.all(sol.qdot >= lo - 1e-12) and np.all(sol.qdot <= up + 1e-12)
        assert np.all(np.isfinite(sol.qdot))
        statuses.add(sol.status)
        q = r.integrate(q, sol.qdot, c.dt)
    assert statuses <= {"scaled", "least_squares", "optimal", "singular"}
    assert statuses & {"scaled", "least_squares", "singular"}
    assert np.all(q >= r.q_min) and np.all(q <= r.q_max)


def test_failing_solver_is_a_status_not_a_crash(monkeypatch):
    from qpik import backends

    class Broken(backends.Backend):
        name = "daqp"

        def _solve(self, H, g, C, l, u, lb, ub):
            raise RuntimeError("boom")

    monkeypatch.setitem(backends._DIRECT, "daqp", Broken)
    monkeypatch.setattr("qpik.subspace.RECOVERY_SOLVERS", ())
    r = robot("srs7")
    c = Controller(r, 1e-3, solver="daqp", engine="reference")  # the Python backends
    far = r.frame_pose(r.home)
    far.translation += np.array([0.3, 0.0, 0.0])  # too fast for the bounds: the QP must run
    c.add_task(PoseTask(target=far, gain=20.0), 0)
    sol = c.solve(r.home)
    assert sol.status == "failed" and "boom" in sol.message
    lo, up = qpik.joint_velocity_bounds(r, r.home, c.dt)
    assert np.all(sol.qdot >= lo) and np.all(sol.qdot <= up)


def test_add_remove_and_retarget():
    r = robot("srs7")
    c = Controller(r, 1e-3, solver="daqp")
    with pytest.raises(ValueError, match="no task"):
        c.solve(r.home)
    pose = c.add_task(PoseTask(gain=10.0), 0)
    posture = c.add_task(PostureTask(gain=1.0), 1)
    assert len(c.levels) == 2
    c.remove_task(posture)
    assert len(c.levels) == 1
    T = r.frame_pose(r.home)
    T.translation += 0.01
    pose.set_target(T)
    sol = c.solve(r.home)
    assert np.linalg.norm(r.jacobian(r.home)[:3] @ sol.qdot - 10.0 * 0.01 * np.ones(3)) < 1e-9
    with pytest.raises(ValueError, match="not in this controller"):
        c.remove_task(posture)
    with pytest.raises(ValueError, match="weight"):
        c.add_task(PostureTask(), 1, weight=-1.0)
    with pytest.raises(ValueError, match="method"):
        Controller(r, 1e-3, method="pinv")


@pytest.mark.parametrize("name", ["elbow_swing", "panda_elbow"])
def test_shipped_demo_scenarios_meet_the_issue_targets(name):
    p = run_cli("run", str(ROOT / "tasks" / f"{name}.toml"), "--json")
    assert p.returncode == 0, p.stderr
    out = p.stdout
    m = json.loads(out)
    assert m["steps"] == 5000
    assert m["ee_position_drift_max_m"] <= 1e-6
    assert m["ee_orientation_drift_max_rad"] <= 1e-6
    assert m["elbow_travel_m"] >= 0.15
    assert m["joint_limit_violations"] == 0
    assert m["status_counts"] == {"optimal": 5000}

"""TSID's side of qpik's acceleration-level comparison: run by the Python of an environment
with ``tsid`` (see ``tsid_peer``).

Reads one JSON object on stdin: a URDF (its locked joints already fixed), a frame, gains
and weights, and a list of cases (q, v, the frame's target pose, the posture's reference).
For each case it builds TSID's InverseDynamicsFormulationAccForce on the fixed-base robot
with a TaskSE3Equality on the frame (world-aligned axes, K_p and K_d on all six
components) at ``pose_priority`` (0: a hard constraint, 1: a weighted cost) and a
TaskJointPosture at priority 1, and solves it with SolverHQuadProgFast. Prints
{"version", "cases": [{"status", "qdd", "tau", "qdd_exact", "tau_exact", "hessian_reg",
"us"}, ...]}: the solver's answer, and TSID's tasks (A q̈ = b as TSID computed them)
solved exactly by their KKT system, with τ from RNEA, without the Hessian
regularisation that the solver adds (measured off its QP, retrieveQPData). On a fixed
base TSID's QP is over q̈ alone; τ = M q̈ + h after it. ``us`` times computeProblemData
+ solve.

This file imports neither qpik nor anything beyond TSID's own environment but
urdf_file, next to it.
"""

import json
import sys
import time
from importlib import metadata

import numpy as np
from urdf_file import meshless_urdf  # (next to this file)


def _robot(tsid, urdf: str):
    with meshless_urdf(urdf) as path:  # dynamics only
        return tsid.RobotWrapper(path, [], False)  # no free flyer: the fixed base


def _exact(qp, tasks, n: int) -> tuple[np.ndarray, float]:
    """TSID's formulation solved exactly: min Σ w‖A q̈ − b‖² over the priority-1 tasks s.t.
    A q̈ = b for the priority-0 ones, each task's (A, b) as TSID computed it (its
    constraint after computeProblemData), by the KKT system; and the solver's Hessian
    regularisation ε, diag(H) less that of Σ w AᵀA."""
    H = np.zeros((n, n))
    g = np.zeros(n)
    rows, rhs = [], []
    for task, weight, priority in tasks:
        c = task.getConstraint()
        A, b = np.array(c.matrix), np.array(c.vector)
        if priority == 0:
            rows.append(A)
            rhs.append(b)
        else:
            H += weight * A.T @ A
            g -= weight * A.T @ b
    eps = float(np.median(np.diag(np.array(qp.H)) - np.diag(H)))
    CE = np.vstack(rows) if rows else np.zeros((0, n))
    m = CE.shape[0]
    K = np.block([[H, CE.T], [CE, np.zeros((m, m))]])
    x = np.linalg.solve(K, np.concatenate([-g, *rhs]))
    return x[:n], eps


def main() -> None:
    job = json.load(sys.stdin)
    import pinocchio as pin
    import tsid.tsid_pywrap as tsid  # (the 1.7.1 wheel's package __init__ is misplaced)

    robot = _robot(tsid, job["urdf"])
    n = robot.nv
    form = tsid.InverseDynamicsFormulationAccForce("qpik", robot, False)
    pose = tsid.TaskSE3Equality("pose", robot, job["frame"])
    pose.useLocalFrame(False)
    pose.setKp(job["kp"] * np.ones(6))
    pose.setKd(job["kd"] * np.ones(6))
    form.addMotionTask(pose, job["pose_weight"], job["pose_priority"], 0.0)
    posture = tsid.TaskJointPosture("posture", robot)
    posture.setKp(job["posture_kp"] * np.ones(robot.na))
    posture.setKd(job["posture_kd"] * np.ones(robot.na))
    form.addMotionTask(posture, job["posture_weight"], 1, 0.0)
    tasks = [(pose, job["pose_weight"], job["pose_priority"]),
             (posture, job["posture_weight"], 1)]
    solver = tsid.SolverHQuadProgFast("qp")
    solver.resize(form.nVar, form.nEq, form.nIn)
    out = []
    for case in job["cases"]:
        q, v = np.array(case["q"]), np.array(case["v"])
        pose.setReference(tsid.TrajectorySE3Constant(
            "target", pin.SE3(np.array(case["target"]))).computeNext())
        posture.setReference(tsid.TrajectoryEuclidianConstant(
            "reference", np.array(case["q_ref"])).computeNext())
        t0 = time.perf_counter()
        data = form.computeProblemData(0.0, q, v)
        sol = solver.solve(data)
        t1 = time.perf_counter()
        qdd_exact, eps = _exact(solver.retrieveQPData(data), tasks, n)
        tau_exact = pin.rnea(robot.model(), pin.Data(robot.model()), q, v, qdd_exact)
        out.append({"status": int(sol.status), "qdd": form.getAccelerations(sol).tolist(),
                    "tau": form.getActuatorForces(sol).tolist(),
                    "qdd_exact": qdd_exact.tolist(), "tau_exact": tau_exact.tolist(),
                    "hessian_reg": eps, "us": (t1 - t0) * 1e6})
    json.dump({"version": metadata.version("tsid"), "cases": out}, sys.stdout)


if __name__ == "__main__":
    main()

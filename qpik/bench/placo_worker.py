"""PlaCo's side of ``qpik bench``: run by the Python of an environment with ``placo``.

Reads one JSON object on stdin (see ``placo_peer.run``), replays the given configurations
and targets through PlaCo's KinematicsSolver — the flange's frame task (soft, position
and orientation weights 1), a joints task toward q0 (soft, ``posture_cost``²: PlaCo's
weights multiply the squared error, pink's costs are squared), joint and velocity limits,
the floating base that PlaCo always adds masked, its regularisation set to the peers'
1e-12 — and prints {"us": [...], "qdot": [[...], ...], "version": ...}. The timed call
is ``update_kinematics()`` + ``solve(False)`` at a configuration set from outside.

This file imports neither qpik nor anything beyond PlaCo's own environment but
urdf_file, next to it.
"""

import json
import sys
import time
from importlib import metadata

import numpy as np
from urdf_file import meshless_urdf  # (next to this file)


def spin(job: dict) -> None:
    """Keep the CPU busy for the job's ``warm_seconds`` before a timed loop (qpik's
    scenarios.WARM_SECONDS: this machine's CPU comes back slow from an idle wait)."""
    end = time.perf_counter() + job.get("warm_seconds", 0.0)
    while time.perf_counter() < end:
        pass


def kinematics_solver(placo, robot, dt: float):
    """PlaCo's KinematicsSolver as every kinematic row of the bench sets it: the floating
    base masked, joint and velocity limits, the time step, the peers' damping 1e-12."""
    solver = placo.KinematicsSolver(robot)
    solver.mask_fbase(True)
    solver.enable_joint_limits(True)
    solver.enable_velocity_limits(True)
    solver.dt = dt
    solver.problem.regularization = 1e-12
    return solver


def main() -> None:
    job = json.load(sys.stdin)
    import placo

    with meshless_urdf(job["urdf"]) as path:  # kinematics only
        robot = placo.RobotWrapper(path, placo.Flags.ignore_collisions)
    names = job["joints"]
    q0 = job["q0"]
    for name, v in zip(names, q0, strict=True):
        robot.set_joint(name, float(v))
    robot.update_kinematics()
    # Where each of qpik's joints sits in PlaCo's configuration (after its free flyer).
    index = [robot.model.joints[robot.model.getJointId(n)].idx_q for n in names]
    vindex = [robot.model.joints[robot.model.getJointId(n)].idx_v for n in names]

    if job.get("solver") == "dynamics":
        dynamics(placo, robot, job, index, vindex)
        return
    if job.get("mode") == "mechanism":
        mechanism(placo, robot, job, index)
        return
    solver = kinematics_solver(placo, robot, job["dt"])
    frame = solver.add_frame_task(job["frame"], np.array(job["targets"][0]))
    frame.configure("frame", "soft", 1.0, 1.0)
    posture = solver.add_joints_task()
    posture.set_joints({n: float(v) for n, v in zip(names, q0, strict=True)})
    posture.configure("posture", "soft", job["posture_cost"] ** 2)

    if job.get("mode") == "stream":
        stream(robot, solver, frame, job)
        return
    replay(robot, solver, frame, job, index, vindex)


def replay(robot, solver, frame, job: dict, index: list[int], vindex: list[int]) -> None:
    """Each given configuration set from outside the clock, then the timed
    ``update_kinematics()`` + ``solve(False)`` (and the target, with target_in_clock).
    Between steps the loop only sets the next configuration (made beforehand) and keeps
    the answer, as qpik's side of the binding replay only keeps its own."""
    states = []
    for q in job["q"]:
        state = robot.state.q.copy()
        state[index] = q
        states.append(state)
    targets = [np.array(T) for T in job["targets"]]
    us, dqs = [], []
    timed_target = job.get("target_in_clock", False)  # (a streaming loop's step)
    spin(job)
    for state, T in zip(states, targets, strict=True):
        robot.state.q = state
        if not timed_target:
            frame.T_world_frame = T
        t0 = time.perf_counter()
        if timed_target:
            frame.T_world_frame = T
        robot.update_kinematics()
        dq = solver.solve(False)
        t1 = time.perf_counter()
        us.append((t1 - t0) * 1e6)
        dqs.append(np.array(dq))  # (a copy, whatever the binding returns)
    qdot = [(dq[vindex] / job["dt"]).tolist() for dq in dqs]
    json.dump({"us": us, "qdot": qdot, "version": metadata.version("placo")}, sys.stdout)


def stream(robot, solver, frame, job: dict) -> None:
    """PlaCo's own closed loop on streamed targets (made beforehand): each timed step
    sets the frame task's target, updates the kinematics and solves, applying the
    step to its own configuration, the garbage collector on (qpik bench stream). Prints
    {"us": [...], "version": ...}."""
    own_loop(robot, solver, frame, "T_world_frame", [np.array(T) for T in job["targets"]],
             job=job)


def own_loop(robot, solver, task, attribute: str, targets: list, index: list[int] | None = None,
             job: dict | None = None) -> None:
    """PlaCo's closed loop: each timed step sets ``task.<attribute>`` to the next target,
    updates the kinematics and solves, applying the step. Prints {"us": [...], "version":
    ...}, with "q" after each step (in the job's joint order) where ``index`` is given."""
    us, qs = [], []
    spin(job or {})
    for x in targets:
        t0 = time.perf_counter()
        setattr(task, attribute, x)
        robot.update_kinematics()
        solver.solve(True)
        t1 = time.perf_counter()
        us.append((t1 - t0) * 1e6)
        if index is not None:
            qs.append(np.asarray(robot.state.q)[index].tolist())
    out = {"us": us, "version": metadata.version("placo")}
    if index is not None:
        out["q"] = qs
    json.dump(out, sys.stdout)


def mechanism(placo, robot, job: dict, index: list[int]) -> None:
    """PlaCo's recipe for a closed mechanism, on its own closed loop: the loop cut open in
    the URDF, each cut's two frames held together by a hard relative-position task (its
    target zero: frame_b's origin at frame_a's), the effector's position task soft
    (weight 1) on the streamed targets, joint and velocity limits, every joint a variable
    (the passive ones too), the floating base masked. Each timed step sets the target,
    updates the kinematics and solves, applying the step. Prints {"us": [...], "q":
    [[...], ...], "version": ...} (own_loop)."""
    solver = kinematics_solver(placo, robot, job["dt"])
    for a, b in job["closures"]:
        cut = solver.add_relative_position_task(a, b, np.zeros(3))
        cut.configure(f"{a}-{b}", "hard", 1.0)
    targets = [np.array(p) for p in job["targets"]]
    effector = solver.add_position_task(job["frame"], targets[0])
    effector.configure("effector", "soft", 1.0)
    own_loop(robot, solver, effector, "target_world", targets, index, job)


def dynamics(placo, robot, job: dict, index: list[int], vindex: list[int]) -> None:
    """PlaCo's DynamicsSolver on the bench's acceleration-level problem: the frame task
    (soft, weights 1, kp and kd) on a moving target, a joints task toward q0 (soft,
    weight posture_weight, the same gains), joint, velocity and torque limits, the
    floating base masked. Times ``update_kinematics()`` + ``solve(False)`` at each replayed
    (q, v); prints {"us", "qdd", "tau", "version"}."""
    names = job["joints"]
    solver = placo.DynamicsSolver(robot)
    solver.mask_fbase(True)
    solver.dt = job["dt"]
    solver.enable_joint_limits(True)
    solver.enable_velocity_limits(True)
    solver.enable_torque_limits(True)
    frame = solver.add_frame_task(job["frame"], np.array(job["targets"][0]))
    frame.configure("frame", "soft", 1.0, 1.0)
    for task in (frame.position(), frame.orientation()):
        task.kp, task.kd = job["kp"], job["kd"]
    posture = solver.add_joints_task()
    posture.set_joints({n: float(v) for n, v in zip(names, job["q0"], strict=True)})
    posture.configure("posture", "soft", job["posture_weight"])
    posture.kp, posture.kd = job["posture_kp"], job["posture_kd"]
    q_state, v_state = robot.state.q.copy(), robot.state.qd.copy()
    us, qdd, tau = [], [], []
    for q, v, T in zip(job["q"], job["v"], job["targets"], strict=True):
        q_state[index] = q
        v_state[vindex] = v
        robot.state.q, robot.state.qd = q_state, v_state
        frame.T_world_frame = np.array(T)
        t0 = time.perf_counter()
        robot.update_kinematics()
        res = solver.solve(False)
        t1 = time.perf_counter()
        us.append((t1 - t0) * 1e6)
        qdd.append(np.asarray(res.qdd)[vindex].tolist())
        tau.append(np.asarray(res.tau)[vindex].tolist())
    json.dump({"us": us, "qdd": qdd, "tau": tau, "version": metadata.version("placo")},
              sys.stdout)


if __name__ == "__main__":
    main()

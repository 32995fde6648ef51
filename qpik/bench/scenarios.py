"""The bench scenarios and their timing loops."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pinocchio as pin

from ..controller import Controller
from ..qp import VelocityQP, solve_velocity_qp
from ..robot import Robot, load_robot
from ..tasks import ElbowTask, PoseTask, PostureTask
from ..trajectory import Sine
from . import peers

DT = 1e-3


def _stats(us: list[float]) -> tuple[float, float]:
    a = np.asarray(us)
    return float(np.median(a)), float(np.percentile(a, 99))


def peer_controller(robot: Robot, q0: np.ndarray, target: pin.SE3, solver: str) -> Controller:
    """pink's/mink's problem in qpik terms: one level, the pose (log error, gain 1/dt so
    that ṗ = e/dt: the peers ask J Δq = e) and the posture (weight cost² = 1e-6), their
    Tikhonov damping 1e-12, and the same limits (gain 0.5)."""
    return _peer_problem(robot, q0, target, solver, peers.FRAME)


def peer(solvers: list[str], steps: int = 2000, warmup: int = 200) -> dict[str, Any]:
    """qpik, pink and mink step by step on the Panda (fingers locked), same q each step."""
    robot = load_robot("panda")
    q0 = robot.home.copy()
    target = peers.peer_target(robot, q0)
    missing = peers.missing()
    rows, ratios, diffs = [], {}, {}
    for solver in solvers:
        systems: dict[str, Any] = {"qpik": peer_controller(robot, q0, target, solver)}
        if not missing:
            systems["pink"] = peers.PinkPeer(robot, q0, target, DT)
            systems["mink"] = peers.MinkPeer(robot, q0, target, DT)
        options = peers.PEER_OPTIONS.get(solver, {})
        times: dict[str, list[float]] = {k: [] for k in systems}
        diff = {k: 0.0 for k in systems if k != "qpik"}
        q = q0.copy()
        qp = systems["qpik"]
        for k in range(warmup + steps):
            t0 = time.perf_counter()
            v = qp.solve(q).qdot
            t1 = time.perf_counter()
            if k >= warmup:
                times["qpik"].append((t1 - t0) * 1e6)
            for name, sys_ in systems.items():
                if name == "qpik":
                    continue
                t0 = time.perf_counter()
                vp = sys_.solve(q, solver, options)
                t1 = time.perf_counter()
                if k >= warmup:
                    times[name].append((t1 - t0) * 1e6)
                diff[name] = max(diff[name], float(np.abs(vp - v).max()))
            q = robot.integrate(q, v, DT)
            qp.time += DT
        for name, us in times.items():
            med, p99 = _stats(us)
            rows.append({"system": name, "solver": solver, "median_us": med, "p99_us": p99})
        for name, d in diff.items():
            diffs[f"{name}/{solver}"] = d
            if d <= 1e-6:
                ratios[f"qpik/{name}/{solver}"] = _stats(times["qpik"])[0] / _stats(times[name])[0]
    out = {"scenario": "peer", "robot": "panda", "steps": steps, "rows": rows,
           "ratios": ratios, "velocity_difference": diffs,
           "max_velocity_difference": max(diffs.values()) if diffs else None}
    if missing:
        out["missing"] = f"pip install -e '.[bench]' (missing: {', '.join(missing)})"
    return out


def seed_controller(robot: Robot, method: str, solver: str) -> Controller:
    W = np.array([2.0, 2.0, 1.5, 1.5, 1.0, 1.0, 1.0])
    c = Controller(robot, DT, W=W, solver=solver, method=method)
    c.add_task(PoseTask(gain=1000.0), 0)  # the hand: a hard equality
    c.add_task(ElbowTask(gain=10.0).follow(Sine(0.1, 1, 4.0)), 1)
    return c


def seed(solver: str = "daqp", steps: int = 2000, warmup: int = 200) -> dict[str, Any]:
    """The chapter's problem on the Panda, both methods, steps alternating between them."""
    robot = load_robot("panda")
    ctrls = {m: seed_controller(robot, m, solver) for m in ("qp", "nullspace")}
    qs = {m: robot.home.copy() for m in ctrls}
    times: dict[str, list[float]] = {m: [] for m in ctrls}
    for k in range(warmup + steps):
        for m, c in ctrls.items():
            t0 = time.perf_counter()
            sol = c.solve(qs[m])
            t1 = time.perf_counter()
            if k >= warmup:
                times[m].append((t1 - t0) * 1e6)
            qs[m] = robot.integrate(qs[m], sol.qdot, DT)
            c.time += DT
    rows = []
    for m, us in times.items():
        med, p99 = _stats(us)
        rows.append({"system": "qpik", "method": m, "solver": solver if m == "qp" else "-",
                     "median_us": med, "p99_us": p99})
    return {"scenario": "seed", "robot": "panda", "steps": steps, "rows": rows}


def chain_robot(n: int) -> Robot:
    """A serial chain of n revolute joints alternating z, y, 0.1 m apart."""
    model = pin.Model()
    parent = 0
    for i in range(n):
        axis = pin.JointModelRZ() if i % 2 == 0 else pin.JointModelRY()
        placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.1 if i else 0.0]))
        parent = model.addJoint(parent, axis, placement, f"j{i}",
                                np.full(1, 100.0), np.full(1, 3.0), np.full(1, -3.0),
                                np.full(1, 3.0))
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"link{i}", parent, pin.SE3.Identity(), pin.FrameType.BODY))
    model.addFrame(pin.Frame("tip", parent, pin.SE3(np.eye(3), np.array([0, 0, 0.1])),
                             pin.FrameType.OP_FRAME))
    home = np.tile([0.3, 0.5], n // 2 + 1)[:n]
    return Robot(name=f"chain{n}", model=model, end_effector="tip", home=home,
                 elbow=f"link{n // 2}")


def scale(solver: str = "daqp", steps: int = 500, warmup: int = 50) -> dict[str, Any]:
    """µs per step against n on the peer problem (pose + posture costs, limits), for qpik
    and pink, on serial chains of 7..56 joints and the dual-arm Baxter (15 DoF)."""
    robots = [chain_robot(n) for n in (7, 14, 28, 56)] + [load_robot("baxter")]
    have_pink = "pin-pink" not in peers.missing()
    rows = []
    for robot in robots:
        q0 = robot.home.copy()
        T = robot.frame_pose(q0)
        target = pin.SE3(T.rotation, T.translation + np.array([0.02, 0.0, 0.0]))
        systems: dict[str, Any] = {"qpik": _peer_problem(robot, q0, target, solver)}
        if have_pink:
            systems["pink"] = peers.PinkPeer(robot, q0, target, DT, frame=robot.end_effector)
        times: dict[str, list[float]] = {k: [] for k in systems}
        diff = 0.0
        q = q0.copy()
        for k in range(warmup + steps):
            t0 = time.perf_counter()
            v = systems["qpik"].solve(q).qdot
            t1 = time.perf_counter()
            if k >= warmup:
                times["qpik"].append((t1 - t0) * 1e6)
            if have_pink:
                t0 = time.perf_counter()
                vp = systems["pink"].solve(q, solver, {})
                if k >= warmup:
                    times["pink"].append((time.perf_counter() - t0) * 1e6)
                diff = max(diff, float(np.abs(vp - v).max()))
            q = robot.integrate(q, v, DT)
        for name, us in times.items():
            med, p99 = _stats(us)
            rows.append({"system": name, "robot": robot.name, "n": robot.nv, "solver": solver,
                         "median_us": med, "p99_us": p99,
                         **({"max_velocity_difference": diff} if name == "pink" else {})})
    exponents = {}
    for name in ("qpik", "pink"):
        chains = [r for r in rows if r["system"] == name and r["robot"].startswith("chain")]
        if len(chains) >= 2:
            exponents[name] = float(np.polyfit(np.log([r["n"] for r in chains]),
                                               np.log([r["median_us"] for r in chains]), 1)[0])
    return {"scenario": "scale", "rows": rows, "growth_exponent": exponents,
            "note": "exponent: slope of log(median µs) against log(n) over the chains; mink "
                    "is not run here (it needs an MJCF model of each synthetic chain)"}


def _peer_problem(robot: Robot, q0: np.ndarray, target: pin.SE3, solver: str,
                  frame: str | None = None) -> Controller:
    c = Controller(robot, DT, solver=solver, limit_gain=0.5, tikhonov=1e-12)
    c.add_task(PoseTask(frame or robot.end_effector, target=target, gain=1.0 / DT,
                        error="log"), 0, 1.0)
    c.add_task(PostureTask(q0, gain=1.0 / DT), 0, peers.POSTURE_COST**2)
    return c


def qp(solvers: list[str], calls: int = 300) -> dict[str, Any]:
    """The reusable VelocityQP against the one-shot solve_velocity_qp, 6 x 7 problems."""
    rng = np.random.default_rng(0)
    problems = []
    for _ in range(calls):
        J = rng.standard_normal((6, 7))
        A = rng.standard_normal((7, 7))
        problems.append((J, A @ A.T / 7 + 0.3 * np.eye(7), rng.standard_normal(6)))
    rows = []
    for solver in solvers:
        reusable = VelocityQP(7, 6, solver=solver)
        t_re, t_one = [], []
        for J, W, p in problems:
            t0 = time.perf_counter()
            reusable.solve(J, p, W, -100.0, 100.0)
            t1 = time.perf_counter()
            solve_velocity_qp(J, p, W, -100.0, 100.0, solver=solver)
            t2 = time.perf_counter()
            t_re.append((t1 - t0) * 1e6)
            t_one.append((t2 - t1) * 1e6)
        rows.append({"solver": solver, "reusable_median_us": _stats(t_re)[0],
                     "one_shot_median_us": _stats(t_one)[0]})
    return {"scenario": "qp", "rows": rows}

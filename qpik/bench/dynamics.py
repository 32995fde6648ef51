"""``qpik bench dynamics``: the cost of one acceleration-level step.

The problem (issue 17): the Panda's flange on a 10 cm circle (one turn per 1.2566 s,
0.5 m/s) set as its pose target at every step, plus a posture task toward home at
weight 1e-3 on the same level, K_p = 400, K_d = 40 on both, joint position, velocity and
torque limits, dt = 1 ms. The closed loop of qpik's compiled acceleration step is
recorded once — (q, v, target) at every step — and then replayed by each system:

- qpik compiled at acceleration level: the same weighted level (the row compared with
  PlaCo), and with strict priorities (the pose at priority 0, the posture at 1);
- qpik compiled at velocity level on the same tasks (gain 20, the pose's time constant);
- qpik's reference engine at acceleration level;
- PlaCo's ``DynamicsSolver`` in its own environment (``placo_peer.run_dynamics``): the
  frame task and a joints task, soft, with the same weights and gains, the same limits;
- TSID in its own (``tsid_peer``): the same two tasks weighted at priority 1, without
  limits; and its equivalence with qpik on random states (``tsid_peer.equivalence``).

Only the step is timed: ``Controller.step`` from Python, and the compiled step's own
C++ clock beside it; PlaCo's ``update_kinematics()`` + ``solve()``. PlaCo's formulation
is not qpik's (its tasks are weighted inside one QP over q̈, τ and contact forces, its
limits are its own), so its q̈ is reported against qpik's for information, not asserted.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pinocchio as pin

from ..controller import Controller
from ..robot import Robot, load_robot
from ..tasks import PoseTask, PostureTask
from . import peers

DT = 1e-3
RADIUS, PERIOD = 0.10, 1.2566370614359172
KP, KD = 400.0, 40.0
POSTURE_WEIGHT = 1e-3


def _target(T0: pin.SE3, t: float) -> pin.SE3:
    w = 2 * np.pi / PERIOD
    offset = RADIUS * np.array([0.0, np.cos(w * t) - 1.0, np.sin(w * t)])
    return pin.SE3(T0.rotation, T0.translation + offset)


def controller(robot: Robot, level: str, priorities: bool = False,
               engine: str = "compiled") -> Controller:
    c = Controller(robot, DT, level=level, engine=engine)
    pose = c.add_task(PoseTask(peers.FRAME, gain=np.sqrt(KP)))
    posture = c.add_task(PostureTask(gain=np.sqrt(KP)), 1 if priorities else 0,
                         weight=1.0 if priorities else POSTURE_WEIGHT)
    for task in (pose, posture):
        task.kp, task.kd = KP, KD
    return c


def _record(robot: Robot, n: int) -> tuple[list, list, list]:
    c = controller(robot, "acceleration")
    q, v = robot.home.copy(), np.zeros(robot.nv)
    T0 = robot.frame_pose(q, peers.FRAME)
    pose = c.levels[0][0]
    qs, vs, targets = [], [], []
    for k in range(n):
        T = _target(T0, k * DT)
        pose.target = T
        qs.append(q.copy())
        vs.append(v.copy())
        targets.append(T)
        q, v = c.step(q, v)
    return qs, vs, targets


def _time(c: Controller, qs, vs, targets, warmup: int) -> dict[str, Any]:
    """Replay: the pose target set outside the clock, the step timed."""
    pose = c.levels[0][0]
    acceleration = c.level == "acceleration"
    us, cpp, qdd = [], [], []
    for k, (q, v, T) in enumerate(zip(qs, vs, targets, strict=True)):
        pose.target = T
        c.time = k * DT
        if acceleration:
            t0 = time.perf_counter()
            c.step(q, v)
            t1 = time.perf_counter()
        else:
            t0 = time.perf_counter()
            c.step(q)
            t1 = time.perf_counter()
        if k >= warmup:
            us.append((t1 - t0) * 1e6)
            if c.engine == "compiled":
                cpp.append(c._compiled.core.timing.total * 1e6)
            if acceleration:
                qdd.append(c.last.qddot)
    row = {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
    if cpp:
        row["cpp_median_us"] = float(np.median(cpp))
    return row, np.asarray(qdd)


def dynamics(steps: int = 2000, warmup: int = 200, placo_python: str | None = None,
             tsid_python: str | None = None) -> dict[str, Any]:
    robot = load_robot("panda")
    qs, vs, targets = _record(robot, warmup + steps)
    rows = []
    reference_qdd = None
    for name, level, prio, engine in (
            ("qpik compiled, acceleration", "acceleration", False, "compiled"),
            ("qpik compiled, acceleration, priorities", "acceleration", True, "compiled"),
            ("qpik compiled, velocity", "velocity", False, "compiled"),
            ("qpik reference, acceleration", "acceleration", False, "reference")):
        c = controller(robot, level, prio, engine)
        row, qdd = _time(c, qs, vs, targets, warmup)
        if name == "qpik compiled, acceleration":
            reference_qdd = qdd
        elif engine == "reference":
            row["max_qdd_difference"] = float(np.abs(qdd - reference_qdd).max())
        rows.append({"system": name, **row})
    from . import placo_peer

    try:
        res = placo_peer.run_dynamics(
            placo_python, robot, peers.FRAME, qs, vs, [T.homogeneous for T in targets], DT,
            {"kp": KP, "kd": KD, "posture_kp": KP, "posture_kd": KD,
             "posture_weight": POSTURE_WEIGHT})
        us = res["us"][warmup:]
        rows.append({"system": "placo DynamicsSolver", "median_us": float(np.median(us)),
                     "p99_us": float(np.percentile(us, 99)), "version": res["version"],
                     "max_qdd_difference": float(np.abs(np.asarray(res["qdd"][warmup:])
                                                        - reference_qdd).max())})
    except placo_peer.PlacoUnavailable as exc:
        rows.append({"system": "placo DynamicsSolver", "skipped": str(exc)})
    out = {"scenario": "dynamics", "robot": "panda", "steps": steps, "dt": DT, "rows": rows}
    from . import tsid_peer

    try:
        cases = [{"q": q.tolist(), "v": v.tolist(), "target": T.homogeneous.tolist(),
                  "q_ref": robot.home.tolist()} for q, v, T in zip(qs, vs, targets, strict=True)]
        res = tsid_peer.run(tsid_python, robot, cases, pose_priority=1,
                            posture_weight=POSTURE_WEIGHT, frame=peers.FRAME, gains=(KP, KD))
        us = [c["us"] for c in res["cases"][warmup:]]
        qdd = np.array([c["qdd"] for c in res["cases"][warmup:]])
        rows.append({"system": f"tsid {res['version']} (no limits)",
                     "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
                     "max_qdd_difference": float(np.abs(qdd - reference_qdd).max())})
        out["tsid"] = tsid_peer.equivalence(tsid_python)
    except tsid_peer.TsidUnavailable as exc:
        rows.append({"system": "tsid", "skipped": str(exc)})
    return out


def print_dynamics(res: dict[str, Any]) -> None:
    print("\ndynamics scenario (Panda flange on a 10 cm circle at 0.5 m/s, posture at 1e-3, "
          "kp 400, kd 40, joint/velocity/torque limits; dt 1 ms)")
    for row in res["rows"]:
        if "skipped" in row:
            print(f"  {row['system']:42s} {row['skipped']}")
            continue
        cpp = f"   C++ {row['cpp_median_us']:6.2f} µs" if "cpp_median_us" in row else ""
        diff = (f"   max |Δq̈| vs qpik compiled {row['max_qdd_difference']:.1e}"
                if "max_qdd_difference" in row else "")
        print(f"  {row['system']:42s} median {row['median_us']:7.2f} µs   p99 "
              f"{row['p99_us']:7.2f} µs{cpp}{diff}")
    if "tsid" in res:
        from .tsid_peer import print_equivalence

        print_equivalence(res["tsid"])

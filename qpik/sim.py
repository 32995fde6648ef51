"""``qpik sim``: a task file's controller driving the MuJoCo plant (:mod:`qpik.plant`).

Velocity mode: the controller runs as in ``qpik run`` — its own configuration q_r
integrated from its joint velocities, the kinematic reference — and a joint PD turns
(q_r, q̇_r) into torques on the plant, computed-torque style so that every joint
answers alike whatever its inertia:

    τ = M(q) (q̈_r + K_p (q_r ⊖ q) + K_d (q̇_r − q̇)) + h(q, q̇)      (Pinocchio's RNEA)

with q̈_r the change of the commanded q̇_r over a period, K_p = 400 s⁻², K_d = 40 s⁻¹
(20 rad/s, critically damped).

Acceleration mode: the controller runs at ``level="acceleration"`` on the plant's own
state (q, q̇) and its torques τ = M q̈ + h go to the motors: no joint PD, the task-space
PD of :mod:`qpik.acceleration` closes the loop.

What the plant does is measured on its own state: the level-0 frame tasks' position
error against their targets at each step (``tracking_error_max``, ``tracking_error_rms``,
m), every task's largest error (``task_errors_max``: m, or rad for orientations and
swivel angles), the steps on which a joint is outside its position or velocity limits
(``limit_violations``) and the share of steps on which a motor saturated
(``torque_saturation_fraction``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin

from .plant import MujocoPlant
from .taskfile import Scenario
from .tasks.frame import _FrameTask

KP = 400.0
KD = 40.0
MODES = ("velocity", "acceleration")


def simulate(scenario: Scenario, mode: str = "velocity", latency_steps: int = 0,
             friction: Any = 0.0, torque_limits: bool = True, steps: int | None = None,
             engine: str | None = None, record: Any = None) -> dict[str, Any]:
    """Run ``scenario`` on the plant for ``steps`` control periods (default: its
    duration) and return the report's metrics. ``record(t, q, v, tau, errors)``, when
    given, is called after every step with the plant's state."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    n = scenario.steps if steps is None else int(steps)
    if n < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    robot = scenario.robot
    c = scenario.controller(engine=engine, level=mode, torque_limits=torque_limits)
    plant = MujocoPlant(robot, scenario.dt, latency_steps, friction, torque_limits)
    model, data = robot.model, robot.model.createData()
    q_ref, qdot_ref = scenario.q0.copy(), np.zeros(robot.nv)
    plant.reset(q_ref, np.zeros(robot.nv))
    first = [t for t in c.levels[0] if isinstance(t, _FrameTask)]
    watch = [t for level in c.levels for t in level]
    errors, violations = [], 0
    worst_task = {t.name: 0.0 for t in watch}
    dt = scenario.dt
    for _ in range(n):
        q, v = plant.state()
        if mode == "acceleration":  # the hierarchy in q̈ on the plant's state, τ = M q̈ + h
            c.step(q, v)
            tau = c.last.tau
        else:  # the kinematic reference tracked by a computed-torque joint PD
            q_next = c.step(q_ref)
            qdot = c.last.qdot
            a = (qdot - qdot_ref) / dt + KP * pin.difference(model, q, q_next) + \
                KD * (qdot - v)
            tau = pin.rnea(model, data, q, v, a)
            q_ref, qdot_ref = q_next, qdot
        plant.apply(tau)
        plant.step()
        q, v = plant.state()
        if np.any(q < robot.q_min - 1e-9) or np.any(q > robot.q_max + 1e-9) or \
                np.any(np.abs(v) > robot.v_max + 1e-9):
            violations += 1
        now = _task_errors(robot, q, c.time, watch)
        for name, e in now.items():
            worst_task[name] = max(worst_task[name], e)
        errors.append(max((now[t.name] for t in first), default=0.0))
        if record is not None:
            record(c.time, q, v, tau, now)
    e = np.asarray(errors)
    return {"file": str(scenario.path), "robot": robot.name, "mode": mode, "steps": n,
            "dt": scenario.dt, "latency_steps": plant.latency_steps,
            "friction": plant.friction.tolist(), "torque_limits": plant.tau_max is not None,
            "engine": c.engine, "tracking_error_max": float(e.max()),
            "tracking_error_rms": float(math.sqrt(float(np.mean(e * e)))),
            "limit_violations": violations,
            "torque_saturation_fraction": plant.saturated_steps / n,
            "task_errors_max": worst_task}


def _task_errors(robot, q: np.ndarray, t: float, tasks) -> dict[str, float]:
    """Each task's distance from its reference at the plant's q and time t: a frame
    task's position error (m; an orientation task's angle, rad), a swivel task's angle
    (rad), any other task's error norm."""
    robot.update(q)
    out = {}
    for task in tasks:
        task.set_time(t)
        if isinstance(task, _FrameTask):
            pos, rot = task.deviation()
            out[task.name] = rot if task.rows.start >= 3 else pos
        else:
            task._evaluate(q)
            out[task.name] = float(np.linalg.norm(task.error(q)))
    return out

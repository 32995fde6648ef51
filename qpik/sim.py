"""``qpik sim``: a task file's controller driving the MuJoCo plant (:mod:`qpik.plant`).

Velocity mode: the controller runs as in ``qpik run`` — its own configuration q_r
integrated from its joint velocities, the kinematic reference — and a joint PD turns
(q_r, q̇_r) into torques on the plant, computed-torque style so that every joint
answers alike whatever its inertia:

    τ = M(q) (K_p (q_r ⊖ q) + K_d (q̇_r − q̇)) + h(q, q̇)        (Pinocchio's RNEA)

with K_p = 400 s⁻², K_d = 40 s⁻¹ (20 rad/s, critically damped). What the plant does is
measured on its own state: the level-0 frame tasks' position error against their
targets at each step (``tracking_error_max``, ``tracking_error_rms``, m), the steps on
which a joint is outside its position or velocity limits (``limit_violations``) and the
share of steps on which a motor saturated (``torque_saturation_fraction``).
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
MODES = ("velocity",)


def simulate(scenario: Scenario, mode: str = "velocity", latency_steps: int = 0,
             friction: Any = 0.0, torque_limits: bool = True, steps: int | None = None,
             engine: str | None = None) -> dict[str, Any]:
    """Run ``scenario`` on the plant for ``steps`` control periods (default: its
    duration) and return the report's metrics."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    n = scenario.steps if steps is None else int(steps)
    if n < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    robot = scenario.robot
    c = scenario.controller(engine=engine)
    plant = MujocoPlant(robot, scenario.dt, latency_steps, friction, torque_limits)
    model, data = robot.model, robot.model.createData()
    q_ref = scenario.q0.copy()
    plant.reset(q_ref, np.zeros(robot.nv))
    frames = [t for t in c.levels[0] if isinstance(t, _FrameTask)]
    errors, violations = [], 0
    for _ in range(n):
        q_next = c.step(q_ref)
        qdot = c.last.qdot
        q, v = plant.state()
        a = KP * pin.difference(model, q, q_next) + KD * (qdot - v)
        plant.apply(pin.rnea(model, data, q, v, a))
        plant.step()
        q_ref = q_next
        q, v = plant.state()
        if np.any(q < robot.q_min - 1e-9) or np.any(q > robot.q_max + 1e-9) or \
                np.any(np.abs(v) > robot.v_max + 1e-9):
            violations += 1
        pin.forwardKinematics(model, robot.data, q)
        pin.updateFramePlacements(model, robot.data)
        worst = 0.0
        for task in frames:
            task.set_time(c.time)
            worst = max(worst, task.deviation()[0])
        errors.append(worst)
    e = np.asarray(errors)
    return {"file": str(scenario.path), "robot": robot.name, "mode": mode, "steps": n,
            "dt": scenario.dt, "latency_steps": plant.latency_steps,
            "friction": plant.friction.tolist(), "torque_limits": plant.tau_max is not None,
            "engine": c.engine, "tracking_error_max": float(e.max()),
            "tracking_error_rms": float(math.sqrt(float(np.mean(e * e)))),
            "limit_violations": violations,
            "torque_saturation_fraction": plant.saturated_steps / n}

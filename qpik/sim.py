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


class PlantLoop:
    """A task file's controller driving the plant, one control period per ``step()``:
    the body of :func:`simulate` and of the live view (``qpik sim FILE --viz``). After a
    step, ``q``, ``v`` and ``tau`` are the plant's state and the torque sent, ``errors``
    each task's error on that state (:func:`_task_errors`), ``tracking_error`` the
    level-0 frame tasks' worst position error (m)."""

    def __init__(self, scenario: Scenario, mode: str = "velocity", latency_steps: int = 0,
                 friction: Any = 0.0, torque_limits: bool = True,
                 engine: str | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.scenario, self.mode = scenario, mode
        robot = self.robot = scenario.robot
        self.controller = c = scenario.controller(engine=engine, level=mode,
                                                  torque_limits=torque_limits)
        self.plant = MujocoPlant(robot, scenario.dt, latency_steps, friction, torque_limits)
        self._data = robot.model.createData()
        self._q_ref, self._qdot_ref = scenario.q0.copy(), np.zeros(robot.nv)
        self.plant.reset(self._q_ref, np.zeros(robot.nv))
        self.q, self.v = self.plant.state()
        self.tau = np.zeros(robot.nv)
        self._first = [t for t in c.levels[0] if isinstance(t, _FrameTask)]
        self._watch = [t for level in c.levels for t in level]
        self.errors = {t.name: 0.0 for t in self._watch}
        self.worst = dict(self.errors)
        self.tracking_error = 0.0
        self._squares, self.steps, self.violations = 0.0, 0, 0
        self.tracking_error_max = 0.0

    def step(self) -> None:
        c, model, dt = self.controller, self.robot.model, self.scenario.dt
        q, v = self.q, self.v
        if self.mode == "acceleration":  # the hierarchy in q̈ on the plant's state
            c.step(q, v)
            self.tau = c.last.tau
        else:  # the kinematic reference tracked by a computed-torque joint PD
            q_next = c.step(self._q_ref)
            qdot = c.last.qdot
            a = (qdot - self._qdot_ref) / dt + KP * pin.difference(model, q, q_next) + \
                KD * (qdot - v)
            self.tau = pin.rnea(model, self._data, q, v, a)
            self._q_ref, self._qdot_ref = q_next, qdot
        self.plant.apply(self.tau)
        self.plant.step()
        self.q, self.v = q, v = self.plant.state()
        r = self.robot
        if np.any(q < r.q_min - 1e-9) or np.any(q > r.q_max + 1e-9) or \
                np.any(np.abs(v) > r.v_max + 1e-9):
            self.violations += 1
        self.errors = _task_errors(r, q, c.time, self._watch)
        for name, e in self.errors.items():
            self.worst[name] = max(self.worst[name], e)
        self.tracking_error = max((self.errors[t.name] for t in self._first), default=0.0)
        self.tracking_error_max = max(self.tracking_error_max, self.tracking_error)
        self._squares += self.tracking_error**2
        self.steps += 1

    def torque_share(self) -> float:
        """max |τ_i| / τ_max,i of the last torque sent (nan without torque limits)."""
        if self.plant.tau_max is None:
            return float("nan")
        return float(np.max(np.abs(self.tau) / self.plant.tau_max))

    def report(self) -> dict[str, Any]:
        sc, plant, n = self.scenario, self.plant, max(self.steps, 1)
        return {"file": str(sc.path), "robot": self.robot.name, "mode": self.mode,
                "steps": self.steps, "dt": sc.dt, "latency_steps": plant.latency_steps,
                "friction": plant.friction.tolist(),
                "torque_limits": plant.tau_max is not None, "engine": self.controller.engine,
                "tracking_error_max": self.tracking_error_max,
                "tracking_error_rms": math.sqrt(self._squares / n),
                "limit_violations": self.violations,
                "torque_saturation_fraction": plant.saturated_steps / n,
                "task_errors_max": dict(self.worst)}


def simulate(scenario: Scenario, mode: str = "velocity", latency_steps: int = 0,
             friction: Any = 0.0, torque_limits: bool = True, steps: int | None = None,
             engine: str | None = None) -> dict[str, Any]:
    """Run ``scenario`` on the plant for ``steps`` control periods (default: its
    duration) and return the report's metrics."""
    n = scenario.steps if steps is None else int(steps)
    if n < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    loop = PlantLoop(scenario, mode, latency_steps, friction, torque_limits, engine)
    for _ in range(n):
        loop.step()
    return loop.report()


def report_lines(m: dict[str, Any], description: str = "") -> list[str]:
    """The report as ``qpik sim`` prints it."""
    how = "joint PD" if m["mode"] == "velocity" else "torques τ = M q̈ + h"
    worst = ", ".join(f"{name} {e:.3g}" for name, e in m["task_errors_max"].items())
    return [f"{m['file']}: {description}",
            f"  MuJoCo plant, {m['mode']} mode ({how}), {m['steps']} steps of "
            f"{m['dt'] * 1e3:g} ms, latency {m['latency_steps']} steps, friction "
            f"{max(m['friction']):g} N·m, torque limits {'on' if m['torque_limits'] else 'off'}",
            f"  tracking error max {m['tracking_error_max'] * 1e3:.3f} mm, rms "
            f"{m['tracking_error_rms'] * 1e3:.3f} mm",
            f"  limit violations {m['limit_violations']} steps; torque saturated on "
            f"{100 * m['torque_saturation_fraction']:.1f}% of the steps",
            f"  largest error of each task (m; rad for angles): {worst}"]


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

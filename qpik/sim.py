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

The plant loop keeps the plant inside its limits where the robot can (issue 28). In
velocity mode the PD is a velocity loop, a = q̈_r + K_d (q̇_d − q̇) with
q̇_d = q̇_r + (K_p/K_d)(q_r ⊖ q) (the same PD while q̇_d is inside the joint velocity
bounds at the plant's q, :func:`qpik.joint_velocity_bounds`), and q̇_d is clipped to
them, as is the velocity q̇ + a·dt the step leads to: a plant behind its reference
catches up at its joints' speed limits, not beyond them, and brakes before its position
limits. Its acceleration is scaled down, its
direction kept, where its torque would exceed the effort limits (``pd_scaled_steps``),
rather than clipped joint by joint by the motors: a reference that jumps (a collision
damper engaging) asks the PD for thousands of rad/s².

What the plant does is measured on its own state: the level-0 frame tasks' position
error against their targets at each step (``tracking_error_max``, ``tracking_error_rms``,
m), every task's largest error (``task_errors_max``: m, or rad for orientations and
swivel angles), the steps on which a joint is outside its position or velocity limits
by more than ``LIMIT_TOLERANCE`` (``limit_violations``, with the worst excess in
``limit_excess_max``), the share of steps on which a motor saturated
(``torque_saturation_fraction``) and the largest commanded torque's share of its limit
(``torque_share_max``). ``warnings`` lists what is known at start to keep the plant from
doing what the controller asks: a latency that the gains cannot be stable with, a joint
whose motor cannot hold it against gravity at q0, a joint whose acceleration bound caps
its torque below its friction.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin

from .acceleration import delayed_spectral_radius, max_stable_latency
from .checks import Array
from .limits import velocity_bounds
from .plant import MujocoPlant
from .taskfile import Scenario
from .tasks.frame import _FrameTask

KP = 400.0
KD = 40.0
MODES = ("velocity", "acceleration")
#: A joint counts as outside its limits beyond q_min − 1e-4 rad / q_max + 1e-4 rad, or
#: |q̇| > (1 + 1e-3)·v_max: what a plant tracking its reference at its limits overshoots
#: by in a step is not a violation.
LIMIT_TOLERANCE = {"position_rad": 1e-4, "velocity_share": 1e-3}


class PlantLoop:
    """A task file's controller driving the plant, one control period per ``step()``:
    the body of :func:`simulate` and of the live view (``qpik sim FILE --viz``). After a
    step, ``q``, ``v`` and ``tau`` are the plant's state and the torque sent, ``errors``
    each task's error on that state (:func:`_task_errors`), ``tracking_error`` the
    level-0 frame tasks' worst position error (m)."""

    def __init__(self, scenario: Scenario, mode: str = "velocity", latency_steps: int = 0,
                 friction: Any = 0.0, torque_limits: bool = True,
                 engine: str | None = None, plant: MujocoPlant | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.scenario, self.mode = scenario, mode
        robot = self.robot = scenario.robot
        if plant is None:
            plant = MujocoPlant(robot, scenario.dt, latency_steps, friction, torque_limits)
        elif not math.isclose(plant.dt, scenario.dt, rel_tol=1e-12):
            raise ValueError(f"plant: its period dt = {plant.dt:g} s is not the controller's "
                             f"{scenario.dt:g} s; a controller must run at its plant's "
                             "period (a 1 ms controller on a 10 ms plant diverges)")
        self.plant = plant
        self._data = robot.model.createData()
        self.warnings: list[str] = []
        self.accel_max = scenario.limits["accel_max"]
        self.controller = c = scenario.controller(engine=engine, level=mode,
                                                  torque_limits=torque_limits)
        self._check_start(c)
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
        self.pd_scaled_steps, self.stalled_steps = 0, 0
        self.torque_share_max = 0.0
        self.excess = {kind: {"joint": "", "excess": 0.0} for kind in ("position", "velocity")}

    def _check_start(self, c) -> None:
        """The warnings known before the first step (see the module doc)."""
        dt, k = self.scenario.dt, self.plant.latency_steps
        if self.mode == "velocity":
            loops = [("the joint PD", KP, KD)]
        else:
            loops = [(t.name, t.kd * t.gain if t.asks_velocity else t.kp, t.kd)
                     for level in c.levels for t in level]
        self._check_gravity()
        for name, kp, kd in loops:
            if k and delayed_spectral_radius(kp, kd, dt, k) >= 1.0:
                self.warnings.append(
                    f"{name}: kp = {kp:g}, kd = {kd:g} cannot be stable with a latency of "
                    f"{k} steps of {dt:g} s (at most {max_stable_latency(kp, kd, dt)} "
                    "steps): lower the gains or the latency")
        friction, accel = self.plant.friction, self.accel_max
        if self.mode == "acceleration" and accel is not None and np.any(friction > 0):
            M = np.diag(pin.crba(self.robot.model, self._data, self.scenario.q0))
            capped = [f"{self.robot.velocity_names[i]} (a_max·M_ii = {accel[i] * M[i]:.3g} "
                      f"< {friction[i]:g} N·m)" for i in range(self.robot.nv)
                      if accel[i] * M[i] < friction[i]]
            if capped:
                self.warnings.append("accel_max caps the torque below the friction of "
                                     + ", ".join(capped) + ": those joints cannot move; "
                                     "raise limits.accel_max or lower the friction")

    def _check_gravity(self) -> None:
        """A warning naming the joints whose motors cannot hold the robot at q0."""
        r, tau_max = self.robot, self.plant.tau_max
        if tau_max is None:
            return
        g = pin.computeGeneralizedGravity(r.model, self._data, self.scenario.q0)
        weak = [f"{r.velocity_names[i]} (|g| = {abs(g[i]):.3g} > {tau_max[i]:.3g} N·m)"
                for i in range(r.nv) if abs(g[i]) > tau_max[i]]
        if weak:
            self.warnings.append("the motors cannot hold the robot against gravity at its "
                                 "start: " + ", ".join(weak) + " (a real arm may have "
                                 "springs the URDF does not model); its torques will "
                                 "saturate (or run with --no-torque-limits)")

    def step(self) -> None:
        c, model, dt = self.controller, self.robot.model, self.scenario.dt
        q, v = self.q, self.v
        if self.mode == "acceleration":  # the hierarchy in q̈ on the plant's state
            c.step(q, v)
            self.tau = c.last.tau
        else:  # the kinematic reference tracked by a computed-torque joint PD
            q_next = c.step(self._q_ref)
            qdot = c.last.qdot
            r = self.robot
            lo, up = velocity_bounds(q[r.tangent_index], r.tangent_q_min, r.tangent_q_max,
                                     r.v_max, dt)
            wanted = qdot + (KP / KD) * pin.difference(model, q, q_next)
            a = (qdot - self._qdot_ref) / dt + KD * (np.clip(wanted, lo, up) - v)
            # and q̇ + a·dt within them too: a feedforward of a jumping reference does not
            # carry the plant past its limits
            a = np.clip(a, (lo - v) / dt, (up - v) / dt)
            self.tau = self._pd_torque(q, v, a)
            self._q_ref, self._qdot_ref = q_next, qdot
        self.stalled_steps += c.last.status == "stalled"
        tau_max = self.plant.tau_max
        if tau_max is not None:
            self.torque_share_max = max(self.torque_share_max,
                                        float(np.max(np.abs(self.tau) / tau_max)))
        self.plant.apply(self.tau)
        self.plant.step()
        self.q, self.v = q, v = self.plant.state()
        self._count_violations(q, v)
        r = self.robot
        self.errors = _task_errors(r, q, c.time, self._watch)
        for name, e in self.errors.items():
            self.worst[name] = max(self.worst[name], e)
        self.tracking_error = max((self.errors[t.name] for t in self._first), default=0.0)
        self.tracking_error_max = max(self.tracking_error_max, self.tracking_error)
        self._squares += self.tracking_error**2
        self.steps += 1

    def _pd_torque(self, q: Array, v: Array, a: Array) -> Array:
        """τ = M a + h, with a scaled by the largest s <= 1 that keeps every |τ_i| within
        its effort (the direction of the PD's acceleration kept)."""
        model, data = self.robot.model, self._data
        h = pin.rnea(model, data, q, v, np.zeros(self.robot.nv))
        tau = pin.rnea(model, data, q, v, a)
        tau_max = self.plant.tau_max
        if tau_max is None or np.all(np.abs(tau) <= tau_max):
            return tau
        Ma = tau - h
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(Ma > 0, (tau_max - h) / Ma, np.where(Ma < 0, (-tau_max - h) / Ma,
                                                                   np.inf))
        s = float(np.clip(np.min(room), 0.0, 1.0))
        self.pd_scaled_steps += 1
        return np.clip(h + s * Ma, -tau_max, tau_max)

    def _count_violations(self, q: Array, v: Array) -> None:
        """A step outside the limits beyond LIMIT_TOLERANCE, and the worst excess of each
        kind so far (rad beyond a position limit, share of v_max beyond a velocity one)."""
        r, tol = self.robot, LIMIT_TOLERANCE
        beyond = {"position": np.maximum(r.q_min - q, q - r.q_max),
                  "velocity": np.abs(v) / r.v_max - 1.0}
        if (beyond["position"] > tol["position_rad"]).any() or \
                (beyond["velocity"] > tol["velocity_share"]).any():
            self.violations += 1
        for kind, x in beyond.items():
            i = int(np.argmax(x))
            if x[i] > self.excess[kind]["excess"]:
                self.excess[kind] = {"joint": r.velocity_names[i], "excess": float(x[i])}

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
                "limit_tolerance": dict(LIMIT_TOLERANCE),
                "limit_excess_max": {k: dict(e) for k, e in self.excess.items()},
                "torque_saturation_fraction": plant.saturated_steps / n,
                "torque_share_max": self.torque_share_max,
                "pd_scaled_steps": self.pd_scaled_steps,
                "stalled_steps": self.stalled_steps,
                "accel_max": None if self.accel_max is None else
                [float(a) for a in self.accel_max],
                "task_errors_max": dict(self.worst), "warnings": list(self.warnings)}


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
    pos, vel = m["limit_excess_max"]["position"], m["limit_excess_max"]["velocity"]
    worst = ", ".join(f"{name} {e:.3g}" for name, e in m["task_errors_max"].items())
    return [f"{m['file']}: {description}",
            f"  MuJoCo plant, {m['mode']} mode ({how}), {m['steps']} steps of "
            f"{m['dt'] * 1e3:g} ms, latency {m['latency_steps']} steps, friction "
            f"{max(m['friction']):g} N·m, torque limits {'on' if m['torque_limits'] else 'off'}",
            f"  tracking error max {m['tracking_error_max'] * 1e3:.3f} mm, rms "
            f"{m['tracking_error_rms'] * 1e3:.3f} mm",
            f"  limit violations {m['limit_violations']} steps (beyond "
            f"{m['limit_tolerance']['position_rad']:g} rad, "
            f"{m['limit_tolerance']['velocity_share']:.1%} of v_max; worst "
            f"{pos['excess']:.2g} rad{' at ' + pos['joint'] if pos['excess'] > 0 else ''}, "
            f"{vel['excess']:.2%} of v_max{' at ' + vel['joint'] if vel['excess'] > 0 else ''})",
            f"  torque saturated on {100 * m['torque_saturation_fraction']:.1f}% of the steps"
            + (f", largest {m['torque_share_max']:.2f} of its limit" if m["torque_limits"]
               else "")
            + (f"; PD scaled to the limits on {m['pd_scaled_steps']} steps"
               if m["torque_limits"] and m["mode"] == "velocity" else ""),
            f"  largest error of each task (m; rad for angles): {worst}"
            + (f"; stalled on {m['stalled_steps']} steps" if m["stalled_steps"] else "")]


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

"""Running a scenario and measuring what matters: hand drift, elbow travel, limits, timing."""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from . import engine
from .analysis import analyze
from .backends import default_solver
from .checks import Array
from .controller import Controller, Solution
from .robot import Robot
from .taskfile import Scenario
from .tasks import SwivelTask
from .tasks.base import Task
from .tasks.closure import ClosureTask
from .tasks.elbow import _reference, swivel_angle
from .tasks.frame import ContactTask, _FrameTask


@dataclass
class RunLog:
    """Per-step records for plots (arrays of length steps)."""

    t: list[float] = field(default_factory=list)
    qdot: list[np.ndarray] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    residuals: list[list[float]] = field(default_factory=list)
    swivel: list[float] = field(default_factory=list)
    manipulability: list[float] = field(default_factory=list)
    sigma_min: list[float] = field(default_factory=list)
    solve_us: list[float] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    alpha: list[float] = field(default_factory=list)


@dataclass
class RunReport:
    metrics: dict[str, Any]
    log: RunLog


class Monitor:
    """Measures a running controller step by step (shared by ``qpik run`` and the demo)."""

    def __init__(self, controller: Controller, record: bool = True) -> None:
        self.c = controller
        self.robot = controller.robot
        self.record = record
        self.log = RunLog()
        # the frames the top level holds: the first level with a task of the user's (a
        # closed mechanism's loop closures form a level above every task)
        top = next((lv for lv in controller.levels
                    if any(not isinstance(t, ClosureTask) for t in lv)), [])
        self.poses = [t for t in top if isinstance(t, _FrameTask)]
        self.pos_drift = 0.0
        self.rot_drift = 0.0
        self.last_pos_drift = 0.0
        self.status = Counter()
        self.residuals: list[list[float]] = []
        self.violations = 0
        self.elbow_travel = 0.0
        self._elbow_prev = None
        self._elbow_fid = self.robot.frame_id(self.robot.elbow) if self.robot.elbow else None
        # a limit violation: beyond a limit by more than round-off
        self._q_low, self._q_high = self.robot.q_min - 1e-12, self.robot.q_max + 1e-12
        self.steps = 0
        r = self.robot
        self._swivel_fids = None
        if r.shoulder and r.elbow and r.wrist:
            self._swivel_fids = [r.frame_id(f) for f in (r.shoulder, r.elbow, r.wrist)]
        self._swivel_task = next((t for lv in controller.levels for t in lv
                                  if isinstance(t, SwivelTask)), None)
        self._swivel_ref = None
        self.joint_travel = np.zeros(self.robot.nv)
        #: The first time each task was reported stalled (qpik.progress), and at the end.
        self.stalled_since: dict[str, float] = {}
        self.stalled_now: tuple[str, ...] = ()
        self.q_last: np.ndarray | None = None
        self.last_status = ""
        #: With collision avoidance: the smallest distance of any pair over the run (m)
        #: and its two names.
        self.min_distance, self.min_distance_pair = float("inf"), ()
        #: Contacts: the largest drift of a contact frame from its held pose (m); with a
        #: support polygon, the smallest distance of the centre of mass's projection
        #: inside its edges over the run (m; negative: outside).
        self.contacts = [t for lv in controller.levels for t in lv if isinstance(t, ContactTask)]
        self.contact_drift = 0.0
        self.com_margin = float("inf")

    def swivel(self) -> float:
        """The elbow's swivel angle (the swivel task's reference direction if there is one)."""
        if self._swivel_fids is None:
            return float("nan")
        s, e, w = (self.robot.data.oMf[f].translation for f in self._swivel_fids)
        if self._swivel_task is not None and self._swivel_task.ref is not None:
            self._swivel_ref = self._swivel_task.ref
        elif self._swivel_ref is None:
            self._swivel_ref = _reference((w - s) / np.linalg.norm(w - s))
        return swivel_angle(s, e, w, self._swivel_ref)

    def after_step(self, q_next: np.ndarray, sol: Solution) -> None:
        """Record the step that produced q_next with solution sol."""
        r = self.robot
        self.steps += 1
        self.status[sol.status] += 1
        self.residuals.append(sol.residuals)
        self.last_status = sol.status
        self.q_last = q_next
        self.stalled_now = sol.stalled
        for name in sol.stalled:
            self.stalled_since.setdefault(name, self.c.time)
        self.joint_travel += np.abs(sol.qdot) * self.c.dt
        if sol.min_distance < self.min_distance:
            self.min_distance, self.min_distance_pair = sol.min_distance, sol.min_distance_pair
        if (q_next < self._q_low).any() or (q_next > self._q_high).any():
            self.violations += 1
        J0 = None
        if self.record:
            J0 = self.c.level_jacobian(0)
        pin.forwardKinematics(r.model, r.data, q_next)
        pin.updateFramePlacements(r.model, r.data)
        worst = 0.0
        for task in self.poses:
            task.set_time(self.c.time)
            dp, dr = task.deviation()
            worst = max(worst, dp)
            self.pos_drift = max(self.pos_drift, dp)
            self.rot_drift = max(self.rot_drift, dr)
        self.last_pos_drift = worst
        for task in self.contacts:
            if task.target is not None:
                self.contact_drift = max(self.contact_drift, task.deviation()[0])
        for sp in self.c.support_polygons:
            if sp.A is not None:
                c = pin.centerOfMass(r.model, r.data, q_next)
                self.com_margin = min(self.com_margin, float(np.min(sp.b - sp.A @ c[:2])))
        if self._elbow_fid is not None:
            e = r.data.oMf[self._elbow_fid].translation.copy()
            if self._elbow_prev is not None:
                self.elbow_travel += math.dist(e, self._elbow_prev)
            self._elbow_prev = e
        if self.record:
            lg = self.log
            lg.t.append(self.c.time)
            lg.q.append(q_next.copy())
            lg.qdot.append(sol.qdot.copy())
            lg.residuals.append(list(sol.residuals))
            lg.swivel.append(self.swivel())
            a = analyze(J0)
            lg.manipulability.append(a.manipulability)
            lg.sigma_min.append(a.sigma_min)
            lg.solve_us.append(sol.timing["total"] * 1e6)
            lg.status.append(sol.status)
            lg.alpha.append(sol.alpha)

    def warnings(self) -> list[str]:
        """One line per task that stalled during the run (see :mod:`qpik.progress`)."""
        out = []
        for name, t in self.stalled_since.items():
            still = "and still is at the end" if name in self.stalled_now else \
                "and recovered later"
            out.append(f"warning: task {name!r} stalled at t = {t:.3f} s {still}: its error "
                       "stopped decreasing while the velocity bounds or a singular direction "
                       "block it (a target out of reach, or moving faster than the joints "
                       "can follow)")
        return out

    def level_residuals(self) -> list[dict[str, float]]:
        """Each level's residual ‖J_k qdot − ṗ_k‖ over the run, its median and maximum:
        what the level was asked for and not given at every step, where the final
        errors read one instant only."""
        if not self.residuals:
            return []
        r = np.asarray(self.residuals, dtype=float)
        return [{"median": float(np.median(r[:, k])), "max": float(r[:, k].max())}
                for k in range(r.shape[1])]

    def final_errors(self) -> dict[str, dict[str, float]]:
        """Each task's error at the last configuration, by task name (see
        :func:`task_errors`)."""
        if self.q_last is None:
            return {}
        c = self.c
        return task_errors(self.robot, [t for level in c.levels for t in level], self.q_last,
                           c.time)

    def final_distance(self) -> None:
        """Take the configuration the last step reached into ``min_distance`` too."""
        if self.q_last is None or not self.c.collision_groups:
            return
        self.robot.update(self.q_last)
        for group in self.c.collision_groups:
            group.distances(self.c.time)
            near = group.closest()
            if near is not None and near.distance < self.min_distance:
                self.min_distance, self.min_distance_pair = near.distance, near.names

    def metrics(self, solve_us: list[float]) -> dict[str, Any]:
        c = self.c
        collision = {}
        if c.collision_groups:
            self.final_distance()
            collision = {"min_distance": self.min_distance,
                         "min_distance_pair": list(self.min_distance_pair)}
        return {
            "robot": self.robot.name,
            "method": c.method,
            "solver": c.solver or default_solver() if c.engine == "reference" else
            engine.COMPILED_SOLVER,
            "engine": c.engine,
            "dt": c.dt,
            "steps": self.steps,
            # None where there is nothing to measure: no frame task at level 0 (a hand
            # whose level 0 holds a grasp's shape), no elbow
            "held_frames": [t.name for t in self.poses],
            "ee_position_drift_max_m": self.pos_drift if self.poses else None,
            "ee_orientation_drift_max_rad": self.rot_drift if self.poses else None,
            "elbow_travel_m": self.elbow_travel if self.robot.elbow else None,
            "joint_limit_violations": self.violations,
            "status_counts": dict(self.status),
            "final_status": self.last_status,
            "final_errors": self.final_errors(),
            "level_residuals": self.level_residuals(),
            "stalled_since_s": dict(self.stalled_since),
            "stalled_at_end": list(self.stalled_now),
            "joint_travel_rad": [round(float(v), 6) for v in self.joint_travel],
            "solve_us_median": float(np.median(solve_us)) if solve_us else None,
            "solve_us_p99": float(np.percentile(solve_us, 99)) if solve_us else None,
            **collision,
            **({"contact_drift_max_m": self.contact_drift} if self.contacts else {}),
            **({"com_margin_min_m": self.com_margin} if self.c.support_polygons else {}),
        }


def run_scenario(scenario: Scenario, steps: int | None = None, method: str | None = None,
                 solver: str | None = None, record: bool = True,
                 on_step: Callable[[int, np.ndarray, Solution, Monitor], None] | None = None,
                 engine: str | None = None) -> RunReport:
    """Run a scenario for ``steps`` (default: its duration) and measure it."""
    c = scenario.controller(method, solver, engine)
    n = scenario.steps if steps is None else int(steps)
    if n < 1:
        raise ValueError(f"steps must be >= 1, got {n}")
    mon = Monitor(c, record)
    q = scenario.q0.copy()
    solve_us = []
    for k in range(n):
        t0 = time.perf_counter()
        q = c.step(q)
        solve_us.append((time.perf_counter() - t0) * 1e6)
        sol = c.last
        mon.after_step(q, sol)
        if on_step is not None:
            on_step(k, q, sol, mon)
    metrics = mon.metrics(solve_us)
    metrics["scenario"] = str(scenario.path)
    metrics["warnings"] = mon.warnings()
    if record and mon.log.swivel and np.isfinite(mon.log.swivel[0]):
        sw = np.degrees(np.unwrap(mon.log.swivel))
        metrics["swivel_range_deg"] = [float(sw.min()), float(sw.max())]
    return RunReport(metrics, mon.log)


def task_errors(robot: Robot, tasks: Sequence[Task], q: Array, t: float
                ) -> dict[str, dict[str, float]]:
    """Each task's error at q and time t, by task name: ``error`` = ‖e‖ of its controlled
    components (task units: m and rad, rad for a posture, the gradient's norm for a
    null-space gradient task), and for frame tasks ``position_m`` / ``rotation_rad`` where
    it controls them. A repeated name gets a suffix (_2, _3, ...)."""
    robot.update(q)
    out: dict[str, dict[str, float]] = {}
    for task in tasks:
        task.set_time(t)
        task.compute(q)
        entry = {"error": float(np.linalg.norm(task.error(q)))}
        if isinstance(task, _FrameTask):
            comps = np.arange(6)[task.rows][task.mask]
            dp, dr = task.deviation()
            if (comps < 3).any():
                entry["position_m"] = dp
            if (comps >= 3).any():
                entry["rotation_rad"] = dr
        name, k = task.name, 1
        while name in out:  # API-built controllers may repeat a name
            k += 1
            name = f"{task.name}_{k}"
        out[name] = entry
    return out

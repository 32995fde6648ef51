"""The redundancy-resolution controller: robot + prioritised tasks + joint limits.

Each step: update the kinematics once, let every task write its (J, ṗ) into buffers
allocated when it was added, stack them per priority level (rows scaled by √weight,
so tasks of one level are combined by weighted least squares), compute the joint
velocity bounds of :func:`qpik.joint_velocity_bounds`, and hand the levels to a
reusable :class:`qpik.hierarchy.Hierarchy`. Infeasible targets and solver failures
are statuses on the :class:`Solution`, never exceptions.

Two engines run that step: the compiled one (``qpik/_core``, C++, see
:mod:`qpik.engine`) and this module's Python reference, which computes the same
mathematics readably. ``engine="auto"`` runs the compiled step whenever every task is
built in; ``controller.engine`` says which one runs and ``controller.engine_reason``
why.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import acceleration as acc_mod
from . import checks
from . import engine as engine_mod
from . import stepper as stepper_mod
from .checks import Array
from .collision import D_I, D_S, XI, CollisionAvoidance
from .engine import ENGINES, CompiledStep
from .errors import ObstacleError
from .hierarchy import DEFAULTS, METHODS, Hierarchy, HierarchyResult
from .limits import DEFAULT_GAIN, velocity_bounds
from .progress import STALLED, StallMonitor, level_norms
from .robot import Robot
from .solution import Solution
from .support import SupportPolygon
from .tasks.base import Task, damped_tasks
from .tasks.closure import ClosureTask

#: Keywords of Controller() besides the QP backend's settings.
_CONTROLLER_KEYWORDS = ("robot", "dt", "W", "solver", "limits", "method", "limit_gain",
                        "margin", "fallback", "engine", "accel_max", "curvature",
                        "level", "torque_limits", "null_damping", "closed_form",
                        *engine_mod.HIERARCHY_OPTIONS)


@dataclass
class _Entry:
    task: Task
    priority: int
    weight: float


#: The priority of a robot's loop closures (:mod:`qpik.closure`), which every controller
#: of a closed mechanism holds as hard equalities above every task.
CLOSURE_PRIORITY = -(10**9)
#: K_c·dt of their drift correction J_c q̇ = −K_c r_c: half the residual left by the
#: integration is taken back at each step.
CLOSURE_GAIN_DT = 0.5


def _level_above(prios: Sequence[int], priority: int) -> int:
    """The index of the first level an inequality group of ``priority`` holds above (the
    number of the task priorities ``prios`` higher than it)."""
    return sum(1 for p in prios if p < priority)


class Controller:
    """Strict-priority differential IK for a robot.

    A closed mechanism's loop closures (its manifest's ``[[closures]]``) are held above
    every task (:data:`CLOSURE_PRIORITY`); its passive joints are free variables of every
    level, and ``Solution.qdot_actuated`` is the motors' command.

    ``W`` weighs joint velocities (eq. 3-43; 1-D for a diagonal). ``limits`` applies
    the position and velocity limits as bounds at every level (``limit_gain`` and
    ``margin`` as in :func:`qpik.joint_velocity_bounds`; ``accel_max``, rad/s² per joint
    or one number, bounds the change of qdot between steps too). ``curvature`` κ (m per
    rad², default: the manifest's ``curvature``, else the robot's
    :attr:`~qpik.Robot.reach`) sets the step
    damping h = dt·κ of :mod:`qpik.singular` near singularities; 0 turns it off.
    ``method`` is "qp"
    (cascade of QPs, bounds at every level) or "nullspace" (recursive closed form).
    ``engine`` is "auto", "compiled" or "reference" (see the module doc); ``solver``,
    ``fallback`` and backend settings in ``options`` choose the reference engine's QP
    backend, while ``damping``, ``threshold``, ``regularization``, ``rank_tol`` and
    ``tikhonov`` (see :class:`qpik.hierarchy.Hierarchy`) apply to both engines.

    ``level="acceleration"`` resolves the same hierarchy in q̈ (:mod:`qpik.acceleration`):
    ``solve(q, v)`` returns q̈ and the torques τ (``qddot``, ``tau``), ``step(q, v)``
    returns (q, v); ``torque_limits`` holds |τ| <= the URDF's effort limits,
    ``null_damping`` K_n (1/s) brakes what the tasks leave free (q̈ − (−K_n q̇) is the
    W-smallest, eq. 3-42's z = −K_n q̇), and ``W="inertia"`` weighs by M(q) (the
    kinetic-energy metric; at either level).
    """

    def __init__(self, robot: Robot, dt: float, W: Any = None, solver: str | None = None,
                 limits: bool = True, method: str = "qp", *, limit_gain: float = DEFAULT_GAIN,
                 margin: float = 0.0, fallback: Sequence[str] = (), engine: str = "auto",
                 accel_max: Any = None, curvature: float | None = None,
                 level: str = "velocity", torque_limits: bool = True,
                 null_damping: float = acc_mod.NULL_DAMPING, **options: Any) -> None:
        if not isinstance(robot, Robot):
            raise TypeError(f"robot must be a qpik.Robot (qpik.load_robot(...)), got "
                            f"{type(robot).__name__}")
        dt = checks.number(dt, "dt", positive=True)
        limit_gain = checks.number(limit_gain, "limit_gain", positive=True)
        if limit_gain > 1.0:
            raise ValueError(f"limit_gain must be in (0, 1], got {limit_gain}")
        margin = checks.number(margin, "margin")
        if margin < 0 or np.any(2 * margin >= robot.tangent_q_max - robot.tangent_q_min):
            raise ValueError(f"margin must be >= 0 and below half of every joint range, "
                             f"got {margin}")
        if isinstance(fallback, str):
            fallback = (fallback,)
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        if accel_max is not None:
            accel_max = checks.per_joint(accel_max, "accel_max", robot.nv)
            if np.any(accel_max <= 0):
                raise ValueError(f"accel_max must be positive, got {accel_max.tolist()}")
        from .backends import check_options

        check_options(solver, options, _CONTROLLER_KEYWORDS, "Controller()")
        if curvature is None:  # (the reach bounds the position map's curvature)
            curvature = robot.curvature or (robot.reach if robot.reach > 0 else 1.0)
        self.curvature = checks.number(curvature, "curvature")
        if self.curvature < 0:
            raise ValueError(f"curvature must be >= 0, got {curvature}")
        self.accel_max = accel_max
        self.robot, self.dt = robot, float(dt)
        self.level = acc_mod.check_level(level)
        self.null_damping = checks.number(null_damping, "null_damping")
        if self.null_damping < 0:
            raise ValueError(f"null_damping must be >= 0 (1/s), got {null_damping}")
        #: W = M(q), recomputed at every step (``W="inertia"``).
        self.inertia_weighted = isinstance(W, str) and W == "inertia"
        if isinstance(W, str) and not self.inertia_weighted:
            raise ValueError(f"W must be a weight (1-D diagonal or n x n) or 'inertia', "
                             f"got {W!r}")
        if self.inertia_weighted or self.level == "acceleration":
            from .plant import check_inertias

            check_inertias(robot, "the acceleration level" if self.level == "acceleration"
                           else "W='inertia'")
        self._tau_max = None
        if self.level == "acceleration" and torque_limits:
            from .plant import effort_limits

            self._tau_max = effort_limits(robot, "Controller(..., torque_limits=False)")
        self.torque_limits = self._tau_max is not None
        self.W = None if self.inertia_weighted else checks.weight(W, robot.nv)
        if self.W is None and not self.inertia_weighted and np.any(robot.weights != 1.0):
            self.W = robot.weights.copy()  # the manifest's base_weight (eq. 3-43)
        self.solver, self.method, self.limits = solver, method, bool(limits)
        self.limit_gain, self.margin = limit_gain, margin
        self.fallback, self.options = tuple(fallback), options
        self._entries: list[_Entry] = []
        self._collisions: list[CollisionAvoidance] = []
        self._supports: list[SupportPolygon] = []
        self._hierarchy: Hierarchy | None = None
        self.time = 0.0
        self._fast_step = self._fast_solve = None
        self._stepper: stepper_mod.Stepper = stepper_mod.stepper(self, None)
        n = robot.nv
        self._lo, self._up, self._qt = np.empty(n), np.empty(n), np.empty(n)
        self._no_lo, self._no_up = np.full(n, -np.inf), np.full(n, np.inf)
        self._q_shape, self._v_shape = (robot.nq,), (robot.nv,)
        self._last: Solution | None = None
        #: The reference engine's dynamics (acceleration level, W = M(q)), or None.
        self._dynamics = acc_mod.Dynamics(robot, self._tau_max, self.null_damping) \
            if self.level == "acceleration" or self.inertia_weighted else None
        self.engine_request = engine
        self._compiled: CompiledStep | None = None
        self._engine: tuple[str, str] | None = None  # (engine, reason) once chosen
        for closure in robot.closures:  # a closed mechanism's loops, above every task
            hold = ClosureTask(closure, gain=CLOSURE_GAIN_DT / self.dt)
            hold.name = f"closure {closure.name}"
            self.add_task(hold, CLOSURE_PRIORITY)

    # -- engine ------------------------------------------------------------------------
    @property
    def engine(self) -> str:
        """The engine that runs this controller's step: "compiled" or "reference"."""
        return self._choose()[0]

    @property
    def engine_reason(self) -> str:
        """Why that engine runs."""
        return self._choose()[1]

    def _choose(self) -> tuple[str, str]:
        if self._engine is not None:
            return self._engine
        if self._compiled is not None:
            self._compiled.release()
            self._compiled = None
        self._fast_step = self._fast_solve = None
        self._stepper = stepper_mod.stepper(self, None)
        if self.engine_request == "reference":
            self._engine = ("reference", "engine='reference' was asked for")
            return self._engine
        if not self._entries:
            return ("compiled" if self.engine_request == "compiled" else "reference",
                    "no task yet")
        config = self.step_config()
        reason = engine_mod.why_not(config)
        if reason is None:
            self._compiled = CompiledStep(config, self)
            self._stepper = stepper_mod.stepper(self, self._compiled)
            if self.level == "velocity":  # (the fast paths are the velocity level's)
                self._fast_step = self._compiled.fast_step()
                self._fast_solve = self._compiled.fast_solve()
            backend = [k for k in self.options if k not in engine_mod.HIERARCHY_OPTIONS]
            note = (f"; solver={self.solver!r}, fallbacks and backend settings "
                    f"{backend or ''} apply to the reference engine only"
                    if self.solver or self.fallback or backend else "")
            back = [b for b in map(engine_mod.called_back, (e.task for e in self._entries))
                    if b]
            what = ("the compiled step runs (" + ", ".join(back) + " called back to "
                    "Python each step: its rows are Python's, the rest C++)" if back else
                    "every task is built in: the compiled step runs")
            self._engine = ("compiled", f"{what}, its QPs solved by "
                            f"{engine_mod.COMPILED_SOLVER}{note}")
        elif self.engine_request == "compiled":
            raise engine_mod.EngineError(f"engine='compiled' cannot run this controller: "
                                         f"{reason}")
        else:
            self._engine = ("reference", f"the reference engine runs: {reason}")
        return self._engine

    def step_config(self) -> engine_mod.StepConfig:
        """The configuration of this controller's step as the compiled engine takes it
        (:class:`qpik.engine.StepConfig`): levels numbered from 0, every inequality
        group with the level it holds above."""
        n = self.robot.nv
        W = np.eye(n) if self.W is None else (np.diag(self.W) if self.W.ndim == 1 else self.W)
        prios = sorted({e.priority for e in self._entries})
        level = {p: k for k, p in enumerate(prios)}
        return engine_mod.StepConfig(
            robot=self.robot, dt=self.dt, W=W, nullspace=self.method == "nullspace",
            hierarchy={k: float(self.options.get(k, DEFAULTS[k]))
                       for k in engine_mod.HIERARCHY_OPTIONS},
            step_damping=self.step_damping(), limits=self.limits,
            limit_gain=self.limit_gain, margin=self.margin, accel_max=self.accel_max,
            tasks=tuple((e.task, level[e.priority], e.weight) for e in self._entries),
            supports=tuple((sp, _level_above(prios, sp.priority)) for sp in self._supports),
            collisions=tuple((g, _level_above(prios, g.priority)) for g in self._collisions),
            level=self.level, tau_max=self._tau_max, null_damping=self.null_damping,
            inertia_weighted=self.inertia_weighted,
            closed_form=self.options.get("closed_form", True) is not False)

    def _invalidate(self) -> None:
        """A task, method, solver or engine changed: the next solve chooses and builds
        again (the fast paths, bound to the old twin, go with it)."""
        self._hierarchy = None
        self._engine = None
        self._fast_step = self._fast_solve = None

    @property
    def last(self) -> Solution | None:
        """The outcome of the last step (or solve), or None before the first."""
        if self._compiled is not None and self._engine is not None:
            return self._compiled.solution()
        return self._last

    # -- tasks -----------------------------------------------------------------------
    def add_task(self, task: Task, priority: int = 0, weight: float = 1.0) -> Task:
        """Add ``task`` at ``priority`` (an integer; a lower number is a strictly higher
        priority) with ``weight`` (> 0) against the other tasks of its priority (their
        rows are stacked, each scaled by √weight); returns the task."""
        if not isinstance(task, Task):
            raise TypeError(f"task must be a qpik task, got {type(task).__name__}")
        weight = checks.number(weight, "weight", positive=True)
        if int(priority) != priority:
            raise ValueError(f"priority must be an integer, got {priority}")
        if self.engine_request == "compiled":
            reason = engine_mod.task_reason(task)
            if reason:
                raise engine_mod.EngineError(f"engine='compiled' cannot run this "
                                             f"controller: {reason}")
        if self.level == "acceleration":
            reason = task.acceleration_form()
            if reason:
                raise ValueError(f"add_task at level='acceleration': {reason}")
        task.bind(self.robot)
        self._entries.append(_Entry(task, int(priority), float(weight)))
        self._invalidate()
        return task

    def add_collision_avoidance(self, obstacles: Sequence[Any] = (),
                                self_collision: bool = True, d_i: float = D_I,
                                d_s: float = D_S, xi: float = XI, priority: int = 0,
                                pairs: Sequence[Sequence[str]] | None = None,
                                exclude: Sequence[Sequence[str]] = ()) -> CollisionAvoidance:
        """Keep the robot's links apart from each other (``self_collision``) and from the
        ``obstacles`` (:class:`qpik.Obstacle` or tables of its fields) by the velocity
        damper of :mod:`qpik.collision`: pairs nearer than ``d_i`` (m) approach at most
        at ``xi`` (m/s) there, and never nearer than ``d_s``. The rows hold from
        ``priority`` down: above the tasks of that priority, below those of higher ones
        (0: above every task, for safety). Call again for another group of pairs with
        its own distances. ``pairs`` lists the only pairs of link names to check (None:
        every pair the robot's manifest allows), ``exclude`` pairs never to check. Only the
        QP method has inequalities. Returns the group (its ``pairs``, ``closest()``)."""
        if self.method != "qp":
            raise ObstacleError("collision avoidance is an inequality: method="
                                f"{self.method!r} has none; use method='qp'")
        if self.level != "velocity":
            raise ObstacleError("collision avoidance's velocity damper bounds a velocity: "
                                "it is not built at level='acceleration'")
        group = CollisionAvoidance(self.robot, self.dt, obstacles, self_collision, d_i, d_s,
                                   xi, priority, pairs, exclude)
        self._collisions.append(group)
        self._invalidate()
        return group

    def add_support_polygon(self, frames: Sequence[str], half_size: Any = (0.1, 0.05),
                            margin: float = 0.02, gain: float = DEFAULT_GAIN,
                            priority: int = 0) -> SupportPolygon:
        """Keep the centre of mass over the convex hull of the contact frames' soles
        (``half_size`` (m): half length and width of each sole in its frame's x-y plane),
        ``margin`` (m) inside: the inequality of :mod:`qpik.support`, at ``priority`` as
        collision avoidance's rows; ``gain`` (in (0, 1]) is the share of the distance to
        the edge that one step may close. Only the QP method has inequalities. Returns
        the polygon."""
        if self.method != "qp":
            raise ValueError("the support polygon is an inequality: method="
                             f"{self.method!r} has none; use method='qp'")
        if self.level != "velocity":
            raise ValueError("the support polygon's rows bound a velocity: they are not "
                             "built at level='acceleration'")
        group = SupportPolygon(self.robot, self.dt, frames, half_size, margin, gain, priority)
        self._supports.append(group)
        self._invalidate()
        return group

    @property
    def support_polygons(self) -> list[SupportPolygon]:
        return list(self._supports)

    @property
    def collision_groups(self) -> list[CollisionAvoidance]:
        return list(self._collisions)

    def move_obstacle(self, name: str, position: Any, velocity: Any = None) -> None:
        """Put the obstacle called ``name`` at ``position`` (m, base frame) now: a moving
        one goes on at its velocity from there, or at ``velocity`` (m/s, base frame) if
        given, which the velocity damper then counts with (every group that has it)."""
        p = checks.vector(position, "position", 3)
        v = None if velocity is None else checks.vector(velocity, "velocity", 3)
        found = False
        for g, group in enumerate(self._collisions):
            hit = group.obstacle(name)
            if hit is None:
                continue
            i, o = hit
            o.set_motion(p, self.time, v)
            found = True
            if self._compiled is not None:
                self._compiled.core.set_obstacle(g, i, o.position, o.velocity)
        if not found:
            names = sorted({o.name for g in self._collisions for o in g.obstacles})
            raise ObstacleError(f"move_obstacle: no obstacle {name!r}; the obstacles are "
                                f"{names}")

    def remove_task(self, task: Task) -> None:
        """Take ``task`` out of the controller (ValueError if it is not in it); the next
        solve builds the hierarchy again."""
        before = len(self._entries)
        self._entries = [e for e in self._entries if e.task is not task]
        if len(self._entries) == before:
            raise ValueError("remove_task: that task is not in this controller")
        self._invalidate()

    @property
    def levels(self) -> list[list[Task]]:
        return [[e.task for e in group] for group in self._groups()]

    def _groups(self) -> list[list[_Entry]]:
        prios = sorted({e.priority for e in self._entries})
        return [[e for e in self._entries if e.priority == p] for p in prios]

    def _build(self) -> None:
        groups = self._groups()
        if not groups:
            raise ValueError("the controller has no task: add_task() first")
        if self.level == "acceleration":
            for e in self._entries:
                acc_mod.check_gains(e.task.name, e.task.kp, e.task.kd, self.dt)
        n = self.robot.nv
        self._plan = []
        for group in groups:
            m = sum(e.task.dim for e in group)
            J, p = np.zeros((m, n)), np.zeros(m)
            weights = np.concatenate([np.full(e.task.dim, e.weight) for e in group])
            uniform = bool(np.all(weights == weights[0]))
            self._plan.append((group, J, p, None if uniform else weights))
        self._monitor = StallMonitor(len(self._plan))
        self._hierarchy = Hierarchy(n, [len(p) for _, _, p, _ in self._plan], self.W,
                                    self.method, self.solver, self.fallback,
                                    step_damping=self.step_damping(),
                                    curved=self.curved_rows(), **self.options)

    def curved_rows(self) -> list[Array | None]:
        """Per level, which of its rows belong to tasks with a curved map (None: all);
        the step damping acts on those rows' singular directions only."""
        out = []
        for group in self._groups():
            flags = damped_tasks([(e.task, e.priority) for e in group], self.robot)
            mask = np.concatenate([np.full(e.task.dim, f)
                                   for e, f in zip(group, flags, strict=True)])
            out.append(None if mask.all() else mask)
        return out

    def step_damping(self) -> float:
        """h of :mod:`qpik.singular`'s ρ = h‖r‖: dt·κ, which prices a step's displacement
        dt·q̇. At acceleration level r ≈ K_d × a velocity residual, so h = dt·κ/K_d with
        the tasks' largest K_d (at least 1/s): the velocity level's damping of the
        velocity residual that the reference carries (acceleration.py). Fixed when the
        solver is built (the first solve)."""
        h = self.dt * self.curvature
        if self.level == "acceleration" and self._entries:
            h /= max(1.0, max(e.task.kd for e in self._entries))
        return h

    # -- control -------------------------------------------------------------------------
    def solve(self, q: Any, v: Any = None) -> Solution:
        """Joint velocity at q for all tasks, their priorities and the limits; at
        acceleration level q̈ and τ at (q, v)."""
        fast = self._fast_solve
        if fast is not None and v is None:
            try:
                sol = fast(q)
            except TypeError:  # not a contiguous float64 array: the checked path below
                sol = None
            if sol is not None:
                return sol
        if self._engine is None:
            return self._first(self._solve, q, v)
        return self._solve(q, v)

    def _first(self, call: Any, q: Any, v: Any) -> Any:
        """The first solve or step: the engine chosen, then a warning where collision
        avoidance starts with a pair inside each other."""
        self._choose()
        out = call(q, v)
        sol = self.last
        if self._collisions and sol is not None and sol.min_distance < 0.0:
            import warnings

            warnings.warn(f"collision avoidance: {' and '.join(sol.min_distance_pair)} start "
                          f"{-1e3 * sol.min_distance:.1f} mm inside each other; the damper "
                          "pushes them apart over the next steps (an obstacle placed "
                          "inside the robot?)", stacklevel=3)
        return out

    def _solve(self, q: Any, v: Any) -> Solution:
        return self._stepper.solve(q, v)

    def _q(self, q: Any) -> np.ndarray:
        if q.__class__ is np.ndarray and q.shape == self._q_shape and q.dtype == np.float64 \
                and q.flags.c_contiguous:
            return q  # the compiled step checks finiteness itself
        return self.robot.check_q(q).copy()  # the slow path also explains what is wrong

    def _v(self, v: Any) -> np.ndarray:
        if v is None:
            raise TypeError("at level='acceleration' solve and step take (q, v): the joint "
                            "velocities v are the state too")
        if v.__class__ is np.ndarray and v.shape == self._v_shape and \
                v.dtype == np.float64 and v.flags.c_contiguous:
            return v  # the compiled step checks finiteness itself; the reference's bounds
            # and checks.vector below would say what is wrong
        return np.ascontiguousarray(checks.vector(v, "v", self.robot.nv), dtype=float)

    def _solve_reference(self, q: Any, v: Array | None = None) -> Solution:
        t0 = time.perf_counter()
        if not (q.__class__ is np.ndarray and q.shape == self._q_shape
                and q.dtype == np.float64 and np.isfinite(q).all()) or (
                    not self.robot.euclidean and not self.robot.normalized(q)):
            q = self.robot.check_q(q)  # the slow path also explains what is wrong
        if v is not None and not np.isfinite(v).all():
            checks.vector(v, "v", self.robot.nv)  # says which entry is not finite
        if self._hierarchy is None:
            self._build()
        if v is None:
            self.robot.update(q)
        else:
            self.robot.update_motion(q, v)
        t1 = time.perf_counter()
        levels = self._task_levels(q, v)
        lo, up = self._bounds(q, v)
        inequalities, closest = self._collision_rows(self.time)
        dyn = self._dynamics
        if dyn is not None:
            dyn.update(q, v)
            if self.inertia_weighted:
                self._hierarchy.set_weight(dyn.M)
            rows = dyn.torque_rows() if v is not None else None
            if rows is not None:
                inequalities.insert(0, (0, *rows))
        if v is not None:
            lo, up = dyn.brake(v, levels, lo, up, inequalities)
        t2 = time.perf_counter()
        if not all(np.isfinite(p).all() for _, p, _ in levels):
            res = self._nonfinite(levels, lo, up)
        else:
            res = self._hierarchy.solve_trusted(levels, lo, up, inequalities)
        norms = [level_norms(J, p, w, res.qdot) for J, p, w in levels]
        flags = self._monitor.update(self.time, res.level_status, [a for a, _ in norms],
                                     [b for _, b in norms])
        stalled = self.stalled_tasks(flags)
        qdot, qddot, tau = res.qdot, None, None
        if v is not None:  # acceleration level: res.qdot is q̈ − q̈₀
            qdot, qddot, tau = dyn.outputs(res.qdot, v, self.dt)
        t3 = time.perf_counter()
        sol = Solution(qdot, STALLED if stalled else res.status, res.alpha,
                       res.residuals, res.solve_time,
                       {"kinematics": t1 - t0, "tasks": t2 - t1, "solve": t3 - t2,
                        "total": t3 - t0}, res.method_used, res.solver, res.message,
                       res.level_status, res, stalled=stalled, solve_status=res.status,
                       qddot=qddot, tau=tau, qdot_actuated=qdot[self.robot.actuated_index],
                       closure_residual=self.robot.closure_residual(q))
        if closest is not None:
            sol.min_distance, sol.min_distance_pair = closest.distance, closest.names
        self._last = sol
        return sol

    def _task_levels(self, q: Array, v: Array | None) -> list:
        """Every level's (J, ṗ, row weights) at q, or (J, ẍ, row weights) at (q, v)."""
        levels = []
        now = self.time
        for group, J, p, w in self._plan:
            if len(group) == 1:  # one task: its own buffers are the level's
                task = group[0].task
                if task.trajectory is not None:
                    task.set_time(now)
                rows = task.compute(q) if v is None else task.compute_acceleration(q, v)
                levels.append((*rows, w))
                continue
            row = 0
            for e in group:
                if e.task.trajectory is not None:
                    e.task.set_time(now)
                Jt, pt = (e.task.compute(q) if v is None
                          else e.task.compute_acceleration(q, v))
                m = len(pt)
                J[row:row + m] = Jt
                p[row:row + m] = pt
                row += m
            levels.append((J, p, w))
        return levels

    def _bounds(self, q: Array, v: Array | None) -> tuple[Array, Array]:
        """The joint bounds on q̇ (velocity level) or q̈ (acceleration level)."""
        if not self.limits:
            return self._no_lo, self._no_up
        r = self.robot
        np.take(q, r.tangent_index, out=self._qt)
        if v is not None:
            return acc_mod.acceleration_bounds(self._qt, v, r.tangent_q_min, r.tangent_q_max,
                                               r.v_max, self.dt, self.limit_gain,
                                               self.margin, self.accel_max,
                                               out=(self._lo, self._up))
        prev = None
        if self.accel_max is not None:
            prev = self._last.qdot if self._last is not None else np.zeros(r.nv)
        return velocity_bounds(self._qt, r.tangent_q_min, r.tangent_q_max, r.v_max,
                               self.dt, self.limit_gain, self.margin, prev, self.accel_max,
                               out=(self._lo, self._up))

    def _collision_rows(self, now: float):
        """The inequality rows of every collision group at the current kinematics, with
        the level each holds from, and the nearest pair of all groups."""
        rows, closest = [], None
        if not self._collisions and not self._supports:
            return rows, closest
        prios = {e.priority for e in self._entries}
        for support in self._supports:
            G, h = support.rows(now)
            rows.append((_level_above(prios, support.priority), G, h))
        for group in self._collisions:
            G, h = group.rows(now)
            if h.size:
                rows.append((_level_above(prios, group.priority), G, h))
            near = group.closest()
            if near is not None and (closest is None or near.distance < closest.distance):
                closest = near
        return rows, closest

    def stalled_tasks(self, flags: Sequence[bool]) -> tuple[str, ...]:
        """The names of the tasks of the levels that ``flags`` (one bool per level) marks
        stalled (:mod:`qpik.progress`)."""
        if not any(flags):
            return ()
        return tuple(e.task.name for k, group in enumerate(self._groups()) if flags[k]
                     for e in group if e.task.can_stall)

    def _nonfinite(self, levels, lo: Array, up: Array) -> HierarchyResult:
        """A task produced NaN/inf (e.g. a singular task Jacobian): report, do not move."""
        bad = [k for k, (_, p, _) in enumerate(levels) if not np.isfinite(p).all()]
        x = np.minimum(np.maximum(np.zeros(self.robot.nv), lo), up)
        return HierarchyResult(x, "failed", 0.0, [float("nan")] * len(levels), "", 0.0,
                               self.method, f"non-finite task velocity at level(s) {bad}",
                               ["failed"] * len(levels), _lo=lo.copy(), _up=up.copy())

    def step(self, q: Any, v: Any = None, out: Array | None = None
             ) -> Array | tuple[Array, Array]:
        """Solve at q, integrate qdot over dt on the configuration manifold, advance time;
        the step's :class:`Solution` is ``last``; returns the next configuration (nq),
        in ``out`` when given (an array of nq floats the loop reuses: nothing allocated;
        it must not be q itself). At acceleration level: solve at (q, v) and return
        (q ⊕ q̇⁺ dt, q̇⁺) with q̇⁺ = v + q̈ dt."""
        if out is not None:
            fast = self._fast_step
            if fast is not None and v is None and out is not q:
                try:
                    q_next = fast(q, out)
                except TypeError:
                    q_next = None
                if q_next is not None:
                    return q_next
            return self._step_out(q, v, out)
        if self._engine is None:
            return self._first(self.step, q, v)
        fast = self._fast_step
        if fast is not None and v is None:
            try:
                q_next = fast(q)
            except TypeError:  # not a contiguous float64 array: the checked path below
                q_next = None
            if q_next is not None:
                return q_next
        return self._stepper.step(q, v)

    def _step_out(self, q: Any, v: Any, out: Array) -> Array | tuple[Array, Array]:
        """step() into ``out`` off the fast path (checked)."""
        if not (isinstance(out, np.ndarray) and out.shape == (self.robot.nq,)
                and out.dtype == np.float64 and out.flags.c_contiguous
                and out.flags.writeable):
            raise ValueError(f"out must be a writeable contiguous float64 array of shape "
                             f"({self.robot.nq},)")
        if out is q:
            raise ValueError("out must not be q itself (the step reads q while it writes)")
        res = self.step(q, v)
        q_next = res[0] if isinstance(res, tuple) else res
        out[:] = q_next
        return (out, res[1]) if isinstance(res, tuple) else out

    def level_jacobian(self, k: int = 0) -> Array:
        """The stacked Jacobian of priority level k at the last step (unweighted rows)."""
        if self._compiled is not None and self._engine is not None:
            return self._compiled.core.level_jacobian(k)
        return np.vstack([t._J[t.mask] for t in self.levels[k]])

    def reset(self, t: float = 0.0) -> None:
        """Set the clock to t and forget the progress record (:mod:`qpik.progress`)."""
        self.time = float(t)
        if self._hierarchy is not None:
            self._monitor.reset()
        if self._compiled is not None:
            self._compiled.core.reset_progress()

    def set_method(self, method: str) -> None:
        """Switch ``method`` between "qp" and "nullspace" (takes effect at the next
        solve)."""
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if method != "qp" and self._collisions:
            raise ObstacleError("collision avoidance is an inequality: method="
                                f"{method!r} has none; keep method='qp'")
        if method != "qp" and self._supports:
            raise ValueError("the support polygon is an inequality: method="
                             f"{method!r} has none; keep method='qp'")
        self.method = method
        self._invalidate()

    def set_solver(self, solver: str) -> None:
        """Switch the QP backend to ``solver`` (a name of :func:`qpik.available_solvers`;
        takes effect at the next solve)."""
        from .backends import available_solvers, check_options

        if solver not in available_solvers():
            raise ValueError(f"solver must be one of {available_solvers()}, got {solver!r}")
        check_options(solver, self.options, _CONTROLLER_KEYWORDS, "set_solver()")
        self.solver = solver
        self._invalidate()

    def set_engine(self, engine: str) -> None:
        """Ask for ``engine`` "auto", "compiled" or "reference" (takes effect at the next
        solve)."""
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        self.engine_request = engine
        self._invalidate()

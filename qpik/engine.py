"""The compiled engine: a :class:`qpik.Controller`'s whole step in C++ (``qpik._compiled``).

The C++ core in ``qpik/_core`` mirrors the Python layers one to one — ``robot.cpp``
(kinematics), ``tasks.cpp``, ``subspace.cpp``, ``velocity_qp.cpp``, ``nullspace.cpp``,
``cascade.cpp``, ``hierarchy.cpp``, ``controller.cpp`` — and computes the same
mathematics as the Python reference, which stays the readable version to check against
the chapter. Its QPs are solved by its own Goldfarb–Idnani solver (``dual_qp.cpp``, the
algorithm of quadprog, with every loop capped), whatever ``solver`` names: that choice
applies to the reference engine.

This module is the thin layer between them: it decides whether a controller can be
compiled (every task and trajectory built in, a robot loaded from a URDF), builds the
compiled twin from the Python objects — the model from the same URDF text with the same
locked joints, every task from its parameters — and keeps the twin in step when a task
changes (its gain, target or trajectory: every setter marks the twin for refresh).
Targets a task holds from its first configuration are resolved here, in Python, so both
engines hold the same target.
"""

from __future__ import annotations

import functools
import importlib
import weakref
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from . import closure as closure_mod
from .acceleration import check_gains
from .collision import GJK_TOLERANCE, CollisionAvoidance
from .errors import QpikError
from .hierarchy import DEFAULTS
from .solution import CompiledSolution, held_elsewhere
from .tasks import registry
from .tasks.base import Task, damped_tasks
from .trajectory import Circle, Line, Offset, Sine, Trajectory

if TYPE_CHECKING:
    from .controller import Controller
    from .robot import Robot
    from .support import SupportPolygon

ENGINES = ("auto", "compiled", "reference")
#: Hierarchy parameters both engines take; every other option is a backend setting.
HIERARCHY_OPTIONS = tuple(DEFAULTS)
BUILTIN_TRAJECTORIES = (Trajectory, Offset, Line, Circle, Sine)
#: The QP backend of the compiled step (its results' ``solver``; the extension's
#: ``COMPILED_QP``, which a test holds this to).
COMPILED_SOLVER = "goldfarb-idnani"


class EngineError(QpikError):
    """The compiled engine was asked for and cannot run (says why and what to do)."""


_core: ModuleType | None = None
_core_error: str | None = None


def core() -> ModuleType:
    """The extension module, checked against the Pinocchio it runs with."""
    global _core, _core_error
    if _core is not None:
        return _core
    if _core_error is None:
        try:
            mod = importlib.import_module("qpik._compiled")
        except ImportError as exc:
            _core_error = (f"qpik's compiled step could not be loaded ({exc}); rebuild it "
                           "with `pip install -e .` in this environment")
        else:
            import pinocchio

            if mod.pinocchio_version != pinocchio.__version__:
                _core_error = (
                    f"qpik's compiled step was built against Pinocchio "
                    f"{mod.pinocchio_version} but Pinocchio {pinocchio.__version__} is "
                    f"installed; install pin=={mod.pinocchio_version} or rebuild qpik "
                    "(pip install --force-reinstall --no-deps -e .)")
            else:
                _core = mod
                return mod
    raise EngineError(_core_error)


def compiled_robot(robot: Robot) -> Any:
    """The C++ twin of a robot: the same URDF text, the same locked joints; checked."""
    twin = getattr(robot, "_twin", None)
    if twin is not None:
        return twin
    if robot.urdf_xml is None:  # an MJCF model: the compiled step copies Pinocchio's
        twin = core().Robot.from_model(robot.model, robot.base)
    else:
        twin = core().Robot(robot.urdf_xml, robot.base, list(robot.locked_joints),
                            [float(v) for v in robot.locked_joints.values()])
    mismatch = []
    if twin.nq != robot.nq or twin.nv != robot.nv:
        mismatch.append(f"sizes {twin.nq}/{twin.nv} vs {robot.nq}/{robot.nv}")
    elif not np.array_equal(twin.tangent_index(), robot.tangent_index):
        mismatch.append("position limits' indices")
    elif twin.joint_names() != robot.joint_names:
        mismatch.append("joint names")
    elif twin.frame_names() != robot.frame_names:
        mismatch.append("frame names")
    else:
        twin.update(robot.home.copy())
        robot.update(robot.home.copy())
        fid = robot.frame_id()
        if np.abs(twin.translation(fid) - robot.data.oMf[fid].translation).max() > 1e-12:
            mismatch.append("forward kinematics")
    if mismatch:
        raise EngineError(f"robot {robot.name!r}: the compiled model differs from the "
                          f"Python one ({mismatch[0]})")
    robot._twin = twin
    return twin


@dataclass(frozen=True)
class StepConfig:
    """Everything a compiled step is built from, made explicit
    (:meth:`qpik.Controller.step_config`): nothing else of the controller is read."""

    robot: Robot
    #: The control period (s).
    dt: float
    #: The weight W (nv x nv) of the minimum-norm joint velocity (eq. 3-43).
    W: np.ndarray
    #: Whether the cascade is resolved by null-space projections ("nullspace") or QPs.
    nullspace: bool
    #: The hierarchy's parameters (:data:`HIERARCHY_OPTIONS`) -> value.
    hierarchy: dict[str, float]
    #: h of the step damping (qpik.singular; Controller.step_damping).
    step_damping: float
    #: The joint bounds: whether on, their gain and margin, the acceleration bound.
    limits: bool
    limit_gain: float
    margin: float
    accel_max: np.ndarray | None
    #: (task, level index, weight) of every task, levels numbered from 0 (highest).
    tasks: tuple[tuple[Task, int, float], ...]
    #: (polygon, level it holds above) and (collision group, level it holds above).
    supports: tuple[tuple[SupportPolygon, int], ...]
    collisions: tuple[tuple[CollisionAvoidance, int], ...]
    #: "velocity" or "acceleration"; at acceleration level the torque bounds (None: none)
    #: and K_n of the null space's braking.
    level: str
    tau_max: np.ndarray | None
    null_damping: float
    #: W = M(q) at every step.
    inertia_weighted: bool
    #: False: every level through a QP (the reference engine's check of its QP path).
    closed_form: bool = True


def why_not(config: StepConfig) -> str | None:
    """Why a step of this configuration cannot run compiled, or None when it can."""
    for task, _, _ in config.tasks:
        reason = task_reason(task)
        if reason:
            return reason
    if config.collisions and config.robot.urdf_xml is None:
        return (f"robot {config.robot.name!r} was not built from a URDF, from which the "
                "compiled collision model loads its geometry")
    if not config.closed_form:
        return ("closed_form=False sends every step through a QP backend of the "
                "reference engine (a check of its QP path)")
    try:
        core()
    except EngineError as exc:
        return str(exc)
    return None


def task_reason(task: Task) -> str | None:
    """Why a task cannot be compiled, or None: every task can (a user's own is called
    back, :func:`called_back`)."""
    return None


def called_back(task: Task) -> str | None:
    """What of a task the compiled step calls back to Python each step, or None: a
    user's Task subclass (its _evaluate), a user's Trajectory subclass."""
    if not registry.is_builtin(task):
        return f"task {task.name!r} ({type(task).__name__})"
    if task.trajectory is not None and type(task.trajectory) not in BUILTIN_TRAJECTORIES:
        return f"task {task.name!r}'s trajectory ({type(task.trajectory).__name__})"
    return None


def compiled_collision_group(group: CollisionAvoidance, level: int) -> Any:
    """The compiled twin of a collision group: the same geometry built in C++ from the
    URDF, the manifest's capsules and the obstacles, with the reference's pairs."""
    r = group.robot
    objs = group.geom.geometryObjects
    n_caps = len(r.collision.get("capsules", []))
    caps = list(objs)[len(objs) - n_caps:]
    obs = group.obstacles
    pairs = [(p.a, -1 if p.b is None else p.b,
              -1 if p.obstacle is None else obs.index(p.obstacle)) for p in group.pairs]
    return core().CollisionGroup.build(
        compiled_robot(r), str(r.urdf_path), list(r.package_dirs),
        list(r.locked_joints), [float(v) for v in r.locked_joints.values()],
        [o.name for o in caps], [int(o.parentJoint) for o in caps],
        [int(o.parentFrame) for o in caps], [o.placement.rotation for o in caps],
        [o.placement.translation for o in caps], [float(o.geometry.radius) for o in caps],
        [float(2 * o.geometry.halfLength) for o in caps],
        [o.shape for o in obs], [np.asarray(o.size, dtype=float) for o in obs],
        [o.placement(0.0).rotation for o in obs], [np.asarray(o.position) for o in obs],
        [np.asarray(o.velocity) for o in obs], [o.mesh or "" for o in obs], pairs,
        [o.name for o in objs], group.d_i, group.d_s, group.xi, group.margin,
        GJK_TOLERANCE, level)


class CompiledStep:
    """The compiled twin of one step configuration: built once, refreshed when a task
    changes. ``owner`` is the controller whose clock (``time``) the fast paths advance
    and whose ``stalled_tasks`` name a stalled level's tasks; everything else comes from
    ``config``."""

    def __init__(self, config: StepConfig, owner: Controller) -> None:
        cfg = config
        mod = core()
        r = cfg.robot
        self.config, self.controller = cfg, owner
        params = mod.HierarchyParams()
        params.nullspace = cfg.nullspace
        for key in HIERARCHY_OPTIONS:
            setattr(params, key, float(cfg.hierarchy[key]))
        params.step_damping = cfg.step_damping
        accel = np.zeros(0) if cfg.accel_max is None else cfg.accel_max
        self.core = mod.Controller(compiled_robot(r), cfg.dt, cfg.W, params, cfg.limits,
                                   r.tangent_q_min, r.tangent_q_max, r.v_max,
                                   cfg.limit_gain, cfg.margin, accel)
        if not all(registry.is_builtin(t) for t, _, _ in cfg.tasks):
            # a user's task reads the step's kinematics in robot.data, given to it by the
            # step itself (one copy per update, not a second kinematics pass)
            compiled_robot(r).share_data(r.data)
        self.tasks: list[Task] = []
        self._index: dict[int, int] = {}
        self._dirty = [True]
        damped = damped_tasks([(t, level) for t, level, _ in cfg.tasks], r)
        for (task, level, weight), curved in zip(cfg.tasks, damped, strict=True):
            self._add(task, level, weight, curved)
        for sp, level in cfg.supports:
            self.core.add_support(level, 4 * len(sp.frames), sp.margin, sp.gain, cfg.dt)
        for group, level in cfg.collisions:
            self.core.add_collision(compiled_collision_group(group, level))
        if cfg.level == "acceleration":
            self.core.set_acceleration(np.zeros(0) if cfg.tau_max is None else cfg.tau_max,
                                       cfg.null_damping)
        if cfg.inertia_weighted:  # W = M(q) at every step, set by the step itself
            self.core.set_inertia_weight()
        robot = cfg.robot
        if robot.closures:  # the closing step (closure.py)
            for t in robot.closure_tasks():
                self.core.add_closing(*t.twin_arguments())
            self.core.set_passive(closure_mod.passive_index(robot).tolist())
        self.core.finalize()
        self._last: CompiledSolution | None = None
        self._spare: CompiledSolution | None = None

    # -- building and refreshing ------------------------------------------------------------
    def _add(self, task: Task, level: int, weight: float, curved: bool) -> None:
        """The twin of one task: a built-in type by its registered compiled kind and its
        twin's arguments (its target and parameters come with the first refresh), a
        user's own as a row block called back."""
        core, mask = self.core, [int(i) for i in task.mask]
        if registry.is_builtin(task):
            ints, reals = task.twin_arguments()
            i = core.add_task(type(task).compiled_kind, level, weight, task.gain, mask,
                              ints, reals)
        else:  # a user's own task: its rows come from its _evaluate, called back
            calls = self._callbacks(task)
            i = core.add_callback(level, weight, task.gain, mask, task.full_dim, **calls)
            for key in ("q", "v"):  # the step fills them, the user's code reads them
                calls[key].flags.writeable = False
        assert i == len(self.tasks)
        core.set_curved(i, curved)  # (tasks.base.damped_tasks)
        self.tasks.append(task)
        self._index[id(task)] = i
        task._twin = (core, i)
        task._watchers.append(self)
        task._push_target = [functools.partial(core.set_target, i),
                             functools.partial(core.set_stream, i), True,
                             functools.partial(core.set_pose_target, i),
                             functools.partial(core.set_pose_stream, i)] if \
            len(task._watchers) == 1 and registry.is_builtin(task) and task.has_target() \
            else None

    def _callbacks(self, task: Task) -> dict[str, Any]:
        """Controller.add_callback's keywords for a user's task (evaluate, drift, q, v, J,
        e, ff, drift_values, acc_ff, feedforward): the callbacks run the task's own methods, which
        fill its buffers, on the step's kinematics in robot.data (Robot.share_data: joint
        and frame placements, joint Jacobians, and at acceleration level v and a; where
        the data cannot be shared, the callbacks compute them). The step copies its
        configuration and velocity into q and v, read-only arrays made once, so that a
        call back creates no array."""
        # The C++ controller holds the callbacks, and the Python collector cannot see
        # through C++: they hold the task (which holds the controller's twin) weakly.
        ref = weakref.ref(task)
        J, e, ff, drift = task._J, task._e, task._ff, task._drift
        acc_ff = np.zeros(task.full_dim)
        robot = self.config.robot
        q, v = np.zeros(robot.nq), np.zeros(robot.nv)
        shared = compiled_robot(self.config.robot).shares_data

        def evaluate(t: float) -> None:
            task = ref()
            if not shared:
                task.robot.update(q)
            task.set_time(t)
            task._evaluate(q)
            if task._J is not J or task._e is not e or task._ff is not ff:
                J[...], e[...], ff[...] = task._J, task._e, task._ff  # (rebound: copied)

        def drift_call(t: float) -> None:
            task = ref()
            if not shared:
                task.robot.update_motion(q, v)
            task.set_time(t)
            task._evaluate(q)  # (as Task.compute_acceleration: the drift after _evaluate)
            task._evaluate_drift(q, v)
            if task._drift is not drift:
                drift[...] = task._drift
            if task.trajectory is not None:
                acc_ff[...] = task._feedforward_acceleration()

        return {"evaluate": evaluate, "drift": drift_call, "q": q, "v": v, "J": J, "e": e,
                "ff": ff, "drift_values": drift, "acc_ff": acc_ff,
                "feedforward": task.trajectory is not None}

    def release(self) -> None:
        """Detach the Python tasks from this twin (the controller changed)."""
        for task in self.tasks:
            if self in task._watchers:
                task._watchers.remove(self)
            if task._twin is not None and task._twin[0] is self.core:
                task._twin = None
            task._push_target = None

    def changed(self, task: Task) -> None:
        """A task's gain, target or trajectory changed: push it at once (a target moved
        every step costs one call), or at the next step if a held target is pending."""
        i = self._index.get(id(task))
        if i is None:
            return
        if task.hold_pending():
            self._dirty[0] = True
        else:
            self._push(i, task)

    def target_changed(self, task: Task) -> None:
        """A task's target (and its streamed feedforward) changed: straight into the twin,
        nothing else (Task.set_target's fast path)."""
        i = self._index.get(id(task))
        if i is None:
            return
        if task.hold_pending():
            self._dirty[0] = True
            return
        core = self.core
        if registry.is_builtin(task):  # (a user's task reads its own target, called back)
            core.set_target(i, task._target_values())
        core.set_stream(i, task._stream_v, task._stream_a)

    def _push(self, i: int, t: Task) -> None:
        core = self.core
        core.set_gain(i, t.gain)
        core.set_error_limit(i, 0.0 if t.error_limit is None else t.error_limit)
        if self.config.level == "acceleration":
            check_gains(t.name, t.kp, t.kd, self.config.dt)
            core.set_acceleration_gains(i, t.kp, t.kd, t.asks_velocity)
        builtin = registry.is_builtin(t)
        if builtin:
            params = t.twin_parameters()
            if params is not None:
                core.set_parameters(i, params)
            if t.has_target():
                core.set_target(i, t._target_values())
        core.set_stream(i, t._stream_v, t._stream_a)
        tr = t.trajectory
        if not builtin:  # its _evaluate fills the feedforward itself
            core.set_callback_feedforward(i, tr is not None)
        elif tr is not None and type(tr) not in BUILTIN_TRAJECTORIES:
            core.set_trajectory_callback(i, tr, tr.acceleration)
        else:
            core.set_trajectory(i, *_trajectory(tr))

    def _refresh(self, q: np.ndarray) -> None:
        """Resolve held targets and support polygons at q and push every task's
        parameters and every polygon."""
        supports = [sp for sp, _ in self.config.supports]
        if any(t.hold_pending() for t in self.tasks) or any(s.pending() for s in supports):
            robot = self.config.robot
            q = robot.check_q(q)  # a held target is never taken from NaN
            robot.update(q)
            for t in self.tasks:
                if t.hold_pending():
                    t.resolve_hold()
            for sp in supports:
                if sp.pending():
                    sp.resolve()
        for g, sp in enumerate(supports):
            self.core.set_support_polygon(g, sp.A, sp.b)
        for i, t in enumerate(self.tasks):
            self._push(i, t)
        self._dirty[0] = False

    # -- the step -----------------------------------------------------------------------------
    def _retire(self) -> None:
        """Before the compiled controller overwrites its outcome: the last solution
        keeps a copy of it if anything still holds it, else it is spare for reuse."""
        last = self._last
        if last is not None:
            if held_elsewhere(last):
                last.keep()
            else:
                self._spare = last
            self._last = None

    def _solution(self, qdot: np.ndarray) -> CompiledSolution:
        spare, solves = self._spare, self.core.solves
        if spare is not None:
            self._spare = None
            spare._reset(qdot, solves)
            self._last = spare
        else:
            self._last = CompiledSolution(self, qdot, solves)
        return self._last

    def solve(self, q: np.ndarray, t: float) -> CompiledSolution:
        if self._dirty[0]:
            self._refresh(q)
        self._retire()
        return self._solution(self.core.solve(q, t))

    def step(self, q: np.ndarray, t: float, out: np.ndarray | None = None) -> np.ndarray:
        if self._dirty[0]:
            self._refresh(q)
        if self._last is not None:
            self._retire()
        if out is None:
            out = np.empty(q.shape[0])
        self.core.step_into(q, t, out)
        return out

    def solve_acceleration(self, q: np.ndarray, v: np.ndarray, t: float) -> CompiledSolution:
        if self._dirty[0]:
            self._refresh(q)
        self._retire()
        self._q_out, self._v_out = np.empty(q.shape[0]), np.empty(v.shape[0])
        self.core.step_acceleration_into(q, v, t, self._q_out, self._v_out)
        return self._solution(self._v_out)

    def step_acceleration(self, q: np.ndarray, v: np.ndarray,
                          t: float) -> tuple[np.ndarray, np.ndarray]:
        self.solve_acceleration(q, v, t)
        return self._q_out, self._v_out

    def fast_step(self):
        """``Controller.step`` for this twin, as lean as Python allows: q goes to C++ as
        it is (float64, contiguous: else TypeError, and the caller takes the slow path
        that converts and explains), the next configuration comes back in a fresh array
        or in ``out``."""
        into, empty, n, dirty = self.core.step_into, np.empty, self.config.robot.nq, \
            self._dirty
        c, dt, twin = self.controller, self.config.dt, self

        def step(q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray | None:
            if dirty[0]:
                return None
            if twin._last is not None:
                twin._retire()
            if out is None:
                out = empty(n)
            into(q, c.time, out)
            c.time += dt
            return out

        return step

    def fast_solve(self):
        """``Controller.solve`` at velocity level for this twin, as lean as Python allows
        (as :meth:`fast_step`): the solution reuses the last one where nothing holds it."""
        into, empty, n, dirty = self.core.solve_into, np.empty, self.config.robot.nv, \
            self._dirty
        c, twin = self.controller, self

        def solve(q: np.ndarray) -> CompiledSolution | None:
            if dirty[0]:
                return None
            if twin._last is not None:
                twin._retire()
            out = empty(n)
            into(q, c.time, out)
            return twin._solution(out)

        return solve

    def solution(self) -> CompiledSolution | None:
        """The last step as a :class:`qpik.Solution` (its fields read on first access)."""
        solves = self.core.solves
        if solves == 0:
            return None
        last = self._last
        if last is not None and last._solves == solves:
            return last
        return self._solution(self.core.qdot)


def _trajectory(tr: Trajectory | None) -> tuple:
    """(kind, comps, values, duration, radius, period, amplitude, component) for C++; a
    circle's ramp travels as its duration."""
    base = [[], [], 1.0, 0.05, 4.0, 0.1, 0]
    if tr is None:
        return ("none", *base)
    if isinstance(tr, Offset):
        return ("offset", list(tr.comps), [float(v) for v in tr.values], *base[2:])
    if isinstance(tr, Line):
        return ("line", list(tr.comps), [float(v) for v in tr.delta], float(tr.duration),
                *base[3:])
    if isinstance(tr, Circle):
        return ("circle", list(tr.comps), [], float(tr.ramp), float(tr.radius),
                float(tr.period), *base[5:])
    if isinstance(tr, Sine):
        return ("sine", [], [], 1.0, 0.05, float(tr.period), float(tr.amplitude),
                int(tr.component))
    return ("hold", *base)

"""Position-level inverse kinematics on the control step: iterate, detect stalls, restart.

"Give me a joint configuration for this pose, within the limits": the control step of
:class:`qpik.Controller` answers it when it is iterated. With dt = 1 and a gain of 1 per
iteration, the end-effector task asks for its whole SE(3) error e at once (ṗ = e, the log
error, whose Jacobian Jlog6·J makes the step exact to first order), so each step is a
Gauss–Newton step on e, solved as the chapter's W-weighted minimum-norm problem (eq.
3-49) with the joint limits as bounds: ``LIMIT_GAIN`` = 1/2 lets a joint close at most
half its distance to a limit per iteration, so every iterate stays inside the limits, and
v_max·dt bounds the step (a trust region of about 2 rad). No step damping (κ = 0 in
:mod:`qpik.singular`): near the solution the iteration converges quadratically, and far
from it a step that the bounds cut is scaled, its direction kept.

Newton's method finds the solution near its start, or a local minimum: a configuration
where Jᵀe = 0 with e ≠ 0, or one where the limits block every direction that would
reduce e. An attempt is *stalled* when its best residual ‖e‖ (1 rad counted as 1 m, the
task's own metric) has not fallen by ``STALL_PROGRESS`` of itself in
``STALL_ITERATIONS`` iterations; the next attempt starts from a uniform random
configuration inside the limits (:meth:`qpik.Robot.random_configuration`, drawn from
``numpy.random.default_rng(seed)``: the same seed, the same restarts). The answer is the
best iterate of all attempts. Joints that do not move the end effector (a dual-arm
robot's other arm) are left out of the iteration and keep q0's values
(:meth:`qpik.Robot.chain`).

The status says what that answer is:

- ``"solved"``: within ``tol_position`` (m) and ``tol_orientation`` (rad) of the target;
- ``"unreachable"``: the search ended without reaching the target although at least
  ``AGREE`` attempts ran to a stall — the target lies beyond what the robot reaches
  inside its limits (certainly so when its position is farther from the chain's first
  joint than the chain stretches), or in a basin too small for the search (fewer than 1
  in 1000 random reachable targets in ``qpik bench ik``). The search stops before the
  budget when ``AGREE_EARLY`` attempts stalled at the same best residual. The answer is
  the closest pose found, with its ``position_error``, ``orientation_error`` and
  ``distance``;
- ``"timeout"``: the budget ran out before ``AGREE`` attempts had run to a stall (raise
  ``time_budget``); the answer is the best pose so far.

With tasks below the target (``tasks=``: "reach this pose with the elbow up"), each
attempt runs in two phases. First the lower tasks ask for nothing (gain 0), so that the
target's Newton steps are not disturbed; once the target is met they get their gains
(every regulation task asks for its whole error per iteration), in the null space of the
target's level, damped by the step damping of :mod:`qpik.singular` (κ = 0.1: a full step
in a thin null space overshoots), until no joint moves by more than ``SETTLE_STEP`` (rad
or m) in a step, at most ``SETTLE_ITERATIONS`` iterations; the last iterate within
tolerance is the answer.

Both engines run the attempt: the compiled one loops in C++ (``qpik/_core/ik.cpp``), the
reference one here in Python (:func:`_descend`), with the same rules. A time budget cuts
the restarts at a time-dependent point; with a budget that does not run out, the same
seed gives the same answer on both.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import checks
from .checks import Array
from .controller import Controller
from .robot import Robot
from .tasks import ElbowTask, PoseTask
from .tasks.base import Task
from .tasks.frame import _FrameTask
from .tasks.gradient import JointLimitAvoidance, Manipulability

#: One iteration is one unit of time: the joint velocity is the iteration's displacement,
#: bounded by v_max·IK_DT (rad or m), a trust region.
IK_DT = 1.0
#: Curvature κ of :mod:`qpik.singular` (m per rad²): the step damping h = IK_DT·κ; none
#: for the target alone (damped steps converged no more often in the benchmark and cost an
#: SVD each), some with tasks below it, whose full steps in a thin null space overshoot.
IK_CURVATURE = 0.0
IK_CURVATURE_TASKS = 0.1
#: The share of the distance to a limit one iteration may close.
LIMIT_GAIN = 0.5
STALL_ITERATIONS = 6
STALL_PROGRESS = 0.1
#: Stalled attempts before a search that ends unsolved counts "unreachable", not "timeout";
#: stalled attempts at the same best residual (to SAME_RESIDUAL) that end it early.
AGREE = 3
AGREE_EARLY = 8
SAME_RESIDUAL = 1e-3
SETTLE_STEP = 1e-6
SETTLE_ITERATIONS = 50
#: An attempt's iteration cap (a stall ends it much sooner).
MAX_ITERATIONS = 1000
#: The largest error a lower task asks for in one iteration (m, or rad; Task.error_limit):
#: a far lower target is approached step by step, never frozen by the size of its request
#: (singular.freeze scales with it), and stops where it can come no closer.
LOWER_STEP = 0.1
#: ... and the target of a robot with a mobile or floating base (m, or rad): a far target
#: is then driven to at about half a metre per iteration, the base's heading steady, where
#: one Newton step on the whole error swings it (tiago 30 m away stalled on that).
BASE_STEP = 0.5
STATUSES = ("solved", "unreachable", "timeout")
#: A target farther than this from the base (m) is refused, not searched for.
MAX_TARGET_DISTANCE = 1e6
#: The time budget of a search without an iteration budget (s).
DEFAULT_TIME_BUDGET = 5e-3
_I3 = np.eye(3)


@dataclass
class IKResult:
    """The answer of :func:`ik`: a configuration inside the joint limits and how good it is.

    ``position_error`` (m) and ``orientation_error`` (rad, the angle of R_targetᵀR) are
    those of ``pose``, the end effector's pose at ``q``; ``iterations`` counts control
    steps over all attempts, ``restarts`` the attempts after the first, ``time`` the
    wall-clock seconds of the call.
    """

    q: Array
    status: str
    position_error: float
    orientation_error: float
    iterations: int
    restarts: int
    time: float
    target: pin.SE3 = field(repr=False)
    engine: str = "compiled"
    robot: Robot | None = field(default=None, repr=False)
    #: With tasks beside the target (``tasks``, ``above``): each one's error at ``q`` by
    #: name (task units: m, rad; see :func:`qpik.runner.task_errors`).
    task_errors: dict[str, dict[str, float]] = field(default_factory=dict)
    #: Which budget ended the search, "time" or "iterations" (None: it ended by itself,
    #: solved or with agreeing stalls).
    budget: str | None = None

    @property
    def pose(self) -> pin.SE3:
        """The end effector's pose at ``q`` (base frame)."""
        return self.robot.frame_pose(self.q)

    @property
    def success(self) -> bool:
        return self.status == "solved"

    @property
    def distance(self) -> float:
        """‖(position error, orientation error)‖, 1 rad counted as 1 m (the residual the
        attempts minimise)."""
        return math.hypot(self.position_error, self.orientation_error)

    def as_dict(self) -> dict[str, Any]:
        """The result as JSON-ready values (``qpik ik --json``)."""
        return {"status": self.status, "q": self.q.tolist(),
                "position_error": self.position_error,
                "orientation_error": self.orientation_error, "iterations": self.iterations,
                "restarts": self.restarts, "time": self.time, "engine": self.engine,
                "position": self.pose.translation.tolist(),
                "rotation": self.pose.rotation.tolist(), "task_errors": self.task_errors,
                "budget": self.budget}


def as_target(target: Any, name: str = "target") -> pin.SE3:
    """A pin.SE3 or a 4x4 homogeneous matrix as a checked pin.SE3."""
    if isinstance(target, pin.SE3):
        R, p = target.rotation, target.translation
    else:
        try:
            T = np.asarray(target, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be a pinocchio.SE3 or a 4x4 matrix, got "
                            f"{type(target).__name__}") from None
        if T.shape != (4, 4):
            raise ValueError(f"{name} must be a pinocchio.SE3 or a 4x4 matrix, got shape "
                             f"{T.shape}")
        if not np.isfinite(T).all():
            raise ValueError(f"{name} contains NaN or inf")
        if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
            raise ValueError(f"{name}: the last row of a homogeneous matrix must be "
                             f"[0, 0, 0, 1], got {T[3].tolist()}")
        R, p = T[:3, :3], T[:3, 3]
    if not (math.isfinite(R.sum()) and math.isfinite(p.sum())):
        raise ValueError(f"{name} contains NaN or inf")
    if np.abs(p).max() > MAX_TARGET_DISTANCE:  # (its errors would overflow)
        raise ValueError(f"{name}: position {p.tolist()} m is farther than "
                         f"{MAX_TARGET_DISTANCE:g} m from the base, beyond any robot's reach; "
                         "not a target")
    x, y, z = R.T  # columns: orthonormal and right-handed, z = x × y
    if np.abs(R.T @ R - _I3).max() > 1e-6 or np.abs(np.cross(x, y) - z).max() > 1e-6:
        raise ValueError(f"{name}: the rotation is not orthonormal with determinant +1 "
                         "(to 1e-6)")
    return target.copy() if isinstance(target, pin.SE3) else pin.SE3(R.copy(), p.copy())


def check_seed(seed: Any) -> None:
    """A restart seed: None or a non-negative integer, else a ValueError naming it."""
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, numbers.Real)
                             or not math.isfinite(seed) or int(seed) != seed or seed < 0):
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")


def pose_errors(pose: pin.SE3, target: pin.SE3) -> tuple[float, float]:
    """(‖p − p_target‖ in m, angle of R_targetᵀR in rad)."""
    ep = float(np.linalg.norm(pose.translation - target.translation))
    eo = float(np.linalg.norm(pin.log3(target.rotation.T @ pose.rotation)))
    return ep, eo


@dataclass
class _Spec:
    fid: int
    target: pin.SE3
    tol_position: float
    tol_orientation: float
    settle_iterations: int
    #: The residual STALL_ITERATIONS iterations can remove at most (inf: all of it): the
    #: progress an attempt must make is STALL_PROGRESS of the smaller of it and the
    #: residual, so that a mobile base travelling at its bounded rate is not stalled.
    span: float = math.inf


class IKSolver:
    """Position-level IK for one robot (and optional lower-priority tasks), built once
    and reused: :func:`ik` keeps one per robot, :func:`qpik.ik_batch` one per worker.

    ``tasks`` are the levels below the target: a task file (path, shipped name or
    :class:`qpik.Scenario` for the same robot: its levels, W and limits' margin; not its
    obstacles or support polygon, a ValueError), or a sequence of tasks and
    ``(task, priority)`` pairs (priority 1 and below; 0 is the target's). Every regulation
    task then asks for its whole error per iteration (gain 1) up to ``LOWER_STEP``; the
    gradient tasks keep their gains; trajectories are read at t = 0. A lower task gets as
    close to its target as the target's null space and the limits allow, and
    ``IKResult.task_errors`` says how close. ``above`` are tasks held above the target
    (a humanoid's feet as :class:`qpik.tasks.ContactTask`: the target is then reached,
    or reported unreachable, without moving them), gain 1, in both phases. ``engine`` is
    the controller's ("auto" runs the compiled loop).

    On a robot with a mobile or floating base the target asks for at most ``BASE_STEP``
    per iteration (``Task.error_limit``): a target 30 m away is driven to at that rate
    rather than by one Newton step that swings the base's heading, and the progress an
    attempt must show is measured against that rate (a steady travel is not a stall).
    """

    def __init__(self, robot: Robot, tasks: Any = None, engine: str = "auto",
                 above: Sequence[Task] = ()) -> None:
        if not isinstance(robot, Robot):
            raise TypeError(f"robot must be a qpik.Robot (qpik.load_robot(...)), got "
                            f"{type(robot).__name__}")
        self.robot = robot
        margin, W, pairs = 0.0, None, []
        above = _above_tasks(robot, above)
        if tasks is not None or above or robot.closures:
            if tasks is not None:
                margin, W, pairs = _task_levels(robot, tasks)
            # (a closed mechanism keeps every joint: its loops run through them all)
            chain, self._q_index = robot, None
        else:  # only the joints that move the end effector: the others keep q0's values
            chain, self._q_index = robot.chain()
            if chain is robot:
                self._q_index = None
        self.chain = chain
        curvature = IK_CURVATURE_TASKS if pairs else IK_CURVATURE
        self.controller = Controller(chain, IK_DT, W, limit_gain=LIMIT_GAIN, margin=margin,
                                     engine=engine, curvature=curvature)
        self.task = self._levels(pairs, above)
        if chain.base != "fixed" and self.task.error_limit is None:
            self.task.error_limit = BASE_STEP
        #: The tasks below the target and their gains in the second phase.
        self._lower = [(t, t.gain) for t, _ in pairs if t is not self.task]
        self._above = above
        self._others = [*above, *(t for t, _ in self._lower)]
        self.lower_levels = bool(self._lower)
        self._set_lower_gains(False)
        self.fid = chain.task_frame_id()
        self._descent = None
        if self.controller.engine == "compiled":  # built now, not in the first budget
            from .engine import core

            self._descent = core().Descent(chain.nq)
        self._root = _chain_reach(chain, self.fid) if chain.base == "fixed" else None
        lim = chain.limited
        m = self.controller.margin
        self._lim_index = chain.tangent_index[lim]
        self._lim_lo = chain.tangent_q_min[lim] + m
        self._lim_hi = chain.tangent_q_max[lim] - m
        # One solve at home's own pose builds what the first step builds (held targets,
        # the QP's workspace) outside any caller's time budget.
        self.solve(robot.frame_pose(robot.home), time_budget=1.0)

    def _levels(self, pairs: list[tuple[Task, int]], above: list[Task]) -> Task:
        """Add the tasks and return the target's: a task file's full pose task on the end
        effector, else a log-error PoseTask above them all (but the ``above`` tasks)."""
        c, chain = self.controller, self.chain
        own = [t for t, _ in pairs if _on_end_effector(t, chain)]
        full = (None, list(range(6)))
        if own and not (isinstance(own[0], PoseTask) and own[0]._mask_arg in full):
            raise ValueError(f"tasks: task {own[0].name!r} on the end effector "
                             f"{chain.end_effector!r} must be a pose task with every "
                             "component: the IK's target is a full pose")
        target = own[0] if own else PoseTask(target=chain.frame_pose(chain.home), error="log")
        top = 1 if above else 0  # the target's priority
        for task in above:
            task.gain = 1.0 / IK_DT
            c.add_task(task, 0)
        shift = top if own else top + 1
        if not own:
            c.add_task(target, top)
        for task, prio in pairs:
            if not isinstance(task, (JointLimitAvoidance, Manipulability)):
                task.gain = 1.0 / IK_DT  # the whole error per iteration, up to LOWER_STEP
                if task is not target and task.error_limit is None:
                    task.error_limit = LOWER_STEP
            c.add_task(task, prio + shift)
        if own:
            target.trajectory = None  # the target is the IK's, not the file's motion
        return target

    @property
    def engine(self) -> str:
        return self.controller.engine

    def solve(self, target: Any, q0: Any = None, tol_position: float = 1e-6,
              tol_orientation: float = 1e-5, time_budget: float | None = None,
              seed: int | None = None, max_iterations: int | None = None) -> IKResult:
        """:func:`qpik.ik` with this solver's robot and tasks: ``target`` (a pinocchio.SE3
        or 4x4 matrix), ``q0``, ``tol_position`` (m), ``tol_orientation`` (rad),
        ``time_budget`` (s), ``seed`` and ``max_iterations`` as there; returns an
        :class:`IKResult`."""
        t0 = time.perf_counter()
        T = as_target(target)
        tol_position = checks.number(tol_position, "tol_position", positive=True)
        tol_orientation = checks.number(tol_orientation, "tol_orientation", positive=True)
        if max_iterations is not None:
            max_iterations = checks.count(max_iterations, "max_iterations")
        if time_budget is not None:
            time_budget = checks.number(time_budget, "time_budget", positive=True)
        elif max_iterations is None:
            time_budget = DEFAULT_TIME_BUDGET
        else:
            time_budget = math.inf  # the iteration budget alone: reproducible
        left = math.inf if max_iterations is None else max_iterations
        check_seed(seed)
        r = self.chain
        q_full = self._start(q0)
        q = q_full if self._q_index is None else q_full[self._q_index]
        self._set_target(T)
        limit = self.task.error_limit
        spec = _Spec(self.fid, T, tol_position, tol_orientation, 0,
                     math.inf if limit is None else STALL_ITERATIONS * limit)
        rng = None
        beyond = self._beyond_reach(T)
        deadline = t0 + time_budget
        best_q, best, best_e, best_held = q, (math.inf, math.inf), math.inf, False
        tol_above = max(tol_position, tol_orientation)
        iterations, attempts, stalls = 0, 0, []
        status, budget = "", None
        while not status:
            outcome, n, q_a, ep, eo = self._attempt(q, spec, deadline - time.perf_counter(),
                                                    int(min(MAX_ITERATIONS, left)))
            attempts += 1
            iterations += n
            left -= n
            e = math.hypot(ep, eo)
            held = self._held(q_a, tol_above)
            if outcome == "converged" and not held:
                outcome = "stalled"  # at the target with a task above it broken: no answer
            if outcome == "converged" or (held, -e) > (best_held, -best_e):
                best_q, best, best_e, best_held = q_a, (ep, eo), e, held
            if outcome == "converged":
                status = "solved"
            elif outcome == "stalled":
                stalls.append(e)
            if not status and _agreeing(stalls, best_e) >= AGREE_EARLY:
                status = "unreachable"
            elif not status and (left <= 0 or time.perf_counter() >= deadline):
                budget = "iterations" if left <= 0 else "time"
                status = "unreachable" if beyond or len(stalls) >= AGREE else "timeout"
            elif not status:
                if rng is None:
                    rng = _Restarts(r, seed)
                q = rng.next()
        if status == "solved" and self.lower_levels:
            best_q, best, n = self._settle(best_q, best, spec, deadline)
            iterations += n
        elif status != "solved" and not best_held:
            best_q, n = self._hold_above(best_q, tol_above)
            best = pose_errors(self.chain.frame_pose(best_q), T)
            iterations += n
        if self._q_index is not None:
            q_full[self._q_index] = best_q
            best_q = q_full
        errors = {}
        if self._others:
            from .runner import task_errors

            errors = task_errors(self.chain, self._others, best_q, 0.0)
        return IKResult(best_q, status, best[0], best[1], iterations, attempts - 1,
                        time.perf_counter() - t0, T, self.controller.engine, self.robot,
                        errors, budget)

    def _hold_above(self, q: Array, tol: float) -> tuple[Array, int]:
        """The tasks above the target brought back within ``tol`` from q, the target and
        the lower tasks silent (an unreachable target's long steps leave the contacts off
        by their second-order drift): at most SETTLE_ITERATIONS steps."""
        silent = [self.task, *(t for t, _ in self._lower)]
        gains = [t.gain for t in silent]
        c, n = self.controller, 0
        try:
            for t in silent:
                t.gain = 0.0
            while n < SETTLE_ITERATIONS and not self._held(q, tol):
                c.time = 0.0
                q = c.step(q)
                n += 1
        finally:
            for t, g in zip(silent, gains, strict=True):
                t.gain = g
        return q, n

    def _held(self, q: Array, tol: float) -> bool:
        """Whether every task above the target is within ``tol`` at q (m or rad)."""
        if not self._above:
            return True
        from .runner import task_errors

        return all(e["error"] <= tol for e in
                   task_errors(self.chain, self._above, q, 0.0).values())

    def _beyond_reach(self, T: pin.SE3) -> bool:
        """Whether the target's position is farther from the chain's first joint than the
        chain can stretch (a certificate that it is unreachable; fixed bases only)."""
        if self._root is None:
            return False
        return float(np.linalg.norm(T.translation - self._root[0])) > self._root[1]

    def _set_lower_gains(self, on: bool) -> None:
        """First phase: the lower tasks ask for nothing (gain 0), so that the target's
        Newton steps are not disturbed; second phase: their own gains."""
        for task, gain in self._lower:
            task.gain = gain if on else 0.0

    def _set_target(self, T: pin.SE3) -> None:
        """The frame task's target, T already checked: straight into the compiled twin
        when one runs (Task.set_target would push every parameter again)."""
        task = self.task
        task._target = T
        twin = task._twin
        if twin is not None:
            twin[0].set_target(twin[1], T.homogeneous)

    def _settle(self, q: Array, errors: tuple[float, float], spec: _Spec, deadline: float):
        """Second phase from a solution: the lower tasks on, the last iterate within
        tolerance kept (the budget left, at least SETTLE_ITERATIONS' worth of a chance)."""
        self._set_lower_gains(True)
        try:
            settle = dataclasses.replace(spec, settle_iterations=SETTLE_ITERATIONS)
            outcome, n, q_s, ep, eo = self._attempt(q, settle, deadline - time.perf_counter())
        finally:
            self._set_lower_gains(False)
        if outcome != "converged":  # not even the start counted: keep the first phase's
            return q, errors, n
        return q_s, (ep, eo), n

    def _start(self, q0: Any) -> Array:
        """q0 (default: home) moved inside the limits: a start outside them would only
        approach them geometrically and never be a valid answer."""
        r = self.robot
        q = r.home.copy() if q0 is None else r.check_q(q0, "q0").copy()
        chain = q if self._q_index is None else q[self._q_index]
        idx = self._lim_index
        chain[idx] = np.clip(chain[idx], self._lim_lo, self._lim_hi)
        if self._q_index is not None:
            q[self._q_index] = chain
        return q

    def _attempt(self, q: Array, spec: _Spec, budget: float,
                 max_iterations: int = MAX_ITERATIONS):
        c = self.controller
        if self._descent is not None:
            step = c._compiled
            if step._dirty[0]:
                step._refresh(q)
            out = np.empty(self.chain.nq)
            T = spec.target
            outcome, n, ep, eo = self._descent.run(
                step.core, q, spec.fid, T.rotation, T.translation, spec.tol_position,
                spec.tol_orientation, STALL_ITERATIONS, STALL_PROGRESS, spec.span,
                spec.settle_iterations, SETTLE_STEP, max_iterations, max(budget, 0.0), out)
            return outcome, n, out, ep, eo
        return _descend(c, q, spec, budget, max_iterations)


def _chain_reach(robot: Robot, fid: int) -> tuple[Array, float] | None:
    """(origin of the frame's first joint, a bound of the frame's distance from it): the
    joint offsets after it, the frame's offset and prismatic travel, as Robot.reach."""
    m = robot.model
    chain = [j for j in m.supports[m.frames[fid].parentJoint] if j > 0]
    if not chain:
        return None
    length = float(np.linalg.norm(m.frames[fid].placement.translation))
    for j in chain:
        if j != chain[0]:
            length += float(np.linalg.norm(m.jointPlacements[j].translation))
        if m.joints[j].shortname().startswith("JointModelP") and m.joints[j].nq == 1:
            i = m.joints[j].idx_q
            travel = max(abs(robot.q_min[i]), abs(robot.q_max[i]))
            if not np.isfinite(travel):
                return None
            length += float(travel)
    origin = np.array(m.jointPlacements[chain[0]].translation)  # the base frame's, fixed
    return origin, length


class _Restarts:
    """Start configurations drawn in blocks from numpy.random.default_rng(seed) (one
    vectorised draw costs about what one configuration does)."""

    BLOCK = 16

    def __init__(self, robot: Robot, seed: int | None) -> None:
        self.robot = robot
        self.rng = np.random.default_rng(0 if seed is None else int(seed))
        self.block, self.i = None, self.BLOCK

    def next(self) -> Array:
        if self.i == self.BLOCK:
            self.block, self.i = self.robot.random_configuration(self.rng, size=self.BLOCK), 0
        self.i += 1
        return self.block[self.i - 1]


def _agreeing(stalls: list[float], best: float) -> int:
    """How many stalled attempts ended at the best residual (to SAME_RESIDUAL of it)."""
    return sum(e <= best * (1.0 + SAME_RESIDUAL) for e in stalls)


def _descend(c: Controller, q0: Array, spec: _Spec, budget: float,
             max_iterations: int = MAX_ITERATIONS):
    """One attempt on the reference engine (twin of ``Descent::run`` in ik.cpp):
    (outcome, iterations, best q, its position and orientation errors)."""
    deadline = time.perf_counter() + budget
    robot = c.robot
    best, ref, since, converged_at = math.inf, math.inf, 0, -1
    q, best_q, ep_best, eo_best = q0, q0, math.inf, math.inf
    n = 0
    for it in range(max_iterations):
        c.time = 0.0  # a trajectory is read at t = 0: IK solves for one instant
        q_next = c.step(q)
        n = it + 1
        ep, eo = pose_errors(robot.data.oMf[spec.fid], spec.target)  # the step's kinematics
        e = math.hypot(ep, eo)
        within = ep <= spec.tol_position and eo <= spec.tol_orientation
        if within or (converged_at < 0 and e < best):
            best, best_q, ep_best, eo_best = e, q, ep, eo
        if within and converged_at < 0:
            converged_at = it
        if converged_at >= 0:
            step = float(np.abs(c.last.qdot).max()) * c.dt
            if spec.settle_iterations == 0 or (within and step <= SETTLE_STEP) or \
                    it - converged_at >= spec.settle_iterations:
                return "converged", n, best_q, ep_best, eo_best
        elif ref == math.inf or ref - e > STALL_PROGRESS * min(ref, spec.span):
            ref, since = e, it
        elif it - since >= STALL_ITERATIONS:
            return "stalled", n, best_q, ep_best, eo_best
        if time.perf_counter() >= deadline:
            return ("converged" if converged_at >= 0 else "timeout"), n, best_q, ep_best, \
                eo_best
        q = q_next
    return ("converged" if converged_at >= 0 else "exhausted"), n, best_q, ep_best, eo_best


def _task_levels(robot: Robot, tasks: Any):
    """(margin, W, [(task, priority)]) for ``tasks``, a task file or a sequence of tasks
    and pairs."""
    from .taskfile import Scenario, find_task_file, load_task_file, make_task

    if isinstance(tasks, (str, Path)):
        tasks = load_task_file(find_task_file(tasks))
    if isinstance(tasks, Scenario):
        sc = tasks
        if sc.robot.urdf_xml != robot.urdf_xml or sc.robot.end_effector != robot.end_effector:
            raise ValueError(f"tasks: the task file {sc.path} is for robot "
                             f"{sc.robot.name!r}, not {robot.name!r}")
        pairs = [(make_task(spec), k) for k, level in enumerate(sc.levels) for spec in level]

        for table, present in (("[[obstacles]]", sc.collisions is not None),
                               ("[support]", sc.support is not None)):
            if present:
                # Their rows bound a velocity over one control period (the damper's
                # second-order margin grows with dt²): at IK's unit step they would not
                # hold at a feasible configuration.
                raise ValueError(f"tasks: {sc.path} has {table}; position-level IK takes "
                                 "a task file's levels, weights and limits, not its "
                                 "collision or support rows")
        return float(sc.limits["margin"]), sc.W, pairs
    if isinstance(tasks, (Task, tuple)):
        tasks = [tasks]
    if not isinstance(tasks, Sequence):
        raise TypeError(f"tasks must be a task file (path or name), a qpik.Scenario or a "
                        f"sequence of tasks and (task, priority) pairs, got "
                        f"{type(tasks).__name__}")
    pairs = []
    for k, item in enumerate(tasks):
        task, prio = (item, 1) if isinstance(item, Task) else _pair(item, k)
        if _on_end_effector(task, robot):
            raise ValueError(f"tasks[{k}]: task {task.name!r} is on the end effector "
                             f"{robot.end_effector!r}, whose pose the IK's target sets; "
                             "leave it out or give it another frame")
        pairs.append((task, prio - 1))  # the target's level goes on top: back to >= 1
    return 0.0, None, pairs


def _above_tasks(robot: Robot, above: Any) -> list[Task]:
    """``above`` checked: tasks (not on the end effector, whose pose is the target's)."""
    if isinstance(above, Task):
        above = [above]
    out = []
    for k, task in enumerate(above):
        if not isinstance(task, Task):
            raise TypeError(f"above[{k}] must be a qpik task, got {task!r}")
        if _on_end_effector(task, robot):
            raise ValueError(f"above[{k}]: task {task.name!r} is on the end effector "
                             f"{robot.end_effector!r}, whose pose the IK's target sets")
        out.append(task)
    return out


def _on_end_effector(task: Task, robot: Robot) -> bool:
    if not isinstance(task, _FrameTask):
        return False
    default = robot.elbow if isinstance(task, ElbowTask) else robot.end_effector
    return (task.frame or default) == robot.end_effector


def _pair(item: Any, k: int) -> tuple[Task, int]:
    if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], Task)):
        raise TypeError(f"tasks[{k}] must be a qpik task or a (task, priority) pair, got "
                        f"{item!r}")
    prio = item[1]
    if isinstance(prio, bool) or int(prio) != prio or prio < 1:
        raise ValueError(f"tasks[{k}]: priority must be an integer >= 1 (0 is the "
                         f"target's), got {prio!r}")
    return item[0], int(prio)


def ik(robot: Robot, target: Any, q0: Any = None, tasks: Any = None,
       tol_position: float = 1e-6, tol_orientation: float = 1e-5,
       time_budget: float | None = None, seed: int | None = None,
       above: Sequence[Task] = (), max_iterations: int | None = None) -> IKResult:
    """A joint configuration inside the limits that puts the robot's end effector at
    ``target`` (a pinocchio.SE3 or a 4x4 matrix, base frame), starting from ``q0``
    (default: home), with restarts from random configurations drawn with ``seed``
    (None: 0) until ``time_budget`` (s; default 5 ms) or ``max_iterations`` (control
    steps over all attempts) runs out; see the module doc for the statuses. With
    ``max_iterations`` alone the search does not look at the clock, so that the same
    seed gives the same answer on any machine at any load (a batch's share of
    timeouts then does not depend on how busy the machine is); ``IKResult.budget``
    says which budget ended it.

    It stops where the position error is below ``tol_position`` (m) and the orientation
    error below ``tol_orientation`` (rad); returns an :class:`IKResult`.

    ``tasks`` (see :class:`IKSolver`) are strictly below the target, ``above`` strictly
    above it (a humanoid's contacts). Without them the solver is built once per robot and
    kept; with them, build an :class:`IKSolver` once and call its ``solve`` to avoid
    rebuilding it.
    """
    if tasks is not None or above:
        return IKSolver(robot, tasks, above=above).solve(target, q0, tol_position,
                                                         tol_orientation, time_budget, seed,
                                                         max_iterations)
    solver = getattr(robot, "_ik_solver", None)
    if solver is None:
        solver = robot._ik_solver = IKSolver(robot)
    return solver.solve(target, q0, tol_position, tol_orientation, time_budget, seed,
                        max_iterations)

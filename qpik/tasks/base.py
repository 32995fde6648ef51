"""The task interface shared by every task."""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..checks import Array

if TYPE_CHECKING:
    from ..robot import Robot
    from ..trajectory import Trajectory


_F64 = np.dtype(np.float64)


class Task(abc.ABC):
    """A task of full dimension ``full_dim``, optionally masked to some components.

    Subclasses fill ``self._J`` (full_dim x nv) and ``self._e`` (full_dim) in
    ``_evaluate``; the base class applies the mask, the gain and the feedforward term
    ṗ = ṗ_ff + K·e and returns views into buffers allocated once in ``bind``.
    A trajectory, if set, moves the task's reference by an offset with known velocity
    (the feedforward) in the task's own coordinates.
    """

    full_dim: int = 0
    #: The task's type; assign an instance's ``name`` to tell tasks apart (task files name
    #: theirs), as in ``Solution.stalled`` and the run report's ``final_errors``.
    name: str = "task"
    #: Whether the task has an error that should converge (qpik.progress reports it
    #: stalled when it stops); a task that asks for a velocity has none.
    can_stall: bool = True
    #: Whether K·e is the velocity the task asks for (gradient and linear tasks) rather
    #: than K times a position error: the acceleration level then drives J q̇ towards it,
    #: ẍ = K_d (K·e − J q̇), instead of the PD on e (:meth:`compute_acceleration`).
    asks_velocity: bool = False
    #: Whether the task's map q ↦ x is curved (a frame's pose, an elbow): only such rows
    #: get the step damping of :mod:`qpik.singular` near their singular directions. A task
    #: with a constant Jacobian (a posture, any joint-space row) has no second-order term
    #: and none (:func:`qpik.singular.curved_damping`) — except on a closed mechanism
    #: (:func:`damped_tasks`).
    curved: bool = True

    # -- the type's declaration (qpik.tasks.registry) ------------------------------------
    #: The kind of its compiled twin, a factory registered in qpik/_core by
    #: ``QPIK_REGISTER_TASK`` (``qpik._compiled.TASK_KINDS``); None: the compiled step
    #: calls the task's ``_evaluate`` back (a user's own task).
    compiled_kind: ClassVar[str | None] = None
    #: The keys a task file's table of this type takes besides the common ones (type,
    #: name, gain, weight, trajectory, kp, kd), with their TOML types: a type, a tuple of
    #: types, a :class:`Choice` or a sub-table's schema (a dict); None: the type is not
    #: in task files.
    file_keys: ClassVar[dict[str, Any] | None] = None
    #: The keys of :attr:`file_keys` that a task file's table must give.
    file_required: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def file_dim(cls, robot: Robot, table: dict[str, Any]) -> int:
        """The full dimension of a task file's task of this type on ``robot`` given its
        ``table`` (before it is built: masks and trajectories are checked against it)."""
        return cls.full_dim

    @classmethod
    def file_reference_dim(cls, robot: Robot, table: dict[str, Any]) -> int:
        """The dimension of a task file's trajectory for this type on ``robot`` given its
        ``table`` (its :attr:`reference_dim`, before the task is built)."""
        return cls.file_dim(robot, table)

    @property
    def reference_dim(self) -> int:
        """The coordinates the task's reference moves in — a trajectory's offsets, a
        streamed velocity and acceleration: its rows (full_dim), or for a task whose rows
        follow from a smaller reference (a grasp's object pose) that one's."""
        return self.full_dim

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> Task:
        """The task a validated task-file table asks for (``spec``: the table's values as
        :mod:`qpik.taskfile` reads them, e.g. ``target`` as an SE3)."""
        raise TypeError(f"{cls.__name__} is not built from task files")

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        """(integers, reals) the compiled twin of kind :attr:`compiled_kind` is built from
        (frame ids, row ranges, constant vectors), after ``bind``."""
        return [], []

    def twin_parameters(self) -> Array | None:
        """The values the twin takes besides its target at every refresh
        (``Controller.set_parameters``), or None when it takes none."""
        return None

    def has_target(self) -> bool:
        """Whether the task takes a target (:meth:`set_target`)."""
        return type(self)._target_values is not Task._target_values

    def __init__(self, gain: float = 1.0, mask: Sequence[int] | None = None) -> None:
        #: The compiled twins of this task (see :mod:`qpik.engine`): each is told of every
        #: parameter change by ``_changed``.
        self._watchers: list[Any] = []
        #: (compiled controller, task index) while a compiled step runs this task.
        self._twin: tuple[Any, int] | None = None
        #: [target setter, stream setter, stream set, SE3 target setter] of the only
        #: compiled twin, bound to the task's index (Task.set_target's fast path); None
        #: otherwise.
        self._push_target: Any = None
        self.gain = gain
        self._mask_arg = None if mask is None else [int(i) for i in mask]
        self._trajectory: Trajectory | None = None
        self.robot: Robot | None = None
        self._time = 0.0
        self._ref_cache: tuple[float, Any, Any] = (float("nan"), None, None)
        self._kp: float | None = None
        self._kd: float | None = None
        self._error_limit: float | None = None
        #: The streamed reference velocity and acceleration (set_target), task coordinates.
        self._stream_v: Array | None = None
        self._stream_a: Array | None = None

    def _changed(self) -> None:
        for twin in self._watchers:
            twin.changed(self)

    @property
    def gain(self) -> float:
        """K of ṗ = ṗ_ff + K·e (1/s)."""
        return self._gain

    @gain.setter
    def gain(self, value: float) -> None:
        from ..checks import number

        value = number(value, "gain")
        if value < 0:
            raise ValueError(f"gain must be >= 0, got {value}")
        self._gain = value
        self._changed()

    @property
    def error_limit(self) -> float | None:
        """The largest error ‖e‖ (of the controlled components, in the task's units; 1 rad
        counts as 1 m) that the task asks for at once, or None (any): a larger error is
        asked for along its own direction at this size, so that a far target is
        approached at a bounded rate (position-level IK's lower tasks and mobile bases)."""
        return self._error_limit

    @error_limit.setter
    def error_limit(self, value: float | None) -> None:
        if value is not None:
            from ..checks import number

            value = number(value, "error_limit")
            if not value > 0:
                raise ValueError(f"error_limit must be > 0 or None, got {value}")
        self._error_limit = value
        self._changed()

    def _error_scale(self) -> float:
        """min(1, error_limit/‖e‖) of the controlled components (after _evaluate)."""
        limit = self._error_limit
        if limit is None:
            return 1.0
        e = self._e[self.mask] if self._masked else self._e
        norm = float(np.sqrt(e @ e))
        return limit / norm if norm > limit else 1.0

    @property
    def kp(self) -> float:
        """K_p of the acceleration level (1/s²); default K², so that the error decays as
        at velocity level, critically damped with K_d = 2K."""
        return self._gain**2 if self._kp is None else self._kp

    @kp.setter
    def kp(self, value: float | None) -> None:
        self._kp = None if value is None else self._nonneg(value, "kp")
        self._changed()

    @property
    def kd(self) -> float:
        """K_d of the acceleration level (1/s); default 2√K_p (critical damping), and for
        a task that asks a velocity (:attr:`asks_velocity`) K_d = 2K."""
        if self._kd is not None:
            return self._kd
        return 2.0 * self._gain if self.asks_velocity else 2.0 * np.sqrt(self.kp)

    @kd.setter
    def kd(self, value: float | None) -> None:
        self._kd = None if value is None else self._nonneg(value, "kd")
        self._changed()

    @staticmethod
    def _nonneg(value: Any, name: str) -> float:
        from ..checks import number

        value = number(value, name)
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value}")
        return value

    @property
    def trajectory(self) -> Trajectory | None:
        """The reference's trajectory (offsets in the task's coordinates), or None."""
        return self._trajectory

    @trajectory.setter
    def trajectory(self, trajectory: Trajectory | None) -> None:
        if trajectory is not None and self.robot is not None:
            trajectory.resize(self.reference_dim)
        self._trajectory = trajectory
        self._changed()

    # -- set-up ----------------------------------------------------------------------
    def bind(self, robot: Robot) -> None:
        """Resolve names and allocate buffers for this robot (called by add_task)."""
        self.robot = robot
        self._setup(robot)
        full = self.full_dim
        mask = list(range(full)) if self._mask_arg is None else self._mask_arg
        if not mask or len(set(mask)) != len(mask) or min(mask) < 0 or max(mask) >= full:
            raise ValueError(
                f"{self.name}: mask must list distinct components in 0..{full - 1}, "
                f"got {self._mask_arg}")
        self.mask = np.array(mask, dtype=int)
        self._masked = len(mask) != full
        self._J = np.zeros((full, robot.nv))
        self._e = np.zeros(full)
        self._ff = np.zeros(full)
        self._pdot = np.zeros(len(mask))
        self._drift = np.zeros(full)  # J̇ q̇ (acceleration level)
        self._acc = np.zeros(full)
        self._xddot = np.zeros(len(mask))
        if self.trajectory is not None:
            self.trajectory.resize(self.reference_dim)

    def follow(self, trajectory: Trajectory | None) -> Task:
        """Move the reference along ``trajectory`` (offsets in the task's coordinates)."""
        self.trajectory = trajectory
        return self

    def set_target(self, target: Any, velocity: Any = None, acceleration: Any = None) -> None:
        """Move the task's reference to ``target`` (as the task takes it: see its class)
        with the reference's ``velocity`` and ``acceleration`` as feedforward, each
        :attr:`reference_dim` numbers in the task's own coordinates (a frame task's twist
        rows [v; ω] in base coordinates, as its split error's rows; a grasp's object
        twist; m/s, rad/s and their rates): ṗ = ṗ_ff + K·e at velocity level,
        ẍ = ẍ_d + K_d(ẋ_d − J q̇) + K_p e − J̇ q̇ at acceleration level. None is zero; a
        target set without them has none (a teleoperation loop streams them with every
        target). A compiled twin gets the target straight away, nothing else."""
        self._set_reference(target)
        streamed = velocity is not None or acceleration is not None
        push = self._push_target  # the one compiled twin's setters, bound to the task
        fast = push is not None and not self.hold_pending()
        v = a = None
        if streamed or self._stream_v is not None or self._stream_a is not None:
            # (the twin checks finiteness itself on the fast path)
            v = self._stream_vector(velocity, "velocity", not fast)
            a = self._stream_vector(acceleration, "acceleration", not fast)
        if fast:
            push[0](self._target_values())
            if streamed or push[2]:
                push[1](v, a)
                push[2] = streamed
            self._stream_v, self._stream_a = v, a
            return
        self._stream_v, self._stream_a = v, a
        for twin in self._watchers:
            twin.target_changed(self)

    def _set_reference(self, target: Any) -> None:
        """Check and store the target (no push to a twin: set_target does that)."""
        raise TypeError(f"task {self.name!r} ({type(self).__name__}) has no target to set")

    def _target_values(self) -> Array:
        """The target as the compiled twin takes it (Controller.set_target)."""
        raise TypeError(f"task {self.name!r} ({type(self).__name__}) has no target")

    def _stream_vector(self, x: Any, name: str, finite: bool = True) -> Array | None:
        """A streamed velocity or acceleration: reference_dim numbers, copied; their
        finiteness checked here unless a compiled twin does (``finite=False``)."""
        if x is None:
            return None
        full = self.reference_dim
        if x.__class__ is not np.ndarray or x.dtype is not _F64 or x.shape != (full,):
            from ..checks import vector

            return vector(x, f"{self.name}: {name}", full).copy()
        if finite and not math.isfinite(x.dot(x)):  # (a reduction costs 1 µs, a dot 0.3)
            raise ValueError(f"{self.name}: {name} contains NaN or inf: {x}")
        return x.copy()

    def _stream_rows(self, x: Array, acceleration: bool) -> Array:
        """A streamed velocity or acceleration (base coordinates) in the task's own rows;
        a frame task turns it into its frame's axes where it works in them."""
        return x

    def _feedforward(self) -> Array | None:
        """ṗ_ff in the task's rows: the trajectory's velocity (``_ff``, filled by
        _evaluate) and the streamed one; None when there is none."""
        traj = self.trajectory is not None
        if self._stream_v is None:
            return self._ff if traj else None
        rows = self._stream_rows(self._stream_v, False)
        return self._ff + rows if traj else rows

    def hold_pending(self) -> bool:
        """Whether the task still has to take its target from the first configuration."""
        return False

    def resolve_hold(self) -> None:  # noqa: B027 (most tasks hold nothing)
        """Take the held target from the robot's current kinematics (what the first
        ``compute`` does); the compiled engine calls it before its first step."""

    def _setup(self, robot: Robot) -> None:
        """Resolve frames for ``robot``; default: nothing to resolve."""
        return None

    @property
    def dim(self) -> int:
        """m, the number of controlled components."""
        return len(self.mask) if hasattr(self, "mask") else (
            len(self._mask_arg) if self._mask_arg is not None else self.full_dim)

    def set_time(self, t: float) -> None:
        """The time ``t`` (s) the trajectory is read at (the controller's clock)."""
        self._time = t

    # -- per step ----------------------------------------------------------------------
    @abc.abstractmethod
    def _evaluate(self, q: Array) -> None:
        """Fill self._J and self._e at q (kinematics already updated), and self._ff
        (the trajectory's feedforward) when the task follows a trajectory.

        q is read-only, and valid for the call only: the compiled step fills one array in
        place each step (copy it to keep it)."""

    def compute(self, q: Array) -> tuple[Array, Array]:
        """(J, ṗ) at q, masked. Requires robot.update(q) to have been called."""
        self._evaluate(q)
        gain = self.gain if self._error_limit is None else self.gain * self._error_scale()
        ff = self._feedforward()
        if self._masked:
            full = gain * self._e
            if ff is not None:
                full += ff
            np.take(full, self.mask, out=self._pdot)
            return self._J[self.mask], self._pdot
        np.multiply(self._e, gain, out=self._pdot)
        if ff is not None:
            self._pdot += ff
        return self._J, self._pdot

    # -- acceleration level (qpik.acceleration) ------------------------------------------
    def acceleration_form(self) -> str | None:
        """Why this task cannot run at acceleration level, or None when it can."""
        return None

    def _evaluate_drift(self, q: Array, v: Array) -> None:
        """Fill self._drift with J̇ q̇ at (q, v) after ``_evaluate`` (the robot's kinematics
        updated with v and zero acceleration); default: a constant J, no drift."""
        self._drift[:] = 0.0

    def _feedforward_acceleration(self) -> Array:
        """ö(t) of the trajectory in the task's coordinates (frame tasks in local axes
        rotate it)."""
        return self.trajectory.acceleration(self._time)

    def compute_acceleration(self, q: Array, v: Array) -> tuple[Array, Array]:
        """(J, ẍ) at (q, v), masked: the resolved-acceleration reference

            ẍ = ö + K_d (ȯ − J q̇) + K_p e − J̇ q̇

        (Luh, Walker and Paul), so that J q̈ = ẍ makes the error obey ë + K_d ė + K_p e
        = 0; a task that asks a velocity (``asks_velocity``) gets ẍ = K_d (K e − J q̇) −
        J̇ q̇. Requires the robot's kinematics at (q, v) (:meth:`qpik.Robot.update_motion`).
        """
        self._evaluate(q)
        self._evaluate_drift(q, v)
        acc = self._acc
        np.dot(self._J, v, out=acc)
        kd, scale = self.kd, self._error_scale()
        if self.asks_velocity:
            acc *= -kd
            acc += (kd * self.gain * scale) * self._e
        else:
            acc *= -kd
            acc += (self.kp * scale) * self._e
            ff = self._feedforward()
            if ff is not None:
                acc += kd * ff
            if self.trajectory is not None:
                acc += self._feedforward_acceleration()
            if self._stream_a is not None:
                acc += self._stream_rows(self._stream_a, True)
        acc -= self._drift
        if self._masked:
            np.take(acc, self.mask, out=self._xddot)
            return self._J[self.mask], self._xddot
        self._xddot[:] = acc
        return self._J, self._xddot

    def error(self, q: Array) -> Array:
        """e(q) of the controlled components (after the last compute's kinematics)."""
        return self._e[self.mask].copy()

    def reference_offset(self) -> tuple[Array | None, Array | None]:
        """Trajectory offset and its velocity at the current time (None if no trajectory)."""
        if self.trajectory is None:
            return None, None
        if self._ref_cache[0] != self._time or self._ref_cache[1] is not self.trajectory:
            self._ref_cache = (self._time, self.trajectory, self.trajectory(self._time))
        return self._ref_cache[2]

    def describe(self) -> dict[str, Any]:
        """The task's settings as a dict (the run report's)."""
        return {"type": type(self).name, "name": self.name, "dim": self.dim,
                "gain": self.gain, "kp": self.kp, "kd": self.kd}


def damped_tasks(tasks: Sequence[tuple[Task, int]], robot: Robot) -> list[bool]:
    """Per (task, priority), whether the step damping of :mod:`qpik.singular` reads the
    task's rows: where its map is curved, and on a closed mechanism every task of a
    level that holds no curved one. The loop closures hold q on a curved manifold, so a
    joint-space row is a curved map of the mechanism's free coordinates: a four-bar's
    rocker driven toward its extreme (a dead point, where the crank's rate per rocker
    rate grows without bound) would otherwise overshoot it at the crank's velocity
    bound at every step, back and forth. Beside a curved task (a pose and a posture at
    a small weight) the joint-space rows stay flat: their small singular values would
    damp the pose in every direction (issue 28)."""
    with_curved = {level for task, level in tasks if type(task).curved}
    closed = bool(robot.closures)
    return [type(task).curved or (closed and level not in with_curved)
            for task, level in tasks]

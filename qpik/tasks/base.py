"""The task interface shared by every task."""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..checks import Array

if TYPE_CHECKING:
    from ..robot import Robot
    from ..trajectory import Trajectory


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

    def __init__(self, gain: float = 1.0, mask: Sequence[int] | None = None) -> None:
        #: The compiled twins of this task (see :mod:`qpik.engine`): each is told of every
        #: parameter change by ``_changed``.
        self._watchers: list[Any] = []
        #: (compiled controller, task index) while a compiled step runs this task.
        self._twin: tuple[Any, int] | None = None
        self.gain = gain
        self._mask_arg = None if mask is None else [int(i) for i in mask]
        self._trajectory: Trajectory | None = None
        self.robot: Robot | None = None
        self._time = 0.0
        self._ref_cache: tuple[float, Any, Any] = (float("nan"), None, None)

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
    def trajectory(self) -> Trajectory | None:
        """The reference's trajectory (offsets in the task's coordinates), or None."""
        return self._trajectory

    @trajectory.setter
    def trajectory(self, trajectory: Trajectory | None) -> None:
        if trajectory is not None and self.robot is not None:
            trajectory.resize(self.full_dim)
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
        if self.trajectory is not None:
            self.trajectory.resize(full)

    def follow(self, trajectory: Trajectory | None) -> Task:
        """Move the reference along ``trajectory`` (offsets in the task's coordinates)."""
        self.trajectory = trajectory
        return self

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
        self._time = t

    # -- per step ----------------------------------------------------------------------
    @abc.abstractmethod
    def _evaluate(self, q: Array) -> None:
        """Fill self._J and self._e at q (kinematics already updated), and self._ff
        (the trajectory's feedforward) when the task follows a trajectory."""

    def compute(self, q: Array) -> tuple[Array, Array]:
        """(J, ṗ) at q, masked. Requires robot.update(q) to have been called."""
        self._evaluate(q)
        if self._masked:
            full = self.gain * self._e
            if self.trajectory is not None:
                full += self._ff
            np.take(full, self.mask, out=self._pdot)
            return self._J[self.mask], self._pdot
        np.multiply(self._e, self.gain, out=self._pdot)
        if self.trajectory is not None:
            self._pdot += self._ff
        return self._J, self._pdot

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
        return {"type": type(self).name, "name": self.name, "dim": self.dim,
                "gain": self.gain}

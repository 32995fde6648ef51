"""A fixed (J, ṗ) pair, for users who bring their own matrices."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from .. import checks
from ..checks import Array
from .base import Task
from .registry import register


@register
class LinearTask(Task):
    """J qdot = ṗ with constant ``J`` (m x nv) and ``pdot`` ṗ (m; the task's units per second; its
    "error" is ṗ itself, gain 1). Not in task files (a matrix is no file's business)."""

    curved = False  # a constant Jacobian

    name = "linear"
    asks_velocity = True  # ṗ itself is asked
    compiled_kind = "linear"

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        return [self.full_dim], []

    def twin_parameters(self) -> Array | None:
        return np.concatenate([self.J.ravel(), self.pdot])

    def __init__(self, J: Any, pdot: Any) -> None:
        super().__init__(gain=1.0)
        self.J = checks.matrix(J, "J").copy()
        self.pdot = checks.vector(pdot, "pdot", self.J.shape[0]).copy()
        self.full_dim = self.J.shape[0]
        self.J.flags.writeable = self.pdot.flags.writeable = False  # change them with set()

    def _setup(self, robot) -> None:
        if self.J.shape[1] != robot.nv:
            raise ValueError(f"LinearTask: J must have {robot.nv} columns (robot nv), "
                             f"got shape {self.J.shape}")

    def set(self, J: Any = None, pdot: Any = None) -> None:
        """Replace ``J`` and/or ``pdot`` between steps (same shapes; None keeps it)."""
        if J is not None:
            self.J = checks.matrix(J, "J", *self.J.shape).copy()
            self.J.flags.writeable = False
        if pdot is not None:
            self.pdot = checks.vector(pdot, "pdot", self.full_dim).copy()
            self.pdot.flags.writeable = False
        self._changed()

    def _evaluate(self, q: Array) -> None:
        self._J[:] = self.J
        self._e[:] = self.pdot


@register
class BaseVelocityTask(LinearTask):
    """The base's velocity (in its own frame) asked to equal ``velocity`` (default 0) on
    ``components`` (default all: (vx, vy, ω) planar, (v, ω) floating).

    Two uses: ``BaseVelocityTask([1])`` above every other task is the differential
    drive's non-holonomic constraint vy = 0 (the wheels cannot slide sideways); the
    default below the hand's task holds the base still wherever the arm alone can do
    the task, so the base drives only where the arm cannot reach.
    """

    name = "base_velocity"
    can_stall = False  # a velocity asked for, not an error that converges
    file_keys: ClassVar[dict[str, Any]] = {"components": list, "velocity": list}

    @classmethod
    def file_dim(cls, robot, table) -> int:
        return len(table.get("components", range(robot.base_nv)))

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> BaseVelocityTask:
        comps = spec.get("components")
        return cls(None if comps is None else [int(c) for c in comps], spec.get("velocity"))

    def __init__(self, components: Sequence[int] | None = None, velocity: Any = None
                 ) -> None:
        Task.__init__(self, gain=1.0)
        self._components = None if components is None else [int(c) for c in components]
        self._velocity = velocity
        self.J = np.zeros((0, 0))
        self.pdot = np.zeros(0)

    def _setup(self, robot) -> None:
        nb = robot.base_nv
        if nb == 0:
            raise ValueError(f"base_velocity: {robot.name} has a fixed base (base = "
                             "\"fixed\" in its robot.toml); a base velocity task needs a "
                             "planar or floating base")
        comps = list(range(nb)) if self._components is None else self._components
        if not comps or len(set(comps)) != len(comps) or min(comps) < 0 or max(comps) >= nb:
            raise ValueError(f"base_velocity: components must be distinct indices in "
                             f"0..{nb - 1} of the {robot.base} base's velocity, got {comps}")
        self.full_dim = len(comps)
        J = np.zeros((len(comps), robot.nv))
        J[np.arange(len(comps)), comps] = 1.0
        vel = np.zeros(len(comps)) if self._velocity is None else checks.vector(
            self._velocity, "base_velocity: velocity", len(comps))
        self.J, self.pdot = J, vel.copy()
        self.J.flags.writeable = self.pdot.flags.writeable = False

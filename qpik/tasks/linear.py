"""A fixed (J, ṗ) pair, for users who bring their own matrices."""

from __future__ import annotations

from typing import Any

from .. import checks
from ..checks import Array
from .base import Task


class LinearTask(Task):
    """J qdot = ṗ with constant J (m x nv) and ṗ (its "error" is ṗ itself, gain 1)."""

    name = "linear"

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
        """Replace J and/or ṗ between steps (same shapes)."""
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

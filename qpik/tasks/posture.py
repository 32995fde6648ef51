"""Posture: drive q towards a reference configuration."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import checks
from ..checks import Array
from .base import Task


class PostureTask(Task):
    """e = q_ref ⊖ q (here q_ref − q: all joints are 1-DoF), J = I."""

    name = "posture"

    def __init__(self, q_ref: Any = None, gain: float = 1.0, mask=None) -> None:
        super().__init__(gain, mask)
        self._q_ref_arg = q_ref

    def _setup(self, robot) -> None:
        self.full_dim = robot.nv
        q_ref = robot.home if self._q_ref_arg is None else self._q_ref_arg
        self._set_q_ref(checks.vector(q_ref, "q_ref", robot.nq))

    def bind(self, robot) -> None:
        super().bind(robot)
        self._J[:] = np.eye(robot.nv)

    def _set_q_ref(self, q_ref: Array) -> None:
        self.q_ref = q_ref.copy()
        self.q_ref.flags.writeable = False  # change it with set_target (compiled twin)
        self._changed()

    def set_target(self, q_ref: Any) -> None:
        self._set_q_ref(checks.vector(q_ref, "q_ref", self.q_ref.size))

    def _evaluate(self, q: Array) -> None:
        off, vel = self.reference_offset()
        np.subtract(self.q_ref, q, out=self._e)
        if off is not None:
            self._e += off
            self._ff[:] = vel

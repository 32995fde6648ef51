"""Posture: drive q towards a reference configuration."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from .. import checks
from ..checks import Array
from .base import Task
from .registry import register


@register
class PostureTask(Task):
    """e = q_ref ⊖ q, J = I (nv x nv): the error lives in the tangent space; ``q_ref`` a
    configuration (nq; None: the robot's home), ``gain`` K (1/s), ``mask`` velocity
    coordinates to control.

    q_ref ⊖ q is ``pin.difference(q, q_ref)``: q_ref − q for 1-DoF joints, the shortest
    signed angle for a continuous joint (so its error passes ±π without a jump), and
    the base's displacement in its own frame. Mask out the base's components (the
    first :attr:`qpik.Robot.base_nv`) to leave a mobile base free."""

    curved = False  # a constant Jacobian

    name = "posture"
    compiled_kind = "posture"
    file_keys: ClassVar[dict[str, Any]] = {"q_ref": list, "mask": list}

    @classmethod
    def file_dim(cls, robot, table) -> int:
        return robot.nv

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> PostureTask:
        return cls(spec.get("q_ref"), spec["gain"], spec.get("mask"))

    def __init__(self, q_ref: Any = None, gain: float = 1.0, mask=None) -> None:
        super().__init__(gain, mask)
        self._q_ref_arg = q_ref

    def _setup(self, robot) -> None:
        self.full_dim = robot.nv
        q_ref = robot.home if self._q_ref_arg is None else self._q_ref_arg
        self._set_q_ref(robot.check_q(q_ref, "q_ref"))

    def bind(self, robot) -> None:
        super().bind(robot)
        self._J[:] = np.eye(robot.nv)

    def _set_q_ref(self, q_ref: Array) -> None:
        self._q_ref = q_ref.copy()
        self._q_ref.flags.writeable = False  # changed only through set_target (compiled twin)

    @property
    def q_ref(self) -> Array | None:
        """The reference configuration (nq), None until the task is bound when none was
        given; ``target`` is the same, as on the other tasks."""
        return getattr(self, "_q_ref", None)

    @q_ref.setter
    def q_ref(self, q_ref: Any) -> None:
        self.set_target(q_ref)

    target = q_ref

    def _target_values(self) -> Array:
        return self._q_ref

    def _set_reference(self, q_ref: Any) -> None:
        """The reference configuration (nq; checked against the robot once bound)."""
        if self.robot is None:
            if self.q_ref is None:  # not bound yet: checked against the robot when it is
                self._q_ref_arg = q_ref
                return
            self._set_q_ref(checks.vector(q_ref, "q_ref", self._q_ref.size))
        else:
            self._set_q_ref(self.robot.check_q(q_ref, "q_ref"))

    def _evaluate(self, q: Array) -> None:
        off, vel = self.reference_offset()
        robot = self.robot
        if robot.euclidean:
            np.subtract(self.q_ref, q, out=self._e)
            if off is not None:
                self._e += off
        else:
            # the trajectory moves the reference on the manifold, q_ref ⊕ o(t): a
            # continuous joint's reference can then turn any number of revolutions, its
            # error (the shortest angle to it) staying continuous
            target = self.q_ref if off is None else pin.integrate(robot.model, self.q_ref,
                                                                  off)
            self._e[:] = pin.difference(robot.model, q, target)
        if off is not None:
            self._ff[:] = vel

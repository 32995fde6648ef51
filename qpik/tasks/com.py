"""The centre of mass as a task: c(q) = Σ m_i c_i(q) / Σ m_i, J_c = ∂c/∂q (3 x nv).

J_c is Pinocchio's ``jacobianCenterOfMass`` at the kinematics of the step's one update
(the mass-weighted sum of the links' Jacobians at their centres of mass, eq. 3-28 at
each link's centre); e = c_t − c in base (world) coordinates, as the position task's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from ..checks import Array
from .base import Task
from .registry import POSITION_TARGET, register


def _target(value: Any) -> Array:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"target must be 3 numbers (m), got {type(value).__name__}") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"target must be 3 finite numbers (m), got {value!r}")
    return a.copy()


@register
class CenterOfMassTask(Task):
    """3-D centre of mass, e = c_t − c: ``target`` 3 numbers (m, world; None holds the
    first solve's), ``gain`` K (1/s), ``mask`` [0, 1] controls the ground projection only
    (a humanoid's balance)."""

    name = "com"
    full_dim = 3
    compiled_kind = "com"
    file_keys: ClassVar[dict[str, Any]] = {"target": POSITION_TARGET, "mask": list}

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> CenterOfMassTask:
        target = spec.get("target")
        return cls(None if target is None else target.translation, spec["gain"],
                   spec.get("mask"))

    def __init__(self, target: Any = None, gain: float = 1.0,
                 mask: Sequence[int] | None = None) -> None:
        super().__init__(gain, mask)
        self._target = None if target is None else _target(target)

    def _setup(self, robot) -> None:
        if robot.model.nbodies < 2 or sum(i.mass for i in robot.model.inertias) <= 0:
            raise ValueError(f"com: {robot.name}'s URDF gives its links no mass, so it has "
                             "no centre of mass")

    @property
    def target(self) -> Array | None:
        """The target (m, world); None until the first solve when the task holds."""
        return None if self._target is None else self._target.copy()

    @target.setter
    def target(self, value: Any) -> None:
        self.set_target(value)

    def _set_reference(self, value: Any) -> None:
        """The target (3 numbers, m); None holds the next solve's centre of mass."""
        self._target = None if value is None else _target(value)

    def _target_values(self) -> Array:
        return self._target

    def hold_pending(self) -> bool:
        return self._target is None

    def resolve_hold(self) -> None:
        if self._target is None:
            self._target = self.position().copy()

    def position(self) -> Array:
        """c at the robot's last update (m, world)."""
        r = self.robot
        pin.jacobianCenterOfMass(r.model, r.data, False)
        return r.data.com[0]

    def _evaluate_drift(self, q: Array, v: Array) -> None:
        # J̇_c q̇: the centre of mass's acceleration at q̈ = 0
        r = self.robot
        pin.centerOfMass(r.model, r.data, q, v, np.zeros(r.nv))
        self._drift[:] = r.data.acom[0]

    def _evaluate(self, q: Array) -> None:
        r = self.robot
        self._J[:] = pin.jacobianCenterOfMass(r.model, r.data, False)
        c = r.data.com[0]
        if self._target is None:
            self._target = c.copy()
        np.subtract(self._target, c, out=self._e)
        off, vel = self.reference_offset()
        if off is not None:
            self._e += off
            self._ff[:] = vel

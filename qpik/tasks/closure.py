"""A loop closure as a task (:mod:`qpik.closure`): the rows S r of the residual
r = [R_aᵀ (p_b − p_a); log3(R_aᵀ R_b)] of frame b in frame a, driven to zero.

Its Jacobian is exact at any configuration (not only at r = 0), so that a closure held
by the hierarchy converges from an open configuration as fast as its gain asks:

    d/dt R_aᵀ (p_b − p_a) = R_aᵀ (J_b,v − J_a,v + [p_b − p_a]× J_a,ω) q̇,
    d/dt log3(R)          = Jlog3(R) R_bᵀ (J_b,ω − J_a,ω) q̇,     R = R_aᵀ R_b,

with J_v, J_ω the frames' base-axes Jacobians (eqs. 3-16..3-18) and Jlog3 Pinocchio's
derivative of log3 under a body-frame rotation. The task asks J q̇ = K e with e = −S r:
held as a hard level above every task, a drifted residual decays as ṙ = −K r.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from ..checks import Array
from .base import Task
from .registry import register

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _skew_times(d: Array, M: Array) -> Array:
    """[d]× M for a 3 x n M (the cross product of d with each column)."""
    return np.cross(d, M.T).T


@register
class ClosureTask(Task):
    """The loop closure ``closure`` (a :class:`qpik.closure.Closure` or the name of one of
    the robot's; None: its first) held with gain ``gain`` K (1/s): the drift correction
    J_c q̇ = −K r_c. A controller adds every closure of its robot above every task
    itself; this class is for a closure of one's own, or at a level of one's choosing."""

    name = "closure"
    compiled_kind = "closure"
    file_keys: ClassVar[dict[str, Any]] = {"closure": str}

    def __init__(self, closure: Any = None, gain: float = 1.0) -> None:
        super().__init__(gain)
        self._closure_arg = closure

    @classmethod
    def file_dim(cls, robot, table) -> int:
        return cls._find(robot, table.get("closure")).dim

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> ClosureTask:
        return cls(spec.get("closure"), spec["gain"])

    @staticmethod
    def _find(robot, closure: Any):
        if closure is not None and not isinstance(closure, str):
            return closure
        if not robot.closures:
            raise ValueError(f"closure: {robot.name} has no loop closure ([[closures]] in "
                             "its robot.toml)")
        if closure is None:
            return robot.closures[0]
        for c in robot.closures:
            if c.name == closure:
                return c
        raise ValueError(f"closure: {robot.name} has no closure {closure!r}; it has "
                         f"{[c.name for c in robot.closures]}")

    def _setup(self, robot) -> None:
        self.closure = self._find(robot, self._closure_arg)
        self.full_dim = self.closure.dim
        self.fids = (robot.task_frame_id(self.closure.frame_a),
                     robot.task_frame_id(self.closure.frame_b))
        self._Ja, self._Jb = np.zeros((6, robot.nv)), np.zeros((6, robot.nv))
        self._Jr = np.zeros((6, robot.nv))
        self._r = np.zeros(6)

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        return list(self.fids), self.closure.S.ravel().tolist()  # (tasks: closure.cpp)

    def residual(self) -> Array:
        """S r at the robot's last update (m and rad, frame_a's axes)."""
        self._residual()
        return self.closure.S @ self._r

    def _residual(self) -> None:
        data = self.robot.data
        Ta, Tb = data.oMf[self.fids[0]], data.oMf[self.fids[1]]
        Rat = Ta.rotation.T
        self._d = Tb.translation - Ta.translation
        self._r[:3] = Rat @ self._d
        self._R = Rat @ Tb.rotation
        self._r[3:] = pin.log3(self._R)

    def _evaluate(self, q: Array) -> None:
        r = self.robot
        self._residual()
        Ja = pin.getFrameJacobian(r.model, r.data, self.fids[0], LWA)
        Jb = pin.getFrameJacobian(r.model, r.data, self.fids[1], LWA)
        Ta, Tb = r.data.oMf[self.fids[0]], r.data.oMf[self.fids[1]]
        Jr = self._Jr
        Jr[:3] = Ta.rotation.T @ (Jb[:3] - Ja[:3] + _skew_times(self._d, Ja[3:]))
        Jr[3:] = pin.Jlog3(self._R) @ Tb.rotation.T @ (Jb[3:] - Ja[3:])
        S = self.closure.S
        np.dot(S, Jr, out=self._J)
        np.dot(S, -self._r, out=self._e)

    def acceleration_form(self) -> str | None:
        return ("closure: the acceleration level's closure rows (J_c q̈ = −J̇_c q̇ − K_d J_c q̇ "
                "− K_p e_c) are not built yet; run a closed mechanism at level='velocity'")

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "closure": self.closure.name,
                "closure_type": self.closure.type}

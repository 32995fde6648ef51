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
from ..closure import SMALL_ANGLE
from .base import Task
from .registry import register
from .relative import LWA, relative_drift, relative_twist_jacobian


def hlog3_along(R: Array, theta: Array, w: Array) -> Array:
    """d/dt Jlog3(R exp(t [w]×)) · w at t = 0, θ = log3(R): Pinocchio's Hlog3(R, w) w,
    or near the identity its series −(1/6) w × (θ × w)."""
    if theta @ theta < SMALL_ANGLE * SMALL_ANGLE:
        return -np.cross(w, np.cross(theta, w)) / 6.0
    return pin.Hlog3(R, w) @ w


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
        self._Jw = np.zeros((3, robot.nv))  # b's angular velocity relative to a, b's axes
        self._r = np.zeros(6)
        self._full_drift = np.zeros(6)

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
        Ja = self._Ja = pin.getFrameJacobian(r.model, r.data, self.fids[0], LWA)
        Jb = self._Jb = pin.getFrameJacobian(r.model, r.data, self.fids[1], LWA)
        Jr = relative_twist_jacobian(Ja, Jb, r.data.oMf[self.fids[0]].rotation, self._d,
                                     self._Jr)
        # the rotation rows of log3(R): Jlog3(R) times the relative angular velocity in
        # frame_b's axes, w = Rᵀ ω (ω in frame_a's axes)
        np.dot(self._R.T, Jr[3:], out=self._Jw)
        self._Jlog = pin.Jlog3(self._R)
        np.dot(self._Jlog, self._Jw, out=Jr[3:])
        S = self.closure.S
        np.dot(S, Jr, out=self._J)
        np.dot(S, -self._r, out=self._e)

    def _evaluate_drift(self, q: Array, v: Array) -> None:
        # J̇ q̇ of S r at q̈ = 0. The position rows are the relative twist's
        # (relative_drift); the rotation rows d/dt [Jlog3(R) w] = Jlog3(R) ẇ + Ḣ w with
        # w = Rᵀ ω and ẇ = Rᵀ ω̇ (Ṙᵀ ω = −[w]× w = 0), Ḣ = d/dt Jlog3(R) along the body
        # velocity w: Pinocchio's Hlog3(R, w).
        r = self.robot
        acc_a = pin.getFrameClassicalAcceleration(r.model, r.data, self.fids[0], LWA)
        acc_b = pin.getFrameClassicalAcceleration(r.model, r.data, self.fids[1], LWA)
        rdd = relative_drift(acc_a, acc_b, self._Ja, self._Jb,
                             r.data.oMf[self.fids[0]].rotation, self._d, v)
        full = self._full_drift
        full[:3] = rdd[:3]
        w = self._Jw @ v
        full[3:] = self._Jlog @ (self._R.T @ rdd[3:]) + hlog3_along(self._R, self._r[3:], w)
        np.dot(self.closure.S, full, out=self._drift)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "closure": self.closure.name,
                "closure_type": self.closure.type}

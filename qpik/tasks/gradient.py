"""Null-space gradient tasks: joint-limit avoidance and manipulability.

Both are n-dimensional tasks with J = I and ṗ = ±K ∇H(q): placed at a lower priority,
the hierarchy projects them into the null space of the higher levels, which is the
classic gradient projection qdot = J⁺ṗ + N(K∇H) (Liégeois).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from ..checks import Array
from ..jacobian import joint_axis
from .base import Task
from .registry import Choice, register

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@register
class JointLimitAvoidance(Task):
    """Descend H(q) = ½ Σ ((q_i − q̄_i)/(q_max,i − q_min,i))², q̄ the middle of the range,
    at the rate ``gain`` K (1/s): ṗ = −K ∇H; ``mask`` the velocity coordinates it acts on
    (default all)."""

    curved = False  # a constant Jacobian

    name = "joint_limit_avoidance"
    asks_velocity = True  # K·e = −K∇H is a velocity (a descent direction)
    compiled_kind = "joint_limit"
    file_keys: ClassVar[dict[str, Any]] = {}

    @classmethod
    def file_dim(cls, robot, table) -> int:
        return robot.nv

    @classmethod
    def from_file(cls, spec: dict) -> JointLimitAvoidance:
        return cls(spec["gain"])

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        return [], [*self._mid.tolist(), *self._inv_span2.tolist()]

    def _setup(self, robot) -> None:
        self.full_dim = robot.nv
        # Per velocity coordinate; continuous joints and the base have no range (H ignores
        # them), and their q is read at 0 (tangent_index) with weight 0.
        lo, hi = robot.tangent_q_min, robot.tangent_q_max
        finite = np.isfinite(lo) & np.isfinite(hi)
        self._mid = np.zeros(robot.nv)
        self._mid[finite] = 0.5 * (lo[finite] + hi[finite])
        span = np.where(finite, hi - lo, np.inf)
        self._inv_span2 = 1.0 / span**2
        self._index = robot.tangent_index

    def bind(self, robot) -> None:
        super().bind(robot)
        self._J[:] = np.eye(robot.nv)

    def cost(self, q: Array) -> float:
        """H(q), the class's cost, at a configuration ``q``."""
        return 0.5 * float(np.sum((q[self._index] - self._mid) ** 2 * self._inv_span2))

    def gradient(self, q: Array) -> Array:
        """∇H at ``q`` in the tangent space (nv)."""
        return (q[self._index] - self._mid) * self._inv_span2

    def _evaluate(self, q: Array) -> None:
        self._e[:] = -self.gradient(q)


def jacobian_derivatives(robot, q: Array, fid: int) -> tuple[Array, Array]:
    """(J, dJ) with dJ[k] = ∂J/∂q_k for a frame's base-frame Jacobian, from joint axes.

    Uses the axis construction of eqs. 3-26/3-27: a revolute joint k upstream of joint i
    rotates column i (∂J_i = b_k × J_i); a joint at or downstream of i moves only the
    frame origin, by J_lin,k, so ∂J_lin,i = b_i × J_lin,k (revolute i) and 0 otherwise.
    Requires updated kinematics (robot.update(q)).
    """
    model, data = robot.model, robot.data
    J = pin.getFrameJacobian(model, data, fid, LWA)
    support = list(model.supports[model.frames[fid].parentJoint])[1:]
    nv = model.nv
    dJ = np.zeros((nv, 6, nv))
    info = []
    for jid in support:
        kind, axis = joint_axis(model.joints[jid])
        info.append((model.joints[jid].idx_v, kind == "revolute",
                     data.oMi[jid].rotation @ axis))
    for pos_i, (i, rev_i, b_i) in enumerate(info):
        for pos_k, (k, rev_k, b_k) in enumerate(info):
            if pos_k < pos_i:
                if rev_k:  # rotating the whole distal column about b_k
                    dJ[k, :3, i] = np.cross(b_k, J[:3, i])
                    dJ[k, 3:, i] = np.cross(b_k, J[3:, i])
            elif rev_i:  # joint k moves the frame origin by J_lin,k
                dJ[k, :3, i] = np.cross(b_i, J[:3, k])
    return J, dJ


@register
class Manipulability(Task):
    """Ascend w(q) = sqrt(det(J Jᵀ)) of a frame's Jacobian (``frame``, default the end
    effector; ``rows``: 'all', 'linear' or 'angular') at the rate ``gain`` K: ṗ = K ∇w.

    ∂w/∂q_k = w · tr((J Jᵀ)⁻¹ J ∂Jᵀ/∂q_k), with ∂J/∂q_k from ``jacobian_derivatives``.
    """

    curved = False  # a constant Jacobian

    name = "manipulability"
    asks_velocity = True
    compiled_kind = "manipulability"
    file_keys: ClassVar[dict[str, Any]] = {"frame": str, "rows": Choice("all", "linear", "angular")}

    @classmethod
    def file_dim(cls, robot, table) -> int:
        return robot.nv

    @classmethod
    def from_file(cls, spec: dict) -> Manipulability:
        return cls(spec.get("frame"), spec["gain"], spec.get("rows", "all"))

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        return [self.fid, self.rows.start, self.rows.stop - self.rows.start], []

    def __init__(self, frame: str | None = None, gain: float = 1.0, rows: str = "all") -> None:
        super().__init__(gain)
        sel = {"all": slice(0, 6), "linear": slice(0, 3), "angular": slice(3, 6)}
        if rows not in sel:
            raise ValueError(f"rows must be 'all', 'linear' or 'angular', got {rows!r}")
        self.rows = sel[rows]
        self.frame = frame
        self._value = float("nan")

    def _setup(self, robot) -> None:
        if robot.base != "fixed" or any(robot.model.joints[j].nv != 1
                                        for j in range(1, robot.model.njoints)):
            raise ValueError(f"manipulability: its gradient (∂J/∂q from the joint axes) "
                             f"needs 1-DoF joints; {robot.name} has a {robot.base} base or "
                             "multi-DoF joints")
        m = self.rows.stop - self.rows.start
        if m > robot.nv:
            # J Jᵀ (m×m) then has rank ≤ n < m: w is zero everywhere, nothing to ascend
            raise ValueError(f"manipulability: rows of {m} Jacobian rows need at least {m} "
                             f"joints, {robot.name} has {robot.nv} (det(J Jᵀ) is zero "
                             "everywhere); choose rows='linear' or 'angular'")
        self.full_dim = robot.nv
        self.frame = self.frame or robot.end_effector
        self.fid = robot.task_frame_id(self.frame)

    def bind(self, robot) -> None:
        super().bind(robot)
        self._J[:] = np.eye(robot.nv)

    def value_and_gradient(self, q: Array) -> tuple[float, Array]:
        """(w, ∇w) at ``q``, the kinematics updated there (∇w in the tangent space)."""
        J, dJ = jacobian_derivatives(self.robot, q, self.fid)
        J = J[self.rows]
        dJ = dJ[:, self.rows]
        M = J @ J.T
        w = float(np.sqrt(max(np.linalg.det(M), 0.0)))
        if w == 0.0:
            return 0.0, np.zeros(self.robot.nv)
        X = np.linalg.solve(M, J)  # (J Jᵀ)⁻¹ J
        grad = w * np.einsum("ij,kij->k", X, dJ)
        return w, grad

    @property
    def value(self) -> float:
        """w(q) at the last solve."""
        if self._twin is not None:
            core, index = self._twin
            return core.value(index)
        return self._value

    def _evaluate(self, q: Array) -> None:
        self._value, grad = self.value_and_gradient(q)
        self._e[:] = grad

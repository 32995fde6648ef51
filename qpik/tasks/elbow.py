"""The elbow of a 7-DoF arm: its position, and its swivel angle about the shoulder–wrist axis.

With the hand fixed, the elbow of a human-like arm can still swing on a circle about
the line from shoulder to wrist (section 3.2.2); the swivel angle ψ parametrises that
self-motion. With s, e, w the shoulder, elbow and wrist points, u = (w − s)/‖w − s‖
the axis, d = P(e − s) the elbow's offset from the axis and r = P z_ref a fixed
reference direction (P = I − uuᵀ projects onto the plane normal to u):

    ψ = atan2(u · (r × d), r · d).

Its 1 x nv Jacobian follows by the chain rule from the three point Jacobians J_s, J_e,
J_w (see ``_swivel_jacobian``) and is checked against finite differences in the tests.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from ..checks import Array
from ..errors import QpikError
from ..geometry import cross3
from .base import Task
from .frame import PositionTask
from .registry import POSITION_TARGET, register

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@register
class ElbowTask(PositionTask):
    """Position of the robot's elbow frame (``robot.elbow`` unless ``frame`` is given):
    ``target`` a point (m, base coordinates; any form of :func:`qpik.tasks.frame.as_se3`,
    its position used; None: hold), ``gain`` K (1/s), ``mask`` components of [x, y, z]."""

    name = "elbow"
    file_keys: ClassVar[dict[str, Any]] = {"frame": str, "target": POSITION_TARGET, "mask": list}

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> ElbowTask:
        return cls(spec.get("target"), spec["gain"], spec.get("frame"), spec.get("mask"))

    def __init__(self, target: Any = None, gain: float = 1.0, frame: str | None = None,
                 mask=None) -> None:
        super().__init__(frame, target, gain, mask)
        self._explicit = frame

    def _setup(self, robot) -> None:
        frame = self._explicit or robot.elbow
        if frame is None:
            raise QpikError(f"ElbowTask: robot {robot.name!r} names no elbow frame; "
                            "pass frame=")
        self.frame = frame
        super()._setup(robot)


def _reference(u: Array) -> Array:
    """World z, or world x when the axis is nearly vertical."""
    z = np.array([0.0, 0.0, 1.0])
    return z if abs(z @ u) < 0.95 else np.array([1.0, 0.0, 0.0])


def swivel_angle(s: Array, e: Array, w: Array, ref: Array) -> float:
    """ψ of the elbow e about the axis s → w, measured from the reference direction."""
    a = w - s
    u = a / np.linalg.norm(a)
    b = e - s
    d = b - (b @ u) * u
    r = ref - (ref @ u) * u
    return float(np.arctan2(u @ cross3(r, d), r @ d))


def _swivel_jacobian(s: Array, e: Array, w: Array, ref: Array, Js: Array, Je: Array,
                     Jw: Array) -> tuple[float, Array]:
    """(ψ, ∂ψ/∂q) by differentiating ψ = atan2(y, x) through u, d and r."""
    a = w - s
    L = np.linalg.norm(a)
    u = a / L
    b = e - s
    ub = u @ b
    d = b - ub * u
    r = ref - (ref @ u) * u
    da = Jw - Js
    db = Je - Js
    du = (da - np.outer(u, u @ da)) / L  # du = (I − uuᵀ) da / L
    # d(Pb) = P db − (u·b) du − u (b·du), with P db = db − u (u·db)
    dd = db - np.outer(u, u @ db + b @ du) - ub * du
    dr = -(ref @ u) * du - np.outer(u, ref @ du)
    rxd = cross3(r, d)
    x = r @ d
    y = u @ rxd
    rho2 = x * x + y * y
    if rho2 < 1e-18 or L < 1e-9:
        # Elbow on the shoulder–wrist axis (arm straight): the swivel angle is undefined
        # and so is its gradient. Report no motion rather than NaN.
        return float(np.arctan2(y, x)), np.zeros(Js.shape[1])
    dx = d @ dr + r @ dd
    dy = rxd @ du + cross3(d, u) @ dr + cross3(u, r) @ dd
    return float(np.arctan2(y, x)), (x * dy - y * dx) / rho2


@register
class SwivelTask(Task):
    """1-D swivel angle ψ of the elbow about the shoulder–wrist axis (7-DoF arms).

    ``target`` the angle (rad; None holds the angle found at the first solve), ``gain`` K
    (1/s); ``shoulder``, ``elbow`` and ``wrist`` name the three frames (default: the
    robot's, from its robot.toml). The error is wrapped to (−π, π].
    """

    name = "swivel"
    full_dim = 1
    compiled_kind = "swivel"
    file_keys: ClassVar[dict[str, Any]] = {"target_deg": (int, float)}

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> SwivelTask:
        deg = spec.get("target_deg")
        return cls(None if deg is None else math.radians(deg), spec["gain"])

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        return list(self.fids), []  # shoulder, elbow, wrist (tasks.cpp: "swivel")

    def twin_parameters(self) -> Array | None:
        return self._ref  # the direction ψ is measured from (resolved before any push)

    def __init__(self, target: float | None = None, gain: float = 1.0,
                 shoulder: str | None = None, elbow: str | None = None,
                 wrist: str | None = None) -> None:
        super().__init__(gain)
        self._target: float | None = None
        if target is not None:
            self.set_target(target)
        self._names = (shoulder, elbow, wrist)
        self._ref: Array | None = None
        self._angle = float("nan")

    def _setup(self, robot) -> None:
        names = [n or getattr(robot, k) for n, k in
                 zip(self._names, ("shoulder", "elbow", "wrist"), strict=True)]
        if None in names:
            raise QpikError(f"SwivelTask: robot {robot.name!r} must name shoulder, elbow "
                            "and wrist frames (robot.toml) or pass them")
        self.frames = names
        self.fids = [robot.task_frame_id(n) for n in names]
        self._Jp = [np.zeros((6, robot.nv)) for _ in range(3)]

    @property
    def target(self) -> float | None:
        """The swivel angle asked for [rad]; None until the first solve when it holds."""
        return self._target

    @target.setter
    def target(self, angle: float | None) -> None:
        self.set_target(angle)

    def _set_reference(self, angle: float | None) -> None:
        """The angle (rad); None holds the next solve's."""
        from ..checks import number

        self._target = None if angle is None else number(angle, "swivel target [rad]")

    def _target_values(self) -> Array:
        return np.array([self._target])

    @property
    def ref(self) -> Array | None:
        """The reference direction the angle is measured from (fixed at the first solve)."""
        return None if self._ref is None else self._ref.copy()

    @ref.setter
    def ref(self, direction: Any) -> None:
        from ..checks import vector

        self._ref = None if direction is None else vector(direction, "swivel ref", 3).copy()
        self._changed()

    @property
    def angle(self) -> float:
        """ψ at the last solve [rad]."""
        if self._twin is not None:
            core, index = self._twin
            return core.value(index)
        return self._angle

    def hold_pending(self) -> bool:
        return self._target is None or self._ref is None

    def resolve_hold(self) -> None:
        s, e, w = self.points()
        if self._ref is None:
            self._ref = _reference((w - s) / np.linalg.norm(w - s))
        if self._target is None:
            self._target = swivel_angle(s, e, w, self._ref)

    def _evaluate_drift(self, q: Array, v: Array) -> None:
        # ψ̈ at q̈ = 0: ∇ψ · p̈ (the three frames' classical accelerations) + ṗᵀ ∇²ψ ṗ, the
        # curvature term as the central difference of the exact rate ∇ψ(p + hṗ) · ṗ along
        # the straight line p + hṗ (h moves the points by 1e-7 m: near the arm's straight
        # pose ψ curves sharply, and the rounding error, ~1e-16·|∇ψ·ṗ|/h, stays ~1e-9).
        robot = self.robot
        pts = self.points()
        vel = [J[:3] @ v for J in self._Jp]
        acc = [pin.getFrameClassicalAcceleration(robot.model, robot.data, f, LWA).linear
               for f in self.fids]
        col = [c[:, None] for c in acc]
        drift = _swivel_jacobian(*pts, self._ref, *col)[1][0]
        scale = max(float(np.linalg.norm(c)) for c in vel)
        if scale > 1e-12:
            h = 1e-7 / scale
            cols = [c[:, None] for c in vel]
            ahead = [p + h * c for p, c in zip(pts, vel, strict=True)]
            behind = [p - h * c for p, c in zip(pts, vel, strict=True)]
            drift += (_swivel_jacobian(*ahead, self._ref, *cols)[1][0]
                      - _swivel_jacobian(*behind, self._ref, *cols)[1][0]) / (2 * h)
        self._drift[0] = drift

    def points(self) -> list[Array]:
        """The shoulder's, elbow's and wrist's positions (m) at the last update."""
        return [self.robot.data.oMf[f].translation for f in self.fids]

    def _evaluate(self, q: Array) -> None:
        robot = self.robot
        for fid, J in zip(self.fids, self._Jp, strict=True):
            J[:] = pin.getFrameJacobian(robot.model, robot.data, fid, LWA)
        s, e, w = self.points()
        if self._ref is None:
            self._ref = _reference((w - s) / np.linalg.norm(w - s))
        psi, grad = _swivel_jacobian(s, e, w, self._ref, self._Jp[0][:3], self._Jp[1][:3],
                                     self._Jp[2][:3])
        self._angle = psi
        if self._target is None:
            self._target = psi
        off, vel = self.reference_offset()
        goal = self._target + (0.0 if off is None else float(off[0]))
        self._J[0] = grad
        self._e[0] = np.angle(np.exp(1j * (goal - psi)))
        if vel is not None:
            self._ff[0] = vel[0]

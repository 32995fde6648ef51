"""Frame tasks: pose (6-D), position (3-D) and orientation (3-D) of a named frame.

Two error conventions for the pose, both first-order exact:

``error="split"`` (the chapter's): e = [p_t − p; log3(R_t Rᵀ)], position difference
    and rotation vector, both in base coordinates, with J the base-frame Jacobian of
    ``Robot.jacobian`` (rows [v; ω], eqs. 3-16 to 3-18).
``error="log"`` (pink's and mink's): e = log6(T⁻¹ T_t), the body twist that carries
    the frame onto the target in unit time, with J = Jlog6(T_t⁻¹ T) · J_body, the
    Jacobian of r = log6(T_t⁻¹ T) = −e: asking J qdot = K·e makes r decay as ṙ = −K r.

``mask`` selects components; ``mask_axes="local"`` expresses the components in the
frame's own axes first (the arc-welding case: mask=[0, 1, 2, 3, 4] leaves the rotation
about the tool's own z axis free).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from ..checks import Array
from .base import Task
from .registry import POSE_TARGET, POSITION_TARGET, Choice, register

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
LOCAL = pin.ReferenceFrame.LOCAL


_FORMS = ("a pinocchio.SE3, a 4x4 homogeneous matrix, a 3x3 rotation, a 3-vector "
          "(position) or a dict {'position': [x, y, z], 'rpy_deg': [r, p, y]} (the task "
          "files' form; either key may be left out)")


def _three(value: Any, name: str, unit: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be 3 numbers ({unit}), got "
                        f"{type(value).__name__}") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers ({unit}), got {value!r}")
    return a


def as_se3(target: Any, name: str = "target") -> pin.SE3:
    """An SE3 from a pin.SE3, a 4x4 matrix, a 3x3 rotation, a 3-vector (position) or the
    task files' dict ``{"position": [...], "rpy_deg": [...]}``."""
    if isinstance(target, pin.SE3):
        if not (np.isfinite(target.rotation).all() and np.isfinite(target.translation).all()):
            raise ValueError(f"{name} contains NaN or inf: {target}")
        return target.copy()
    if isinstance(target, dict):
        unknown = sorted(set(target) - {"position", "rpy_deg"})
        if unknown or not target:
            raise ValueError(f"{name}: a dict target takes the keys 'position' and/or "
                             f"'rpy_deg', got {sorted(target)}")
        p = _three(target.get("position", (0.0, 0.0, 0.0)), f"{name}['position']", "m")
        rpy = _three(target.get("rpy_deg", (0.0, 0.0, 0.0)), f"{name}['rpy_deg']", "deg")
        return pin.SE3(pin.rpy.rpyToMatrix(*np.radians(rpy)), p)
    if isinstance(target, (str, bytes)) or not isinstance(target, (list, tuple, np.ndarray)):
        raise TypeError(f"{name} must be {_FORMS}; got {type(target).__name__}")
    try:
        a = np.asarray(target, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be {_FORMS}; got a {type(target).__name__} that is "
                        "not numbers") from None
    if a.shape == (4, 4) and np.all(np.isfinite(a)):
        R = a[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
            raise ValueError(f"{name}: the 3x3 block is not a rotation matrix")
        return pin.SE3(R, a[:3, 3])
    if a.shape == (3, 3) and np.all(np.isfinite(a)):
        return as_se3(np.block([[a, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]),
                      name)
    if a.shape == (3,) and np.all(np.isfinite(a)):
        return pin.SE3(np.eye(3), a)
    raise ValueError(f"{name} must be {_FORMS}; got an array of shape {a.shape}"
                     + ("" if np.all(np.isfinite(a)) else " with non-finite entries"))


class _FrameTask(Task):
    rows: slice = slice(0, 6)
    compiled_kind = "frame"
    file_keys: ClassVar[dict[str, Any]] = {"frame": str, "target": POSE_TARGET, "mask": list,
                 "mask_axes": Choice("base", "local")}

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> _FrameTask:
        return cls(spec.get("frame"), spec.get("target"), spec["gain"], spec.get("mask"),
                   spec.get("mask_axes", "base"))

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        # fid, first row, rows, log error, local axes (tasks.cpp: "frame")
        return [self.fid, self.rows.start, self.full_dim, int(self.convention == "log"),
                int(self.mask_axes == "local")], []

    def __init__(self, frame: str | None = None, target: Any = None, gain: float = 1.0,
                 mask: Sequence[int] | None = None, mask_axes: str = "base",
                 error: str = "split") -> None:
        super().__init__(gain, mask)
        if error not in ("split", "log"):
            raise ValueError(f"error must be 'split' or 'log', got {error!r}")
        if mask_axes not in ("base", "local"):
            raise ValueError(f"mask_axes must be 'base' or 'local', got {mask_axes!r}")
        self.frame = frame
        self.convention = error
        self.mask_axes = mask_axes
        self._target: pin.SE3 | None = None if target is None else as_se3(target)
        self._Jfull = np.zeros((6, 0))
        self._efull = np.zeros(6)

    def bind(self, robot) -> None:
        super().bind(robot)
        # the controlled components of [x, y, z] and of [rx, ry, rz] (deviation's)
        full = np.arange(6)[self.rows][self.mask]
        self._position_rows, self._rotation_rows = full[full < 3], full[full >= 3] - 3

    def _setup(self, robot) -> None:
        self.frame = self.frame or robot.end_effector
        self.fid = robot.task_frame_id(self.frame)
        self._Jfull = np.zeros((6, robot.nv))

    @property
    def target(self) -> pin.SE3 | None:
        """The target pose (a copy: assign or ``set_target`` to change it); None until the
        first solve when the task holds the pose it starts from."""
        return None if self._target is None else self._target.copy()

    @target.setter
    def target(self, target: Any) -> None:
        self.set_target(target)

    def set_target(self, target: Any, velocity: Any = None, acceleration: Any = None) -> None:
        # The streaming fast path: an SE3 on a compiled twin goes to C++ in one call that
        # also copies it into the task's own SE3 (no array built), with its feedforward
        # when given (float64 vectors, checked there: else TypeError and the checked path
        # below); everything else as every task (Task.set_target).
        push = self._push_target
        if target.__class__ is pin.SE3 and push is not None and self._target is not None:
            if velocity is None and acceleration is None:
                if not push[2]:
                    push[3](target, self._target)
                    return
            elif (velocity is None or velocity.__class__ is np.ndarray) and \
                    (acceleration is None or acceleration.__class__ is np.ndarray):
                try:
                    push[4](target, self._target, velocity, acceleration)
                except TypeError:
                    pass
                else:
                    self._stream_v = None if velocity is None else velocity.copy()
                    self._stream_a = None if acceleration is None else acceleration.copy()
                    push[2] = True
                    return
        super().set_target(target, velocity, acceleration)

    set_target.__doc__ = Task.set_target.__doc__

    def _set_reference(self, target: Any) -> None:
        """The target pose: a pin.SE3 (copied), or any form of :func:`as_se3`; None holds
        the pose found at the next solve."""
        if target.__class__ is pin.SE3 and self._push_target is not None:
            self._target = target.copy()  # (the compiled twin checks its finiteness)
        else:
            self._target = None if target is None else as_se3(target)

    def _target_values(self) -> Array:
        return self._target.homogeneous

    def _stream_rows(self, x: Array, acceleration: bool) -> Array:
        # the trajectory's rule (_evaluate, _feedforward_acceleration): a base-frame
        # velocity into the frame's axes where the task works in them
        local = self.mask_axes == "local" and self.convention == "split"
        if not (local or (self.convention == "log" and not acceleration)):
            return x
        full = np.zeros(6)
        full[self.rows] = x
        Rt = self.robot.data.oMf[self.fid].rotation.T
        full[:3], full[3:] = Rt @ full[:3], Rt @ full[3:]
        return full[self.rows]

    def hold_pending(self) -> bool:
        return self._target is None

    def resolve_hold(self) -> None:
        if self._target is None:
            self._target = self.robot.data.oMf[self.fid].copy()

    def pose(self) -> pin.SE3:
        """The frame's pose at the last update."""
        return self.robot.data.oMf[self.fid]

    def current_target(self) -> pin.SE3:
        """The target including the trajectory offset at the current time."""
        off, _ = self.reference_offset()
        if off is None:
            return self._target
        full = np.zeros(6)
        full[self.rows] = off
        R = self._target.rotation
        if self.rows.stop > 3:  # the offset has a rotation part
            R = pin.exp3(full[3:]) @ R
        return pin.SE3(R, self._target.translation + full[:3])

    def drawn_target(self) -> pin.SE3:
        """The current target in the base frame, where a viewer draws it."""
        return self.current_target()

    def _evaluate(self, q: Array) -> None:
        robot = self.robot
        T = robot.data.oMf[self.fid]
        if self._target is None:  # hold the pose found at the first solve
            self._target = T.copy()
        Tt = self._target if self.trajectory is None else self.current_target()
        J, e = self._Jfull, self._efull
        if self.convention == "split":
            J[:] = pin.getFrameJacobian(robot.model, robot.data, self.fid, LWA)
            e[:3] = Tt.translation - T.translation
            e[3:] = pin.log3(Tt.rotation @ T.rotation.T)
        else:
            np.dot(pin.Jlog6(Tt.actInv(T)),
                   pin.getFrameJacobian(robot.model, robot.data, self.fid, LOCAL), out=J)
            e[:] = pin.log6(T.actInv(Tt)).vector
        local = self.mask_axes == "local" and self.convention == "split"
        if local:
            Rt = T.rotation.T
            J[:3] = Rt @ J[:3]
            J[3:] = Rt @ J[3:]
            e[:3], e[3:] = Rt @ e[:3], Rt @ e[3:]
        if self.trajectory is not None:
            _, vel = self.reference_offset()
            ff = np.zeros(6)
            ff[self.rows] = vel
            if self.convention == "log" or local:  # base-frame velocity into frame axes
                ff[:3], ff[3:] = T.rotation.T @ ff[:3], T.rotation.T @ ff[3:]
            self._ff[:] = ff[self.rows]
        if self.full_dim == 6:
            self._J, self._e = J, e  # no copy: the buffers are the task's own
        else:
            self._J[:] = J[self.rows]
            self._e[:] = e[self.rows]

    def acceleration_form(self) -> str | None:
        if self.convention == "log":
            return (f"{self.name}: error='log' has no acceleration-level form here (the "
                    "derivative of Jlog6 is not built); use error='split'")
        return None

    def _evaluate_drift(self, q: Array, v: Array) -> None:
        # J̇ q̇: the frame's classical acceleration at zero q̈, rows [a; α] in base axes
        # (the time derivative of J q̇ = [v; ω], eqs. 3-16 to 3-18).
        robot = self.robot
        a = pin.getFrameClassicalAcceleration(robot.model, robot.data, self.fid, LWA)
        full = np.concatenate([a.linear, a.angular])
        if self.mask_axes == "local":  # the components of that in the frame's axes
            Rt = self.robot.data.oMf[self.fid].rotation.T
            full[:3], full[3:] = Rt @ full[:3], Rt @ full[3:]
        self._drift[:] = full[self.rows]

    def _feedforward_acceleration(self) -> Array:
        acc = super()._feedforward_acceleration()
        if self.mask_axes != "local":
            return acc
        full = np.zeros(6)
        full[self.rows] = acc
        Rt = self.robot.data.oMf[self.fid].rotation.T
        full[:3], full[3:] = Rt @ full[:3], Rt @ full[3:]
        return full[self.rows]

    def deviation(self) -> tuple[float, float]:
        """(position, rotation) distance of the controlled components from the current
        target, at the robot's last frame placements (m, rad)."""
        T = self.robot.data.oMf[self.fid]
        Tt = self.current_target()
        R = T.rotation
        e_p, e_r = Tt.translation - T.translation, pin.log3(Tt.rotation @ R.T)
        if self.mask_axes == "local":
            e_p, e_r = R.T @ e_p, R.T @ e_r
        # (run by the monitor after every step of a live loop: small numpy calls only)
        return math.hypot(*e_p[self._position_rows]), math.hypot(*e_r[self._rotation_rows])

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "frame": self.frame, "error": self.convention}


@register
class PoseTask(_FrameTask):
    """6-D pose of a frame (default: the end effector); ``target=None`` holds the first pose.

    Arguments: ``frame`` (a frame name; None: the robot's end effector), ``target`` (any
    form of :func:`as_se3`; None: hold), ``gain`` K (1/s), ``mask`` (components of
    [x, y, z, rx, ry, rz] to control), ``mask_axes`` ("base" or "local": the
    components' axes) and ``error`` ("split" or "log", the module's conventions)."""

    name = "pose"
    full_dim = 6
    rows = slice(0, 6)
    file_keys: ClassVar[dict[str, Any]] = {**_FrameTask.file_keys, "error": Choice("split", "log")}

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> PoseTask:
        return cls(spec.get("frame"), spec.get("target"), spec["gain"], spec.get("mask"),
                   spec.get("mask_axes", "base"), spec.get("error", "split"))


class _SplitFrameTask(_FrameTask):
    """A 3-D part of the pose (rows of the base-frame Jacobian), split error only."""

    full_dim = 3

    def __init__(self, frame: str | None = None, target: Any = None, gain: float = 1.0,
                 mask: Sequence[int] | None = None, mask_axes: str = "base") -> None:
        super().__init__(frame, target, gain, mask, mask_axes, "split")


@register
class PositionTask(_SplitFrameTask):
    """3-D position of a frame origin, e = p_t − p in base coordinates, J = linear rows
    (``frame``, ``target``, ``gain``, ``mask`` and ``mask_axes`` as :class:`PoseTask`'s;
    the target's orientation is not used)."""

    name = "position"
    rows = slice(0, 3)
    file_keys: ClassVar[dict[str, Any]] = {**_FrameTask.file_keys, "target": POSITION_TARGET}


@register
class OrientationTask(_SplitFrameTask):
    """3-D orientation of a frame, e = log3(R_t Rᵀ) in base coordinates, J = angular rows
    (``frame``, ``target``, ``gain``, ``mask`` and ``mask_axes`` as :class:`PoseTask`'s;
    the target's position is not used)."""

    name = "orientation"
    rows = slice(3, 6)


@register
class ContactTask(PoseTask):
    """A contact: the frame (a foot's sole, a hand on a table) held at the pose it has at
    the first solve, all six components, as an equality at its priority (put contacts at
    priority 0); ``frame`` its name, ``gain`` K (1/s) of the correction of any drift.
    The support polygon (:class:`qpik.SupportPolygon`) is built from the contacts'
    frames."""

    name = "contact"
    file_keys: ClassVar[dict[str, Any]] = {"frame": str}

    def __init__(self, frame: str, gain: float = 1.0) -> None:
        super().__init__(frame, None, gain)

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> ContactTask:
        return cls(spec.get("frame"), spec["gain"])

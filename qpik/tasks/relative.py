"""Relative frame tasks: the pose (6-D) or position (3-D) of ``frame`` in ``root``'s frame,
two frames of one robot (the grippers of two arms holding one box, a tool seen from a
camera on the robot).

With T_r, T_f the two frames' placements, the relative pose is T = T_r⁻¹ T_f: position
p = R_rᵀ (p_f − p_r), rotation R = R_rᵀ R_f. Its rate in root's axes is the relative twist

    ṗ = R_rᵀ (J_f,v − J_r,v + [p_f − p_r]× J_r,ω) q̇,     ω = R_rᵀ (J_f,ω − J_r,ω) q̇,

with J_v, J_ω the frames' base-axes Jacobians (eqs. 3-16..3-18): the [d]× term is the
root's own rotation carrying frame's origin along. The error conventions are those of
:mod:`qpik.tasks.frame`, in root's frame where a frame task has the base's:

``error="split"``: e = [p_t − p; log3(R_t Rᵀ)] in root's axes, J the relative twist's rows.
``error="log"`` (pink's and mink's ``RelativeFrameTask``): e = log6(T⁻¹ T_t), with
    J = Jlog6(T_t⁻¹ T) · (J_f,body − Ad(T⁻¹) J_r,body), the Jacobian of r = log6(T_t⁻¹ T)
    = −e.

With the world as root, both are the frame task's. A mask selects components of
[x, y, z, rx, ry, rz] in root's axes; a trajectory offsets the target in them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from ..checks import Array
from .frame import LOCAL, LWA, _FrameTask
from .registry import POSE_TARGET, POSITION_TARGET, Choice, register


def _skew_times(d: Array, M: Array) -> Array:
    """[d]× M for a 3 x n M (the cross product of d with each column)."""
    return np.cross(d, M.T).T


def relative_twist_jacobian(Jr: Array, Jf: Array, Rr: Array, d: Array, out: Array) -> Array:
    """The relative twist's Jacobian (6 x nv, rows [v; ω] in root's axes; module doc) from
    the frames' base-axes Jacobians Jr (root) and Jf (frame), root's rotation Rr and
    d = p_f − p_r; written into ``out``."""
    Rt = Rr.T
    out[:3] = Rt @ (Jf[:3] - Jr[:3] + _skew_times(d, Jr[3:]))
    out[3:] = Rt @ (Jf[3:] - Jr[3:])
    return out


def relative_drift(acc_r: pin.Motion, acc_f: pin.Motion, Jr: Array, Jf: Array, Rr: Array,
                   d: Array, v: Array) -> Array:
    """J̇ q̇ of the relative twist (rows [v; ω] in root's axes) at q̈ = 0, from the frames'
    classical accelerations (base axes) and Jacobians: the relative twist R_rᵀ x, with
    x = [ḋ − ω_r × d; ω_f − ω_r], differentiated (Ṙ_rᵀ = −R_rᵀ [ω_r]×):

        r̈_p = R_rᵀ (d̈ − α_r × d − 2 ω_r × ḋ + ω_r × (ω_r × d)),
        ω̇   = R_rᵀ (α_f − α_r − ω_r × (ω_f − ω_r)).
    """
    w_r, w_f = Jr[3:] @ v, Jf[3:] @ v
    dd = Jf[:3] @ v - Jr[:3] @ v
    lin = (acc_f.linear - acc_r.linear - np.cross(acc_r.angular, d) - 2.0 * np.cross(w_r, dd)
           + np.cross(w_r, np.cross(w_r, d)))
    ang = acc_f.angular - acc_r.angular - np.cross(w_r, w_f - w_r)
    return np.concatenate([Rr.T @ lin, Rr.T @ ang])


class _RelativeTask(_FrameTask):
    """A frame task whose pose is the one of ``frame`` in ``root`` (module doc): targets,
    holds, streams and trajectories as a frame task's, in root's frame."""

    compiled_kind = "relative"
    file_keys: ClassVar[dict[str, Any]] = {"frame": str, "root": str, "target": POSE_TARGET,
                                           "mask": list}

    file_required: ClassVar[tuple[str, ...]] = ("root",)

    def __init__(self, frame: str | None, root: str, target: Any = None, gain: float = 1.0,
                 mask: Sequence[int] | None = None, error: str = "split") -> None:
        for arg, value in (("frame", frame), ("root", root)):
            if not isinstance(value, str) and (arg == "root" or value is not None):
                raise TypeError(f"{type(self).__name__}: {arg} must be a frame name"
                                f"{' (None: the end effector)' if arg == 'frame' else ''}, "
                                f"got {type(value).__name__}")
        if frame == root:
            raise ValueError(f"{type(self).__name__}: frame and root are both {frame!r}; "
                             "a relative task needs two frames")
        super().__init__(frame, target, gain, mask, "base", error)
        self.root = root
        self._R = np.eye(3)

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> _RelativeTask:
        return cls(spec.get("frame"), spec.get("root"), spec.get("target"), spec["gain"],
                   spec.get("mask"), spec.get("error", "split"))

    def _setup(self, robot) -> None:
        super()._setup(robot)
        if self.frame == self.root:
            raise ValueError(f"{self.name}: frame and root are both {self.root!r} (the end "
                             "effector); a relative task needs two frames")
        self.root_fid = robot.task_frame_id(self.root)
        self._Jrel = np.zeros((6, robot.nv))

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        # frame's id, root's id, first row, rows, log error (relative.cpp)
        return [self.fid, self.root_fid, self.rows.start, self.full_dim,
                int(self.convention == "log")], []

    def pose(self) -> pin.SE3:
        """The relative pose T_r⁻¹ T_f at the last update."""
        oMf = self.robot.data.oMf
        return oMf[self.root_fid].actInv(oMf[self.fid])

    def resolve_hold(self) -> None:
        if self._target is None:
            self._target = self.pose()

    def drawn_target(self) -> pin.SE3:
        """The current target carried by root's pose at the last update (base frame)."""
        return self.robot.data.oMf[self.root_fid] * self.current_target()

    def _stream_rows(self, x: Array, acceleration: bool) -> Array:
        # the log error works in frame's axes: a root-axes velocity turned into them
        if self.convention != "log" or acceleration:
            return x
        full = np.zeros(6)
        full[self.rows] = x
        Rt = self._R.T
        full[:3], full[3:] = Rt @ full[:3], Rt @ full[3:]
        return full[self.rows]

    def _evaluate(self, q: Array) -> None:
        r = self.robot
        oMf = r.data.oMf
        Tr, Tf = oMf[self.root_fid], oMf[self.fid]
        T = Tr.actInv(Tf)
        self._R = T.rotation
        if self._target is None:  # hold the relative pose found at the first solve
            self._target = T.copy()
        Tt = self._target if self.trajectory is None else self.current_target()
        J, e = self._Jfull, self._efull
        if self.convention == "split":
            self._Jr = pin.getFrameJacobian(r.model, r.data, self.root_fid, LWA)
            self._Jf = pin.getFrameJacobian(r.model, r.data, self.fid, LWA)
            self._d = Tf.translation - Tr.translation
            relative_twist_jacobian(self._Jr, self._Jf, Tr.rotation, self._d, J)
            e[:3] = Tt.translation - T.translation
            e[3:] = pin.log3(Tt.rotation @ T.rotation.T)
        else:
            Jf = pin.getFrameJacobian(r.model, r.data, self.fid, LOCAL)
            Jr = pin.getFrameJacobian(r.model, r.data, self.root_fid, LOCAL)
            np.dot(pin.Jlog6(Tt.actInv(T)), Jf - T.inverse().action @ Jr, out=J)
            e[:] = pin.log6(T.actInv(Tt)).vector
        if self.trajectory is not None:
            _, vel = self.reference_offset()
            ff = np.zeros(6)
            ff[self.rows] = vel
            if self.convention == "log":  # root-axes velocity into frame's axes
                ff[:3], ff[3:] = T.rotation.T @ ff[:3], T.rotation.T @ ff[3:]
            self._ff[:] = ff[self.rows]
        if self.full_dim == 6:
            self._J, self._e = J, e
        else:
            self._J[:] = J[self.rows]
            self._e[:] = e[self.rows]

    def _evaluate_drift(self, q: Array, v: Array) -> None:
        r = self.robot
        acc_r = pin.getFrameClassicalAcceleration(r.model, r.data, self.root_fid, LWA)
        acc_f = pin.getFrameClassicalAcceleration(r.model, r.data, self.fid, LWA)
        full = relative_drift(acc_r, acc_f, self._Jr, self._Jf,
                              r.data.oMf[self.root_fid].rotation, self._d, v)
        self._drift[:] = full[self.rows]

    def deviation(self) -> tuple[float, float]:
        """(position, rotation) distance of the controlled components of the relative pose
        from the current target, at the robot's last update (m, rad)."""
        T, Tt = self.pose(), self.current_target()
        e = np.concatenate([Tt.translation - T.translation,
                            pin.log3(Tt.rotation @ T.rotation.T)])
        full = np.arange(6)[self.rows][self.mask]
        return (float(np.linalg.norm(e[full[full < 3]])),
                float(np.linalg.norm(e[full[full >= 3]])))

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "root": self.root}


@register
class RelativePoseTask(_RelativeTask):
    """6-D pose of ``frame`` in ``root``'s frame (module doc); ``target`` (any form of
    :func:`qpik.tasks.frame.as_se3`, in root's frame; None: hold the relative pose found
    at the first solve), ``gain`` K (1/s), ``mask`` (components of [x, y, z, rx, ry, rz]
    in root's axes) and ``error`` ("split" or "log"). Two arms holding one object: the
    relative pose of the grippers at priority 0 keeps the object's grasp rigid while a
    lower task moves it."""

    name = "relative_pose"
    full_dim = 6
    rows = slice(0, 6)
    file_keys: ClassVar[dict[str, Any]] = {**_RelativeTask.file_keys,
                                           "error": Choice("split", "log")}


@register
class RelativePositionTask(_RelativeTask):
    """3-D position of ``frame``'s origin in ``root``'s frame, e = p_t − p in root's axes
    (``frame``, ``root``, ``target``, ``gain`` and ``mask`` as
    :class:`RelativePoseTask`'s; the target's orientation is not used)."""

    name = "relative_position"
    full_dim = 3
    rows = slice(0, 3)
    file_keys: ClassVar[dict[str, Any]] = {**_RelativeTask.file_keys,
                                           "target": POSITION_TARGET}

    def __init__(self, frame: str | None, root: str, target: Any = None, gain: float = 1.0,
                 mask: Sequence[int] | None = None) -> None:
        super().__init__(frame, root, target, gain, mask, "split")

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> RelativePositionTask:
        return cls(spec.get("frame"), spec.get("root"), spec.get("target"), spec["gain"],
                   spec.get("mask"))

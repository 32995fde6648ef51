"""An object held at the fingertips of a hand (or of several arms): the grasp as a task.

At the first solve the object's frame T_o is ``object_pose`` (an SE3) or, by default, the
fingertips' centroid with the world's orientation, and each fingertip's position in it,
c_i = T_o⁻¹ p_i, is held (the contact points). ``set_target(T)`` moves the object: the
fingertips are asked to be where a rigid motion of the object puts their contacts,

    e_i = T c_i − p_i,  J_i = J_i,v  (3 rows each, base axes, eqs. 3-16..3-18),

and an object twist ν = (v, ω) (streamed with the target, or a trajectory's rate) asks
each fingertip for v + ω × (T c_i − p), the rows of Gᵀ ν, G the grasp matrix of point
contacts. ``contact="soft"`` adds, per fingertip, the rotation about its contact normal
n_i (from the contact into the object's origin, carried with the object): e = n·log3(R_i*
R_iᵀ), J = nᵀ J_i,ω, with R_i* the fingertip's orientation carried rigidly with the object;
ν asks n·ω of it. Rolling and sliding are not modelled: the task holds the contact points
where the first solve found them, so its rows say how the object moves and keep the
fingers on it, not how a real object would roll under them.

Point contacts on one line cannot turn the object about that line (G loses rank); the
grasp is refused then, naming the axis. :class:`GraspShapeTask`, one priority above,
holds the fingertips' mutual distances: an object asked beyond the hand's reach then
leaves the grasp's rows with a residual while the fingers keep to one rigid body.
:meth:`GraspTask.object_pose` gives the object pose that the fingertips' current positions
fit best (the rigid motion of least squares, Wahba's problem through scipy), for plots and
tests.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from ..checks import Array
from .base import Task
from .frame import LWA, as_se3
from .registry import POSE_TARGET, Choice, register

#: Below this share of the contacts' largest spread, their second one is taken as zero: the
#: contacts are on one line.
COLLINEAR = 1e-3


def rigid_fit(contacts: Array, points: Array) -> pin.SE3:
    """The rigid motion T minimising Σ‖T c_i − p_i‖² (contacts c, points p: k x 3)."""
    cc, pc = contacts.mean(axis=0), points.mean(axis=0)
    with warnings.catch_warnings():  # (two points leave the turn about their line free)
        warnings.simplefilter("ignore", UserWarning)
        rot, _ = Rotation.align_vectors(points - pc, contacts - cc)
    R = rot.as_matrix()
    return pin.SE3(R, pc - R @ cc)


def _check_count(names: list[str], where: str) -> None:
    if len(names) < 2:
        raise ValueError(f"GraspTask: {where}: a grasp needs at least two fingertips, got "
                         f"{names}")
    if len(set(names)) != len(names):
        raise ValueError(f"GraspTask: {where}: a fingertip is named twice in {names}")


def _fingertip_names(fingertips: Any, who: str) -> list[str] | None:
    """A task's ``fingertips`` argument checked: frame names, at least two, or None."""
    if fingertips is None:
        return None
    if isinstance(fingertips, str) or not all(isinstance(f, str) for f in fingertips):
        raise TypeError(f"{who}: fingertips must be a list of frame names, got {fingertips!r}")
    _check_count(list(fingertips), "fingertips")
    return list(fingertips)


def grasp_matrix(points: Array, origin: Array, normals: Array | None = None) -> Array:
    """G (6 x 3k, or 6 x 4k with soft contacts' normals), the map from contact forces
    (and the torques about the normals) to the object's wrench about ``origin``: its
    transpose maps the object's twist (v, ω) to the contacts' velocities v + ω × r_i
    (and to n_i·ω)."""
    k = len(points)
    G = np.zeros((6, 3 * k + (0 if normals is None else k)))
    for i, p in enumerate(points):
        r = p - origin
        G[:3, 3 * i:3 * i + 3] = np.eye(3)
        G[3:, 3 * i:3 * i + 3] = pin.skew(r)
    if normals is not None:
        for i, n in enumerate(normals):
            G[3:, 3 * k + i] = n
    return G


@register
class GraspTask(Task):
    """An object held at ``fingertips`` (frame names; None: the robot's ``fingertips``,
    at least two) with ``contact`` "point" (3 rows each) or "soft" (4: and the rotation
    about the contact normal), ``gain`` K (1/s), ``mask`` (rows to control: each
    fingertip's x, y, z, then the soft contacts' normal rows); ``object_pose`` (an SE3
    or any form of :func:`qpik.tasks.frame.as_se3`; None: the fingertips' centroid,
    world axes) is the object's frame at the first solve, ``target`` where the object is
    asked to be (None: where it is). Move the object with ``set_target(T, velocity,
    acceleration)`` (the object's twist and its rate, base axes) or a trajectory of its
    pose's offsets ([x, y, z, rx, ry, rz], base axes); see the module doc."""

    name = "grasp"
    compiled_kind = "grasp"
    file_keys: ClassVar[dict[str, Any]] = {"fingertips": list, "object": POSE_TARGET,
                                           "target": POSE_TARGET,
                                           "contact": Choice("point", "soft"), "mask": list}

    def __init__(self, fingertips: Sequence[str] | None = None, object_pose: Any = None,
                 contact: str = "point", gain: float = 1.0, mask: Sequence[int] | None = None,
                 target: Any = None) -> None:
        super().__init__(gain, mask)
        if contact not in ("point", "soft"):
            raise ValueError(f"GraspTask: contact must be 'point' or 'soft', got {contact!r}")
        self._fingertips_arg = _fingertip_names(fingertips, "GraspTask")
        self.contact = contact
        self._object0 = None if object_pose is None else as_se3(object_pose, "object_pose")
        self._target: pin.SE3 | None = None if target is None else as_se3(target)
        self.contacts: Array | None = None  # c_i (k x 3), object coordinates

    @classmethod
    def file_dim(cls, robot, table) -> int:
        k = len(table.get("fingertips", robot.fingertips))
        return (4 if table.get("contact") == "soft" else 3) * k

    @classmethod
    def file_reference_dim(cls, robot, table) -> int:
        """6 on any ``robot`` and ``table``: a grasp's trajectory moves the object's pose."""
        return 6

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> GraspTask:
        return cls(spec.get("fingertips"), spec.get("object"), spec.get("contact", "point"),
                   spec["gain"], spec.get("mask"), spec.get("target"))

    @property
    def reference_dim(self) -> int:
        return 6

    def _setup(self, robot) -> None:
        self.fingertips, self.fids = _bind_fingertips(self._fingertips_arg, robot)
        k = len(self.fids)
        self.soft = self.contact == "soft"
        self.full_dim = (4 if self.soft else 3) * k

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        return [int(self.soft), *self.fids], []  # (tasks: grasp.cpp)

    def twin_parameters(self) -> Array | None:
        # the contacts c_i, then for soft contacts each fingertip's rotation in the object
        # (row-major) and its normal, object coordinates
        if not self.soft:
            return self.contacts.ravel().copy()
        return np.concatenate([self.contacts.ravel(), self._R_io.reshape(-1),
                               self._n_io.ravel()])

    # -- the hold ----------------------------------------------------------------------
    def hold_pending(self) -> bool:
        return self.contacts is None

    def resolve_hold(self) -> None:
        if self.contacts is not None:
            return
        oMf = self.robot.data.oMf
        p = np.array([oMf[f].translation for f in self.fids])
        T0 = self._object0 if self._object0 is not None else pin.SE3(np.eye(3), p.mean(0))
        c = (p - T0.translation) @ T0.rotation  # rows R_oᵀ (p_i − p_o)
        self._check_spread(c)
        self.contacts = c
        if self.soft:
            norms = np.linalg.norm(c, axis=1)
            if np.any(norms < 1e-9):
                raise ValueError(f"GraspTask: a fingertip of {self.fingertips} is at the "
                                 "object's origin: its contact normal is undefined")
            self._n_io = -c / norms[:, None]
            self._R_io = np.array([T0.rotation.T @ oMf[f].rotation for f in self.fids])
        if self._target is None:
            self._target = T0.copy()

    def _check_spread(self, c: Array) -> None:
        if self.soft:  # the normals' rows turn the object about a line of contacts
            return
        s, vt = np.linalg.svd(c - c.mean(0))[1:]
        if s[1] <= COLLINEAR * s[0]:
            axis = vt[0]
            raise ValueError(
                f"GraspTask: the fingertips {self.fingertips} touch the object on one line "
                f"(axis {np.round(axis, 4).tolist()} in the object's frame): with point "
                "contacts the grasp matrix loses rank and the object cannot be turned about "
                "that axis; add a fingertip off the line or use contact='soft'")

    # -- the target --------------------------------------------------------------------
    @property
    def target(self) -> pin.SE3 | None:
        """The object's target pose (a copy); None until the first solve when the task
        holds the pose it starts from."""
        return None if self._target is None else self._target.copy()

    @target.setter
    def target(self, target: Any) -> None:
        self.set_target(target)

    def _set_reference(self, target: Any) -> None:
        self._target = None if target is None else as_se3(target)

    def _target_values(self) -> Array:
        return self._target.homogeneous

    def current_target(self) -> pin.SE3:
        """The object's target moved by the trajectory's offset at the current time."""
        off, _ = self.reference_offset()
        if off is None:
            return self._target
        return pin.SE3(pin.exp3(off[3:]) @ self._target.rotation,
                       self._target.translation + off[:3])

    def object_pose(self, q: Any = None) -> pin.SE3:
        """The object pose that the fingertips' positions fit best (:func:`rigid_fit` of
        the held contacts) at the configuration ``q``, or None: at the robot's last
        update (the reference engine's step; the compiled one leaves it where it was)."""
        if self.contacts is None:
            raise ValueError("GraspTask.object_pose: the contacts are taken at the first "
                             "solve; none has run")
        if q is not None:
            self.robot.update(q)
        oMf = self.robot.data.oMf
        return rigid_fit(self.contacts, np.array([oMf[f].translation for f in self.fids]))

    def grasp_matrix(self) -> Array:
        """G at the current target: the contacts where the target puts them, about the
        object's origin (:func:`grasp_matrix`)."""
        T = self.current_target()
        points = self.contacts @ T.rotation.T + T.translation
        return grasp_matrix(points, T.translation,
                            self._n_io @ T.rotation.T if self.soft else None)

    # -- the rows ----------------------------------------------------------------------
    def _twist_rows(self, x: Array, T: pin.SE3) -> Array:
        """Gᵀ x of a twist x = (v, ω) (base axes) at the target T."""
        k = len(self.fids)
        r = self.contacts @ T.rotation.T
        rows = np.empty(self.full_dim)
        rows[:3 * k] = (x[:3] + np.cross(x[3:], r)).ravel()
        if self.soft:
            rows[3 * k:] = (self._n_io @ T.rotation.T) @ x[3:]
        return rows

    def _acceleration_rows(self, a: Array, w: Array, T: pin.SE3) -> Array:
        """The contacts' accelerations for the object's acceleration a = (a, α) turning at
        ω: a + α × r + ω × (ω × r) (and n·α: the normal turns with ω, ṅ·ω = 0)."""
        k = len(self.fids)
        r = self.contacts @ T.rotation.T
        rows = np.empty(self.full_dim)
        rows[:3 * k] = (a[:3] + np.cross(a[3:], r) + np.cross(w, np.cross(w, r))).ravel()
        if self.soft:
            rows[3 * k:] = (self._n_io @ T.rotation.T) @ a[3:]
        return rows

    def _stream_rows(self, x: Array, acceleration: bool) -> Array:
        T = self.current_target()
        if not acceleration:
            return self._twist_rows(x, T)
        w = np.zeros(3) if self._stream_v is None else self._stream_v[3:]
        return self._acceleration_rows(x, w, T)

    def _evaluate(self, q: Array) -> None:
        r = self.robot
        if self.contacts is None:  # hold the contacts found at the first solve
            self.resolve_hold()
        T = self.current_target()
        oMf, k = r.data.oMf, len(self.fids)
        for i, f in enumerate(self.fids):
            Jf = pin.getFrameJacobian(r.model, r.data, f, LWA)
            self._J[3 * i:3 * i + 3] = Jf[:3]
            self._e[3 * i:3 * i + 3] = T.act(self.contacts[i]) - oMf[f].translation
            if self.soft:
                n = T.rotation @ self._n_io[i]
                R_star = T.rotation @ self._R_io[i]
                self._J[3 * k + i] = n @ Jf[3:]
                self._e[3 * k + i] = n @ pin.log3(R_star @ oMf[f].rotation.T)
        if self.trajectory is not None:
            _, vel = self.reference_offset()
            self._ff[:] = self._twist_rows(vel, T)

    def _evaluate_drift(self, q: Array, v: Array) -> None:
        # J̇ q̇: each fingertip's classical acceleration at q̈ = 0 (its normal's rows: n·α,
        # the normal held over the step)
        r, k = self.robot, len(self.fids)
        T = self.current_target()
        for i, f in enumerate(self.fids):
            acc = pin.getFrameClassicalAcceleration(r.model, r.data, f, LWA)
            self._drift[3 * i:3 * i + 3] = acc.linear
            if self.soft:
                self._drift[3 * k + i] = (T.rotation @ self._n_io[i]) @ acc.angular

    def _feedforward_acceleration(self) -> Array:
        _, vel = self.reference_offset()
        return self._acceleration_rows(self.trajectory.acceleration(self._time), vel[3:],
                                       self.current_target())

    def deviation(self) -> tuple[float, float]:
        """(largest fingertip distance from its contact point at the current target (m),
        the fitted object pose's rotation from the target (rad))."""
        T = self.current_target()
        oMf = self.robot.data.oMf
        p = np.array([oMf[f].translation for f in self.fids])
        worst = float(np.linalg.norm(p - (self.contacts @ T.rotation.T + T.translation),
                                     axis=1).max())
        fit = self.object_pose()
        return worst, float(np.linalg.norm(pin.log3(T.rotation.T @ fit.rotation)))

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "fingertips": list(self.fingertips),
                "contact": self.contact}


def _bind_fingertips(names: list[str] | None, robot) -> tuple[list[str], list[int]]:
    """The fingertips' names (None: the robot's, at least two) and frame ids."""
    if names is None:
        names = list(robot.fingertips)
        _check_count(names, f"{robot.name}'s fingertips (its manifest)")
    return names, [robot.task_frame_id(f) for f in names]


def shape_pairs(k: int) -> list[tuple[int, int]]:
    """Fingertip pairs whose distances fix the fingertips' shape up to a rigid motion
    (3k − 6 of them from k = 3 on, one for k = 2): every pair of the first four, then each
    further fingertip to the first three (a generically rigid framework)."""
    pairs = [(i, j) for i in range(min(k, 4)) for j in range(i + 1, min(k, 4))]
    return pairs + [(i, j) for j in range(4, k) for i in range(3)]


@register
class GraspShapeTask(Task):
    """The shape of a grasp: the distances between ``fingertips`` (None: the robot's)
    held as the first solve finds them with ``gain`` K (1/s), the rows d_ij = ‖p_i − p_j‖ of
    :func:`shape_pairs` with J = u_ijᵀ (J_i,v − J_j,v), u_ij the unit vector from j to i.
    Put above a :class:`GraspTask` (one priority higher): when the object is asked to go
    beyond the hand's reach the grasp's rows are left with a residual, and the fingers
    still keep to one rigid body, on the object, instead of spreading that residual over
    the contacts."""

    name = "grasp_shape"
    compiled_kind = "grasp_shape"
    file_keys: ClassVar[dict[str, Any]] = {"fingertips": list}

    def __init__(self, fingertips: Sequence[str] | None = None, gain: float = 1.0) -> None:
        super().__init__(gain)
        self._fingertips_arg = _fingertip_names(fingertips, "GraspShapeTask")
        self.distances: Array | None = None

    @classmethod
    def file_dim(cls, robot, table) -> int:
        return len(shape_pairs(len(table.get("fingertips", robot.fingertips))))

    @classmethod
    def from_file(cls, spec: dict[str, Any]) -> GraspShapeTask:
        return cls(spec.get("fingertips"), spec["gain"])

    def _setup(self, robot) -> None:
        self.fingertips, self.fids = _bind_fingertips(self._fingertips_arg, robot)
        self.pairs = shape_pairs(len(self.fids))
        self.full_dim = len(self.pairs)

    def twin_arguments(self) -> tuple[list[int], list[float]]:
        return list(self.fids), []  # (tasks: grasp.cpp)

    def twin_parameters(self) -> Array | None:
        return self.distances.copy()

    def hold_pending(self) -> bool:
        return self.distances is None

    def resolve_hold(self) -> None:
        if self.distances is None:
            oMf = self.robot.data.oMf
            p = [oMf[f].translation for f in self.fids]
            self.distances = np.array([np.linalg.norm(p[i] - p[j]) for i, j in self.pairs])
            if np.any(self.distances < 1e-6):
                raise ValueError(f"GraspShapeTask: two of the fingertips {self.fingertips} "
                                 "coincide: their direction is undefined")

    def _evaluate(self, q: Array) -> None:
        r = self.robot
        self.resolve_hold()
        oMf = r.data.oMf
        Jv = [pin.getFrameJacobian(r.model, r.data, f, LWA)[:3] for f in self.fids]
        for row, (i, j) in enumerate(self.pairs):
            d = oMf[self.fids[i]].translation - oMf[self.fids[j]].translation
            n = float(np.linalg.norm(d))
            self._J[row] = (d / n) @ (Jv[i] - Jv[j])
            self._e[row] = self.distances[row] - n

    def _evaluate_drift(self, q: Array, v: Array) -> None:
        # d/dt (uᵀ ḋ) at q̈ = 0: uᵀ d̈ + (‖ḋ‖² − (uᵀḋ)²)/‖d‖
        r = self.robot
        oMf = r.data.oMf
        acc = [pin.getFrameClassicalAcceleration(r.model, r.data, f, LWA).linear
               for f in self.fids]
        vel = [pin.getFrameJacobian(r.model, r.data, f, LWA)[:3] @ v for f in self.fids]
        for row, (i, j) in enumerate(self.pairs):
            d = oMf[self.fids[i]].translation - oMf[self.fids[j]].translation
            n = float(np.linalg.norm(d))
            u, dd = d / n, vel[i] - vel[j]
            self._drift[row] = u @ (acc[i] - acc[j]) + (dd @ dd - (u @ dd) ** 2) / n

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "fingertips": list(self.fingertips)}

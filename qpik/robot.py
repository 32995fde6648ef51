"""Robot models: a Pinocchio model plus the frames and limits qpik needs.

A robot is described by ``robots/<name>/robot.toml`` (see the README for the fields)
or loaded directly from a URDF. Frame names are resolved to ids once, so the control
loop never looks a frame up by name.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import checks
from .checks import Array
from .closure import parse_closures, passive_index
from .errors import FrameNotFoundError, LockedFrameError, RobotLoadError
from .paths import data_dir, resolve_urdf

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

_MANIFEST_KEYS = {
    "name": str, "description": str, "urdf": str, "end_effector": str, "elbow": str,
    "shoulder": str, "wrist": str, "home": list, "locked_joints": dict, "notes": str,
    "parameters": dict, "source": str, "v_max": list, "collision": dict, "base": str,
    "base_v_max": list, "base_weight": (int, float), "srdf": str, "reference_posture": str,
    "closures": list, "actuated": list, "curvature": (int, float), "fingertips": list,
}
#: Root joints by base type: the model's root is a fixed weld, a planar joint (x, y, θ;
#: nq = 4 with θ as cos θ, sin θ, nv = 3) or a free flyer (nq = 7 with a unit quaternion,
#: nv = 6); the base's velocity is in its own frame (Pinocchio's convention).
BASES = ("fixed", "planar", "floating")
_BASE_NV = {"fixed": 0, "planar": 3, "floating": 6}
_REQUIRED = ("name", "urdf", "end_effector")


@dataclass
class Robot:
    """A kinematic model with named frames, joint limits and a home configuration.

    ``jacobian`` and ``frame_pose`` follow the chapter's convention: everything in base
    coordinates, the Jacobian's rows being [linear velocity of the frame origin;
    angular velocity] (eqs. 3-16 to 3-18), which is Pinocchio's LOCAL_WORLD_ALIGNED.

    Joint limits, one entry per joint in ``joint_names`` order: ``q_min`` and ``q_max``
    (rad or m, the URDF's position limits) and ``v_max`` (rad/s or m/s, the URDF's
    velocity limits unless the manifest's ``v_max`` overrides them); ``home`` is the
    manifest's home configuration and ``reach`` a bound of the frames' distance from the
    base.
    """

    name: str
    model: pin.Model
    end_effector: str
    elbow: str | None = None
    shoulder: str | None = None
    wrist: str | None = None
    home: Array = field(default_factory=lambda: np.zeros(0))
    description: str = ""
    source: str = "urdf"
    urdf_path: Path | None = None
    package_dirs: list[str] = field(default_factory=list)
    locked_joints: dict[str, float] = field(default_factory=dict)
    parameters: dict[str, Any] = field(default_factory=dict)
    notes: str = ""
    #: κ (m/rad²) of the step damping (qpik.singular) when the manifest gives one: a
    #: closed mechanism's motion on its constraint manifold bends far less than its
    #: tree's reach says (the Delta's passive slides add their travel to it). None: the
    #: reach.
    curvature: float | None = None
    v_max_override: Array | None = None
    #: The URDF text the model was built from (None for a model built in Python): the one
    #: model definition the compiled engine builds its twin from.
    urdf_xml: str | None = None
    #: The manifest's ``[collision]`` table (:mod:`qpik.collision`): ``srdf`` (the SRDF
    #: whose disabled pairs are left out, resolved to a path), ``capsules`` (primitives
    #: for links without collision geometry) and ``exclude`` (pairs of link names).
    collision: dict[str, Any] = field(default_factory=dict)

    #: "fixed", "planar" or "floating" (:data:`BASES`): the model's root joint.
    base: str = "fixed"
    #: The base's velocity limit, in its own frame ((vx, vy, ω) planar, (v, ω) floating;
    #: m/s and rad/s); None leaves the base's velocity unbounded.
    base_v_max: Array | None = None
    #: The weight of the base's velocities in the default W (eq. 3-43): above 1, the arm
    #: moves first and the base takes what the arm alone cannot do.
    base_weight: float = 1.0
    #: Frames moved by a locked joint (frame name -> that joint): a task on one is an error.
    locked_frames: dict[str, str] = field(default_factory=dict)
    #: The loop closures of a closed mechanism (:mod:`qpik.closure`): a controller holds
    #: them above every task.
    closures: list[Any] = field(default_factory=list)
    #: The names of the actuated joints (the manifest's ``actuated``); None: every joint.
    actuated: list[str] | None = None
    #: A hand's fingertip frames (the manifest's ``fingertips``), those a
    #: :class:`qpik.GraspTask` holds an object at by default; empty for an arm.
    fingertips: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.data = self.model.createData()
        self._zero_v = np.zeros(self.model.nv)
        self._check_base()
        self._frame_ids: dict[str, int] = {}
        self._frame_names = [f.name for f in self.model.frames]
        for name in (self.end_effector, self.elbow, self.shoulder, self.wrist):
            if name is not None:
                self.task_frame_id(name)
        for name in self.fingertips:
            if name not in self._frame_names:
                missing = FrameNotFoundError(name, self._frame_names, self.name)
                raise RobotLoadError(f"{self.name}: fingertips: {missing}")
        for closure in self.closures:
            for key in ("frame_a", "frame_b"):
                frame = getattr(closure, key)
                if frame not in self._frame_names:
                    missing = FrameNotFoundError(frame, self._frame_names, self.name)
                    raise RobotLoadError(f"{self.name}: closure {closure.name!r}: {key}: "
                                         f"{missing}")
        if self.actuated is not None:
            names = [self.model.names[j] for j in range(1, self.model.njoints)]
            unknown = [a for a in self.actuated if a not in names]
            if unknown:
                raise RobotLoadError(f"{self.name}: actuated: {unknown} are not joints of "
                                     f"the model ({names})")
        self._actuated_index = self._actuated()
        self.q_min = np.array(self.model.lowerPositionLimit, dtype=float)
        self.q_max = np.array(self.model.upperPositionLimit, dtype=float)
        self._tangent_limits()
        self.v_max = self._velocity_limits()
        self.weights = np.ones(self.nv)
        self.weights[:self.base_nv] = checks.number(self.base_weight, "base_weight",
                                                    positive=True)
        if self.home.size == 0:
            self.home = pin.neutral(self.model)
            lim = self.limited
            self.home[self.tangent_index[lim]] = np.clip(0.0, self.tangent_q_min[lim],
                                                         self.tangent_q_max[lim])
        self.home = self.check_q(self.home, f"{self.name}: home")
        self._closure_tasks: list[Any] | None = None
        if self.closures:
            self._check_closed_home()

    def _check_closed_home(self) -> None:
        """A closed mechanism's manifest: its motors must determine it (the closures'
        Jacobian over the passive joints has full column rank at home: else they can move
        with every motor held; an error), and its home should close its loops (a
        warning: ``qpik.close_loops(robot, robot.home)`` closes them)."""
        import warnings

        tasks = self._closures_at(self.home)
        J = np.vstack([t.compute(self.home)[0] for t in tasks])
        passive = passive_index(self)
        if passive.size:
            s = np.linalg.svd(J[:, passive], compute_uv=False)
            rank = int(np.sum(s > 1e-9 * max(1.0, s.max(initial=0.0))))
            if rank < passive.size:
                names = self.actuated if self.actuated is not None else "every joint"
                raise RobotLoadError(
                    f"{self.name}: actuated: {names} do not determine the mechanism: with "
                    f"them held, its {passive.size} passive coordinates can still move along "
                    f"{passive.size - rank} direction(s) (the closures' Jacobian over them has "
                    f"rank {rank} at home); name more motors or more closure rows")
        worst = max(float(np.abs(t._e).max()) for t in tasks)  # (e = −S r, just computed)
        if worst > 1e-6:
            warnings.warn(f"{self.name}: home violates its loop closures by {worst:.3g} "
                          "(m or rad); qpik.close_loops(robot, robot.home).q closes them",
                          stacklevel=3)

    def closure_tasks(self) -> list[Any]:
        """The closures as tasks bound to this robot (gain 1: ṗ = −S r), made once."""
        from .tasks.closure import ClosureTask

        if self._closure_tasks is None:
            self._closure_tasks = [ClosureTask(c) for c in self.closures]
            for t in self._closure_tasks:
                t.bind(self)
        return self._closure_tasks

    def _closures_at(self, q: Array) -> list[Any]:
        """closure_tasks(), the kinematics updated at q."""
        tasks = self.closure_tasks()
        self.update(q)
        return tasks

    def closure_residual(self, q: Any) -> Array:
        """The stacked residuals S r of the closures at q (m and rad, in each closure's
        frame_a axes, in the manifest's order); empty for a kinematic tree."""
        if not self.closures:  # (before the check: the reference engine asks every step)
            return np.zeros(0)
        return np.concatenate([t.residual() for t in self._closures_at(self.check_q(q))])

    @property
    def actuated_q(self) -> Array:
        """The configuration coordinates of the actuated joints (indices into q, in the
        manifest's order), beside :attr:`actuated_index` (into v)."""
        return self._actuated_coordinates("q")

    @property
    def actuated_index(self) -> Array:
        """The velocity coordinates of the actuated joints (all of them when the manifest
        names none): ``Solution.qdot_actuated`` is q̇ at these."""
        return self._actuated_index

    def _actuated(self) -> Array:
        return self._actuated_coordinates("v")

    def _actuated_coordinates(self, space: str) -> Array:
        """The actuated joints' indices into q (``space`` "q") or v ("v")."""
        if self.actuated is None:
            return np.arange(self.nq if space == "q" else self.nv)
        joints = [self.model.joints[self.model.getJointId(a)] for a in self.actuated]
        return np.array([getattr(j, f"idx_{space}") + k for j in joints
                         for k in range(getattr(j, f"n{space}"))], dtype=int)

    def __getstate__(self) -> dict[str, Any]:
        """Picklable (a worker process of :func:`qpik.ik_batch` rebuilds from it): the
        model and the manifest's fields; the Pinocchio data and the compiled twin and IK
        solver built on them are made again where they are needed."""
        state = {k: v for k, v in self.__dict__.items()
                 if k not in ("data", "_twin", "_ik_solver", "_closure_tasks")}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.data = self.model.createData()
        self._closure_tasks = None

    def _check_base(self) -> None:
        if self.base not in BASES:
            raise RobotLoadError(f"{self.name}: base must be one of {BASES}, got {self.base!r}")
        root = self.model.joints[1].shortname() if self.model.njoints > 1 else ""
        want = {"planar": "JointModelPlanar", "floating": "JointModelFreeFlyer"}.get(self.base)
        if want is not None and root != want:
            raise RobotLoadError(f"{self.name}: base = {self.base!r} needs a {want} root "
                                 f"joint, the model's first joint is {root or 'none'}")
        if self.base_v_max is not None and self.base == "fixed":
            raise RobotLoadError(f"{self.name}: base_v_max is a limit on the base's velocity, "
                                 "but this robot has a fixed base (base = \"fixed\"); set "
                                 "base = \"planar\" or \"floating\" or drop base_v_max")

    def _tangent_limits(self) -> None:
        """Position limits per velocity coordinate: a 1-DoF joint (revolute or prismatic,
        nq = nv = 1) has its URDF limits; continuous joints (cos θ, sin θ), the base and
        every other multi-DoF joint have none (±inf)."""
        m = self.model
        self.tangent_index = np.zeros(self.nv, dtype=np.intp)
        self.tangent_q_min = np.full(self.nv, -np.inf)
        self.tangent_q_max = np.full(self.nv, np.inf)
        for j in range(1, m.njoints):
            joint = m.joints[j]
            if joint.nq == 1 and joint.nv == 1:
                self.tangent_index[joint.idx_v] = joint.idx_q
                self.tangent_q_min[joint.idx_v] = self.q_min[joint.idx_q]
                self.tangent_q_max[joint.idx_v] = self.q_max[joint.idx_q]
        #: Velocity indices of the joints that have position limits.
        self.limited = np.flatnonzero(np.isfinite(self.tangent_q_min)
                                      | np.isfinite(self.tangent_q_max))

    def _velocity_limits(self) -> Array:
        v = np.array(self.model.velocityLimit, dtype=float)
        v[:self.base_nv] = np.inf  # a root joint has no URDF limit (Pinocchio: max double)
        try:
            if self.v_max_override is not None:
                v = checks.vector(self.v_max_override, f"{self.name}: v_max", self.nv)
            if self.base_v_max is not None:
                v[:self.base_nv] = checks.vector(self.base_v_max, f"{self.name}: base_v_max "
                                                 f"(the {self.base} base's velocity)",
                                                 self.base_nv)
        except ValueError as exc:
            raise RobotLoadError(str(exc)) from None
        if np.any(v <= 0):
            raise RobotLoadError(
                f"{self.name}: velocity limits must be positive, got {v.tolist()} "
                "(set v_max in robot.toml)"
            )
        return v

    @property
    def base_nv(self) -> int:
        """The number of velocity coordinates of the base (0, 3 or 6), first in qdot."""
        return _BASE_NV[self.base]

    @property
    def euclidean(self) -> bool:
        """Whether q and qdot live in the same space (every joint 1-DoF: nq = nv)."""
        return self.nq == self.nv

    # -- sizes and names -------------------------------------------------------------
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def joint_names(self) -> list[str]:
        return [self.model.names[i] for i in range(1, self.model.njoints)]

    @property
    def velocity_names(self) -> list[str]:
        """One name per velocity coordinate (nv): the joint's name, and for a joint of
        several (the base) its component, e.g. ``root_joint.vx`` … ``root_joint.wz``."""
        out = []
        parts = {3: ("vx", "vy", "wz"), 6: ("vx", "vy", "vz", "wx", "wy", "wz")}
        for j in range(1, self.model.njoints):
            joint, name = self.model.joints[j], self.model.names[j]
            if joint.nv == 1:
                out.append(name)
            else:
                out += [f"{name}.{c}" for c in parts.get(joint.nv, range(joint.nv))]
        return out

    @property
    def frame_names(self) -> list[str]:
        return list(self._frame_names)

    def task_frame_id(self, frame: str | None = None) -> int:
        """:meth:`frame_id` of a frame a task may move: not one a locked joint moves."""
        fid = self.frame_id(frame)
        name = self.model.frames[fid].name
        if name in self.locked_frames:
            raise LockedFrameError(name, self.locked_frames[name], self.name)
        return fid

    def frame_id(self, frame: str | None = None) -> int:
        """Id of a frame (default: the end effector); unknown names list the closest ones."""
        name = self.end_effector if frame is None else frame
        fid = self._frame_ids.get(name)
        if fid is None:
            if not isinstance(name, str) or not self.model.existFrame(name):
                raise FrameNotFoundError(str(name), self._frame_names, self.name)
            fid = self._frame_ids[name] = self.model.getFrameId(name)
        return fid

    @property
    def reach(self) -> float:
        """An upper bound of the distance from the base of any frame's chain to the
        frame (m): the joint offsets along the chain, the frame's own offset, and the
        travel of its prismatic joints. It bounds the curvature of the position map,
        |∂²p/∂q²| per rad², used by :mod:`qpik.singular`."""
        m = self.model
        best = 0.0
        for frame in m.frames:
            length = float(np.linalg.norm(frame.placement.translation))
            j = frame.parentJoint
            while j > (1 if self.base != "fixed" else 0):  # from the base, not the world
                length += float(np.linalg.norm(m.jointPlacements[j].translation))
                kind = m.joints[j].shortname()
                # JointModelP{X,Y,Z}, JointModelPrismaticUnaligned (1-DoF; not Planar)
                if kind.startswith("JointModelP") and m.joints[j].nq == 1:
                    i = m.joints[j].idx_q
                    travel = max(abs(self.q_min[i]), abs(self.q_max[i]))
                    length += float(travel) if np.isfinite(travel) else 0.0
                j = m.parents[j]
            best = max(best, length)
        return best

    # -- kinematics ------------------------------------------------------------------
    def check_q(self, q: Any, name: str = "q") -> Array:
        """q as a configuration: nq entries (not nv), with unit quaternions and unit
        (cos θ, sin θ) pairs where the model has them; errors name it ``name`` and say
        which size and why."""
        try:
            v = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            v = None
        if v is not None and v.ndim == 1 and v.shape[0] == self.nv != self.nq:
            raise ValueError(
                f"{name} must be a configuration of nq = {self.nq} entries, got {self.nv}: "
                f"that is nv, the size of a velocity; {self.name}'s {self._manifold_text()}")
        v = checks.vector(q, name, self.nq)
        if not self.euclidean and not self.normalized(v):
            raise ValueError(f"{name} is not a valid configuration of {self.name}: "
                             f"{self._manifold_text()}, and they must have norm 1 (got "
                             f"{self._norms(v)}); pin.normalize(model, q) makes them so")
        return v

    def normalized(self, q: Array) -> bool:
        """Whether q's unit quaternions and (cos θ, sin θ) pairs have norm 1 (1e-6)."""
        return bool(pin.isNormalized(self.model, q, 1e-6))

    def _manifold_text(self) -> str:
        parts = []
        for j in range(1, self.model.njoints):
            joint = self.model.joints[j]
            kind = joint.shortname()
            if kind == "JointModelFreeFlyer":
                parts.append(f"q[{joint.idx_q + 3}:{joint.idx_q + 7}] is the base's quaternion "
                             "(x, y, z, w)")
            elif joint.nq == joint.nv + 1:
                parts.append(f"q[{joint.idx_q + joint.nq - 2}:{joint.idx_q + joint.nq}] is "
                             f"(cos θ, sin θ) of {self.model.names[j]}")
        return "; ".join(parts)

    def _norms(self, q: Array) -> str:
        out = []
        for j in range(1, self.model.njoints):
            joint = self.model.joints[j]
            if joint.nq == joint.nv + 1:
                k = 4 if joint.shortname() == "JointModelFreeFlyer" else 2
                blk = q[joint.idx_q + joint.nq - k:joint.idx_q + joint.nq]
                out.append(f"{self.model.names[j]}: {np.linalg.norm(blk):.6g}")
        return ", ".join(out)

    def difference(self, q0: Array, q1: Array) -> Array:
        """q1 ⊖ q0: the velocity (nv) that moves q0 to q1 in unit time (pin.difference)."""
        return pin.difference(self.model, q0, q1)

    def update(self, q: Array) -> None:
        """Joint Jacobians and frame placements at q, for the getters below (hot path)."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def update_motion(self, q: Array, v: Array) -> None:
        """``update(q)``, and the joint velocities v with q̈ = 0, for the frames' velocities
        and the drifts J̇ v of the acceleration level (hot path)."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.forwardKinematics(self.model, self.data, q, v, self._zero_v)
        pin.updateFramePlacements(self.model, self.data)

    def frame_pose(self, q: Any, frame: str | None = None) -> pin.SE3:
        """Pose (pinocchio.SE3, m) of ``frame`` in the base frame at ``q`` (default: the
        end effector)."""
        q = self.check_q(q)
        fid = self.frame_id(frame)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def jacobian(self, q: Any, frame: str | None = None) -> Array:
        """The 6 x nv manipulator Jacobian of ``frame`` at ``q`` (default: the end
        effector), rows [v; ω] in base coordinates (eqs. 3-16..3-18)."""
        q = self.check_q(q)
        fid = self.frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, q, fid, LWA).copy()

    def integrate(self, q: Array, qdot: Array, dt: float) -> Array:
        """q ⊕ qdot·dt on the configuration manifold."""
        return pin.integrate(self.model, q, qdot * dt)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0,
                             size: int | None = None) -> Array:
        """A uniform configuration drawn with ``rng``: each limited joint within [q_min +
        margin, q_max − margin] ∩ [−π, π], each continuous joint at a uniform angle, the
        base at home's; with ``size``, that many as the rows of a (size, nq) array (one
        draw)."""
        k = 1 if size is None else int(size)
        q = np.tile(self.home, (k, 1))
        lim = self.limited
        lo = np.maximum(self.tangent_q_min[lim], -np.pi) + margin
        hi = np.minimum(self.tangent_q_max[lim], np.pi) - margin
        q[:, self.tangent_index[lim]] = rng.uniform(lo, hi, size=(k, lim.size))
        for j in range(1 if self.base == "fixed" else 2, self.model.njoints):
            joint = self.model.joints[j]
            if joint.nq == 2 and joint.nv == 1:  # continuous: (cos θ, sin θ)
                theta = rng.uniform(-np.pi, np.pi, size=k)
                q[:, joint.idx_q] = np.cos(theta)
                q[:, joint.idx_q + 1] = np.sin(theta)
        return q[0] if size is None else q

    def chain(self, frame: str | None = None) -> tuple[Robot, Array]:
        """This robot with every joint that does not move ``frame`` (default: the end
        effector) locked at home's values, and where its configuration's entries sit in
        this robot's q: what position-level IK of that frame needs (a dual-arm robot's
        other arm and its head do not move the hand). Returns (self, all indices) when
        every joint moves the frame."""
        m = self.model
        fid = self.task_frame_id(frame)
        keep = set(m.supports[m.frames[fid].parentJoint])
        off = [j for j in range(1, m.njoints) if j not in keep]
        if not off or any(m.joints[j].nv != 1 for j in off) or self.urdf_xml is None:
            return self, np.arange(self.nq)
        locked = dict(self.locked_joints)
        for j in off:
            i = m.joints[j].idx_q
            locked[m.names[j]] = float(self.home[i] if m.joints[j].nq == 1 else
                                       np.arctan2(self.home[i + 1], self.home[i]))
        model, moved = _lock(build_model(self.urdf_xml, self.base), locked, self.name)
        q_index = np.concatenate([np.arange(m.joints[m.getJointId(name)].idx_q,
                                            m.joints[m.getJointId(name)].idx_q
                                            + model.joints[k].nq)
                                  for k, name in enumerate(model.names) if k > 0])
        v_index = np.array([m.joints[m.getJointId(name)].idx_v + d
                            for k, name in enumerate(model.names) if k > 0
                            for d in range(model.joints[k].nv)], dtype=np.intp)
        locked_frames = {**self.locked_frames, **moved}
        # the manifest's elbow, shoulder and wrist where the chain still moves them (a
        # frame past the IK's frame is locked with the joints past it)
        names = set(f.name for f in model.frames) - set(locked_frames)
        sub = Robot(name=f"{self.name}/{self.frame_names[fid]}", model=model,
                    end_effector=self.frame_names[fid],
                    **{k: getattr(self, k) if getattr(self, k) in names else None
                       for k in ("elbow", "shoulder", "wrist")},
                    home=self.home[q_index], description=self.description,
                    source=self.source, urdf_path=self.urdf_path,
                    package_dirs=list(self.package_dirs), locked_joints=locked,
                    urdf_xml=self.urdf_xml,
                    base=self.base, base_v_max=self.base_v_max, base_weight=self.base_weight,
                    locked_frames=locked_frames)
        sub.v_max = self.v_max[v_index]  # this robot's, manifest overrides included
        return sub, q_index

# -- loading ---------------------------------------------------------------------------
def robots_dir() -> Path:
    return data_dir("robots")


def list_robots() -> dict[str, Path]:
    """The registry: robot name -> path of its ``robot.toml``."""
    return {p.parent.name: p for p in sorted(robots_dir().glob("*/robot.toml"))}


def read_manifest(path: Path) -> dict[str, Any]:
    """Parse and validate a ``robot.toml``; errors name the file and the key."""
    try:
        with open(path, "rb") as f:
            man = tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RobotLoadError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise RobotLoadError(f"{path}: cannot be read as a robot.toml: {exc.strerror}") from None
    for key, value in man.items():
        if key not in _MANIFEST_KEYS:
            raise RobotLoadError(f"{path}: unknown key {key!r}; known: {sorted(_MANIFEST_KEYS)}")
        kind = _MANIFEST_KEYS[key]
        if not isinstance(value, kind) or isinstance(value, bool):
            want = " or ".join(k.__name__ for k in kind) if isinstance(kind, tuple) else (
                kind.__name__)
            raise RobotLoadError(f"{path}: key {key!r} must be {want}, "
                                 f"got {type(value).__name__}")
    for key in _REQUIRED:
        if key not in man:
            raise RobotLoadError(f"{path}: missing required key {key!r}")
    return man


def root_joint(base: str) -> pin.JointModel | None:
    """The root joint Pinocchio adds for a base type (None: fixed)."""
    return {"planar": pin.JointModelPlanar(), "floating": pin.JointModelFreeFlyer()}.get(base)


def build_model(xml: str, base: str) -> pin.Model:
    root = root_joint(base)
    return pin.buildModelFromXML(xml) if root is None else pin.buildModelFromXML(xml, root)


def locked_configuration(model: pin.Model, locked: dict[str, float], where: str) -> Array:
    """The neutral configuration with each locked joint at its value: an angle for a
    continuous joint becomes its (cos θ, sin θ)."""
    q_ref = pin.neutral(model)
    for name, value in locked.items():
        if not model.existJointName(name):
            raise RobotLoadError(f"{where}: locked joint {name!r} is not in the model")
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 1:
            q_ref[joint.idx_q] = float(value)
        elif joint.nq == 2 and joint.nv == 1:
            q_ref[joint.idx_q:joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            raise RobotLoadError(f"{where}: locked joint {name!r} is a {joint.shortname()} "
                                 "(only 1-DoF joints can be locked at one value)")
    return q_ref


def _lock(model: pin.Model, locked: dict[str, float], where: str
          ) -> tuple[pin.Model, dict[str, str]]:
    """The model with the locked joints removed, and the frames that only they moved
    (frame -> the nearest locked joint above it)."""
    if not locked:
        return model, {}
    q_ref = locked_configuration(model, locked, where)
    ids = [model.getJointId(name) for name in locked]
    moved: dict[str, str] = {}
    for frame in model.frames:
        j = frame.parentJoint
        while j > 0:
            if j in ids:
                moved.setdefault(frame.name, model.names[j])
                break
            j = model.parents[j]
    return pin.buildReducedModel(model, ids, q_ref), moved


def _reference_posture(model: pin.Model, srdf: Path, name: str, where: str) -> Array:
    """A group state of the SRDF as a configuration (Pinocchio converts continuous
    joints' angles to (cos θ, sin θ) and reads the root joint's pose)."""
    pin.loadReferenceConfigurations(model, str(srdf), False)
    if name not in model.referenceConfigurations:
        known = [k.key() for k in model.referenceConfigurations]
        raise RobotLoadError(f"{where}: reference_posture {name!r} is not a group state "
                             f"of {srdf.name}; it has {known}")
    return np.array(model.referenceConfigurations[name], dtype=float)


def load_robot(name_or_path: str | Path, **overrides: Any) -> Robot:
    """Load a robot: ``name_or_path`` a registry name, a path to a ``robot.toml``, a path
    to a URDF, or a path to a MuJoCo MJCF ``.xml`` (its connect and weld equalities as
    loop closures). Returns a :class:`Robot`.

    Overrides replace manifest fields (``end_effector``, ``elbow``, ``home``,
    ``locked_joints``, ...). Loading a bare URDF or MJCF requires ``end_effector=``.
    """
    for key in overrides:
        if key not in _MANIFEST_KEYS or key == "urdf":
            raise TypeError(f"load_robot() got an unknown override {key!r}")
    target = str(name_or_path)
    registry = list_robots()
    if target in registry:
        manifest_path = registry[target]
    else:
        manifest_path = Path(target)
        if not manifest_path.exists():
            import difflib

            close = difflib.get_close_matches(target, list(registry), n=3, cutoff=0.6)
            hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
            raise RobotLoadError(
                f"robot {target!r} is neither a registry name ({', '.join(registry)}) "
                f"nor an existing robot.toml, URDF or MJCF (.xml) file{hint}"
            )
    if manifest_path.suffix == ".xml":
        return _load_mjcf(manifest_path, overrides)
    if manifest_path.suffix == ".urdf":
        if "end_effector" not in overrides:
            raise RobotLoadError(f"{manifest_path}: loading a URDF needs its end-effector "
                                 "frame: load_robot(path, end_effector=<frame>), or "
                                 "--frame <frame> on the command line")
        man: dict[str, Any] = {"name": manifest_path.stem, "urdf": manifest_path.name}
        base = manifest_path.resolve().parent
        where = str(manifest_path)
    else:
        man = read_manifest(manifest_path)
        base = manifest_path.resolve().parent
        where = str(manifest_path)
    man.update(overrides)
    urdf, package_dirs = resolve_urdf(man["urdf"], base)
    if not urdf.is_file():
        raise RobotLoadError(f"{where}: urdf file {urdf} does not exist")
    base_type = man.get("base", "fixed")
    if base_type not in BASES:
        raise RobotLoadError(f"{where}: base must be one of {BASES}, got {base_type!r}")
    try:
        xml = urdf.read_text(encoding="utf-8")
        model = build_model(xml, base_type)
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotLoadError(f"{urdf}: cannot be read as a URDF: {exc}") from None
    except (RuntimeError, ValueError) as exc:
        raise RobotLoadError(f"{urdf}: Pinocchio could not parse the URDF: {exc}") from None
    locked = {str(k): float(v) for k, v in man.get("locked_joints", {}).items()}
    model, locked_frames = _lock(model, locked, where)
    home = np.asarray(man.get("home", []), dtype=float)
    if home.ndim == 1 and home.size == model.nv != model.nq and base_type == "fixed":
        # One angle per joint: continuous joints' angles become their (cos θ, sin θ).
        home = pin.integrate(model, pin.neutral(model), home)
    if "reference_posture" in man:
        if "srdf" not in man:
            raise RobotLoadError(f"{where}: reference_posture needs srdf (the SRDF file "
                                 "whose group state it names)")
        if "home" in man:
            raise RobotLoadError(f"{where}: give home or reference_posture, not both")
        srdf, _ = resolve_urdf(str(man["srdf"]), base)
        if not srdf.is_file():
            raise RobotLoadError(f"{where}: srdf: {srdf} does not exist")
        home = _reference_posture(model, srdf, man["reference_posture"], where)
    return Robot(
        name=man["name"],
        model=model,
        end_effector=man["end_effector"],
        elbow=man.get("elbow"),
        shoulder=man.get("shoulder"),
        wrist=man.get("wrist"),
        home=home,
        description=man.get("description", ""),
        source=man.get("source", "qpik" if not man["urdf"].startswith("package://") else
                       "example-robot-data"),
        urdf_path=urdf,
        package_dirs=package_dirs,
        locked_joints=locked,
        parameters=dict(man.get("parameters", {})),
        curvature=None if "curvature" not in man else checks.number(
            man["curvature"], f"{where}: curvature", positive=True),
        notes=man.get("notes", ""),
        v_max_override=None if "v_max" not in man else np.asarray(man["v_max"], dtype=float),
        urdf_xml=xml,
        collision=_collision_table(man.get("collision", {}), base, where),
        base=base_type,
        base_v_max=None if "base_v_max" not in man else np.asarray(man["base_v_max"],
                                                                    dtype=float),
        base_weight=float(man.get("base_weight", 1.0)),
        locked_frames=locked_frames,
        closures=parse_closures(man.get("closures", []), where),
        actuated=None if "actuated" not in man else [str(a) for a in man["actuated"]],
        fingertips=[str(f) for f in man.get("fingertips", [])],
    )


#: The MJCF equality constraints qpik takes, as the closure types they become.
MJCF_EQUALITIES = {"connect": "point", "weld": "frame"}


def _load_mjcf(path: Path, overrides: dict[str, Any]) -> Robot:
    """A MuJoCo MJCF model through Pinocchio's parser: its ``<equality>`` connect and weld
    as point and frame closures (each between two frames added at the anchor, on the
    two bodies' joints), its actuators' joints as ``actuated``. Kinematics only: no
    collision model (the compiled step copies the model: qpik.engine.compiled_robot)."""
    import xml.etree.ElementTree as ET

    from .closure import Closure, closure_rows

    where = str(path)
    if "end_effector" not in overrides:
        raise RobotLoadError(f"{where}: loading an MJCF model needs its end-effector frame: "
                             "load_robot(path, end_effector=<frame>)")
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise RobotLoadError(f"{where}: not a readable MJCF file: {exc}") from None
    roots = [b.get("name", "?") for b in root.findall("worldbody/body")]
    if len(roots) > 1:  # (Pinocchio's parser would keep the first and drop the others)
        raise RobotLoadError(f"{where}: <worldbody> holds {len(roots)} bodies ({roots}); "
                             "Pinocchio's MJCF parser takes one: put them in one body")
    names = []
    for k, eq in enumerate(e for block in root.findall("equality") for e in block):
        if eq.tag not in MJCF_EQUALITIES:
            raise RobotLoadError(f"{where}: <equality><{eq.tag} name={eq.get('name')!r}>: "
                                 f"qpik takes {sorted(MJCF_EQUALITIES)} (point and frame "
                                 "closures), not this type")
        names.append((eq.get("name") or f"{eq.tag}_{k}", MJCF_EQUALITIES[eq.tag]))
    try:  # (the legacy rigid constraints: pin 4.1's anchor constraints skip a weld)
        model, constraints = pin.buildModelAndLegacyConstraintsFromMJCF(str(path))
    except (RuntimeError, ValueError) as exc:
        raise RobotLoadError(f"{where}: Pinocchio could not parse the MJCF: {exc}") from None
    if len(constraints) != len(names):
        raise RobotLoadError(f"{where}: Pinocchio's parser made {len(constraints)} "
                             f"constraints of the {len(names)} equalities {names}")
    closures = []
    for (name, kind), con in zip(names, constraints, strict=True):
        frames = []
        for side, joint, placement in (("a", con.joint1_id, con.joint1_placement),
                                       ("b", con.joint2_id, con.joint2_placement)):
            frames.append(f"{name}_{side}")
            model.addFrame(pin.Frame(frames[-1], int(joint), placement, pin.FrameType.OP_FRAME))
        closures.append(Closure(name, frames[0], frames[1], kind, S=closure_rows(kind)))
    motors = [a.get("joint") for block in root.findall("actuator") for a in block
              if a.get("joint")]
    man = {"home": [], **overrides}
    return Robot(name=path.stem, model=model, end_effector=man["end_effector"],
                 home=np.asarray(man["home"], dtype=float), source="mjcf", urdf_path=path,
                 urdf_xml=None, closures=closures,
                 actuated=man.get("actuated", motors or None),
                 curvature=None if "curvature" not in man else checks.number(
                     man["curvature"], f"{where}: curvature", positive=True))


def _collision_table(table: dict[str, Any], base: Path, where: str) -> dict[str, Any]:
    """The manifest's [collision] table with its SRDF resolved (checked by qpik.collision)."""
    out = dict(table)
    unknown = set(out) - {"srdf", "capsules", "exclude"}
    if unknown:
        raise RobotLoadError(f"{where}: collision: unknown key(s) {sorted(unknown)}; "
                             "expected srdf, capsules, exclude")
    if "srdf" in out:
        srdf, _ = resolve_urdf(str(out["srdf"]), base)
        if not srdf.is_file():
            raise RobotLoadError(f"{where}: collision.srdf: {srdf} does not exist")
        out["srdf"] = srdf
    return out

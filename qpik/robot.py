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
from .errors import FrameNotFoundError, RobotLoadError
from .paths import data_dir, resolve_urdf

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

_MANIFEST_KEYS = {
    "name": str, "description": str, "urdf": str, "end_effector": str, "elbow": str,
    "shoulder": str, "wrist": str, "home": list, "locked_joints": dict, "notes": str,
    "parameters": dict, "source": str, "v_max": list, "collision": dict,
}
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
    v_max_override: Array | None = None
    #: The URDF text the model was built from (None for a model built in Python): the one
    #: model definition the compiled engine builds its twin from.
    urdf_xml: str | None = None
    #: The manifest's ``[collision]`` table (:mod:`qpik.collision`): ``srdf`` (the SRDF
    #: whose disabled pairs are left out, resolved to a path), ``capsules`` (primitives
    #: for links without collision geometry) and ``exclude`` (pairs of link names).
    collision: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.data = self.model.createData()
        if self.model.nq != self.model.nv:
            raise RobotLoadError(
                f"{self.name}: nq = {self.model.nq} != nv = {self.model.nv}; qpik supports "
                "models whose joints are all 1-DoF revolute or prismatic (no continuous, "
                "spherical or floating joints)"
            )
        self._frame_ids: dict[str, int] = {}
        self._frame_names = [f.name for f in self.model.frames]
        for name in (self.end_effector, self.elbow, self.shoulder, self.wrist):
            if name is not None:
                self.frame_id(name)
        self.q_min = np.array(self.model.lowerPositionLimit, dtype=float)
        self.q_max = np.array(self.model.upperPositionLimit, dtype=float)
        v = np.array(self.model.velocityLimit, dtype=float)
        if self.v_max_override is not None:
            v = checks.vector(self.v_max_override, f"{self.name}: v_max", self.nv)
        if np.any(v <= 0):
            raise RobotLoadError(
                f"{self.name}: velocity limits must be positive, got {v.tolist()} "
                "(set v_max in robot.toml)"
            )
        self.v_max = v
        if self.home.size == 0:
            self.home = np.clip(np.zeros(self.nq), self.q_min, self.q_max)
        self.home = checks.vector(self.home, f"{self.name}: home", self.nq)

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
    def frame_names(self) -> list[str]:
        return list(self._frame_names)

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
            while j > 0:
                length += float(np.linalg.norm(m.jointPlacements[j].translation))
                kind = m.joints[j].shortname()
                if kind.startswith("JointModelP"):  # JointModelP{X,Y,Z}, ...Prismatic...
                    i = m.joints[j].idx_q
                    travel = max(abs(self.q_min[i]), abs(self.q_max[i]))
                    length += float(travel) if np.isfinite(travel) else 0.0
                j = m.parents[j]
            best = max(best, length)
        return best

    # -- kinematics ------------------------------------------------------------------
    def check_q(self, q: Any) -> Array:
        return checks.vector(q, "q", self.nq)

    def update(self, q: Array) -> None:
        """Joint Jacobians and frame placements at q, for the getters below (hot path)."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def frame_pose(self, q: Any, frame: str | None = None) -> pin.SE3:
        """Pose of a frame in the base frame (default: the end effector)."""
        q = self.check_q(q)
        fid = self.frame_id(frame)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def jacobian(self, q: Any, frame: str | None = None) -> Array:
        """The 6 x nv manipulator Jacobian of a frame, rows [v; ω] in base coordinates."""
        q = self.check_q(q)
        fid = self.frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, q, fid, LWA).copy()

    def integrate(self, q: Array, qdot: Array, dt: float) -> Array:
        """q ⊕ qdot·dt on the configuration manifold."""
        return pin.integrate(self.model, q, qdot * dt)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> Array:
        """A uniform configuration within [q_min + margin, q_max - margin]."""
        lo = np.maximum(self.q_min, -np.pi) + margin
        hi = np.minimum(self.q_max, np.pi) - margin
        return rng.uniform(lo, hi)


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
        if not isinstance(value, _MANIFEST_KEYS[key]):
            raise RobotLoadError(
                f"{path}: key {key!r} must be {_MANIFEST_KEYS[key].__name__}, "
                f"got {type(value).__name__}"
            )
    for key in _REQUIRED:
        if key not in man:
            raise RobotLoadError(f"{path}: missing required key {key!r}")
    return man


def _lock(model: pin.Model, locked: dict[str, float], where: str) -> pin.Model:
    if not locked:
        return model
    q_ref = pin.neutral(model)
    ids = []
    for name, value in locked.items():
        if not model.existJointName(name):
            raise RobotLoadError(f"{where}: locked joint {name!r} is not in the model")
        jid = model.getJointId(name)
        q_ref[model.joints[jid].idx_q] = float(value)
        ids.append(jid)
    return pin.buildReducedModel(model, ids, q_ref)


def load_robot(name_or_path: str | Path, **overrides: Any) -> Robot:
    """Load a robot by registry name, by path to a ``robot.toml``, or by path to a URDF.

    Overrides replace manifest fields (``end_effector``, ``elbow``, ``home``,
    ``locked_joints``, ...). Loading a bare URDF requires ``end_effector=``.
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
                f"nor an existing robot.toml or URDF file{hint}"
            )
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
    try:
        xml = urdf.read_text(encoding="utf-8")
        model = pin.buildModelFromXML(xml)
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotLoadError(f"{urdf}: cannot be read as a URDF: {exc}") from None
    except (RuntimeError, ValueError) as exc:
        raise RobotLoadError(f"{urdf}: Pinocchio could not parse the URDF: {exc}") from None
    locked = {str(k): float(v) for k, v in man.get("locked_joints", {}).items()}
    model = _lock(model, locked, where)
    return Robot(
        name=man["name"],
        model=model,
        end_effector=man["end_effector"],
        elbow=man.get("elbow"),
        shoulder=man.get("shoulder"),
        wrist=man.get("wrist"),
        home=np.asarray(man.get("home", []), dtype=float),
        description=man.get("description", ""),
        source=man.get("source", "qpik" if not man["urdf"].startswith("package://") else
                       "example-robot-data"),
        urdf_path=urdf,
        package_dirs=package_dirs,
        locked_joints=locked,
        parameters=dict(man.get("parameters", {})),
        notes=man.get("notes", ""),
        v_max_override=None if "v_max" not in man else np.asarray(man["v_max"], dtype=float),
        urdf_xml=xml,
        collision=_collision_table(man.get("collision", {}), base, where),
    )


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

"""Obstacles of the workspace: a shape, a pose and an optional constant velocity."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from .checks import Array
from .errors import ObstacleError

#: shape: what its ``size`` holds.
SHAPES = {
    "sphere": "a radius (a number, or [radius])",
    "box": "[half-extent x, y, z]",
    "capsule": "[radius, length] (along its z axis)",
    "halfspace": "the outward normal [nx, ny, nz] (free space on its side)",
    "mesh": "a scale [sx, sy, sz] (default 1); the file is `mesh`",
}
#: Guards an obstacle's position and velocity as one (Obstacle.set_motion, placement).
_MOTION = threading.Lock()
_SIZES = {"sphere": 1, "box": 3, "capsule": 2, "halfspace": 3, "mesh": 3}


@dataclass
class Obstacle:
    """A rigid obstacle: ``shape`` (one of :data:`SHAPES`) of ``size`` at ``position``
    (m, base frame) turned by ``rpy_deg`` (roll, pitch, yaw in degrees), moving with the
    constant ``velocity`` (m/s) from t = 0. A half-space is the solid behind the plane
    through ``position`` whose outward normal is ``size`` (a table: normal [0, 0, 1] at
    its top). A mesh obstacle is the convex hull of the file ``mesh``."""

    name: str
    shape: str
    size: Sequence[float] = ()
    position: Sequence[float] = (0.0, 0.0, 0.0)
    rpy_deg: Sequence[float] = (0.0, 0.0, 0.0)
    velocity: Sequence[float] = (0.0, 0.0, 0.0)
    mesh: str | None = None
    _geometry: Any = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ObstacleError(f"obstacle name must be a non-empty string, got {self.name!r}")
        if self.shape not in SHAPES:
            raise ObstacleError(f"obstacle {self.name!r}: shape must be one of "
                                f"{list(SHAPES)}, got {self.shape!r}")
        if self.shape == "mesh" and len(self.size) == 0:
            self.size = (1.0, 1.0, 1.0)
        self.size = self._vector("size", self.size, _SIZES[self.shape])
        self.position = self._vector("position", self.position, 3)
        self.rpy_deg = self._vector("rpy_deg", self.rpy_deg, 3)
        self.velocity = self._vector("velocity", self.velocity, 3)
        if self.shape == "halfspace":
            norm = float(np.linalg.norm(self.size))
            if not norm > 0:
                raise ObstacleError(f"obstacle {self.name!r}: size: a half-space's normal "
                                    "must not be zero")
            self.size = self.size / norm
        elif np.any(self.size <= 0):
            raise ObstacleError(f"obstacle {self.name!r}: size must be positive: "
                                f"{SHAPES[self.shape]}, got {self.size.tolist()}")
        if self.shape == "mesh" and self.mesh is None:
            raise ObstacleError(f"obstacle {self.name!r}: shape 'mesh' needs `mesh`, the "
                                "path of a mesh file (STL, OBJ, DAE, ...)")
        if self.shape != "mesh" and self.mesh is not None:
            raise ObstacleError(f"obstacle {self.name!r}: `mesh` is a file for shape 'mesh'; "
                                f"this obstacle is a {self.shape}")
        self._geometry = self._build()

    def _vector(self, key: str, value: Any, n: int) -> Array:
        items = value if isinstance(value, (list, tuple, np.ndarray)) else [value]
        if any(isinstance(x, (str, bytes, bool, np.bool_)) for x in np.ravel(items)):
            a = None  # "0.06" is not 6 cm, True not 1 m
        else:
            try:
                a = np.asarray(value, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                a = None
        if a is None or a.size != n or not np.isfinite(a).all():
            what = SHAPES[self.shape] if key == "size" else f"{n} finite numbers"
            raise ObstacleError(f"obstacle {self.name!r}: {key} must be {what}, got "
                                f"{value!r}")
        return a

    def _build(self) -> Any:
        s = self.size
        if self.shape == "sphere":
            return coal.Sphere(s[0])
        if self.shape == "box":
            return coal.Box(*(2 * s))
        if self.shape == "capsule":
            return coal.Capsule(s[0], s[1])
        if self.shape == "halfspace":  # normal in the obstacle's own axes (rpy turns it)
            return coal.Halfspace(s, 0.0)
        path = Path(self.mesh)
        if path.is_dir():
            raise ObstacleError(f"obstacle {self.name!r}: mesh {path} is a directory; give "
                                "the path of a mesh file")
        if not path.is_file():
            raise ObstacleError(f"obstacle {self.name!r}: mesh file {path} does not exist")
        try:
            bvh = coal.MeshLoader().load(str(path), s)
        except Exception as exc:  # assimp's errors come as bare RuntimeErrors
            raise ObstacleError(f"obstacle {self.name!r}: mesh {path} cannot be read "
                                f"({_loader_reason(str(exc))})") from None
        bvh.buildConvexHull(True, "Qt")
        return bvh.convex

    @property
    def geometry(self) -> Any:
        """The coal shape."""
        return self._geometry

    @property
    def moving(self) -> bool:
        return bool(np.any(self.velocity != 0))

    def placement(self, t: float = 0.0) -> pin.SE3:
        """The obstacle's pose at time t (s)."""
        R = pin.rpy.rpyToMatrix(*np.radians(self.rpy_deg))
        with _MOTION:  # (position and velocity of one set_motion)
            p = self.position + t * self.velocity
        return pin.SE3(R, p)

    def set_motion(self, position: np.ndarray, t: float,
                   velocity: np.ndarray | None = None) -> None:
        """Its pose at time t is ``position`` (m), and it moves on at ``velocity`` (m/s;
        default: its own). Both change together for a reader in another thread (the
        viewer's): position is its pose at t = 0, so a velocity read with the other's
        position would put it t·Δv away."""
        with _MOTION:
            if velocity is not None:
                self.velocity = np.array(velocity, dtype=float)
            self.position = np.asarray(position, dtype=float) - t * self.velocity

    def describe(self) -> str:
        """One line: name, shape, size (m), position (m) and velocity (m/s)."""
        extra = f", moving at {self.velocity.tolist()} m/s" if self.moving else ""
        return (f"{self.name}: {self.shape} {np.round(self.size, 4).tolist()} at "
                f"{np.round(self.position, 4).tolist()}{extra}")


@dataclass
class Carried(Obstacle):
    """A body drawn where the robot carries it (a box held in two hands, a ball in a
    hand's fingers): ``shape`` and ``size`` as an obstacle's, at ``position`` and
    ``rpy_deg`` in the coordinates of ``frame`` (a robot frame) or of ``task`` (the name
    of a :class:`qpik.GraspTask`: the object pose its fingertips fit). It is shown, not
    avoided: no collision rows are built for it (task files: ``[[carried]]``)."""

    frame: str = ""
    task: str = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.moving:
            raise ObstacleError(f"carried body {self.name!r}: it moves with what carries "
                                "it; `velocity` is for obstacles")
        if not isinstance(self.frame, str) or not isinstance(self.task, str) or \
                bool(self.frame) == bool(self.task):
            raise ObstacleError(f"carried body {self.name!r}: give `frame` (the robot frame "
                                "that carries it) or `task` (the grasp whose object it is), "
                                f"one of them; got frame={self.frame!r}, task={self.task!r}")

    def placement_on(self, carrier_pose: pin.SE3) -> pin.SE3:
        """The body's pose given its carrier's (its frame's or its grasp's object pose,
        base frame)."""
        return carrier_pose * self.placement(0.0)


def _loader_reason(message: str) -> str:
    """What Coal's loader says is wrong, without its own source file, function and line."""
    lines = [ln.strip() for ln in message.splitlines() if ln.strip()]
    text = [ln.removeprefix("message:").strip() for ln in lines
            if not ln.startswith(("From file:", "in function:", "at line:", "Hint:"))]
    return "; ".join(text) or "its loader gives no reason"


def as_obstacle(spec: Obstacle | dict[str, Any], key: str = "obstacle") -> Obstacle:
    """An Obstacle from itself or from a dict of its fields (a task file's table)."""
    if isinstance(spec, Obstacle):
        return spec
    if not isinstance(spec, dict):
        raise ObstacleError(f"{key} must be a qpik.Obstacle or a table, got "
                            f"{type(spec).__name__}")
    unknown = set(spec) - {"name", "shape", "size", "position", "rpy_deg", "velocity", "mesh"}
    if unknown:
        raise ObstacleError(f"{key}: unknown key(s) {sorted(unknown)}")
    for need in ("name", "shape"):
        if need not in spec:
            raise ObstacleError(f"{key}: missing required key {need!r}")
    return Obstacle(**spec)


"""A robot's geometry as Pinocchio GeometryModels: its visuals (for the viewer) and its
collision shapes (for :mod:`qpik.collision`), built for the robot's own (reduced) model."""

from __future__ import annotations

from typing import Any

import coal
import numpy as np
import pinocchio as pin

from .errors import RobotLoadError
from .robot import Robot, locked_configuration, root_joint


def cross3(a: Any, b: Any) -> np.ndarray:
    """a × b for 3-vectors (np.cross costs ~10 µs a call, in loops that make many)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def geometry_model(robot: Robot, kind: pin.GeometryType) -> tuple[pin.Model, pin.GeometryModel]:
    """The robot's model with the URDF's geometry of ``kind``, joints locked as in
    robot.model (the reduced model's joint ids are robot.model's)."""
    root = root_joint(robot.base)
    path = str(robot.urdf_path)
    full = pin.buildModelFromUrdf(path) if root is None else pin.buildModelFromUrdf(path, root)
    geom = pin.buildGeomFromUrdf(full, path, kind, package_dirs=robot.package_dirs)
    if robot.locked_joints:
        q_ref = locked_configuration(full, robot.locked_joints, path)
        ids = [full.getJointId(name) for name in robot.locked_joints]
        full, geom = pin.buildReducedModel(full, geom, ids, q_ref)
    return full, geom


def collision_model(robot: Robot) -> pin.GeometryModel:
    """The robot's collision shapes: the URDF's collision elements, meshes replaced by
    their convex hulls (smooth distances and normals, and a fast GJK), and the
    manifest's ``[collision] capsules`` for links the URDF gives no collision shape."""
    _, geom = geometry_model(robot, pin.GeometryType.COLLISION)
    for obj in geom.geometryObjects:
        g = obj.geometry
        if isinstance(g, coal.BVHModelBase):
            g.buildConvexHull(True, "Qt")
            obj.geometry = g.convex
    for i, cap in enumerate(robot.collision.get("capsules", [])):
        geom.addGeometryObject(_capsule(robot, cap, f"collision.capsules[{i}]"))
    return geom


def _capsule(robot: Robot, cap: Any, key: str) -> pin.GeometryObject:
    where = f"robot {robot.name!r}: {key}"
    if not isinstance(cap, dict) or set(cap) != {"link", "radius", "from", "to"}:
        raise RobotLoadError(f"{where}: expected a table with link, radius, from, to")
    link = cap["link"]
    if not isinstance(link, str) or not robot.model.existFrame(link):
        raise RobotLoadError(f"{where}.link: {link!r} is not a frame of the robot")
    try:
        radius = float(cap["radius"])
        a, b = (np.asarray(cap[k], dtype=float) for k in ("from", "to"))
    except (TypeError, ValueError):
        raise RobotLoadError(f"{where}: radius must be a number, from and to 3 numbers") \
            from None
    if a.shape != (3,) or b.shape != (3,) or not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise RobotLoadError(f"{where}: from and to must be 3 finite numbers (m)")
    length = float(np.linalg.norm(b - a))
    if not (np.isfinite(radius) and radius > 0) or length <= 0:
        raise RobotLoadError(f"{where}: radius must be > 0 and from != to")
    frame = robot.model.frames[robot.model.getFrameId(link)]
    # coal's capsule lies along its z axis, centred: rotate z onto b − a, at the midpoint
    R = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), (b - a) / length)
    local = pin.SE3(R.toRotationMatrix(), (a + b) / 2)
    obj = pin.GeometryObject(f"{link}_capsule", frame.parentJoint, frame.placement * local,
                             coal.Capsule(radius, length))
    obj.parentFrame = robot.model.getFrameId(link)
    return obj

"""The manipulator Jacobian built column by column from the joint axes (eqs. 3-26 to 3-29).

This is the chapter's construction, kept independent of Pinocchio's Jacobian routines
so that the two can check each other: only the joint placements (the products of
link transforms in eqs. 3-28 and 3-29) come from Pinocchio's forward kinematics.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from .checks import Array
from .errors import QpikError
from .robot import Robot

_CANONICAL = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def joint_axis(joint: Any) -> tuple[str, Array]:
    """('revolute' | 'prismatic', unit axis b in the joint's own frame)."""
    short = joint.shortname()  # e.g. JointModelRZ, JointModelPY, JointModelRevoluteUnaligned
    kind = short.removeprefix("JointModel")
    # A continuous joint (RUB{X,Y,Z}, RevoluteUnboundedUnaligned) turns about its axis as a
    # revolute one does; only its configuration (cos θ, sin θ) differs.
    kind = {"RevoluteUnboundedUnaligned": "RevoluteUnaligned"}.get(kind, kind)
    if len(kind) == 4 and kind.startswith("RUB"):
        kind = "R" + kind[3]
    if kind in ("RevoluteUnaligned", "PrismaticUnaligned"):
        axis = np.array(joint.axis, dtype=float)
        return ("revolute" if kind.startswith("R") else "prismatic"), axis / np.linalg.norm(axis)
    if len(kind) == 2 and kind[0] in "RP" and kind[1] in _CANONICAL:
        return ("revolute" if kind[0] == "R" else "prismatic"), np.array(_CANONICAL[kind[1]])
    raise QpikError(f"axis_jacobian supports 1-DoF revolute/prismatic joints, not {short}")


#: A mobile base as the joints its velocity coordinates are, in the base's own axes
#: (Pinocchio's planar and free-flyer velocities are the base frame's twist): prismatic
#: along its x, y (z) axes, then revolute about them, all at the base's origin.
_BASE_AXES = {
    "JointModelPlanar": [("prismatic", 0), ("prismatic", 1), ("revolute", 2)],
    "JointModelFreeFlyer": [("prismatic", 0), ("prismatic", 1), ("prismatic", 2),
                            ("revolute", 0), ("revolute", 1), ("revolute", 2)],
}


def joint_axes(joint: Any) -> list[tuple[str, Array]]:
    """Per velocity coordinate of a joint, ('revolute' | 'prismatic', unit axis in the
    joint's own frame): one for a 1-DoF joint, one per component for a mobile base."""
    base = _BASE_AXES.get(joint.shortname())
    if base is not None:
        return [(kind, np.eye(3)[k]) for kind, k in base]
    return [joint_axis(joint)]


def axis_jacobian(robot: Robot, q: Any, frame: str | None = None) -> Array:
    """J of ``frame`` (default: the end effector) of ``robot`` at ``q``, from joint axes
    b_{i-1} and position vectors r_{i-1,e}.

    Column i is [b_{i-1}; 0] for a prismatic joint (eq. 3-26) and
    [b_{i-1} × r_{i-1,e}; b_{i-1}] for a revolute joint (eq. 3-27; a continuous joint is
    one, a planar or floating base a few: :func:`joint_axes`), with b_{i-1} the
    joint axis in base coordinates (eq. 3-28) and r_{i-1,e} the vector from the joint
    origin to the frame origin (eq. 3-29). Rows: [linear; angular], base coordinates.
    """
    q = robot.check_q(q)
    fid = robot.frame_id(frame)
    model, data = robot.model, robot.data
    pin.forwardKinematics(model, data, q)
    p_e = pin.updateFramePlacement(model, data, fid).translation
    # Joints that move the frame: the frame's parent joint and its ancestors.
    support = model.supports[model.frames[fid].parentJoint]
    J = np.zeros((6, model.nv))
    for jid in list(support)[1:]:
        placement = data.oMi[jid]
        for k, (kind, axis) in enumerate(joint_axes(model.joints[jid])):
            b = placement.rotation @ axis
            col = model.joints[jid].idx_v + k
            if kind == "prismatic":
                J[:3, col] = b
            else:
                J[:3, col] = np.cross(b, p_e - placement.translation)
                J[3:, col] = b
    return J

"""Where the camera stands: framing a robot from its size, for every shipped robot.

A fixed camera frames one arm and misses the next (a 15-DoF Baxter is twice a Panda, a
planar arm lies flat in the plane it moves in). The view is computed from the points the
robot occupies — its frames' origins over the configurations it takes (a demo's own
motion, or configurations around one) — as a bounding sphere seen from a fixed direction
(front-right, from above), or from above the plane of a planar arm, at the distance
where the sphere fills the narrower field of view of the perspective camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..checks import Array
from ..robot import Robot

#: MeshCat's perspective camera: vertical field of view (degrees).
FOV_DEG = 75.0
#: The view direction (base coordinates, z up) of a spatial arm: front-right, above.
SPATIAL_DIRECTION = np.array([1.4, -1.1, 0.7])
#: A planar arm is seen along its plane's normal, tilted by this angle (degrees).
PLANAR_TILT_DEG = 25.0
#: Margin around the frames' origins for the links' own thickness (m, and relative).
MARGIN_M, MARGIN_REL = 0.06, 0.08
#: The sphere fills this share of the narrower field of view.
FILL = 0.85


@dataclass
class View:
    """A camera looking at ``target`` (base coordinates) from ``target + offset``; the
    bounding sphere of the robot has its centre at target and radius ``radius``."""

    target: Array
    offset: Array
    radius: float

    @property
    def position(self) -> Array:
        return self.target + self.offset

    def meshcat_offset(self) -> list[float]:
        """The offset in MeshCat's camera frame (three.js, y up): (x, z, −y)."""
        x, y, z = self.offset
        return [float(x), float(z), float(-y)]


def robot_points(robot: Robot, qs: list[Array]) -> Array:
    """The origins of every frame of ``robot`` at each configuration, and the base."""
    data = robot.model.createData()
    pts = [np.zeros(3)]
    for q in qs:
        pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
        pts.extend(data.oMf[i].translation.copy() for i in range(robot.model.nframes))
    return np.array(pts)


def sample_configurations(robot: Robot, q0: Array, spread: float = 0.1,
                          n: int = 12, seed: int = 0) -> list[Array]:
    """q0 and configurations around it (±spread of each joint's range, within limits; a
    continuous joint's range is 2π, the base stays): the region a demo moves in, seeded
    so the view is the same every time."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.tangent_q_min, robot.tangent_q_max
    with np.errstate(invalid="ignore"):
        span = np.where(np.isfinite(hi - lo), hi - lo, 2 * np.pi)
    span[:robot.base_nv] = 0.0
    q0 = np.asarray(q0, dtype=float)
    lim = robot.limited
    qs = [q0]
    for _ in range(n):
        q = pin.integrate(robot.model, q0, spread * span * rng.uniform(-0.5, 0.5, robot.nv))
        k = robot.tangent_index[lim]
        q[k] = np.clip(q[k], lo[lim], hi[lim])
        qs.append(q)
    return qs


def frame_points(points: Array, aspect: float = 1.0, fov_deg: float = FOV_DEG) -> View:
    """The view that frames ``points`` (N x 3, base coordinates) on a camera of this
    aspect ratio (width/height) and vertical field of view: aimed at their bounding box's
    centre from a fixed direction, at the nearest distance where every point, with the
    margin for the links' thickness, projects inside FILL of the field of view (a tall
    robot is framed by its height, not by the sphere around it)."""
    points = np.asarray(points, dtype=float)
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = (lo + hi) / 2
    rel = points - center
    radius = float(np.linalg.norm(rel, axis=1).max())
    radius = radius * (1 + MARGIN_REL) + MARGIN_M
    direction = _direction(rel)
    half_v = np.radians(fov_deg) / 2
    half_h = np.arctan(np.tan(half_v) * aspect)
    up = np.array([0.0, 0.0, 1.0]) - direction[2] * direction
    if np.linalg.norm(up) < 1e-9:  # looking straight down: the image's up is +x
        up = np.array([1.0, 0.0, 0.0]) - direction[0] * direction
    up /= np.linalg.norm(up)
    right = np.cross(up, direction)
    pad = MARGIN_REL * float(np.linalg.norm(rel, axis=1).max()) + MARGIN_M
    depth = rel @ direction  # toward the camera
    need_v = (np.abs(rel @ up) + pad) / np.tan(half_v * FILL)
    need_h = (np.abs(rel @ right) + pad) / np.tan(half_h * FILL)
    distance = float(np.max(depth + np.maximum(need_v, need_h)))
    distance = max(distance, float(np.max(depth)) + pad + 0.1)  # every point in front
    return View(center, direction * distance, radius)


def frame_robot(robot: Robot, qs: Array | list[Array], aspect: float = 1.0) -> View:
    """The view of ``robot`` at the configurations ``qs`` (a list), or moving around one
    configuration (an array: see :func:`sample_configurations`)."""
    if isinstance(qs, np.ndarray) and qs.ndim == 1:
        qs = sample_configurations(robot, qs)
    return frame_points(robot_points(robot, list(qs)), aspect)


def _direction(centered: Array) -> Array:
    """Unit view direction (from the target toward the camera)."""
    _, s, Vt = np.linalg.svd(centered, full_matrices=False)
    if s[0] > 0 and s[-1] < 0.05 * s[0]:  # planar: look along the plane's normal
        normal = Vt[-1] * (1.0 if Vt[-1][2] >= 0 else -1.0)
        if abs(normal[2]) > 0.5:  # a plane lying down: seen from above, toward +x
            side = np.array([0.0, -1.0, 0.0])
        else:  # a plane standing up: seen from its front, from a little above
            side = np.array([0.0, 0.0, 1.0])
        side = side - (side @ normal) * normal
        side /= np.linalg.norm(side)
        tilt = np.radians(PLANAR_TILT_DEG)
        d = np.cos(tilt) * normal + np.sin(tilt) * side
    else:
        d = SPATIAL_DIRECTION
    return d / np.linalg.norm(d)

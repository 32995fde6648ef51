"""The support polygon: the centre of mass kept over the convex hull of the contacts.

Static balance asks the ground projection of the centre of mass c to stay inside the
support polygon, the convex hull of the soles' corners: a_iᵀ c_xy ≤ b_i for each edge i
(a_i its outward unit normal). As a velocity constraint over one step of length dt, in
the form the joint position limits take (:mod:`qpik.limits`):

  a_iᵀ J_c,xy qdot ≤ γ (b_i − margin − a_iᵀ c_xy) / dt,   J_c,xy the first two rows of J_c,

with γ in (0, 1]: the remaining distance to an edge shrinks by at most a factor 1 − γ a
step, so the projection approaches an edge smoothly and does not cross it. The rows
join the QP cascade as an inequality group at ``priority`` (:class:`qpik.cascade.
Inequality`), as collision avoidance does. The polygon is built once, from the
contact frames' poses at the first solve: the contacts hold the feet there.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from . import checks
from .checks import Array
from .limits import DEFAULT_GAIN
from .robot import Robot


def sole_corners(placement: pin.SE3, half_size: Array) -> Array:
    """The four corners (4 x 3, world) of a sole: ±half_size in the frame's x-y plane."""
    lx, ly = half_size
    local = np.array([[lx, ly, 0.0], [lx, -ly, 0.0], [-lx, -ly, 0.0], [-lx, ly, 0.0]])
    return local @ placement.rotation.T + placement.translation


def polygon(points_xy: Array) -> tuple[Array, Array]:
    """(A, b): the convex hull of points as half-planes A x ≤ b, A's rows unit normals."""
    hull = ConvexHull(points_xy)
    eq = hull.equations  # [a, c] with a·x + c ≤ 0 inside, ‖a‖ = 1
    return np.ascontiguousarray(eq[:, :2]), np.ascontiguousarray(-eq[:, 2])


class SupportPolygon:
    """Keep the centre of mass of ``robot`` (a floating base) over the hull of ``frames``'
    soles (``half_size`` (m) per frame, or one for all: half length along the frame's x,
    half width along its y), ``margin`` (m) inside the edges; a step of ``dt`` (s) closes
    at most the share ``gain`` of the distance to an edge; the rows hold above the tasks
    of ``priority`` (as collision avoidance's)."""

    def __init__(self, robot: Robot, dt: float, frames: Sequence[str],
                 half_size: Any = (0.1, 0.05), margin: float = 0.02,
                 gain: float = DEFAULT_GAIN, priority: int = 0) -> None:
        self.robot, self.dt = robot, dt
        if robot.base != "floating":
            raise ValueError(f"support polygon: it keeps a floating base's centre of mass over "
                             f"its feet; robot {robot.name!r} has a {robot.base} base, which "
                             "cannot fall over")
        if isinstance(frames, str) or len(frames) == 0:
            raise ValueError(f"support polygon: frames must be a list of contact frames, got "
                             f"{frames!r}")
        self.frames = list(frames)
        self.fids = [robot.task_frame_id(f) for f in self.frames]
        sizes = np.asarray(half_size, dtype=float)
        if sizes.shape == (2,):
            sizes = np.tile(sizes, (len(self.frames), 1))
        if sizes.shape != (len(self.frames), 2) or not np.all(np.isfinite(sizes)) or np.any(
                sizes <= 0):
            raise ValueError(f"support polygon: half_size must be 2 positive numbers (m), or "
                             f"one pair per frame ({len(self.frames)}), got {half_size!r}")
        self.half_size = sizes
        self.margin = checks.number(margin, "support polygon: margin")
        if self.margin < 0:
            raise ValueError(f"support polygon: margin must be >= 0, got {margin}")
        self.gain = checks.number(gain, "support polygon: gain", positive=True)
        if self.gain > 1:
            raise ValueError(f"support polygon: gain must be in (0, 1], got {gain}")
        if int(priority) != priority:
            raise ValueError(f"support polygon: priority must be an integer, got {priority}")
        self.priority = int(priority)
        self.A: Array | None = None
        self.b: Array | None = None
        self._G = np.zeros((0, robot.nv))
        self._h = np.zeros(0)
        self._com = np.zeros(3)
        # The polygon at home, now: a margin that leaves no room fails here, not at the
        # first step (which builds it again from its own configuration).
        data = robot.model.createData()
        pin.framesForwardKinematics(robot.model, data, robot.home)
        self._polygon(data, "at the robot's home")

    def pending(self) -> bool:
        """Whether the polygon waits for the first configuration."""
        return self.A is None

    def _polygon(self, data: Any, where: str) -> tuple[Array, Array]:
        corners = np.vstack([sole_corners(data.oMf[f], s)
                             for f, s in zip(self.fids, self.half_size, strict=True)])
        A, b = polygon(corners[:, :2])
        inner = b - self.margin
        if np.any(inner <= A @ corners[:, :2].mean(axis=0)):
            raise ValueError(f"support polygon: margin {self.margin} m leaves no room inside "
                             f"the hull of {self.frames} {where}")
        return A, b

    def resolve(self) -> None:
        """Build the polygon from the contact frames at the robot's last update."""
        A, b = self._polygon(self.robot.data, "at the first configuration")
        self.A, self.b = A, b
        self._G = np.zeros((len(b), self.robot.nv))
        self._h = np.zeros(len(b))

    def com(self) -> Array:
        """The centre of mass at the last ``rows`` (m, world)."""
        return self._com.copy()

    def inside(self, c: Array, tol: float = 0.0) -> bool:
        """Whether a centre of mass ``c``'s projection is inside the polygon (not the
        margin), within ``tol`` (m)."""
        assert self.A is not None and self.b is not None
        return bool(np.all(self.A @ c[:2] <= self.b + tol))

    def rows(self, t: float = 0.0) -> tuple[Array, Array]:
        """(G, h) of the module doc at the robot's last update (``t``, s: unused, as
        every inequality group's rows take the time)."""
        if self.A is None:
            self.resolve()
        r = self.robot
        Jc = pin.jacobianCenterOfMass(r.model, r.data, False)
        self._com[:] = r.data.com[0]
        np.dot(self.A, Jc[:2], out=self._G)
        self._h[:] = self.gain / self.dt * (self.b - self.margin - self.A @ self._com[:2])
        return self._G, self._h

    def describe(self) -> dict[str, Any]:
        """The polygon's settings as a dict (the run report's)."""
        return {"frames": self.frames, "half_size": self.half_size.tolist(),
                "margin": self.margin, "gain": self.gain, "priority": self.priority}

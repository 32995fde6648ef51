"""Reachability maps: which cells of the workspace the end effector reaches, and in how
many orientations.

The workspace is sampled on a grid of cubic cells of edge ``resolution`` (m) around the
base, out to the robot's :attr:`~qpik.Robot.reach`; in each cell the end effector is
asked to reach the cell's centre with each of ``orientations`` tool orientations, whose
approach axes (the tool's z axis) are spread evenly over the sphere (a Fibonacci
lattice). Every (cell, orientation) is one :func:`qpik.ik` problem, solved together with
:func:`qpik.ik_batch`. A cell's *reachability index* is the share of its orientations
solved (Zacharias et al.'s index: 1 where the hand reaches from every direction, 0 where
it does not reach at all); cells farther than the reach from the base are not asked.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import checks
from .batch import ik_batch
from .checks import Array
from .robot import Robot


@dataclass
class ReachabilityMap:
    """The grid (cell centres along ``x``, ``y``, ``z``, m, base frame), the tool
    orientations tried (``orientations``, (k, 3, 3)), which problems were solved
    (``solved``, (nx, ny, nz, k)) and the reachability index per cell (``index``)."""

    robot: str
    frame: str
    resolution: float
    x: Array
    y: Array
    z: Array
    orientations: Array
    solved: Array
    asked: Array
    time: float = 0.0

    @property
    def index(self) -> Array:
        return self.solved.mean(axis=-1)

    def centres(self) -> Array:
        """Every cell's centre, (nx, ny, nz, 3)."""
        return np.stack(np.meshgrid(self.x, self.y, self.z, indexing="ij"), axis=-1)

    def save(self, path: str | Path) -> None:
        """Write the map to ``path``, a NumPy .npz file: x, y, z, orientations, solved,
        asked, index and the names."""
        np.savez_compressed(path, robot=self.robot, frame=self.frame,
                            resolution=self.resolution, x=self.x, y=self.y, z=self.z,
                            orientations=self.orientations, solved=self.solved,
                            asked=self.asked, index=self.index, time=self.time)

    @classmethod
    def load(cls, path: str | Path) -> ReachabilityMap:
        """The map :meth:`save` wrote to ``path`` (ValueError if it is not one)."""
        with np.load(path) as f:
            missing = sorted({"robot", "frame", "resolution", "x", "y", "z", "orientations",
                              "solved", "asked"} - set(f.files))
            if missing:
                raise ValueError(f"{path}: not a qpik reachability map (missing {missing})")
            return cls(str(f["robot"]), str(f["frame"]), float(f["resolution"]), f["x"],
                       f["y"], f["z"], f["orientations"], f["solved"], f["asked"],
                       float(f["time"]))


def approach_orientations(k: int) -> Array:
    """k rotations whose z axes are a Fibonacci lattice on the unit sphere: (k, 3, 3)."""
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    phi = np.pi * (1.0 + 5.0 ** 0.5) * i
    r = np.sqrt(1.0 - z * z)
    axes = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    out = np.empty((k, 3, 3))
    for n, a in enumerate(axes):
        # Any x axis orthogonal to a: the seed axis least aligned with it, made orthogonal.
        seed = np.eye(3)[np.argmin(np.abs(a))]
        x = seed - (seed @ a) * a
        x /= np.linalg.norm(x)
        out[n] = np.column_stack([x, np.cross(a, x), a])
    return out


def reachability_map(robot: Robot, resolution: float = 0.1, orientations: int = 8,
                     processes: int | None = None, address: str | None = None,
                     **ik_options: Any) -> ReachabilityMap:
    """The reachability map of ``robot``'s end effector: a grid of cells of
    ``resolution`` (m) over its reach, each tried with ``orientations`` hand
    orientations; the grid's IK problems solved with :func:`qpik.ik_batch`
    (``processes``, ``address`` and ``ik_options`` as there). Returns the map."""
    resolution = checks.number(resolution, "resolution", positive=True)
    if isinstance(orientations, bool) or int(orientations) != orientations or orientations < 1:
        raise ValueError(f"orientations must be a positive integer, got {orientations!r}")
    reach = robot.reach
    n = int(np.ceil(reach / resolution))
    if (2 * n) ** 3 * orientations > 5_000_000:
        raise ValueError(f"resolution {resolution} m with {orientations} orientations makes "
                         f"{(2 * n) ** 3 * orientations} IK problems for a reach of "
                         f"{reach:.2f} m; take a coarser resolution")
    axis = (np.arange(2 * n) - n + 0.5) * resolution
    x = y = z = axis
    R = approach_orientations(int(orientations))
    centres = np.stack(np.meshgrid(x, y, z, indexing="ij"), axis=-1)
    asked = np.linalg.norm(centres, axis=-1) <= reach + 0.5 * resolution * 3 ** 0.5
    cells = np.argwhere(asked)
    targets = [pin.SE3(Rk, centres[tuple(c)]) for c in cells for Rk in R]
    t0 = time.perf_counter()
    results = ik_batch(robot, targets, processes=processes, address=address, **ik_options)
    elapsed = time.perf_counter() - t0
    solved = np.zeros((*asked.shape, len(R)), dtype=bool)
    flags = np.array([r.success for r in results], dtype=bool).reshape(len(cells), len(R))
    solved[tuple(cells.T)] = flags
    return ReachabilityMap(robot.name, robot.end_effector, resolution, x, y, z, R, solved,
                           asked, elapsed)


def plot_slice(rmap: ReachabilityMap, path: str | Path, z: float | None = None) -> float:
    """Draw the horizontal slice of the index nearest height ``z`` (default: the slice
    with the most reachable cells) to a PNG; returns the slice's height."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    index = rmap.index
    k = int(np.argmax((index > 0).sum(axis=(0, 1)))) if z is None else \
        int(np.argmin(np.abs(rmap.z - z)))
    fig, ax = plt.subplots(figsize=(6, 5))
    h = rmap.resolution / 2
    im = ax.imshow(index[:, :, k].T, origin="lower", cmap="viridis", vmin=0.0, vmax=1.0,
                   extent=(rmap.x[0] - h, rmap.x[-1] + h, rmap.y[0] - h, rmap.y[-1] + h))
    fig.colorbar(im, ax=ax, label="reachability index (share of orientations solved)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{rmap.robot}: {rmap.frame} reachability at z = {rmap.z[k]:.2f} m")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return float(rmap.z[k])


def voxel_meshes(rmap: ReachabilityMap, bins: int = 5) -> list[tuple[Array, Array, float]]:
    """The reachable cells as cubes, one triangle mesh per band of the index:
    (vertices (v, 3), faces (f, 3), the band's upper index) for each non-empty band."""
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)],
                       dtype=float) - 0.5
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
             (1, 5, 7, 3)]
    tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    index, centres = rmap.index, rmap.centres()
    size = 0.8 * rmap.resolution  # gaps between the cubes let the eye see inside
    out = []
    for b in range(bins):
        lo, hi = b / bins, (b + 1) / bins
        mask = (index > lo) & (index <= hi)
        if not mask.any():
            continue
        c = centres[mask]
        verts = (c[:, None, :] + size * corners[None]).reshape(-1, 3)
        faces = (tris[None] + 8 * np.arange(len(c))[:, None, None]).reshape(-1, 3)
        out.append((verts, faces, hi))
    return out


def show_voxels(rmap: ReachabilityMap, robot: Robot, host: str = "127.0.0.1",
                port: int | None = None, hold: bool = False) -> Any:
    """Show the robot at home and the map as coloured voxels in MeshCat (red: reached
    in few orientations, green: in all); returns the viewer (``hold``: wait for Ctrl-C)."""
    import meshcat.geometry as g
    from matplotlib import colormaps

    from .viz.camera import frame_points, robot_points
    from .viz.server import MeshcatServer
    from .viz.viewer import Viewer

    viewer = Viewer(robot, server=MeshcatServer(port=port, host=host), overlays=False)
    viewer.show(robot.home)
    node = viewer.vis["qpik/reachability"]
    cmap = colormaps["RdYlGn"]
    for verts, faces, hi in voxel_meshes(rmap):
        r, gr, b, _ = cmap(hi)
        color = (int(255 * r) << 16) | (int(255 * gr) << 8) | int(255 * b)
        node[f"index_{hi:.1f}"].set_object(
            g.TriangularMeshGeometry(verts, faces),
            g.MeshLambertMaterial(color=color, opacity=0.15 + 0.6 * hi * hi, transparent=True))
    # The camera frames the robot and every reached cell.
    points = np.vstack([robot_points(robot, [robot.home]),
                        rmap.centres()[rmap.index > 0].reshape(-1, 3)])
    viewer.view = frame_points(points)
    viewer._apply_view(viewer.view)
    print(f"reachability map of {rmap.robot}: open {viewer.url}", flush=True)
    if hold:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return viewer

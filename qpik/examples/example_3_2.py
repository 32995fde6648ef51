"""Example 3-2, part 3 (Figures 3-7 and 3-8): tracking a path near singular points.

The chapter gives no coordinates, so qpik uses this path for the two-link arm
(l1 = l2 = 1): the straight line y = ``offset`` (default 0.1 m) from
A = (+1.99 cos, ...) i.e. x = +sqrt(1.99² − offset²) to D at the mirror point,
travelled at a constant tangential speed (default 0.5 m/s). Near A and D the arm is
almost fully extended and the motion is radial; between B (x = +0.3) and C
(x = −0.3) the path passes ``offset`` from the origin, where the arm is almost
fully folded and the links must swing round quickly. The elbow stays on the
θ2 > 0 branch throughout.

Exact joint velocities come from eqs. 3-35 and 3-36 (resolved rate, eq. 3-33) at the
exact inverse-kinematics solution; the damped solution integrates
qdot = Jᵀ(JJᵀ + λ²I)⁻¹(v + K e) from A, so its tracking error e is real.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import Array
from ..inverse import damped_least_squares, resolved_rate

R_END = 1.99  # distance of A and D from the origin (the boundary is at 2.0)
X_B = 0.3  # |x| of points B and C


@dataclass
class Example32:
    t: Array
    path: Array  # (T, 2) desired endpoint positions
    qdot_exact: Array  # (T, 2) eqs. 3-35/3-36
    qdot_damped: Array  # (T, 2) singularity-robust inverse
    error_damped: Array  # (T,) ‖p_desired − p‖ of the damped run
    points: dict[str, Array]
    offset: float
    speed: float
    damping: float

    def peaks(self) -> dict[str, float]:
        """Peak joint speeds per segment (rad/s) and the damped run's largest error (m)."""
        x = self.path[:, 0]
        x_a = self.points["A"][0]
        near_a = x > x_a - 0.2
        near_d = x < -x_a + 0.2
        between = np.abs(x) < X_B
        middle = ~(near_a | near_d | between)
        out: dict[str, float] = {}
        for tag, mask in (("A", near_a), ("BC", between), ("D", near_d), ("mid", middle)):
            for j in (0, 1):
                out[f"exact_theta{j + 1}_{tag}"] = float(np.abs(self.qdot_exact[mask, j]).max())
        out["damped_theta1_max"] = float(np.abs(self.qdot_damped[:, 0]).max())
        out["damped_theta2_max"] = float(np.abs(self.qdot_damped[:, 1]).max())
        out["damped_error_max_m"] = float(self.error_damped.max())
        return out


def planar2r_jacobian(theta: Array) -> Array:
    """Eq. 3-34 (l1 = l2 = 1)."""
    s1, c1 = np.sin(theta[0]), np.cos(theta[0])
    s12, c12 = np.sin(theta[0] + theta[1]), np.cos(theta[0] + theta[1])
    return np.array([[-s1 - s12, -s12], [c1 + c12, c12]])


def planar2r_position(theta: Array) -> Array:
    """Eq. 3-1 (l1 = l2 = 1)."""
    return np.array([np.cos(theta[0]) + np.cos(theta[0] + theta[1]),
                     np.sin(theta[0]) + np.sin(theta[0] + theta[1])])


def planar2r_ik(p: Array) -> Array:
    """The θ2 > 0 inverse-kinematics solution of eq. 3-1."""
    c2 = np.clip((p @ p - 2.0) / 2.0, -1.0, 1.0)
    t2 = np.arccos(c2)
    t1 = np.arctan2(p[1], p[0]) - np.arctan2(np.sin(t2), 1.0 + np.cos(t2))
    return np.array([t1, t2])


def run(offset: float = 0.1, speed: float = 0.5, dt: float = 1e-3, damping: float = 0.1,
        gain: float = 20.0) -> Example32:
    if not (0 < offset < 1.0):
        raise ValueError(f"offset must be in (0, 1) m, got {offset}")
    if speed <= 0 or dt <= 0 or damping < 0:
        raise ValueError("speed and dt must be positive and damping >= 0")
    x_a = np.sqrt(R_END**2 - offset**2)
    length = 2 * x_a
    t = np.arange(0.0, length / speed, dt)
    path = np.column_stack([x_a - speed * t, np.full_like(t, offset)])
    v = np.array([-speed, 0.0])
    qdot_exact = np.empty_like(path)
    qdot_damped = np.empty_like(path)
    err = np.empty(len(t))
    theta = planar2r_ik(path[0])
    for k, p in enumerate(path):
        qdot_exact[k] = resolved_rate(planar2r_jacobian(planar2r_ik(p)), v)
        e = p - planar2r_position(theta)
        err[k] = np.linalg.norm(e)
        qdot_damped[k] = damped_least_squares(planar2r_jacobian(theta), v + gain * e, damping)
        theta = theta + dt * qdot_damped[k]
    points = {"A": path[0], "B": np.array([X_B, offset]), "C": np.array([-X_B, offset]),
              "D": path[-1]}
    return Example32(t, path, qdot_exact, qdot_damped, err, points, offset, speed, damping)


def plot(ex: Example32, filename: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 8), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=[1, 2])
    ax_path = fig.add_subplot(grid[:, 0])
    circle = np.linspace(0, 2 * np.pi, 400)
    ax_path.plot(2 * np.cos(circle), 2 * np.sin(circle), "k:", lw=0.8, label="reach boundary")
    ax_path.plot(ex.path[:, 0], ex.path[:, 1], "b-", label="path")
    ax_path.plot(0, 0, "k+", ms=10)
    for name, p in ex.points.items():
        ax_path.annotate(name, p, textcoords="offset points", xytext=(0, 8), ha="center")
        ax_path.plot(*p, "bo", ms=4)
    ax_path.set_aspect("equal")
    ax_path.set_xlim(-2.1, 2.1)
    ax_path.set_ylim(-2.1, 2.1)
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.set_title(f"Figure 3-7: path, {ex.speed} m/s")
    ax_path.legend(loc="lower left", fontsize=8)
    ax1 = fig.add_subplot(grid[0, 1])
    ax2 = fig.add_subplot(grid[1, 1], sharex=ax1)
    ax3 = fig.add_subplot(grid[2, 1], sharex=ax1)
    for ax, j in ((ax1, 0), (ax2, 1)):
        ax.plot(ex.t, ex.qdot_exact[:, j], "b-", label="exact, eqs. 3-35/3-36")
        ax.plot(ex.t, ex.qdot_damped[:, j], "r-", label=f"damped, λ = {ex.damping}")
        ax.set_ylabel(f"θ̇{j + 1} [rad/s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    x = ex.path[:, 0]
    for name, xp in (("A", x[0]), ("B", X_B), ("C", -X_B), ("D", x[-1])):
        k = int(np.argmin(np.abs(x - xp)))
        for ax in (ax1, ax2, ax3):
            ax.axvline(ex.t[k], color="gray", lw=0.6, ls="--")
        ax1.annotate(name, (ex.t[k], 1), xycoords=("data", "axes fraction"),
                     textcoords="offset points", xytext=(2, -12), fontsize=9)
    ax1.set_title("Figure 3-8: joint velocities")
    ax3.semilogy(ex.t, np.maximum(ex.error_damped, 1e-12), "r-")
    ax3.set_ylabel("damped tracking error [m]")
    ax3.set_xlabel("time [s]")
    ax3.grid(alpha=0.3)
    fig.savefig(filename, dpi=110)
    plt.close(fig)

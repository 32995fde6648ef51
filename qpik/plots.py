"""One figure of a run: joint velocities, task errors per level, swivel angle,
manipulability and each joint's distance to its limits."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .robot import Robot
from .runner import RunLog


def level_label(k: int, names: Sequence[str] = ()) -> str:
    """``level 1: elbow`` where the task file names the level, else ``level 1``."""
    name = names[k] if k < len(names) else ""
    return f"level {k}: {name}" if name else f"level {k}"


def plot_run(log: RunLog, robot: Robot, filename: str, title: str = "",
             level_names: Sequence[str] = ()) -> dict[str, list[str]]:
    """Write the run's figure to ``filename``; ``level_names`` label the residual curves
    (a task file's ``[[levels]] name``). Returns the legend labels, by panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(log.t)
    qdot = np.asarray(log.qdot)
    q = np.asarray(log.q)
    res = np.asarray(log.residuals)
    fig, axes = plt.subplots(5, 1, figsize=(10, 13), sharex=True, constrained_layout=True)
    ax = axes[0]
    for j in range(qdot.shape[1]):
        (line,) = ax.plot(t, qdot[:, j], lw=1, label=robot.joint_names[j])
        ax.axhline(robot.v_max[j], color=line.get_color(), lw=0.5, ls=":")
        ax.axhline(-robot.v_max[j], color=line.get_color(), lw=0.5, ls=":")
    ax.set_ylabel("joint velocity [rad/s]")
    ax.legend(fontsize=7, ncol=4, loc="upper right")
    ax.set_title(title or f"{robot.name}: dotted lines are the velocity limits")
    ax = axes[1]
    for k in range(res.shape[1]):
        ax.semilogy(t, np.maximum(res[:, k], 1e-16), label=level_label(k, level_names))
    ax.set_ylabel("task error ‖J q̇ − ṗ‖")
    ax.legend(fontsize=8)
    ax = axes[2]
    sw = np.asarray(log.swivel)
    if np.all(np.isnan(sw)):
        ax.text(0.5, 0.5, "no swivel angle (robot names no shoulder/elbow/wrist)",
                ha="center", va="center", transform=ax.transAxes)
    else:
        ax.plot(t, np.degrees(np.unwrap(sw)), "m-")
    ax.set_ylabel("swivel angle [deg]")
    ax = axes[3]
    ax.plot(t, log.manipulability, "g-", label="manipulability √det(JJᵀ)")
    ax.plot(t, log.sigma_min, "k--", label="σ_min(J)")
    ax.set_ylabel("level-0 Jacobian")
    ax.legend(fontsize=8)
    ax = axes[4]
    lim = robot.limited  # the joints that have position limits (per velocity coordinate)
    qt = q[:, robot.tangent_index[lim]]
    dist = np.minimum(qt - robot.tangent_q_min[lim], robot.tangent_q_max[lim] - qt)
    names = robot.velocity_names
    for j in range(dist.shape[1]):
        ax.plot(t, dist[:, j], lw=1, label=names[lim[j]])
    ax.set_ylabel("distance to limit [rad or m]")
    ax.set_xlabel("time [s]")
    ax.set_ylim(bottom=0)
    for a in axes:
        a.grid(alpha=0.3)
    fig.savefig(filename, dpi=100)
    labels = {"residuals": axes[1].get_legend_handles_labels()[1]}
    plt.close(fig)
    return labels

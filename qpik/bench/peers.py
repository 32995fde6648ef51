"""The peers (pin-pink, mink), set up for the peer scenario; optional (the bench extra)."""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np
import pinocchio as pin

from ..robot import Robot

FRAME = "panda_link8"  # the flange, addressed identically in all three systems
POSTURE_COST = 1e-3


def missing() -> list[str]:
    """Peer packages that are not installed (pip install -e '.[bench]')."""
    need = {"pink": "pin-pink", "mink": "mink", "mujoco": "mujoco"}
    return [pkg for mod, pkg in need.items() if importlib.util.find_spec(mod) is None]


def peer_target(robot: Robot, q: np.ndarray) -> pin.SE3:
    """10 cm along x from the flange's home pose, turned 0.3 rad about z."""
    T = robot.frame_pose(q, FRAME)
    return pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.3])) @ T.rotation,
                   T.translation + np.array([0.10, 0.0, 0.0]))


def mujoco_panda(robot: Robot):
    """The same URDF in MuJoCo (:func:`qpik.plant.mujoco_model`: geometry stripped,
    fingers fixed, static bodies kept so that the flange body survives)."""
    from ..plant import mujoco_model

    return mujoco_model(robot)


class PinkPeer:
    name = "pink"

    def __init__(self, robot: Robot, q0: np.ndarray, target: pin.SE3, dt: float,
                 frame: str = FRAME) -> None:
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit

        self._pink = pink
        self.model = robot.model
        self.conf = pink.Configuration(self.model, self.model.createData(), q0)
        self.frame = pink.tasks.FrameTask(frame, position_cost=1.0, orientation_cost=1.0)
        self.frame.set_target(target)
        posture = pink.tasks.PostureTask(cost=POSTURE_COST)
        posture.set_target(q0)
        self.tasks = [self.frame, posture]
        self.limits = [ConfigurationLimit(self.model, config_limit_gain=0.5),
                       VelocityLimit(self.model)]
        self.dt = dt

    def set_target(self, target: pin.SE3) -> None:
        self.frame.set_target(target)

    def solve(self, q: np.ndarray, solver: str, options: dict[str, Any]) -> np.ndarray:
        self.conf.update(q)
        return self._pink.solve_ik(self.conf, self.tasks, self.dt, solver=solver,
                                   limits=self.limits, **options)


class MinkPeer:
    name = "mink"

    def __init__(self, robot: Robot, q0: np.ndarray, target: pin.SE3, dt: float) -> None:
        import mink

        self._mink = mink
        self.frame = None
        mjm = mujoco_panda(robot)
        self.conf = mink.Configuration(mjm, q0)
        self.frame = mink.FrameTask(FRAME, "body", position_cost=1.0, orientation_cost=1.0)
        self.set_target(target)
        posture = mink.PostureTask(mjm, cost=POSTURE_COST)
        posture.set_target(q0)
        self.tasks = [self.frame, posture]
        v_max = {mjm.joint(i).name: float(robot.v_max[robot.joint_names.index(mjm.joint(i).name)])
                 for i in range(mjm.njnt)}
        self.limits = [mink.ConfigurationLimit(mjm, gain=0.5), mink.VelocityLimit(mjm, v_max)]
        self.dt = dt

    def set_target(self, target: pin.SE3) -> None:
        self.frame.set_target(self._mink.SE3.from_matrix(target.homogeneous))

    def solve(self, q: np.ndarray, solver: str, options: dict[str, Any]) -> np.ndarray:
        self.conf.update(q)
        return self._mink.solve_ik(self.conf, self.tasks, self.dt, solver=solver,
                                   limits=self.limits, **options)


#: Peers' first-order solvers run at their defaults far from the exact solution
#: (OSQP's defaults miss it by up to 0.5 rad/s here). For an identical-problem
#: comparison they get tolerances tight enough to meet 1e-6 in velocity: their QP is in
#: Δq = qdot·dt with dense limit rows, which needs ~1e-12 where qpik's box QP in qdot
#: needs 1e-10.
PEER_OPTIONS = {
    "osqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 100000, "verbose": False},
    "proxqp": {"eps_abs": 1e-13, "eps_rel": 0.0, "max_iter": 100000},
}

"""A user's own task, written as the README's "Writing a task" says: the hand's height z
as a 1-D task, six lines of ``_evaluate`` on Pinocchio's frame Jacobian. Nothing in qpik
knows it: the compiled step calls it back for its one row (``qpik bench stream`` times
it beside the built-ins; tests/test_callbacks.py holds it to the reference engine)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..tasks.base import Task

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class Height(Task):
    """The hand's height z, held ``rise`` (m) above where it starts at home; with a
    trajectory, its z offset and rate fill the feedforward."""

    name = "height"
    full_dim = 1

    def __init__(self, gain: float = 1.0, mask: list[int] | None = None,
                 rise: float = 0.05) -> None:
        super().__init__(gain, mask)
        self.rise = rise

    def _setup(self, robot) -> None:
        self.fid = robot.frame_id()
        self.z = robot.frame_pose(robot.home).translation[2] + self.rise

    def _evaluate(self, q: np.ndarray) -> None:
        J = pin.getFrameJacobian(self.robot.model, self.robot.data, self.fid, LWA)
        self._J[0] = J[2]
        off, vel = self.reference_offset()
        goal = self.z + (0.0 if off is None else off[0])
        self._e[0] = goal - self.robot.data.oMf[self.fid].translation[2]
        if vel is not None:
            self._ff[0] = vel[0]

    def _evaluate_drift(self, q: np.ndarray, v: np.ndarray) -> None:
        a = pin.getFrameClassicalAcceleration(self.robot.model, self.robot.data, self.fid,
                                              LWA)
        self._drift[0] = a.linear[2]

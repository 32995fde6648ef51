"""How a controller's step runs: one class per level × engine, chosen with the engine
(:meth:`qpik.Controller._choose`), so that ``Controller.solve`` and ``step`` do not
branch on them. Each takes (q, v) as the user gave them; the controller's checks
(``_q``, ``_v``) make them arrays of the right shape, and its clock advances by dt at
every step.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, Any

import numpy as np

from .checks import Array
from .closure import close_step

if TYPE_CHECKING:
    from .controller import Controller
    from .engine import CompiledStep
    from .solution import Solution


def _no_velocity(v: Any, call: str) -> None:
    if v is not None:
        raise TypeError(f"{call}(q, v): v is the acceleration level's; this controller is "
                        f"at level='velocity' ({call}(q))")


class Stepper(abc.ABC):
    """solve(q, v) → Solution and step(q, v) → the next state of one controller."""

    def __init__(self, controller: Controller) -> None:
        self.c = controller

    @abc.abstractmethod
    def solve(self, q: Any, v: Any) -> Solution:
        """The step's solution at (q, v) (v None at velocity level)."""

    @abc.abstractmethod
    def step(self, q: Any, v: Any) -> Array | tuple[Array, Array]:
        """Solve, integrate over dt, advance the clock: q⁺, or (q⁺, q̇⁺)."""

    def _advance(self, q: Any, qdot: Array) -> Array:
        """q ⊕ q̇ dt on the configuration manifold, the clock one dt on."""
        c = self.c
        q_next = c.robot.integrate(np.asarray(q, dtype=float), qdot, c.dt)
        c.time += c.dt
        return q_next


class ReferenceVelocity(Stepper):
    """The Python reference engine at velocity level: q⁺ = q ⊕ q̇ dt."""

    def solve(self, q: Any, v: Any) -> Solution:
        _no_velocity(v, "solve")
        return self.c._solve_reference(q)

    def step(self, q: Any, v: Any) -> Array:
        _no_velocity(v, "step")
        q_next = self._advance(q, self.c._solve_reference(q).qdot)
        robot = self.c.robot
        if not robot.closures:
            return q_next
        q_next = close_step(robot, q_next)
        robot.update(np.asarray(q, dtype=float))  # the step's kinematics stay at q
        return q_next


class ReferenceAcceleration(Stepper):
    """The Python reference engine at acceleration level: (q ⊕ q̇⁺ dt, q̇⁺)."""

    def solve(self, q: Any, v: Any) -> Solution:
        return self.c._solve_reference(q, self.c._v(v))

    def step(self, q: Any, v: Any) -> tuple[Array, Array]:
        sol = self.c._solve_reference(q, self.c._v(v))
        q_next = self._advance(q, sol.qdot)
        robot = self.c.robot
        if not robot.closures:
            return q_next, sol.qdot
        out = close_step(robot, q_next, sol.qdot)
        robot.update_motion(np.asarray(q, dtype=float), self.c._v(v))  # still at (q, v)
        return out


class CompiledVelocity(Stepper):
    """The compiled step at velocity level (the checked path: the controller's fast
    paths go around it for contiguous float64 input)."""

    def __init__(self, controller: Controller, twin: CompiledStep) -> None:
        super().__init__(controller)
        self.twin = twin

    def solve(self, q: Any, v: Any) -> Solution:
        _no_velocity(v, "solve")
        return self.twin.solve(self.c._q(q), self.c.time)

    def step(self, q: Any, v: Any) -> Array:
        _no_velocity(v, "step")
        c = self.c
        q_next = self.twin.step(c._q(q), c.time)
        c.time += c.dt
        return q_next


class CompiledAcceleration(CompiledVelocity):
    """The compiled step at acceleration level."""

    def solve(self, q: Any, v: Any) -> Solution:
        c = self.c
        return self.twin.solve_acceleration(c._q(q), c._v(v), c.time)

    def step(self, q: Any, v: Any) -> tuple[Array, Array]:
        c = self.c
        out = self.twin.step_acceleration(c._q(q), c._v(v), c.time)
        c.time += c.dt
        return out


def stepper(controller: Controller, twin: CompiledStep | None) -> Stepper:
    """The stepper of a controller's level on its engine (twin None: the reference)."""
    acceleration = controller.level == "acceleration"
    if twin is None:
        return ReferenceAcceleration(controller) if acceleration else \
            ReferenceVelocity(controller)
    return CompiledAcceleration(controller, twin) if acceleration else \
        CompiledVelocity(controller, twin)

"""The exceptions of qpik. All derive from :class:`QpikError`.

Exceptions are for misuse (bad shapes, unknown names, broken files) and carry the
objects needed to debug them. Infeasible targets in the control loop are *not*
exceptions: they are statuses on the result.
"""

from __future__ import annotations

import difflib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .analysis import JacobianAnalysis


class QpikError(Exception):
    """Base class of every error raised by qpik."""

    def __reduce__(self) -> tuple[Any, ...]:
        # Its subclasses take their own arguments, not the message that Exception's
        # pickling would pass back: rebuilt from the message and the attributes, an
        # error raised in a worker process (qpik.ik_batch) reaches the caller as itself.
        return _rebuild, (type(self), self.args, self.__dict__)


def _rebuild(cls: type[QpikError], args: tuple, state: dict[str, Any]) -> QpikError:
    error = cls.__new__(cls)
    Exception.__init__(error, *args)
    error.__dict__.update(state)
    return error


class FrameNotFoundError(QpikError, KeyError):
    """A frame name that the robot model does not have."""

    def __init__(self, frame: str, available: list[str], robot: str = "robot") -> None:
        self.frame = frame
        self.closest = difflib.get_close_matches(frame, available, n=5, cutoff=0.3)
        hint = ", ".join(repr(n) for n in self.closest) or "none"
        super().__init__(
            f"frame {frame!r} not found in {robot}; closest frame names: {hint}"
        )

    def __str__(self) -> str:  # KeyError would quote the message otherwise
        return str(self.args[0])


class LockedFrameError(QpikError, ValueError):
    """A task on a frame that only a locked joint moves (robot.toml's locked_joints)."""

    def __init__(self, frame: str, joint: str, robot: str) -> None:
        self.frame, self.joint = frame, joint
        super().__init__(
            f"frame {frame!r} of {robot} is moved by joint {joint!r}, which its robot.toml "
            "locks (locked_joints); a task cannot move it: choose a frame above that joint "
            "or unlock the joint")


class SingularJacobianError(QpikError, ValueError):
    """J is rank deficient within tolerance; ``analysis`` says which directions are lost."""

    def __init__(self, message: str, analysis: JacobianAnalysis) -> None:
        super().__init__(message)
        self.analysis = analysis


class SolverError(QpikError, RuntimeError):
    """A QP backend raised, returned a non-solved status or a non-finite vector."""

    def __init__(self, solver: str, status: str, detail: Any = None) -> None:
        self.solver = solver
        self.status = status
        self.detail = detail
        super().__init__(f"QP backend {solver!r} failed: {status}")


class ResultOverflowError(QpikError, OverflowError):
    """Finite input whose exact answer is not a finite float64 (e.g. |ṗ|/σ above 1e308)."""


class RobotLoadError(QpikError, ValueError):
    """A robot manifest or URDF that cannot be loaded."""


class TaskFileError(QpikError, ValueError):
    """A task file that does not validate: names the file, the key path and what was expected."""

    def __init__(self, path: str, key: str, message: str) -> None:
        self.path = path
        self.key = key
        super().__init__(f"{path}: {key}: {message}" if key else f"{path}: {message}")


class ObstacleError(QpikError, ValueError):
    """An obstacle or a collision-avoidance setting that does not make sense: names the
    obstacle (or pair), the field and what was expected."""

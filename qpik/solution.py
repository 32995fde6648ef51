"""A control step's outcome: :class:`Solution`, and the compiled step's lazy one.

The reference engine builds a :class:`Solution` with every field. The compiled step
does not: building every field from C++ costs several times the step itself (8 µs
against 3), and a loop that wants the joint velocity, ``ctrl.solve(q).qdot``, would pay
it every step. :class:`CompiledSolution` holds the step's joint velocity and reads any
other field from the compiled controller when it is first asked for. A solution that
is still held when the next solve runs is given a copy of its step's outcome first
(one C++ copy, :meth:`CompiledSolution.keep`), so that every solution answers for its
own step; one that nobody holds any more is reused for the next step, so that a loop
creates no object for the garbage collector to chase.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

from .checks import Array
from .hierarchy import HierarchyResult
from .status import Status

if TYPE_CHECKING:
    from .engine import CompiledStep


@dataclass
class Solution:
    """One control step's outcome.

    ``qdot`` is the joint velocity (rad/s or m/s, nv entries; at acceleration level the
    next velocity q̇ + q̈ dt); ``status`` is the step's own (``solve_status``: optimal,
    scaled, least_squares, singular, failed) or "stalled" once a blocked level has
    stopped making progress (:mod:`qpik.progress`); ``stalled`` then names its tasks.
    ``alpha`` is the share of level 0's request delivered (1: all, < 1: scaled to the
    bounds), ``residuals`` each level's ‖J q̇ − ṗ‖, ``level_status`` each level's status,
    ``solve_time`` and ``timing`` (s) what the step took, ``method_used``, ``solver`` and
    ``message`` how it was solved, ``hierarchy`` the full :class:`HierarchyResult`.
    """

    qdot: Array
    status: str
    alpha: float
    residuals: list[float]
    solve_time: float
    timing: dict[str, float]
    method_used: str
    solver: str
    message: str = ""
    level_status: list[str] = field(default_factory=list)
    hierarchy: HierarchyResult | None = field(default=None, repr=False)
    engine: str = "reference"
    stalled: tuple[str, ...] = ()
    solve_status: str = ""
    #: With collision avoidance (:meth:`Controller.add_collision_avoidance`): the
    #: smallest distance of any pair at this step's q (m) and its two names.
    min_distance: float = float("inf")
    min_distance_pair: tuple[str, ...] = ()
    #: At acceleration level (``Controller(level="acceleration")``): q̈, and the torques
    #: τ = M q̈ + h that realise it; ``qdot`` is then the next velocity q̇ + q̈ dt.
    qddot: Array | None = None
    tau: Array | None = None
    #: q̇ at the actuated joints (:attr:`qpik.Robot.actuated_index`): what the motors of a
    #: closed mechanism are commanded, its passive joints following (all of q̇ for a
    #: robot whose manifest names no ``actuated``).
    qdot_actuated: Array | None = None
    #: The stacked residuals of the robot's loop closures at the solve's q
    #: (:meth:`qpik.Robot.closure_residual`: m and rad); empty for a kinematic tree.
    closure_residual: Array | None = None

    def __post_init__(self) -> None:
        if not self.solve_status:
            self.solve_status = self.status
        self.status, self.solve_status = Status(self.status), Status(self.solve_status)
        self.level_status = [Status(s) for s in self.level_status]

    @property
    def active_lower(self) -> Array:
        """Indices of joints at their lower velocity bound."""
        return self.hierarchy.active_lower

    @property
    def active_upper(self) -> Array:
        return self.hierarchy.active_upper


_FIELDS = tuple(f.name for f in fields(Solution))
_MISSING = object()


def _stalled(s: CompiledSolution) -> tuple[str, ...]:
    return s._twin.controller.stalled_tasks(s._source.stalled)


def _hierarchy(s: CompiledSolution) -> HierarchyResult:
    c = s._source
    return HierarchyResult(s.qdot, c.status, c.alpha, list(c.residuals), c.solver,
                           c.timing.solve, c.method_used, c.message, list(c.level_status),
                           _lo=c.lower, _up=c.upper,
                           inequality_status=list(c.inequality_status))


def _timing(s: CompiledSolution) -> dict[str, float]:
    tm = s._source.timing
    return {"kinematics": tm.kinematics, "tasks": tm.tasks, "solve": tm.solve,
            "total": tm.total}


def _min_pair(s: CompiledSolution) -> tuple[str, ...]:
    c = s._source
    if c.min_group < 0:
        return ()
    return s._twin.config.collisions[c.min_group][0].pairs[c.min_pair].names


def _acceleration(name: str):
    def read(s: CompiledSolution) -> Array | None:
        return getattr(s._source, name) if s._twin.config.level == "acceleration" \
            else None
    return read


#: How each field of a compiled step's Solution is read off its source (the compiled
#: controller, or its ResultSnapshot once the next step has run).
_READERS: dict[str, Any] = {
    "status": lambda s: Status.STALLED if s.stalled else Status(s._source.status),
    "solve_status": lambda s: Status(s._source.status),
    "alpha": lambda s: s._source.alpha,
    "residuals": lambda s: list(s._source.residuals),
    "solve_time": lambda s: s._source.timing.solve,
    "timing": _timing,
    "method_used": lambda s: s._source.method_used,
    "solver": lambda s: s._source.solver,
    "message": lambda s: s._source.message,
    "level_status": lambda s: [Status(x) for x in s._source.level_status],
    "hierarchy": _hierarchy,
    "engine": lambda s: "compiled",
    "stalled": _stalled,
    "min_distance": lambda s: s._source.min_distance,
    "min_distance_pair": _min_pair,
    "qddot": _acceleration("qddot"),
    "tau": _acceleration("tau"),
    "qdot_actuated": lambda s: s.qdot[s._twin.config.robot.actuated_index],
    "closure_residual": lambda s: s._source.closure_residual,
}


class CompiledSolution(Solution):
    """A compiled step's :class:`Solution`: ``qdot`` at once, every other field read
    off the compiled controller (or the copy of its step's outcome it was given before
    the next step, :meth:`keep`) when first asked for, then kept."""

    def __init__(self, twin: CompiledStep, qdot: Array, solves: int) -> None:
        d = self.__dict__
        d["_twin"], d["_core"], d["_values"] = twin, twin.core, {}
        self._reset(qdot, solves)

    def _reset(self, qdot: Array, solves: int) -> None:
        d = self.__dict__
        d["_qdot"], d["_solves"], d["_source"] = qdot, solves, d["_core"]
        d["_values"].clear()

    def keep(self) -> None:
        """Copy the step's outcome out of the controller, which the next solve
        overwrites (called by the twin before it, for a solution still held)."""
        d = self.__dict__
        if d["_source"] is d["_core"]:
            d["_source"] = d["_core"].snapshot()

    def _field(self, name: str) -> Any:
        values = self.__dict__["_values"]
        v = values.get(name, _MISSING)
        if v is _MISSING:
            v = values[name] = _READERS[name](self)
        return v

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "qdot":
            self.__dict__["_qdot"] = value
        elif name in _READERS:
            self.__dict__["_values"][name] = value
        else:
            object.__setattr__(self, name, value)

    def __repr__(self) -> str:
        return (f"CompiledSolution(qdot={self.qdot!r}, status={self.status!r}, "
                f"alpha={self.alpha!r}, level_status={self.level_status!r})")


def _property(name: str) -> property:
    return property(lambda self: self._field(name), doc=f"See :class:`Solution`: {name}.")


for _name in _FIELDS:
    if _name != "qdot":
        setattr(CompiledSolution, _name, _property(_name))
CompiledSolution.qdot = property(lambda self: self.__dict__["_qdot"],  # type: ignore[assignment]
                                 doc="The step's joint velocity (see :class:`Solution`).")


def held_elsewhere(solution: CompiledSolution) -> bool:
    """Whether anything but the twin's own reference (and this call's) holds it."""
    return sys.getrefcount(solution) > _OWN_REFERENCES


#: sys.getrefcount of a solution that only its twin holds, seen from held_elsewhere
#: called as CompiledStep._retire calls it: the twin's attribute, _retire's local, this
#: call's argument and getrefcount's own (a test holds this to what CPython counts).
_OWN_REFERENCES = 4

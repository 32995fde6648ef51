"""The statuses of a step and of its levels, as a string enum.

Each member equals the string the statuses have always been ("optimal", "scaled", ...),
so that ``sol.status == "optimal"`` and ``sol.status == Status.OPTIMAL`` both hold; the
C++ enum of the compiled step (``qpik/_core/subspace.hpp``, ``Status``) has the same
members but ``stalled``, which the loop's progress record adds (tests/test_constants.py
holds the two to each other).
"""

from __future__ import annotations

import enum


class Status(str, enum.Enum):
    """A step's or a level's status (see :class:`qpik.Solution`)."""

    #: Every level solved as asked.
    OPTIMAL = "optimal"
    #: Level 0's request scaled down to fit the bounds, its direction kept.
    SCALED = "scaled"
    #: Level 0 met in the least-squares sense only (no multiple of ṗ fits the bounds).
    LEAST_SQUARES = "least_squares"
    #: A QP had no solution (or hit its iteration cap): the level kept the answer above.
    FAILED = "failed"
    #: The step damping acted: a near-singular configuration of the level's curved rows.
    SINGULAR = "singular"
    #: Inequality rows held only at the smallest violation the levels above allow.
    RELAXED = "relaxed"
    #: A blocked level stopped making progress (qpik.progress; loop status only).
    STALLED = "stalled"

    def __str__(self) -> str:
        return self.value

    def __repr__(self) -> str:
        # printed inside lists and dicts (level_status, status counts) as the string it is
        return repr(self.value)

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)

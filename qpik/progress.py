"""Whether a blocked level still makes progress: the loop's "stalled" status.

A single step cannot tell an unreachable target from a far one: both are solved in the
least-squares sense, scaled to the bounds or damped near a singular configuration
(:mod:`qpik.singular`). The loop can. For a regulation task the request is ṗ = K e, so
‖ṗ‖ falls with the error while the arm approaches; at the closest reachable pose of an
unreachable target (Jᵀe = 0, or bounds that block every direction that would reduce e)
it stops falling, and the arm comes to rest: the level's task no longer moves. A level is
*stalled* when, for STALL_WINDOW seconds, its step has been blocked — status scaled,
least_squares or singular, and its task moved by less than BLOCKED_SHARE of what it
asked, ‖J q̇‖ < BLOCKED_SHARE·‖ṗ‖ (norms in the level's row weights, so that a
small-weight posture beside a pose counts as little as it weighs) — and ‖ṗ‖ has not
fallen by STALL_PROGRESS of itself. A level that tracks a moving target with a steady
lag, even damped near a singular configuration or slowed by its bounds, keeps ‖ṗ‖ flat
but moves its task with the target: it is not blocked, and never stalled (issue 28). The
flag clears as soon as the level is unblocked or ‖ṗ‖ falls again (a new target, a moving
trajectory that comes back into reach).

The compiled twin is ``StallMonitor`` in ``qpik/_core/controller.cpp``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .checks import Array

#: Seconds a blocked level may go without progress before it counts as stalled.
STALL_WINDOW = 0.25
#: The relative fall of ‖ṗ‖ that counts as progress.
STALL_PROGRESS = 1e-3
#: Level statuses that mean "the level's request was not met as asked".
BLOCKED = ("scaled", "least_squares", "singular")
#: ... and the share of ‖ṗ‖ that the task's motion ‖J q̇‖ must reach for the level not to
#: count as blocked.
BLOCKED_SHARE = 0.1
#: The status a stalled controller reports (the step's own stays in ``solve_status``).
STALLED = "stalled"


def level_norms(J: Array, p: Array, w: Array | None, x: Array) -> tuple[float, float]:
    """(‖ṗ‖, ‖J x‖) of one level in its row weights (x: the step's joint velocity, or at
    acceleration level the hierarchy's own variable)."""
    Jx = J @ x
    if w is None:
        return float(np.sqrt(p @ p)), float(np.sqrt(Jx @ Jx))
    return float(np.sqrt(p @ (w * p))), float(np.sqrt(Jx @ (w * Jx)))


class StallMonitor:
    """Per level: the last ‖ṗ‖ that counted as progress and when it was seen."""

    def __init__(self, n_levels: int) -> None:
        self.n = n_levels
        self.reset()

    def reset(self) -> None:
        self._ref = [math.nan] * self.n
        self._since = [0.0] * self.n
        self._last_t = -math.inf
        self.stalled = [False] * self.n

    def update(self, t: float, level_status: Sequence[str], request_norms: Sequence[float],
               delivered: Sequence[float]) -> list[bool]:
        """Record one step at time t (per level: status, ‖ṗ‖ and ‖J q̇‖, row-weighted);
        returns the stalled flag of every level."""
        if t < self._last_t:  # the controller's clock went back: a new run
            self.reset()
        self._last_t = t
        for k in range(self.n):
            norm, ref = request_norms[k], self._ref[k]
            blocked = k < len(level_status) and level_status[k] in BLOCKED and \
                delivered[k] < BLOCKED_SHARE * norm
            if not blocked or math.isnan(ref) or norm < ref * (1.0 - STALL_PROGRESS):
                self._ref[k], self._since[k], self.stalled[k] = norm, t, False
            elif t - self._since[k] >= STALL_WINDOW * (1.0 - 1e-9):
                self.stalled[k] = True
        return self.stalled

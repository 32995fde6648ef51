"""The QP cascade of strict priorities, with the joint bounds at every level.

Level 0 with at most n rows is the chapter's problem (:class:`qpik.VelocityQP`: the
W-smallest qdot with J₀ qdot = ṗ₀, its speed scaled or least squares when the bounds do
not allow it). Every other level k is the least-squares problem

    min ‖J_k qdot − ṗ_k‖²   over   qdot = x̄ + Z c,   lo <= qdot <= up,

where x̄ is the answer so far and Z spans what the higher levels leave free
(:mod:`qpik.subspace`): the higher levels keep the values they achieved by
construction. When freedom is left after the last level, the W-smallest qdot among the
lexicographic optima is taken (eq. 3-49's choice). A level whose QP no backend solves
keeps the higher levels' answer, with its own status ``failed``; the step goes on.

Inequality rows G qdot <= h (collision avoidance, :mod:`qpik.collision`) sit between
levels: a group at level k is met first (:meth:`qpik.subspace.LevelSolver.inequality`:
x̄ moves within Z only where they do not hold at x̄, to the smallest violation), and
from then on every QP of the levels below keeps them, as it keeps the bounds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .checks import Array, fast_clip
from .nullspace import WeightedLevel, ls_tie_break_needed
from .qp import FAILED, LEAST_SQUARES, OPTIMAL, VelocityQP
from .subspace import Curved, LevelSolver, SubspaceQP, full_space


@dataclass
class CascadeResult:
    x: Array
    status: str
    alpha: float
    solver: str
    message: str = ""
    level_status: list[str] = field(default_factory=list)
    recovered_from: str = ""
    #: One status per group of inequality rows: "optimal" (they hold), "relaxed" (held
    #: at the smallest violation the levels above and the bounds allow) or "failed".
    inequality_status: list[str] = field(default_factory=list)


#: A group of inequality rows G qdot <= h that holds from level ``k`` down: above the
#: tasks of level k, below those of level k − 1 (k = number of levels: below them all).
Inequality = tuple[int, Array, Array]


class Cascade:
    """The cascade for n joints and ``dims[k]`` rows per level (W already normalised)."""

    def __init__(self, n: int, dims: Sequence[int], W: Array | None, solver: str | None,
                 fallback: Sequence[str], options: dict[str, Any], rank_tol: float,
                 regularization: float, tikhonov: float, step_damping: float = 0.0) -> None:
        self.n, self.dims = n, list(dims)
        self.hard0 = dims[0] <= n
        self.qp = SubspaceQP(n, solver, fallback, options)
        self.levels = LevelSolver(n, W, self.qp, regularization, rank_tol, tikhonov,
                                  step_damping)
        self.Z0 = full_space(W, n)
        self.vqp = None
        if self.hard0:
            self.vqp = VelocityQP(n, dims[0], solver, fallback, rank_tol=rank_tol,
                                  regularization=regularization,
                                  step_damping=step_damping, **options)
            self.vqp.set_weight(W)
        self.tie_break = ls_tie_break_needed(len(dims), self.hard0)

    def _set_rows(self, rows: tuple[Array, Array] | None) -> None:
        self.qp.rows = rows
        if self.vqp is not None:
            self.vqp._qp.rows = rows

    def _inequalities(self, groups: Sequence[Inequality], k: int, x: Array, Z: Array,
                      lo: Array, up: Array, out: CascadeResult, notes: list[str]) -> Array:
        """The inequality groups of level k, in order: each holds from here down."""
        for level, G, h in groups:
            if level != k or not h.size:
                continue
            x, h_kept, status, name = self.levels.inequality(G, h, x, Z, lo, up)
            out.inequality_status.append(status)
            if name not in ("none", "closed form"):
                out.solver = name
            if status != OPTIMAL:
                notes.append(f"inequality rows before level {k}: {status} (the levels above "
                             "and the bounds do not let them hold)")
            rows = self.qp.rows
            self._set_rows((G, h_kept) if rows is None else
                           (np.vstack([rows[0], G]), np.concatenate([rows[1], h_kept])))
        return x

    def solve(self, lv: list[WeightedLevel], lo: Array, up: Array,
              inequalities: Sequence[Inequality] = (), curved: list[Curved] | None = None
              ) -> CascadeResult:
        """``curved[k]``: level k's curved rows (:meth:`LevelSolver.unconstrained`)."""
        self._set_rows(None)
        try:
            return self._solve(lv, lo, up, inequalities, curved)
        finally:
            self._set_rows(None)

    def _solve(self, lv: list[WeightedLevel], lo: Array, up: Array,
               inequalities: Sequence[Inequality], curved: list[Curved] | None
               ) -> CascadeResult:
        start = x = fast_clip(np.zeros(self.n), lo, up)
        Z, gap = self.Z0, float("inf")
        out = CascadeResult(x, OPTIMAL, 1.0, "closed form")
        notes, recovered = [], []
        for k, (J, p) in enumerate(lv):
            x = self._inequalities(inequalities, k, x, Z, lo, up, out, notes)
            if Z.shape[1] == 0:  # the higher levels fixed every joint velocity
                out.level_status.append(OPTIMAL)
                continue
            if k == 0 and self.hard0:
                # where inequality rows pushed x̄ off clip(0) (an obstacle nearer than
                # d_s), the level's least-squares fallback starts from there
                r = self.vqp.solve_level(J, p, lo, up, None if x is start else x)
                x, Z, gap = r.x, r.Z, r.sigma_gap
                out.status, out.alpha, out.solver = r.status, r.alpha, r.solver
                out.level_status.append(r.status)
                notes.append(r.message)
                recovered.append(r.recovered_from)
                if r.status == FAILED:
                    out.level_status += [FAILED] * (len(lv) - 1)
                    break
                continue
            step = self.levels.least_squares(J, p, x, Z, lo, up, gap,
                                             None if curved is None else curved[k])
            x, Z, gap = step.x, step.Z, step.sigma_gap
            out.level_status.append(step.status)
            if step.solver not in ("closed form", "none"):
                out.solver = step.solver
            notes.append(f"level {k}: {step.message}" if step.message else "")
        x = self._inequalities(inequalities, len(lv), x, Z, lo, up, out, notes)
        # The W-norm decides what the levels left free, and what a least-squares level 0
        # left free when it is alone.
        tie_break = self.tie_break or out.status == LEAST_SQUARES
        if out.status != FAILED and tie_break and Z.shape[1]:
            step = self.levels.w_min(x, Z, lo, up, gap)
            x = step.x
            notes.append(step.message)
        out.x = x
        out.message = "; ".join(n for n in notes if n)
        out.recovered_from = "; ".join(r for r in recovered if r)
        return out


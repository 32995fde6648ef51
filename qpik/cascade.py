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
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .checks import Array, fast_clip
from .nullspace import WeightedLevel, ls_tie_break_needed
from .qp import FAILED, LEAST_SQUARES, OPTIMAL, VelocityQP
from .subspace import LevelSolver, SubspaceQP, full_space


@dataclass
class CascadeResult:
    x: Array
    status: str
    alpha: float
    solver: str
    message: str = ""
    level_status: list[str] = field(default_factory=list)
    recovered_from: str = ""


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

    def solve(self, lv: list[WeightedLevel], lo: Array, up: Array) -> CascadeResult:
        x = fast_clip(np.zeros(self.n), lo, up)
        Z, gap = self.Z0, float("inf")
        out = CascadeResult(x, OPTIMAL, 1.0, "closed form")
        notes, recovered = [], []
        for k, (J, p) in enumerate(lv):
            if Z.shape[1] == 0:  # the higher levels fixed every joint velocity
                out.level_status.append(OPTIMAL)
                continue
            if k == 0 and self.hard0:
                r = self.vqp.solve_level(J, p, lo, up)
                x, Z, gap = r.x, r.Z, r.sigma_gap
                out.status, out.alpha, out.solver = r.status, r.alpha, r.solver
                out.level_status.append(r.status)
                notes.append(r.message)
                recovered.append(r.recovered_from)
                if r.status == FAILED:
                    out.level_status += [FAILED] * (len(lv) - 1)
                    break
                continue
            step = self.levels.least_squares(J, p, x, Z, lo, up, gap)
            x, Z, gap = step.x, step.Z, step.sigma_gap
            out.level_status.append(step.status)
            if step.solver not in ("closed form", "none"):
                out.solver = step.solver
            notes.append(f"level {k}: {step.message}" if step.message else "")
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

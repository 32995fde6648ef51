"""Strict task priorities: a list of levels (J_k, ṗ_k), level 0 the most important.

Two methods, with identical results when no bound is active and no level is close to
an algorithmic singularity:

``method="qp"`` — the QP cascade of :mod:`qpik.cascade`: level 0 with at most n rows is
    the chapter's problem exactly (a hard equality with the least W-norm, eq. 3-43), the
    other levels are least-squares problems in the null space of the levels above, the
    joint bounds hold at every level. When the bounds were not active at the last step,
    the cascade's own unconstrained answer (:func:`qpik.nullspace.exact_closed_form`) is
    tried first: if it lies inside the bounds it is the cascade's optimum (every bound
    multiplier zero) and no QP is solved.
``method="nullspace"`` — the recursive closed form qdot = J₁⁺ṗ₁ + N₁(J₂N₁)⁺(ṗ₂ −
    J₂J₁⁺ṗ₁) with damping of σ(J_kN_{k−1}) below ``threshold``
    (:func:`qpik.nullspace.damped_closed_form`). It has no inequalities of its own: when
    its solution would leave the bounds or break an inequality row (the torque limits of
    :mod:`qpik.acceleration`), that step is solved by the QP cascade instead
    (``method_used`` says so), so the returned qdot always respects them. Where
    the damping acts (σ < threshold) the two methods differ by design.

Rows within a level can carry weights (weighted least squares between the tasks of
one level); residuals are reported unweighted.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import checks
from .cascade import Cascade, Inequality
from .checks import Array, fast_clip
from .nullspace import damped_closed_form, exact_closed_form
from .qp import LEAST_SQUARES, OPTIMAL, RANGE_TOL, SINGULAR, ActiveBounds
from .subspace import Curved, LevelSolver, SubspaceQP, full_space

METHODS = ("qp", "nullspace")
#: The hierarchy's settings and their defaults, the one place both engines read them from
#: (the compiled HierarchyParams' are held to these by tests/test_constants.py).
DEFAULTS = {"damping": 1e-2, "threshold": 1e-3, "regularization": 1e-10, "rank_tol": 1e-9,
            "tikhonov": 0.0}
NO_INEQUALITIES = ("method='nullspace' has no inequalities (collision avoidance is one): "
                   "use method='qp', whose cascade keeps them at their priority")


@dataclass
class HierarchyResult(ActiveBounds):
    """qdot for all levels; ``residuals[k]`` = ‖J_k qdot − ṗ_k‖ (unweighted)."""

    qdot: Array
    status: str
    alpha: float
    residuals: list[float]
    solver: str
    solve_time: float
    method_used: str
    message: str = ""
    level_status: list[str] = field(default_factory=list)
    _lo: Array = field(default=None, repr=False)
    _up: Array = field(default=None, repr=False)
    recovered_from: str = ""
    #: One status per group of inequality rows (see :class:`qpik.cascade.Inequality`).
    inequality_status: list[str] = field(default_factory=list)


Level = tuple[Array, Array] | tuple[Array, Array, Array]


class Hierarchy:
    """Reusable solver for a fixed structure: n joints and ``dims[k]`` rows per level.

    ``damping`` and ``threshold`` shape the null-space method's damping; ``rank_tol``
    decides ranks (σ > rank_tol·‖A‖_F); ``regularization`` is the floor μ/‖A‖²_F of the
    cascade's least-squares levels; ``tikhonov`` > 0 replaces that floor by the damping
    tikhonov·‖qdot‖²_W of pink and mink; ``step_damping`` is the h = dt·κ of
    :mod:`qpik.singular` (0, the default here: every level exact at any σ; the
    controller sets it from its dt; tikhonov > 0 turns it off: that damping is then
    the only one). ``curved`` (per level: a boolean mask of its rows, or None for all)
    marks the rows whose task map is curved, the only ones whose near-singular
    directions the step damping acts on (:func:`qpik.singular.curved_damping`; a
    posture's rows are not). ``closed_form=False`` sends every step through its QP,
    even where the closed form is inside the bounds (to check a backend and the QP path
    against the closed form). Other keywords are backend settings.
    """

    def __init__(self, n: int, dims: Sequence[int], W: Any = None, method: str = "qp",
                 solver: str | None = None, fallback: Sequence[str] = (),
                 damping: float = DEFAULTS["damping"],
                 threshold: float = DEFAULTS["threshold"],
                 regularization: float = DEFAULTS["regularization"],
                 rank_tol: float = DEFAULTS["rank_tol"],
                 tikhonov: float = DEFAULTS["tikhonov"], step_damping: float = 0.0,
                 curved: Sequence[Any] | None = None, closed_form: bool = True,
                 **options: Any) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        from .backends import check_options

        check_options(solver, options, ("n", "dims", "W", "method", "solver", "fallback",
                                        "damping", "threshold", "regularization", "rank_tol",
                                        "tikhonov", "step_damping", "curved",
                                        "closed_form"),
                      "Hierarchy()")
        for name, value in (("damping", damping), ("threshold", threshold),
                            ("regularization", regularization), ("rank_tol", rank_tol),
                            ("tikhonov", tikhonov), ("step_damping", step_damping)):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if isinstance(fallback, str):
            fallback = (fallback,)
        if not dims or any(d < 1 for d in dims):
            raise ValueError(f"every level needs at least one row, got dims={list(dims)}")
        self.n, self.dims, self.method = n, list(dims), method
        self._curved_rows = _curved_rows(curved, self.dims)
        W = checks.weight(W, n)
        # Only W's shape matters (eq. 3-49 is invariant to its scale): normalise it to a
        # unit mean diagonal so that damping thresholds and tolerances mean the same for
        # any scale.
        self.W = None if W is None else W * (n / (W.sum() if W.ndim == 1 else np.trace(W)))
        self.damping, self.threshold = float(damping), float(threshold)
        self.regularization, self.rank_tol = float(regularization), float(rank_tol)
        self.tikhonov = float(tikhonov)
        # Tikhonov damping is pink's and mink's whole formulation, kept as they have it.
        self.step_damping = 0.0 if self.tikhonov > 0 else float(step_damping)
        self.solver = solver
        self.hard0 = dims[0] <= n
        self.Z0 = full_space(self.W, n)
        self.cascade = Cascade(n, dims, self.W, solver, fallback, options, self.rank_tol,
                               self.regularization, self.tikhonov, self.step_damping)
        if not isinstance(closed_form, bool):
            raise ValueError(f"closed_form must be True or False, got {closed_form!r}")
        self.closed_form = closed_form
        self.cascade.qp.closed_form = closed_form
        if self.cascade.vqp is not None:
            self.cascade.vqp._qp.closed_form = closed_form
        # The certificate's least-squares steps are the cascade's (same floor μ).
        self._ls = LevelSolver(n, self.W, SubspaceQP(n), self.regularization, self.rank_tol,
                               self.tikhonov, self.step_damping)
        self._inf = np.full(n, np.inf)
        self._bounds_were_active = False
        self._w_seen: Array | None = None
        self._w_sqrt: Array | None = None

    def set_weight(self, W: Array) -> None:
        """Replace W (validated, n x n or its diagonal) between solves: W = M(q) at every
        step for the kinetic-energy metric. Normalised as in the constructor."""
        n = self.n
        self.W = W * (n / (W.sum() if W.ndim == 1 else np.trace(W)))
        self.Z0 = full_space(self.W, n)
        Wm = np.diag(self.W) if self.W.ndim == 1 else self.W
        self._ls.Wm = self.cascade.levels.Wm = Wm
        self.cascade.Z0 = self.Z0
        if self.cascade.vqp is not None:
            self.cascade.vqp.set_weight(self.W)  # normalising again changes nothing

    # -- validation ----------------------------------------------------------------------
    def _check_levels(self, levels: Sequence[Level]) -> list[tuple[Array, Array, Array | None]]:
        if len(levels) != len(self.dims):
            raise ValueError(f"levels must have {len(self.dims)} entries, got {len(levels)}")
        out = []
        for k, (level, m) in enumerate(zip(levels, self.dims, strict=True)):
            if len(level) not in (2, 3):
                raise ValueError(f"levels[{k}] must be (J, pdot) or (J, pdot, row_weights)")
            J = checks.matrix(level[0], f"levels[{k}] J", m, self.n)
            p = checks.vector(level[1], f"levels[{k}] pdot", m)
            w = None
            if len(level) == 3 and level[2] is not None:
                w = checks.vector(level[2], f"levels[{k}] row_weights", m)
                if np.any(w <= 0):
                    raise ValueError(f"levels[{k}] row_weights must be positive")
            out.append((J, p, w))
        return out

    # -- solve -------------------------------------------------------------------------
    def solve(self, levels: Sequence[Level], lower: Any = None, upper: Any = None,
              inequalities: Sequence[Any] = ()) -> HierarchyResult:
        """Resolve ``levels`` = [(J_k, ṗ_k[, row_weights_k]), ...] within the bounds and
        the ``inequalities`` [(k, G, h), ...]: G qdot <= h from level k down."""
        lv = self._check_levels(levels)
        lo, up = checks.bounds(lower, upper, self.n)
        ineq = self._check_inequalities(inequalities)
        with np.errstate(over="ignore", invalid="ignore"):  # reported below
            out = self.solve_trusted(lv, -self._inf if lo is None else lo,
                                     self._inf if up is None else up, ineq)
        checks.finite_result(out.qdot, "solve_hierarchy")
        return out

    def _check_inequalities(self, inequalities: Sequence[Any]) -> list[Inequality]:
        out = []
        for i, item in enumerate(inequalities):
            if not isinstance(item, (list, tuple)) or len(item) != 3:
                raise ValueError(f"inequalities[{i}] must be (level, G, h)")
            k, G, h = item
            if int(k) != k or not 0 <= k <= len(self.dims):
                raise ValueError(f"inequalities[{i}] level must be an integer in "
                                 f"0..{len(self.dims)}, got {k!r}")
            G = checks.matrix(G, f"inequalities[{i}] G", None, self.n)
            out.append((int(k), G, checks.vector(h, f"inequalities[{i}] h", G.shape[0])))
        return out

    def solve_trusted(self, lv, lo: Array, up: Array,
                      inequalities: Sequence[Inequality] = ()) -> HierarchyResult:
        """``solve`` without validation (hot path): lv = [(J, p, weights or None), ...]."""
        t0 = time.perf_counter()
        lo, up = lo.copy(), up.copy()  # callers reuse their buffers; results keep these
        weighted = [self._weighted(J, p, w) for J, p, w in lv]
        curved = self._curved(lv)
        if inequalities and self.method != "nullspace":  # the cascade keeps them
            return self._cascade(lv, weighted, lo, up, t0, "qp", inequalities, curved)
        if self.method == "nullspace":
            x, damped = damped_closed_form(weighted, self.Z0, self.rank_tol, self.damping,
                                           self.threshold, self.tikhonov, self.step_damping,
                                           self.hard0, curved)
            slack_lo, slack_up = _slack(lo), _slack(up)
            if (x >= lo - slack_lo).all() and (x <= up + slack_up).all() and all(
                    (G @ x <= h + _slack(h)).all() for _, G, h in inequalities):
                fast_clip(x, lo, up, out=x)
                res = _residuals(lv, x)
                # A hard level 0 that is not met was only met in the least-squares sense;
                # a weighted level 0 (more rows than joints) is least squares by
                # definition, as in the cascade.
                level_status = [SINGULAR if d else OPTIMAL for d in damped]
                if level_status[0] == OPTIMAL and self.hard0 and not self._met(res[0],
                                                                               lv[0][1]):
                    level_status[0] = LEAST_SQUARES
                return HierarchyResult(x, level_status[0], 1.0, res, "closed form",
                                       time.perf_counter() - t0, "nullspace",
                                       level_status=level_status, _lo=lo, _up=up,
                                       inequality_status=[OPTIMAL] * len(inequalities))
            return self._cascade(lv, weighted, lo, up, t0,
                                 "qp (the nullspace solution left the bounds)", inequalities,
                                 curved)
        if self.closed_form and not self._bounds_were_active:
            # Optimality certificate: the cascade's unconstrained answer, if it lies inside
            # the bounds, is the cascade's optimum too. Skipped while bounds keep being
            # active.
            x, damped = exact_closed_form(weighted, self.Z0, self.hard0, self._ls, lo, up,
                                          curved)
            if (x >= lo).all() and (x <= up).all():
                res = _residuals(lv, x)
                if not self.hard0 or damped[0] or self._met(res[0], lv[0][1]):
                    level_status = [SINGULAR if d else OPTIMAL for d in damped]
                    return HierarchyResult(x, level_status[0], 1.0, res, "closed form",
                                           time.perf_counter() - t0,
                                           "qp (no bound active: closed-form optimum)",
                                           level_status=level_status, _lo=lo, _up=up)
        out = self._cascade(lv, weighted, lo, up, t0, "qp", (), curved)
        self._bounds_were_active = bool(out.active_lower.size or out.active_upper.size)
        return out

    def _cascade(self, lv, weighted, lo: Array, up: Array, t0: float,
                 method_used: str, inequalities: Sequence[Inequality] = (),
                 curved: list[Curved] | None = None) -> HierarchyResult:
        c = self.cascade.solve(weighted, lo, up, inequalities, curved)
        return HierarchyResult(c.x, c.status, c.alpha, _residuals(lv, c.x), c.solver,
                               time.perf_counter() - t0, method_used, c.message,
                               c.level_status, _lo=lo, _up=up,
                               recovered_from=c.recovered_from,
                               inequality_status=c.inequality_status)

    def _curved(self, lv) -> list[Curved] | None:
        """Per level, its curved rows and their largest weight (None: all, weight 1)."""
        if all(rows is None for rows in self._curved_rows) and all(w is None for *_, w in lv):
            return None
        out = []
        for rows, (_, p, w) in zip(self._curved_rows, lv, strict=True):
            if rows is None and w is None:
                out.append(None)
                continue
            idx = np.arange(p.size) if rows is None else rows
            omega = float(w[idx].max()) if w is not None and idx.size else 1.0
            out.append((idx, omega))
        return out

    @staticmethod
    def _met(residual: float, p: Array) -> bool:
        return residual <= RANGE_TOL * max(1.0, float(np.abs(p).max()))

    def _weighted(self, J: Array, p: Array, w: Array | None) -> tuple[Array, Array]:
        if w is None:
            return J, p
        if w is not self._w_seen:  # √w, cached for the array the controller passes
            self._w_seen, self._w_sqrt = w, np.sqrt(w)
        sw = self._w_sqrt
        return J * sw[:, None], p * sw


def _curved_rows(curved: Sequence[Any] | None, dims: Sequence[int]) -> list[Array | None]:
    """``curved`` checked against the levels' sizes: per level the curved rows' indices
    (None: every row)."""
    if curved is None:
        return [None] * len(dims)
    if len(curved) != len(dims):
        raise ValueError(f"curved must have one entry per level ({len(dims)}), got "
                         f"{len(curved)}")
    out = []
    for k, (mask, m) in enumerate(zip(curved, dims, strict=True)):
        if mask is None:
            out.append(None)
            continue
        mask = np.asarray(mask)
        if mask.shape != (m,) or mask.dtype != bool:
            raise ValueError(f"curved[{k}] must be a boolean mask of the level's {m} rows "
                             f"or None, got {mask!r}")
        out.append(None if mask.all() else np.flatnonzero(mask))
    return out


def _slack(b: Array) -> Array:
    return 1e-12 * np.maximum(1.0, np.abs(np.where(np.isfinite(b), b, 0.0)))


def _residuals(lv, x: Array) -> list[float]:
    out = []
    for J, p, _ in lv:
        r = J @ x - p
        out.append(float(np.sqrt(r @ r)))
    return out


def solve_hierarchy(levels: Sequence[Level], W: Any = None, lower: Any = None,
                    upper: Any = None, method: str = "qp", solver: str | None = None,
                    **options: Any) -> HierarchyResult:
    """Strict-priority resolution of ``levels`` = [(J_0, ṗ_0), (J_1, ṗ_1), ...] with the
    weight ``W`` (None: I), the bounds ``lower`` <= qdot <= ``upper`` (None: none), by
    ``method`` ("qp" or "nullspace") and the QP backend ``solver``; see the module doc.
    Returns a :class:`HierarchyResult`."""
    if not isinstance(levels, (list, tuple)) or not levels or not all(
            isinstance(level, (list, tuple)) for level in levels):
        raise ValueError("levels must be a non-empty list of (J, pdot) pairs")
    J0 = checks.matrix(levels[0][0], "levels[0] J")
    dims = [np.asarray(level[0]).shape[0] if np.ndim(level[0]) == 2 else 0 for level in levels]
    return Hierarchy(J0.shape[1], dims, W, method, solver, **options).solve(levels, lower, upper)

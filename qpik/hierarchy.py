"""Strict task priorities: a list of levels (J_k, ṗ_k), level 0 the most important.

Two methods, with identical results when no bound is active:

``method="qp"`` — a cascade of QPs. Level 0 with at most n rows is the chapter's
    problem exactly: min qdotᵀWqdot s.t. J₀ qdot = ṗ₀ and the bounds
    (:class:`qpik.VelocityQP`, with its scaled and least-squares recovery). Any other
    level k is the least-squares problem
        min ‖J_k qdot − ṗ_k‖² + μ qdotᵀWqdot  s.t.  C qdot = C qdot_{k−1},  bounds,
    where the rows C span all higher levels' Jacobians (held at the values they
    achieved) and the tiny μ (``regularization``, relative to ‖J_k‖²) makes the
    W-smallest minimiser the unique one — the W-weighted tie-break of eq. 3-49.
``method="nullspace"`` — the closed form
        qdot = J₁⁺ṗ₁ + N₁(J₂N₁)⁺(ṗ₂ − J₂J₁⁺ṗ₁),   recursively over the levels,
    with W-weighted pseudo-inverses (computed in whitened coordinates y = Lᵀqdot,
    W = LLᵀ, where every projector is orthogonal) and damping of σ(J_kN_{k−1}) below
    ``threshold`` (algorithmic singularities). It has no inequalities: when its
    solution would leave the bounds, that step is solved by the QP cascade instead
    (``method_used`` says so), so the returned qdot always respects the bounds.

Rows within a level can carry weights (weighted least squares between the tasks of
one level).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import lapack

from . import checks
from .backends import SolverChain
from .checks import Array, fast_clip
from .errors import SolverError
from .inverse import damping_for
from .qp import FAILED, LEAST_SQUARES, OPTIMAL, RECOVERY_SOLVERS, ActiveBounds, VelocityQP

METHODS = ("qp", "nullspace")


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


Level = tuple[Array, Array] | tuple[Array, Array, Array]


class Hierarchy:
    """Reusable solver for a fixed structure: n joints and ``dims[k]`` rows per level."""

    def __init__(self, n: int, dims: Sequence[int], W: Any = None, method: str = "qp",
                 solver: str | None = None, fallback: Sequence[str] = (),
                 damping: float = 1e-2, threshold: float = 1e-3,
                 regularization: float = 1e-10, rank_tol: float = 1e-9,
                 tikhonov: float = 0.0, **options: Any) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        for name, value in (("damping", damping), ("threshold", threshold),
                            ("regularization", regularization), ("rank_tol", rank_tol)):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if isinstance(fallback, str):
            fallback = (fallback,)
        if not dims or any(d < 1 for d in dims):
            raise ValueError(f"every level needs at least one row, got dims={list(dims)}")
        self.n, self.dims, self.method = n, list(dims), method
        W = checks.weight(W, n)
        # Only W's shape matters (eq. 3-49 is invariant to its scale): normalise it to a
        # unit mean diagonal so that damping thresholds and tolerances mean the same for
        # any scale.
        self.W = None if W is None else W * (n / (W.sum() if W.ndim == 1 else np.trace(W)))
        self.damping, self.threshold = damping, threshold
        self.regularization, self.rank_tol = regularization, rank_tol
        self._solver_args = (solver, tuple(fallback), options)
        self.solver = solver
        self._hard0 = dims[0] <= n
        self._vqp = VelocityQP(n, dims[0], solver, fallback, **options) if self._hard0 else None
        self._chains: dict[int, SolverChain] = {}
        self._Wm = np.diag(self.W) if self.W is not None and self.W.ndim == 1 else (
            np.eye(n) if self.W is None else self.W)
        if self.W is None:
            self._whiten = np.ones(n)
        elif self.W.ndim == 1:
            self._whiten = 1.0 / np.sqrt(self.W)
        else:
            self._L = np.linalg.cholesky(self.W)
            self._whiten = None
        self._inf = np.full(n, np.inf)
        if not (np.isfinite(tikhonov) and tikhonov >= 0):
            raise ValueError(f"tikhonov must be a number >= 0, got {tikhonov}")
        self.tikhonov = float(tikhonov)
        self._wdiag = np.ones(n) if self.W is None else (self.W if self.W.ndim == 1 else None)
        self._H = [np.empty((n, n)) for _ in dims]
        self._g = [np.empty(n) for _ in dims]
        self._bounds_were_active = False
        self._single_ls = len(dims) == 1 and not self._hard0
        self._w_seen: Array | None = None
        self._w_sqrt: Array | None = None
        self._tie_break_needed = sum(dims) < n and not (len(dims) == 1 and self._hard0)
        if self._vqp is not None:
            self._vqp.set_weight(self.W)

    # -- helpers ---------------------------------------------------------------------
    def _chain(self, m: int) -> SolverChain:
        chain = self._chains.get(m)
        if chain is None:
            solver, fallback, options = self._solver_args
            name = solver
            extra = [s for s in RECOVERY_SOLVERS if s != name and s not in fallback]
            from .backends import available_solvers

            extra = [s for s in extra if s in available_solvers()]
            chain = self._chains[m] = SolverChain(solver, [*fallback, *extra], self.n, m,
                                                  options)
        return chain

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
    def solve(self, levels: Sequence[Level], lower: Any = None,
              upper: Any = None) -> HierarchyResult:
        """Resolve ``levels`` = [(J_k, ṗ_k[, row_weights_k]), ...] within the bounds."""
        lv = self._check_levels(levels)
        lo, up = checks.bounds(lower, upper, self.n)
        return self.solve_trusted(lv, -self._inf if lo is None else lo,
                                  self._inf if up is None else up)

    def solve_trusted(self, lv, lo: Array, up: Array) -> HierarchyResult:
        """``solve`` without validation (hot path): lv = [(J, p, weights or None), ...]."""
        t0 = time.perf_counter()
        lo, up = lo.copy(), up.copy()  # callers reuse their buffers; results keep these
        if self._single_ls:
            return self._one_least_squares_level(lv, lo, up, t0)
        if self.method == "nullspace":
            x = self._nullspace(lv)
            if (x >= lo - self._slack(lo)).all() and (x <= up + self._slack(up)).all():
                fast_clip(x, lo, up, out=x)
                res = self._residuals(lv, x)
                # A hard level 0 that is not met was only met in the least-squares
                # sense; a weighted level 0 (more rows than joints) is least squares by
                # definition, as in the cascade.
                status = OPTIMAL if not self._hard0 or res[0] <= 1e-9 * max(
                    1.0, np.abs(lv[0][1]).max()) else LEAST_SQUARES
                return HierarchyResult(x, status, 1.0, res, "closed form",
                                       time.perf_counter() - t0, "nullspace", _lo=lo, _up=up)
            out = self._cascade(lv, lo, up, t0)
            out.method_used = "qp (the nullspace solution left the bounds)"
            return out
        if not self._bounds_were_active:
            # Optimality certificate: the undamped lexicographic optimum without bounds,
            # if it lies inside them, is the QP cascade's optimum too (every bound
            # multiplier zero). Skipped while bounds keep being active.
            x = self._nullspace(lv, damped=False)
            if (x >= lo).all() and (x <= up).all():
                res = self._residuals(lv, x)
                status = OPTIMAL if not self._hard0 or res[0] <= 1e-9 * max(
                    1.0, np.abs(lv[0][1]).max()) else None
                if status is not None:
                    return HierarchyResult(x, status, 1.0, res, "closed form",
                                           time.perf_counter() - t0,
                                           "qp (no bound active: closed-form optimum)",
                                           _lo=lo, _up=up)
        out = self._cascade(lv, lo, up, t0)
        al, au = out.active_lower, out.active_upper
        self._bounds_were_active = bool(al.size or au.size)
        return out

    def _one_least_squares_level(self, lv, lo: Array, up: Array, t0: float) -> HierarchyResult:
        """A single level of weighted tasks (e.g. pose + posture costs): one normal-equation
        matrix H serves both the unconstrained solution (Cholesky) and, when that leaves
        the bounds, the bounded QP."""
        H, g = self._normal_equations(0, *lv[0])
        mu = self.tikhonov or self.regularization * max(1.0, float(np.trace(H)) / self.n)
        self._add_weight(H, mu)
        method, info = "closed form", 1
        if not self._bounds_were_active:  # while bounds keep being active, go to the QP
            c, info = lapack.dpotrf(H, lower=0, clean=0)
            if info == 0:
                x = lapack.dpotrs(c, -g, lower=0)[0]
                if not self.tikhonov:  # one proximal refinement removes the μ bias
                    x = lapack.dpotrs(c, mu * (self._Wm @ x) - g, lower=0)[0]
        if info != 0 or not ((x >= lo).all() and (x <= up).all()):
            x, method = self._solve_level(H, g, None, None, lo, up, None,
                                          refine=0.0 if self.tikhonov else mu)
            self._bounds_were_active = bool(((x <= lo) | (x >= up)).any())
        else:
            self._bounds_were_active = False
        return HierarchyResult(x, OPTIMAL, 1.0, self._residuals(lv, x), method,
                               time.perf_counter() - t0, self.method, _lo=lo, _up=up)

    def _normal_equations(self, k: int, J: Array, p: Array, w: Array | None
                          ) -> tuple[Array, Array]:
        """H = JᵀΛJ and g = −JᵀΛṗ of level k (Λ = row weights) in the level's buffers."""
        H, g = self._H[k], self._g[k]
        if w is not None:
            sw = self._sqrt_weights(w)
            J, p = J * sw[:, None], p * sw
        np.dot(J.T, J, out=H)
        np.dot(J.T, p, out=g)
        np.negative(g, out=g)
        return H, g

    def _sqrt_weights(self, w: Array) -> Array:
        """√w, cached for the weight array the controller passes every step."""
        if w is not self._w_seen:
            self._w_seen, self._w_sqrt = w, np.sqrt(w)
        return self._w_sqrt

    @staticmethod
    def _slack(b: Array) -> Array:
        return 1e-12 * np.maximum(1.0, np.abs(np.where(np.isfinite(b), b, 0.0)))

    @staticmethod
    def _residuals(lv, x: Array) -> list[float]:
        out = []
        for J, p, _ in lv:
            r = J @ x - p
            out.append(float(np.sqrt(r @ r)))
        return out

    def _to_y(self, J: Array) -> Array:
        """J L⁻ᵀ: the Jacobian in whitened coordinates y = Lᵀ qdot."""
        if self._whiten is not None:
            return J * self._whiten
        import scipy.linalg

        return scipy.linalg.solve_triangular(self._L, J.T, lower=True).T

    def _from_y(self, y: Array) -> Array:
        if self._whiten is not None:
            return self._whiten * y
        import scipy.linalg

        return scipy.linalg.solve_triangular(self._L.T, y, lower=False)

    def _nullspace(self, lv, damped: bool = True) -> Array:
        """The recursive closed form in whitened coordinates (all projectors orthogonal).

        Z holds an orthonormal basis of what the higher levels leave free (y = Lᵀ qdot
        coordinates; None: everything). Level k solves min ‖J̃_k Z u − r_k‖ by an SVD of
        the small matrix J̃_k Z (rank, and damping of σ below ``threshold``), moves
        y by Z u, and keeps the part of Z that J̃_k does not see: this is
        qdot = J₁⁺ṗ₁ + N₁(J₂N₁)⁺(ṗ₂ − J₂J₁⁺ṗ₁) with N_k = Z Zᵀ.
        """
        y = np.zeros(self.n)
        Z: Array | None = None
        last = len(lv) - 1
        for k, (J, p, w) in enumerate(lv):
            Jy = self._to_y(J)
            r = p - Jy @ y
            if w is not None:
                sw = np.sqrt(w)
                Jy, r = Jy * sw[:, None], r * sw
            C = Jy if Z is None else Jy @ Z
            keep_null = k < last
            U, s, Vt, info = lapack.dgesdd(C, full_matrices=int(keep_null))
            if info != 0:
                U, s, Vt = np.linalg.svd(C, full_matrices=keep_null)
            rank = int(np.count_nonzero(s > self.rank_tol * max(1.0, s[0]))) if s.size else 0
            if rank:
                sk = s[:rank]
                lam2 = self.tikhonov + (
                    damping_for(sk[-1], self.damping, True, self.threshold) if damped else 0.0)
                u = Vt[:rank].T @ ((sk / (sk * sk + lam2)) * (U[:, :rank].T @ r))
                y += u if Z is None else Z @ u
            if keep_null:
                null = Vt[rank:].T
                Z = null if Z is None else Z @ null
                if Z.shape[1] == 0:  # nothing left for the lower levels
                    break
        return self._from_y(y)

    def _cascade(self, lv, lo: Array, up: Array, t0: float) -> HierarchyResult:
        n = self.n
        x = fast_clip(np.zeros(n), lo, up)
        C: Array | None = None
        status, alpha, message, solver = OPTIMAL, 1.0, "", self.solver or ""
        level_status: list[str] = []
        last = len(lv) - 1
        for k, (J, p, w) in enumerate(lv):
            try:
                if k == 0 and self._hard0:
                    if w is not None:  # row weights matter only where the rows conflict
                        sw = self._sqrt_weights(w)
                        r = self._vqp.solve_trusted(J * sw[:, None], p * sw, lo, up)
                    else:
                        r = self._vqp.solve_trusted(J, p, lo, up)
                    x, status, alpha, message, solver = (r.qdot, r.status, r.alpha,
                                                         r.message, r.solver)
                    level_status.append(r.status)
                else:
                    x, solver = self._least_squares_level(k, J, p, w, C, x, lo, up)
                    level_status.append(OPTIMAL)
            except SolverError as exc:
                level_status.append(FAILED)
                status, message = FAILED, f"level {k}: {exc}"
                break
            if k < last or self._tie_break_needed:
                C = J if C is None else np.vstack([C, J])
                if k < last and (C.shape[0] > n or k > 0):
                    C = self._row_basis(C)
        # Freedom left after all levels (fewer stacked rows than joints): take the
        # W-smallest qdot among the lexicographic optima. A single hard level has had
        # it already (VelocityQP minimises the W-norm); with >= n rows C is taken to
        # have full rank (an exactly singular stack keeps the proximal solution).
        if status != FAILED and self._tie_break_needed and C is not None:
            try:
                x = self._tie_break(C, x, lo, up)
            except SolverError as exc:
                message = f"tie-break: {exc}"
        return HierarchyResult(x, status, alpha, self._residuals(lv, x), solver,
                               time.perf_counter() - t0, "qp", message, level_status,
                               _lo=lo, _up=up)

    def _row_basis(self, C: Array) -> Array:
        """Orthonormal rows spanning the rows of C (drops dependent ones)."""
        _, s, Vt = np.linalg.svd(C, full_matrices=False)
        keep = s > self.rank_tol * max(1.0, s[0])
        return Vt[keep]

    def _least_squares_level(self, k, J, p, w, C, x_prev, lo, up) -> tuple[Array, str]:
        """min ‖J x − p‖² (+ μ‖x − x_c‖²_W) s.t. C x = C x_prev and the bounds.

        With ``tikhonov`` > 0 the level minimises ‖J x − p‖² + tikhonov·xᵀWx (one
        solve). Otherwise a tiny proximal term μ keeps H definite and one proximal
        refinement (x_c = the first solution) removes its O(μ) bias; the tie-break
        between minimisers is the final W-norm pass of the cascade.
        """
        H, g = self._normal_equations(k, J, p, w)
        A, d = None, None
        if C is not None:
            if C.shape[0] >= self.n:  # higher levels fix everything: nothing left to do
                return x_prev, "none"
            A, d = C, C @ x_prev
        if self.tikhonov > 0:
            self._add_weight(H, self.tikhonov)
            return self._solve_level(H, g, A, d, lo, up, x_prev, refine=0.0)
        mu = self.regularization * max(1.0, float(np.trace(H)) / self.n)
        self._add_weight(H, mu)
        return self._solve_level(H, g, A, d, lo, up, x_prev, refine=mu)

    def _add_weight(self, H: Array, c: float) -> None:
        if self._wdiag is not None:
            H.flat[:: self.n + 1] += c * self._wdiag
        else:
            H += c * self._Wm

    def _solve_level(self, H, g, A, d, lo, up, x_prev, refine: float) -> tuple[Array, str]:
        for attempt in range(2):
            try:
                m = 0 if A is None else A.shape[0]
                chain = self._chain(m)
                check = (_box_check, lo, up, A, d)
                x, name, _ = chain.solve(H, g, A, d, lo, up, check)
                if refine:
                    x, name, _ = chain.solve(H, g - refine * (self._Wm @ x), A, d, lo, up,
                                             check)
                return fast_clip(x, lo, up, out=x), name
            except SolverError:
                if attempt or A is None:
                    raise
                A = self._row_basis(A)  # dependent rows (e.g. a singular level 0)
                if A.shape[0] >= self.n:
                    return x_prev, "none"
                d = A @ x_prev
        raise AssertionError("unreachable")

    def _tie_break(self, C: Array, x: Array, lo: Array, up: Array) -> Array:
        """The W-smallest qdot that keeps every level's achieved value (eq. 3-49's choice)."""
        C = self._row_basis(C)
        if C.shape[0] >= self.n:
            return x
        d = C @ x
        chain = self._chain(C.shape[0])
        xt, _, _ = chain.solve(self._Wm, np.zeros(self.n), C, d, lo, up,
                               (_box_check, lo, up, C, d))
        return fast_clip(xt, lo, up)


def _box_check(lo: Array, up: Array, C: Array | None = None, d: Array | None = None):
    def check(x: Array) -> str | None:
        scale = 1e-6 * np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, 0.0)))
        if np.any(x < lo - scale) or np.any(x > up + 1e-6 * np.maximum(1.0, np.abs(
                np.where(np.isfinite(up), up, 0.0)))):
            return "bound violation"
        if C is not None and np.max(np.abs(C @ x - d)) > 1e-6 * max(1.0, np.abs(d).max()):
            return f"higher-level drift {np.max(np.abs(C @ x - d)):.3g}"
        return None

    return check


def solve_hierarchy(levels: Sequence[Level], W: Any = None, lower: Any = None,
                    upper: Any = None, method: str = "qp", solver: str | None = None,
                    **options: Any) -> HierarchyResult:
    """Strict-priority resolution of ``levels`` = [(J_0, ṗ_0), (J_1, ṗ_1), ...]; see module doc."""
    if not isinstance(levels, (list, tuple)) or not levels or not all(
            isinstance(level, (list, tuple)) for level in levels):
        raise ValueError("levels must be a non-empty list of (J, pdot) pairs")
    J0 = checks.matrix(levels[0][0], "levels[0] J")
    dims = [np.asarray(level[0]).shape[0] if np.ndim(level[0]) == 2 else 0 for level in levels]
    return Hierarchy(J0.shape[1], dims, W, method, solver, **options).solve(levels, lower, upper)

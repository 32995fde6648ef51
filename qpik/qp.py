"""The weighted minimum-norm problem of eq. 3-43 as a QP, with joint-velocity bounds.

    min ½ qdotᵀ W qdot   s.t.   J qdot = ṗ,   lower <= qdot <= upper

With no bound active its solution is eq. 3-49. When ṗ cannot be met inside the
bounds, the direction of ṗ is kept and its speed scaled: the largest α in [0, 1]
with J qdot = α ṗ feasible (a linear programme, solved as a slightly regularised QP
by DAQP), then the minimum-W-norm qdot at that α. When α would be ~0 (ṗ points
along a blocked direction, or the bounds exclude every multiple of ṗ) the bounded
least-squares solution is returned.
Whatever happens, the returned qdot is finite and inside the bounds.

Recovery: the scaled and least-squares solves fall back on an exact active-set backend
(daqp, then quadprog) when the chosen backend fails on them; ``solver`` on the result
says which one solved it.

Projection: a backend's tiny bound violation (at most ``bound_tol``, default 1e-6
relative) is clipped back into the box before returning; larger violations count
as a backend failure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import scipy.optimize

from . import checks
from .backends import SolverChain, available_solvers
from .checks import Array, fast_clip
from .errors import SolverError

OPTIMAL, SCALED, LEAST_SQUARES, FAILED = "optimal", "scaled", "least_squares", "failed"

#: α below this counts as "no progress possible along ṗ" (least-squares fallback).
ALPHA_MIN = 1e-6


class ActiveBounds:
    """Active bound indices of a result's ``qdot`` against its ``_lo``/``_up``, computed on
    first access (the control loop pays for them only when someone looks)."""

    qdot: Array
    _lo: Array
    _up: Array

    @cached_property
    def _active(self) -> tuple[Array, Array]:
        return active_bounds(self.qdot, self._lo, self._up)

    @property
    def active_lower(self) -> Array:
        """Indices of joints at their lower bound."""
        return self._active[0]

    @property
    def active_upper(self) -> Array:
        """Indices of joints at their upper bound."""
        return self._active[1]


@dataclass
class VelocityResult(ActiveBounds):
    """Outcome of one velocity QP. ``residual`` is ‖J qdot − alpha·ṗ‖ (computed on first
    access, like the active bounds)."""

    qdot: Array
    status: str
    alpha: float
    solver: str
    solve_time: float
    message: str = ""
    _J: Array = field(default=None, repr=False)
    _pdot: Array = field(default=None, repr=False)
    _lo: Array = field(default=None, repr=False)
    _up: Array = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.status == OPTIMAL

    @cached_property
    def residual(self) -> float:
        return float(np.linalg.norm(self._J @ self.qdot - self.alpha * self._pdot))


def active_bounds(x: Array, lo: Array, up: Array, tol: float = 1e-9) -> tuple[Array, Array]:
    """Indices of x at its lower and at its upper bound (relative tolerance; an infinite
    bound is never active)."""
    with np.errstate(invalid="ignore"):  # inf - inf where a bound is absent
        at_lo = x <= lo + tol * np.maximum(1.0, np.abs(lo))
        at_up = x >= up - tol * np.maximum(1.0, np.abs(up))
    return np.flatnonzero(at_lo & np.isfinite(lo)), np.flatnonzero(at_up & np.isfinite(up))


class VelocityQP:
    """A reusable solver for the velocity QP of fixed size n joints, m task rows.

    Buffers and the backend (a persistent OSQP, warm-started, or ProxQP where chosen)
    are kept between calls, so repeated solves pay no fresh setup.
    ``fallback`` lists backends tried in order when the first raises, fails or
    returns a non-finite vector; without it such a failure raises SolverError.
    """

    def __init__(self, n: int, m: int, solver: str | None = None,
                 fallback: Sequence[str] = (), *, bound_tol: float = 1e-6,
                 eq_tol: float = 1e-6, direct: bool = True, **options: Any) -> None:
        if n < 1 or m < 0:
            raise ValueError(f"VelocityQP needs n >= 1 and m >= 0, got n={n}, m={m}")
        self.n, self.m = n, m
        self.bound_tol, self.eq_tol = bound_tol, eq_tol
        self._chain = SolverChain(solver, fallback, n, m, options, direct)
        self._ls_args = (solver, fallback, n, options, direct)
        self._ls_chain: SolverChain | None = None
        self._recovery_chain: SolverChain | None = None
        self._alpha_qp = None
        self._H = np.empty((n, n))
        self._g = np.zeros(n)
        self._inf = np.full(n, np.inf)
        self._W: Array | None = None
        self.set_weight(None)

    @property
    def solver(self) -> str:
        return self._chain.name

    def set_weight(self, W: Array | None) -> None:
        """Set the (validated) W of eq. 3-43 used by ``solve_trusted``.

        The QP's Hessian is W / (tr W / n): the minimiser does not depend on W's overall
        scale, and the solvers' tolerances then do not either.
        """
        self._W = W
        self._H[:] = 0.0
        if W is None:
            self._H.flat[:: self.n + 1] = 1.0
        elif W.ndim == 1:
            self._H.flat[:: self.n + 1] = W * (self.n / W.sum())
        else:
            self._H[:] = W * (self.n / np.trace(W))

    def _checker(self, J: Array, b: Array, lo: Array, up: Array):
        bt, et = self.bound_tol, self.eq_tol

        def check(x: Array) -> str | None:
            viol = max(float(np.max(lo - x, initial=0.0)), float(np.max(x - up, initial=0.0)))
            finite = np.concatenate([lo, up])
            scale = max(1.0, float(np.max(np.abs(finite[np.isfinite(finite)]), initial=1.0)))
            if viol > bt * scale:
                return f"bound violation {viol:.3g}"
            if J.shape[0] and np.max(np.abs(J @ x - b)) > et * max(1.0, float(np.abs(b).max())):
                return f"equality residual {np.max(np.abs(J @ x - b)):.3g}"
            return None

        return check

    def solve(self, J: Any, pdot: Any, W: Any = None, lower: Any = None,
              upper: Any = None) -> VelocityResult:
        """Solve eq. 3-43 with bounds for this J, ṗ, W (validated)."""
        n, m = self.n, self.m
        J = checks.matrix(J, "J", m, n)
        pdot = checks.vector(pdot, "pdot", m)
        self.set_weight(checks.weight(W, n))
        lo, up = checks.bounds(lower, upper, n)
        return self.solve_trusted(J, pdot, -self._inf if lo is None else lo,
                                  self._inf if up is None else up)

    def solve_trusted(self, J: Array, pdot: Array, lo: Array, up: Array) -> VelocityResult:
        """``solve`` without validation, with the W of the last ``set_weight`` (hot path)."""
        try:
            x, name, t = self._chain.solve(self._H, self._g, J, pdot, lo, up,
                                           self._checker(J, pdot, lo, up))
            return self._result(x, OPTIMAL, 1.0, J, pdot, lo, up, name, t)
        except SolverError as first_failure:
            return self._infeasible(J, pdot, self._W, lo, up, first_failure)

    # -- infeasible targets --------------------------------------------------------
    def _max_alpha(self, J: Array, pdot: Array, lo: Array, up: Array) -> float | None:
        """max α in [0, 1] with J qdot = α ṗ inside the bounds; None if even α = 0 is not.

        Solved as the QP  min −α + ½ε(qdotᵀWqdot + α²)  over (qdot, α) with DAQP (tens of
        µs; the bias of the tiny ε is ~1e-9 of α); HiGHS' LP where DAQP is missing or
        fails otherwise.
        """
        n, m = self.n, self.m
        if "daqp" not in available_solvers():
            return max_feasible_alpha(J, pdot, lo, up)
        if self._alpha_qp is None:
            from .backends import DaqpBackend

            self._alpha_qp = DaqpBackend(n + 1, m, {})
            self._alpha_H = np.zeros((n + 1, n + 1))
            self._alpha_g = np.zeros(n + 1)
            self._alpha_g[n] = -1.0
            self._alpha_A = np.zeros((m, n + 1))
            self._alpha_lo, self._alpha_up = np.zeros(n + 1), np.ones(n + 1)
        eps = 1e-9  # self._H is W normalised to unit mean diagonal
        self._alpha_H[:n, :n] = eps * self._H
        self._alpha_H[n, n] = 1e-9
        self._alpha_A[:, :n] = J
        self._alpha_A[:, n] = -pdot
        self._alpha_lo[:n], self._alpha_up[:n] = lo, up
        x, _ = self._alpha_qp._solve(self._alpha_H, self._alpha_g, self._alpha_A,
                                     np.zeros(m), self._alpha_lo, self._alpha_up)
        if x is not None:
            return float(min(max(x[n], 0.0), 1.0))
        if self._alpha_qp.last_flag == -1:
            return None
        return max_feasible_alpha(J, pdot, lo, up)

    def _infeasible(self, J: Array, pdot: Array, W: Array | None, lo: Array, up: Array,
                    failure: SolverError) -> VelocityResult:
        alpha = self._max_alpha(J, pdot, lo, up)
        if alpha is not None and alpha >= 1.0 - 1e-9:
            # The target was feasible: the backend itself failed.
            raise failure
        if alpha is not None and alpha > ALPHA_MIN:
            # At α* the feasible set can shrink to a point; first-order solvers then call
            # it infeasible. Back off α slightly, and let an active-set backend (exact on
            # such problems) take over where the chosen one still fails.
            failure = None
            for shrink in SCALE_MARGINS:
                a = alpha * (1.0 - shrink)
                b = a * pdot
                try:
                    x, name, t = self._recovery().solve(self._H, self._g, J, b, lo, up,
                                                        self._checker(J, b, lo, up))
                except SolverError as exc:
                    failure = exc
                    continue
                return self._result(x, SCALED, a, J, pdot, lo, up, name, t,
                                    f"ṗ scaled to {a:.6g} of its speed to fit the bounds")
            assert failure is not None
            raise failure
        return self._least_squares(J, pdot, W, lo, up)

    def _recovery(self) -> SolverChain:
        if self._recovery_chain is None:
            solver, fallback, n, options, direct = self._ls_args
            extra = [s for s in RECOVERY_SOLVERS if s != self.solver and s not in fallback
                     and s in available_solvers()]
            self._recovery_chain = SolverChain(solver, [*fallback, *extra], n, self.m,
                                               options, direct)
        return self._recovery_chain

    def _least_squares(self, J: Array, pdot: Array, W: Array | None, lo: Array,
                       up: Array) -> VelocityResult:
        if self._ls_chain is None:
            solver, fallback, n, options, direct = self._ls_args
            extra = [s for s in RECOVERY_SOLVERS if s != self.solver and s not in fallback
                     and s in available_solvers()]
            self._ls_chain = SolverChain(solver, [*fallback, *extra], n, 0, options, direct)
        H = J.T @ J
        # A tiny W-regularisation keeps H definite and selects the W-smallest solution
        # (self._H is W normalised to unit mean diagonal).
        H += LS_REGULARIZATION * max(float(np.trace(H)) / self.n, 1e-12) * self._H
        g = -(J.T @ pdot)
        x, name, t = self._ls_chain.solve(H, g, None, None, lo, up,
                                          self._checker(J[:0], pdot[:0], lo, up))
        achieved = J @ fast_clip(x, lo, up)
        norm2 = float(pdot @ pdot)
        alpha = float(fast_clip(achieved @ pdot / norm2, 0.0, 1.0)) if norm2 > 0 else 0.0
        return self._result(x, LEAST_SQUARES, alpha, J, pdot, lo, up, name, t,
                            "ṗ is not achievable inside the bounds: bounded least squares")

    def _result(self, x: Array, status: str, alpha: float, J: Array, pdot: Array,
                lo: Array, up: Array, name: str, t: float, message: str = "") -> VelocityResult:
        fast_clip(x, lo, up, out=x)  # documented projection of tiny violations
        return VelocityResult(x, status, alpha, name, t, message, J, pdot, lo, up)


LS_REGULARIZATION = 1e-10
#: Relative reductions of α* tried in turn for the scaled solve (see _infeasible).
SCALE_MARGINS = (1e-9, 1e-6)
#: Exact active-set backends that take over the scaled and least-squares solves when the
#: chosen backend fails on them (the feasible set at α* may be a single point).
RECOVERY_SOLVERS = ("daqp", "quadprog")


def max_feasible_alpha(J: Array, pdot: Array, lo: Array, up: Array) -> float | None:
    """max α in [0, 1] s.t. J qdot = α ṗ, lo <= qdot <= up (LP, HiGHS); None if infeasible."""
    m, n = J.shape
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_eq = np.hstack([J, -pdot[:, None]])
    bnds = [(None if not np.isfinite(a) else a, None if not np.isfinite(b) else b)
            for a, b in zip(lo, up, strict=True)] + [(0.0, 1.0)]
    res = scipy.optimize.linprog(c, A_eq=A_eq, b_eq=np.zeros(m), bounds=bnds, method="highs")
    if res.status != 0:
        return None
    return float(res.x[-1])


def solve_velocity_qp(J: Any, pdot: Any, W: Any = None, lower: Any = None, upper: Any = None,
                      solver: str | None = None, fallback: Sequence[str] = (),
                      **options: Any) -> VelocityResult:
    """One-shot form of :class:`VelocityQP` (eq. 3-43 with bounds); see the module doc."""
    J = checks.matrix(J, "J")
    return VelocityQP(J.shape[1], J.shape[0], solver, fallback, **options).solve(
        J, pdot, W, lower, upper)

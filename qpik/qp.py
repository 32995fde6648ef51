"""The weighted minimum-norm problem of eq. 3-43 as a QP, with joint-velocity bounds.

    min ½ qdotᵀ W qdot   s.t.   J qdot = ṗ,   lower <= qdot <= upper

The equality is eliminated rather than handed to a solver: with the W-weighted
particular solution x_p = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ṗ (eq. 3-49) and a W-orthonormal basis Z of
the null space of J (eq. 3-42), every qdot with J qdot = α ṗ is α x_p + Z u and its cost
is α²‖x_p‖²_W + ‖u‖². So:

1. x_p inside the bounds: it is the answer (``optimal``), the closed form.
2. Else one QP in (u, α),
       min ½(α − 2)² + ½ε‖u‖²  s.t.  lo <= α x_p + Z u <= up,  0 <= α <= 1,
   with ε = 1e-4/‖x_p‖²_W: a regularised LP (the pull toward α = 2 is at least 1 at
   every feasible α, the ε-term is far smaller), whose solution is the largest feasible
   α and, at that α, the smallest ‖u‖, i.e. the W-smallest qdot. α = 1 is the bounded
   optimum (``optimal``), α < 1 keeps the direction of ṗ and scales its speed
   (``scaled``). The unconstrained minimiser (u, α) = (0, 2) is of the problem's own
   scale, so active-set updates lose no digits; and the QP is feasible whenever any α in
   [0, 1] is, so no backend is asked to prove a problem infeasible on the common path.
3. When α would be ~0 (ṗ points along a blocked direction, eq. 3-38, or outside the
   range of J, or the bounds exclude every multiple of ṗ): bounded least squares in two
   exact stages, the smallest ‖J qdot − ṗ‖ and then the W-smallest qdot among its
   minimisers (``least_squares``).

No QP here has an equality row, so none can be inconsistent in floating point. A
backend that fails on a QP is replaced by the exact active-set backends (daqp, then
quadprog); ``recovered_from`` says what failed. Whatever happens, the returned qdot
is finite and inside the bounds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import scipy.optimize

from . import checks
from .checks import Array, fast_clip
from .errors import SolverError
from .singular import request_gain
from .subspace import Decomposition, LevelSolver, Step, SubspaceQP, decompose, full_space

OPTIMAL, SCALED, LEAST_SQUARES, FAILED = "optimal", "scaled", "least_squares", "failed"
#: The request was damped along near-singular directions (:mod:`qpik.singular`): the
#: level is met in the others, at the speed ``alpha``.
SINGULAR = "singular"

#: α below this counts as "no progress possible along ṗ" (least-squares fallback).
ALPHA_MIN = 1e-6
#: With step damping (:mod:`qpik.singular`), a scaled α below this blends in the bounded
#: least-squares step (see ``VelocityQP._blend``).
ALPHA_BLEND = 1e-2
#: With step damping, ε of the α-QP is at least ALPHA_EPS_DAMPED·λ₀²/‖J x_p‖² (``_eps``).
ALPHA_EPS_DAMPED = 10.0
#: α above 1 − ALPHA_TOL counts as the full speed (status optimal).
ALPHA_TOL = 1e-9
#: An inexact backend's α above 1 − INEXACT_ALPHA_TOL is re-checked at full speed.
INEXACT_ALPHA_TOL = 1e-4
#: ε·‖x_p‖²_W of the α-QP: small enough that the regularised LP keeps α* exactly where
#: the null-space part is of the size of x_p (see ALPHA_REG_SHARE).
ALPHA_EPS = 1e-4
#: The regularisation keeps α* only while ε·u·du/dα < 1 along the optimal face: where the
#: bounds need a null-space part u far larger than x_p, ε‖u‖² above this share of the
#: α-term's slope says it may not have, and the α-QP is solved again with ε·ALPHA_EPS_RETRY.
ALPHA_REG_SHARE = 1e-3
#: What ε is multiplied by in that second α-QP.
ALPHA_EPS_RETRY = 1e-2
#: ṗ counts as inside the range of J when ‖J x_p − ṗ‖ <= RANGE_TOL·max(1, ‖ṗ‖∞).
RANGE_TOL = 1e-9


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
    recovered_from: str = ""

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


@dataclass
class Level0:
    """The hard level's outcome inside a hierarchy: the point, the directions left for
    the levels below (the null space of J, or of what least squares fixed), status, α."""

    x: Array
    Z: Array
    status: str
    alpha: float
    solver: str
    message: str = ""
    recovered_from: str = ""
    #: The smallest singular value the level kept (:func:`qpik.singular.freeze`).
    sigma_gap: float = float("inf")


class VelocityQP:
    """A reusable solver for the velocity QP of fixed size n joints, m task rows.

    ``direct`` (default True) solves a level without bounds in closed form.
    ``solver`` is the backend of its QPs (default: the fastest available); ``fallback``
    lists backends tried before the exact active-set recovery. ``rank_tol`` decides the
    rank of J (σ > rank_tol·‖J‖_F after whitening), ``regularization`` the floor of the
    least-squares stage (see :mod:`qpik.subspace`), ``step_damping`` the h of
    :mod:`qpik.singular` (0: no damping, eq. 3-49 at every σ).
    """

    def __init__(self, n: int, m: int, solver: str | None = None,
                 fallback: Sequence[str] = (), *, rank_tol: float = 1e-9,
                 regularization: float = 1e-10, step_damping: float = 0.0,
                 direct: bool = True, **options: Any) -> None:
        if n < 1 or m < 0:
            raise ValueError(f"VelocityQP needs n >= 1 and m >= 0, got n={n}, m={m}")
        if isinstance(fallback, str):
            fallback = (fallback,)
        self.n, self.m = n, m
        self.rank_tol, self.regularization = rank_tol, regularization
        self.step_damping = step_damping
        self._qp = SubspaceQP(n, solver, fallback, options, direct)
        self._inf = np.full(n, np.inf)
        self._start: Array | None = None
        self.set_weight(None)

    @property
    def solver(self) -> str:
        from .backends import default_solver

        return self._qp.solver or default_solver()

    def set_weight(self, W: Array | None) -> None:
        """Set the (validated) W of eq. 3-43 used by ``solve_trusted``.

        Only W's shape matters (eq. 3-49 is invariant to its scale): it is normalised to
        a unit mean diagonal, so that tolerances mean the same for any scale.
        """
        n = self.n
        if W is not None:
            W = W * (n / (W.sum() if W.ndim == 1 else np.trace(W)))
        self.W = W
        self.Z0 = full_space(W, n)
        self._levels = LevelSolver(n, W, self._qp, self.regularization, self.rank_tol, 0.0,
                                   self.step_damping)

    def solve(self, J: Any, pdot: Any, W: Any = None, lower: Any = None,
              upper: Any = None) -> VelocityResult:
        """Solve eq. 3-43 with bounds for ``J`` (m x n), ``pdot`` (m), ``W`` (n, or n x n;
        None: I) and the bounds ``lower`` <= qdot <= ``upper`` (None: none), validated."""
        n, m = self.n, self.m
        J = checks.matrix(J, "J", m, n)
        pdot = checks.vector(pdot, "pdot", m)
        self.set_weight(checks.weight(W, n))
        lo, up = checks.bounds(lower, upper, n)
        with np.errstate(over="ignore", invalid="ignore"):  # reported below
            out = self.solve_trusted(J, pdot, -self._inf if lo is None else lo,
                                     self._inf if up is None else up)
        # e.g. |ṗ|/σ beyond 1e308: the unbounded answer overflows before the bounds act
        checks.finite_result(out.qdot, "solve_velocity_qp")
        return out

    def solve_trusted(self, J: Array, pdot: Array, lo: Array, up: Array) -> VelocityResult:
        """``solve`` of ``J``, ``pdot`` within ``lo`` <= qdot <= ``up`` without
        validation, with the W of the last ``set_weight`` (hot path)."""
        import time

        t0 = time.perf_counter()
        out = self.solve_level(J, pdot, lo, up)
        x, message = out.x, out.message
        if out.status == LEAST_SQUARES and out.Z.shape[1]:
            # the W-smallest of the minimisers
            tie = self._levels.w_min(x, out.Z, lo, up, out.sigma_gap)
            x = tie.x
            message = "; ".join(s for s in (message, tie.message) if s)
        return VelocityResult(x, out.status, out.alpha, out.solver, time.perf_counter() - t0,
                              message, J, pdot, lo, up, out.recovered_from)

    # -- the level itself ----------------------------------------------------------------
    def solve_level(self, J: Array, p: Array, lo: Array, up: Array,
                    start: Array | None = None) -> Level0:
        """Steps 1-3 of the module doc for ``J`` qdot = ``p`` within ``lo`` <= qdot <=
        ``up``; the tie-break of step 3 is left to the caller.
        ``start`` is where the least-squares stage starts instead of clip(0) (a point
        that satisfies inequality rows that clip(0) does not)."""
        self._start = start
        Z0 = self.Z0
        dec = decompose(J @ Z0, self.rank_tol)
        r = dec.rank
        Z = Z0 @ dec.Vt[r:].T
        p_norm = float(np.sqrt(p @ p))
        gain = request_gain(dec.s, p_norm, self.step_damping, dec.fro2)
        if gain is not None:  # near a singularity: ask only for what one step delivers
            k = dec.s.size
            coef = dec.Vt[:k].T @ (gain * (dec.U[:, :k].T @ p))
            x_p = Z0 @ coef
            achieved = J @ x_p
            achieved_norm = float(np.sqrt(achieved @ achieved))
        else:
            coef = dec.Vt[:r].T @ ((dec.U[:, :r].T @ p) / dec.s[:r])
            x_p = Z0 @ coef
            achieved_norm = p_norm
            if float(np.linalg.norm(J @ x_p - p)) > RANGE_TOL * max(
                    1.0, float(np.abs(p).max(initial=0.0))):  # ṗ outside the range of J
                return self._gap(self._least_squares(J, p, lo, up), dec)
        if self._qp.shortcut(x_p, lo, up):
            out = Level0(x_p, Z, OPTIMAL, 1.0, "closed form")
        else:
            y2 = float(coef @ coef)  # ‖x_p‖²_W
            out = None
            if y2 > 0:
                # (an overflowing ‖x_p‖ is left unscaled: it is reported below)
                eps = self._eps(y2, p_norm, achieved_norm)
                # (step damping's larger ε prices joint speed on purpose: kept as it is)
                out = self._scaled(x_p, Z, eps, lo, up,
                                   float(np.sqrt(y2)) if np.isfinite(y2) else 1.0,
                                   retry=eps == ALPHA_EPS / y2)
            if out is None or (self.step_damping > 0 and out.alpha < ALPHA_BLEND):
                out = self._blend(out, J, p, lo, up)
        if gain is not None and out.status in (OPTIMAL, SCALED):
            out.status = SINGULAR
            out.message = "; ".join(m for m in (
                "ṗ damped along near-singular directions (eq. 3-38)", out.message) if m)
        return self._gap(out, dec)

    @staticmethod
    def _gap(out: Level0, dec: Decomposition) -> Level0:
        """Record the level's smallest kept singular value (see qpik.singular.freeze)."""
        out.sigma_gap = float(dec.s[dec.rank - 1]) if dec.rank else float("inf")
        return out

    def _eps(self, y2: float, p_norm: float, achieved_norm: float) -> float:
        """ε of the α-QP: ALPHA_EPS/‖x_p‖²_W, or with step damping at least
        ALPHA_EPS_DAMPED·λ₀²/‖J x_p‖², which prices joint speed against task speed as the
        damped inverse does (λ₀² = h‖ṗ‖): where bounds make the movable joints nearly
        singular, α then stops growing instead of buying a little task speed with full
        joint speed. The factor keeps the null-space part u from jumping between the
        vertices of a nearly degenerate feasible polygon (α within a few % at each) from
        one step to the next: with a 6-row level 0 at an unreachable target, 49-130 steps
        of flips at factor 1, 0-3 at 10."""
        eps = ALPHA_EPS / y2
        if self.step_damping > 0 and achieved_norm > 0:
            eps = max(eps, ALPHA_EPS_DAMPED * self.step_damping * p_norm
                      / (achieved_norm * achieved_norm))
        return eps

    def _blend(self, scaled: Level0 | None, J: Array, p: Array, lo: Array,
               up: Array) -> Level0:
        """Below α = ALPHA_BLEND the straight line of ṗ is all but blocked: the step
        moves from the scaled answer to the bounded least-squares one, in proportion
        (w = α/ALPHA_BLEND), so that the command does not jump between them and the
        arm keeps descending ‖e‖ along the directions still open."""
        ls = self._least_squares(J, p, lo, up)
        if scaled is None:
            return ls
        if ls.status == FAILED:
            return scaled
        w = scaled.alpha / ALPHA_BLEND
        x = fast_clip(w * scaled.x + (1.0 - w) * ls.x, lo, up)
        norm2 = float(p @ p)
        alpha = float(min(max((J @ x) @ p / norm2, 0.0), 1.0))
        return Level0(x, ls.Z, LEAST_SQUARES, alpha, ls.solver,
                      f"ṗ's direction is nearly blocked (α = {scaled.alpha:.3g}): "
                      f"{1.0 - w:.3g} of the step from bounded least squares",
                      ls.recovered_from or scaled.recovered_from)

    def _scaled(self, x_p: Array, Z: Array, eps: float, lo: Array, up: Array,
                scale: float = 1.0, retry: bool = True) -> Level0 | None:
        """Steps 2 and 3 in one QP: the largest feasible α <= 1 and the W-smallest qdot at
        it (α = 1: the optimum of step 2); None if no α > ALPHA_MIN is feasible.

        The null-space part is u = scale·v with scale = ‖x_p‖_W, so that the QP's
        variables are of one size (its Hessian ε·scale² next to 1 instead of ε next to 1,
        ε ~ 1/‖x_p‖²: a tiny ṗ made it ill-conditioned to 1e20). With ``retry``, an
        answer short of full speed whose ε‖u‖² exceeds ALPHA_REG_SHARE is solved again
        at a smaller ε (a box pinning all but one joint: α 0.9986 where 1 was feasible)."""
        d = Z.shape[1]
        C = np.hstack([Z * scale, x_p[:, None]])
        lb = np.concatenate([np.full(d, -np.inf), [0.0]])
        ub = np.concatenate([np.full(d, np.inf), [1.0]])
        try:
            z, name = self._alpha_qp(eps * scale * scale, C, lo, up, lb, ub)
        except SolverError:
            return None
        share = eps * scale * scale * float(z[:d] @ z[:d])
        if retry and z[d] < 1.0 - ALPHA_TOL and share > ALPHA_REG_SHARE:
            try:
                z2, name2 = self._alpha_qp(eps * scale * scale * ALPHA_EPS_RETRY, C, lo, up,
                                           lb, ub)
            except SolverError:
                pass  # keep the first answer: feasible, at most a little slow
            else:
                if z2[d] >= z[d]:  # (as exact arithmetic has it; an inexact backend may not)
                    z, name = z2, name2
        alpha = float(z[d])
        if alpha <= ALPHA_MIN:
            return None
        recovered = self._qp.recovered_from
        u = scale * z[:d]
        if alpha >= 1.0 - ALPHA_TOL:
            alpha = 1.0
        if not self._qp.exact(name) and d:
            # A first-order or interior-point answer resolves α only to its tolerance and
            # the ε-weighted W-norm hardly at all: an α within INEXACT_ALPHA_TOL of 1 is
            # tried at full speed, and ‖u‖² is minimised at the α kept, on its own.
            for a in ((1.0, alpha) if alpha >= 1.0 - INEXACT_ALPHA_TOL else (alpha,)):
                try:
                    u, name = self._qp.solve(np.eye(d), np.zeros(d), Z, a * x_p, lo, up,
                                             hold=False)
                    alpha = a
                    break
                except SolverError:
                    continue  # keep the α-QP's feasible answer
        status = OPTIMAL if alpha == 1.0 else SCALED
        message = "" if status == OPTIMAL else (
            f"ṗ scaled to {alpha:.6g} of its speed to fit the bounds")
        return Level0(fast_clip(alpha * x_p + Z @ u, lo, up), Z, status, alpha, name,
                      message, recovered)

    def _alpha_qp(self, eps_v: float, C: Array, lo: Array, up: Array, lb: Array,
                  ub: Array) -> tuple[Array, str]:
        """min ½(α − 2)² + ½ε_v‖v‖² s.t. lo <= C (v, α) <= up, lb <= (v, α) <= ub."""
        d = C.shape[1] - 1
        H = np.diag(np.concatenate([np.full(d, eps_v), [1.0]]))
        g = np.zeros(d + 1)
        g[d] = -2.0
        return self._qp.solve(H, g, C, np.zeros(self.n), lo, up, lb, ub, hold=False)

    def _least_squares(self, J: Array, p: Array, lo: Array, up: Array) -> Level0:
        """Step 3, first stage: the smallest residual from x̄ = clip(0) over the whole space."""
        start = fast_clip(np.zeros(self.n), lo, up) if self._start is None else self._start
        step: Step = self._levels.least_squares(J, p, start, self.Z0, lo, up)
        if step.status == FAILED:
            return Level0(start, step.Z, FAILED, 0.0, step.solver, step.message)
        achieved = J @ step.x
        norm2 = float(p @ p)
        alpha = float(min(max(achieved @ p / norm2, 0.0), 1.0)) if norm2 > 0 else 0.0
        return Level0(step.x, step.Z, LEAST_SQUARES, alpha, step.solver,
                      "ṗ is not achievable inside the bounds: bounded least squares",
                      self._qp.recovered_from)


def max_feasible_alpha(J: Array, pdot: Array, lo: Array, up: Array) -> float | None:
    """max α in [0, 1] s.t. J qdot = α ṗ, lo <= qdot <= up (LP, HiGHS); None if infeasible.

    An independent check of the α-QP (tests), not used by the solver.
    """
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
    """One-shot form of :class:`VelocityQP` (eq. 3-43 with bounds): ``J`` qdot = ``pdot``
    minimising qdotᵀ ``W`` qdot within ``lower`` <= qdot <= ``upper``, by ``solver``
    (then each of ``fallback``); see the module doc. Returns a :class:`VelocityResult`."""
    J = checks.matrix(J, "J")
    return VelocityQP(J.shape[1], J.shape[0], solver, fallback, **options).solve(
        J, pdot, W, lower, upper)

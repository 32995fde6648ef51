"""One priority level at a time, in the null space of the levels above it.

Every step of the hierarchy works on x = x̄ + Z c, where x̄ satisfies each higher level
at the value it achieved and the columns of Z span the directions that leave those
levels unchanged. Holding the higher levels is therefore exact by construction: no
equality constraint is left for a solver to find inconsistent in floating point, only
the bounds lo <= x̄ + Z c <= up, for which c = 0 is feasible (x̄ lies in the box).

Z is W-orthonormal (Zᵀ W Z = I): the whitened coordinates of eq. 3-49, in which
‖x‖²_W = ‖c‖² along Z and every projector is orthogonal. The full space is Z₀ = L⁻ᵀ with
W = L Lᵀ.

A least-squares level min ‖J x − ṗ‖² is solved from the SVD A = J Z = U S Vᵀ: in the
rotated coordinates c = Vᵀ u its Hessian is diagonal, s_i² + μ on the range of A and μ
on its null space (a floor μ relative to ‖A‖²_F that makes the QP strictly convex and
lets the null-space part be decided by the levels below), and its gradient is exactly
zero on the null space. Without active bounds the step is c_i = s_i (Uᵀr)_i / (s_i² + μ);
with bounds it is a QP with 2n rows and no equality. The next level works in Z V₀, the
part of Z that A does not see (eqs. 3-41, 3-42).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from .backends import SolverChain, available_solvers
from .checks import Array, fast_clip
from .errors import SolverError
from .singular import GAMMA_SKIP, curved_damping, in_stop_band, room_share, step_freeze, stop_ramp

#: Exact active-set backends that take over a QP when the chosen backend fails on it.
RECOVERY_SOLVERS = ("daqp", "quadprog")
#: The rows lo − x̄ <= B c <= up − x̄ are relaxed by RELAX·max(1, |bound|) and the answer
#: clipped back: x̄ often sits on several bounds at once, more of them than the level has
#: directions (a degenerate vertex), on which active-set solvers report "inconsistent
#: constraints" for a problem that c = 0 satisfies.
RELAX = 1e-12
#: Weight of the null-space block of a least-squares level's QP, relative to ‖A‖²_F. The
#: level's objective does not depend on those directions (the levels below decide them);
#: the weight only makes the QP strictly convex where bounds couple them with the range.
#: Much smaller and the QP is so ill-conditioned that a 1e-14 change of J moves qdot by
#: 1e-9; at 1e-6 the level's residual is optimal to ~1e-6 relative where bounds couple.
NULL_WEIGHT = 1e-6
#: A level's curved rows (:func:`qpik.singular.curved_damping`): their indices and their
#: largest weight, or None for every row at weight 1.
Curved = tuple[Array, float] | None
#: Weight of the joint motion against the rows' violation where inequality rows do not
#: hold at x̄ (:meth:`LevelSolver.inequality`): the violation first, then the least motion.
INEQUALITY_MOTION_WEIGHT = 1e-6
#: An inequality row holds when G x <= h + ROW_SLACK·max(1, |h|) (the QP's relaxation).
ROW_SLACK = 1e-9
#: A level's rows projected into what the levels above leave free, A = J Z, count as zero
#: where ‖A‖_F <= PROJECTED_ZERO·‖J‖_F·‖Z‖_F: what is left there is the rounding of the
#: projection (a task the levels above imply, a mechanism at a dead point), which the
#: rank test relative to ‖A‖ itself would keep as a direction of σ ~ 1e-17, and whose
#: freeze stopped every level below.
PROJECTED_ZERO = 1e-12
#: A level's request r = ṗ − J x̄ is met where ‖r‖ <= REQUEST_MET_TOL·max(1, ‖ṗ‖∞) (the
#: range test of qp.RANGE_TOL).
REQUEST_MET_TOL = 1e-9


def curved_part(A: Array, r: Array, curved: Curved) -> tuple[Array, Array, float]:
    """(A_c, r_c, ω): a level's curved rows and their largest weight."""
    if curved is None:
        return A, r, 1.0
    return A[curved[0]], r[curved[0]], curved[1]


def projected_zero(fro2: float, J: Array, Z: Array) -> bool:
    """Whether A = J Z, of squared norm ``fro2``, is zero but for rounding (PROJECTED_ZERO)."""
    return fro2 <= PROJECTED_ZERO * PROJECTED_ZERO * float(np.vdot(J, J)) * float(np.vdot(Z, Z))


def singular_point(J: Array, r: Array, p: Array, curved: Curved = None) -> bool:
    """A level with nothing left to act on (A = J Z zero) whose curved rows (``curved``:
    :meth:`LevelSolver.unconstrained`; None: every row) do move (J ≠ 0) and whose request
    r on them is not met sits at a singular configuration of those rows within the
    levels above (a four-bar at its dead point, the target beyond its reach): there its
    smallest σ is 0 for the freeze of the levels below (:func:`qpik.singular.freeze`),
    which would otherwise push the mechanism through the dead point for one step at each
    return to it. A level the levels above imply and meet (r = 0) is not one, nor one of
    joint-space rows (a posture: no second-order term, no dead point)."""
    if curved is not None:
        rows = curved[0]
        J, r, p = J[rows], r[rows], p[rows]
    tol = REQUEST_MET_TOL * max(1.0, float(np.abs(p).max(initial=0.0)))
    return bool(J.any()) and float(np.sqrt(r @ r)) > tol


def full_space(W: Array | None, n: int) -> Array:
    """Z₀ = L⁻ᵀ (W = L Lᵀ): a W-orthonormal basis of the whole joint space."""
    if W is None:
        return np.eye(n)
    if W.ndim == 1:
        return np.diag(1.0 / np.sqrt(W))
    L = np.linalg.cholesky(W)
    return scipy.linalg.solve_triangular(L.T, np.eye(n), lower=False)


@dataclass
class Decomposition:
    """The SVD of A = J Z with its numerical rank (σ > rank_tol·‖A‖_F)."""

    U: Array
    s: Array
    Vt: Array
    rank: int
    fro2: float


def decompose(A: Array, rank_tol: float) -> Decomposition:
    U, s, Vt = np.linalg.svd(A, full_matrices=True)
    fro2 = float(s @ s)
    rank = int(np.count_nonzero(s > rank_tol * np.sqrt(fro2))) if fro2 > 0 else 0
    return Decomposition(U, s, Vt, rank, fro2)


def inside(x: Array, lo: Array, up: Array) -> bool:
    return bool((x >= lo).all() and (x <= up).all())


@dataclass
class Step:
    """A level's outcome: the new point, the directions left for the levels below, and
    whether its QP was solved ("optimal") or the level kept x̄ ("failed": its backends
    all failed; the higher levels' answer stands)."""

    x: Array
    Z: Array
    status: str
    solver: str
    message: str = ""
    #: The smallest singular value kept by this level and those above it.
    sigma_gap: float = float("inf")


@dataclass
class Unconstrained:
    """A least-squares level's step without bounds: the point x̄ + B c, the directions
    left for the levels below, the QP data (B, diag H, g) for when the point leaves the
    bounds (None when the level cannot move anything), whether the request was damped
    near a singularity, the norm of the level's request r = ṗ − J x̄ and the smallest
    singular value the level kept."""

    x: Array
    Z: Array
    qp: tuple[Array, Array, Array] | None
    damped: bool = False
    r_norm: float = 0.0
    sigma_min: float = float("inf")
    #: ρ of :func:`qpik.singular.curved_damping` that the step paid, and r itself.
    rho: float = 0.0
    r: Array | None = None


class SubspaceQP:
    """min ½cᵀHc + gᵀc  s.t.  lo − x̄ <= B c <= up − x̄  (n rows, d variables),
    and G (x̄ + B c) <= h for the inequality rows in ``rows`` (None: none), which the
    cascade sets for each step (collision avoidance, :mod:`qpik.collision`).

    One solver chain per number of variables d and of rows, created on first use: the
    chosen backend, the caller's fallbacks, then the exact active-set backends.
    """

    def __init__(self, n: int, solver: str | None = None, fallback: Sequence[str] = (),
                 options: dict[str, Any] | None = None, direct: bool = True) -> None:
        self.n = n
        self.solver, self.fallback = solver, tuple(fallback)
        self.options = options or {}
        self.direct = direct
        #: False: every step goes through its QP, even where the closed form is inside
        #: the bounds (a check of the QP path against the closed form; Hierarchy()).
        self.closed_form = True
        from .backends import available_solvers as have

        for name in (solver, *self.fallback):
            if name is not None and name not in have():
                raise ValueError(f"solver {name!r} is not available here; available: {have()}")
        self._chains: dict[tuple[int, bool, int], SolverChain] = {}
        self.recovered_from = ""
        self.rows: tuple[Array, Array] | None = None

    def chain(self, d: int, box: bool = False, k: int | None = None) -> SolverChain:
        k = self.n if k is None else k
        key = (d, box, k)
        chain = self._chains.get(key)
        if chain is None:
            name = self.solver
            extra = [s for s in RECOVERY_SOLVERS if s != name and s not in self.fallback
                     and s in available_solvers()]
            chain = self._chains[key] = SolverChain(self.solver, [*self.fallback, *extra],
                                                    d, k, box, self.options, self.direct)
        return chain

    def inside(self, x: Array, lo: Array, up: Array) -> bool:
        """Whether x is within the bounds and the inequality rows."""
        if not inside(x, lo, up):
            return False
        if self.rows is None:
            return True
        G, h = self.rows
        return bool((G @ x <= h + ROW_SLACK * np.maximum(1.0, np.abs(h))).all())

    def shortcut(self, x: Array, lo: Array, up: Array) -> bool:
        """Whether the closed-form point x stands: inside the bounds and the rows, and
        the closed form not turned off."""
        return self.closed_form and self.inside(x, lo, up)

    def exact(self, name: str) -> bool:
        """Whether the backend called ``name`` is an exact (active-set) one."""
        return any(b.exact for c in self._chains.values() for b in c.backends
                   if b.name == name)

    def solve(self, H: Array, g: Array, B: Array, x: Array, lo: Array, up: Array,
              lb: Array | None = None, ub: Array | None = None,
              inequality_rows: int = 0, hold: bool = True) -> tuple[Array, str]:
        """(c, backend name), or SolverError when every backend failed. The last
        ``inequality_rows`` rows of B are inequality rows (upper bounds only), held where
        x̄ is if it violates them a little (``hold``: x̄ is the cascade's point, not an
        origin of the QP's own, as the α-QP's 0)."""
        if self.rows is not None:  # the inequality rows join the bounds' rows
            G, h = self.rows
            B, x = np.vstack([B, G @ B]), np.concatenate([x, G @ x])
            lo, up = np.concatenate([lo, np.full(h.size, -np.inf)]), np.concatenate([up, h])
            inequality_rows += h.size
        chain = self.chain(B.shape[1], lb is not None, B.shape[0])
        with np.errstate(invalid="ignore", divide="ignore"):  # ±inf bounds stay infinite
            slack_lo = RELAX * np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, 0.0)))
            slack_up = RELAX * np.maximum(1.0, np.abs(np.where(np.isfinite(up), up, 0.0)))
            if inequality_rows and hold:
                # An inequality row that x̄ already violates a little (the levels above
                # left it on the row, then clipped it into the box; `inside` accepts up
                # to ROW_SLACK) is held where x̄ is, not pulled back: c = 0 stays
                # feasible (else the QP is degenerate and its backends part ways).
                k = slice(up.size - inequality_rows, None)
                slack_up[k] += np.maximum(x[k] - up[k], 0.0)
            # Rows of unit norm: a solver's tolerance then means the same on every row (a
            # row with tiny coefficients would otherwise allow a large step along it).
            # A zero row (a joint this level cannot move) constrains nothing.
            norm = np.sqrt(np.einsum("ij,ij->i", B, B))
            zero = norm == 0.0
            scale = np.where(zero, 1.0, norm)
            l = np.where(zero, -np.inf, (lo - slack_lo - x) / scale)
            u = np.where(zero, np.inf, (up + slack_up - x) / scale)
        c, name, _ = chain.solve(H, g, B / scale[:, None], l, u, lb, ub)
        self.recovered_from = chain.recovered_from
        return c, name


class LevelSolver:
    """The two kinds of step the cascade takes: a least-squares level and the final
    W-norm tie-break. ``regularization`` is μ/‖A‖²_F; ``tikhonov`` > 0 replaces the
    floor by a damping toward qdot = 0, min ‖J x − ṗ‖² + tikhonov·‖x‖²_W (pink's and
    mink's damping); ``step_damping`` is the h of :mod:`qpik.singular`."""

    def __init__(self, n: int, W: Array | None, qp: SubspaceQP, regularization: float,
                 rank_tol: float, tikhonov: float, step_damping: float = 0.0) -> None:
        self.n = n
        self.Wm = np.eye(n) if W is None else (np.diag(W) if W.ndim == 1 else W)
        self.qp = qp
        self.regularization, self.rank_tol, self.tikhonov = regularization, rank_tol, tikhonov
        self.step_damping = step_damping

    def unconstrained(self, J: Array, p: Array, x: Array, Z: Array,
                      curved: Curved = None, rho_min: float = 0.0) -> Unconstrained:
        """The level's step without bounds (see :class:`Unconstrained`).

        With step damping (h > 0) the level is the damped least-squares problem
        min ‖A c − r‖² + ρ‖c‖², ρ of :func:`qpik.singular.curved_damping` (``curved``:
        the rows it reads, None: every row at weight 1), with and without active bounds
        alike: near a singularity of those rows the level then prices joint speed against
        task speed instead of chasing a little residual at full speed, and where no
        feasible direction reduces its residual it asks for no motion; elsewhere ρ = 0.
        ``rho_min``: a ρ the caller found for the joints the bounds leave free
        (:meth:`least_squares`); the larger of the two is paid."""
        A = J @ Z
        dec = decompose(A, self.rank_tol)
        rank = dec.rank
        if rank == 0 or projected_zero(dec.fro2, J, Z):  # A = 0: nothing to move
            r = p - J @ x
            stuck = singular_point(J, r, p, curved)
            return Unconstrained(x, Z, None, stuck and self.step_damping > 0,
                                 float(np.sqrt(r @ r)), 0.0 if stuck else float("inf"))
        d = Z.shape[1]
        B = Z @ dec.Vt.T
        mu = self.tikhonov if self.tikhonov > 0 else self.regularization * dec.fro2
        r = p - J @ x
        r_norm = float(np.sqrt(r @ r))
        rho = max(rho_min, curved_damping(*curved_part(A, r, curved), self.step_damping,
                                          self.rank_tol))
        # ρ on every direction, the null space's too: where bounds couple the two, a
        # joint motion costs the same whichever part of Z it comes from.
        h = np.full(d, (self.tikhonov if self.tikhonov > 0 else NULL_WEIGHT * dec.fro2) + rho)
        s = dec.s[:rank]
        h[:rank] = s ** 2 + mu + rho
        b = dec.U[:, :rank].T @ r
        damped = False
        if self.step_damping > 0:
            damped = rho > 0.0 or in_stop_band(float(s[-1]), dec.fro2)
            if damped:
                b = b * stop_ramp(s, dec.fro2)
        g = np.zeros(d)
        g[:rank] = -s * b
        if self.tikhonov > 0:  # BᵀWB = I: the damping pulls x̄ + B c toward 0
            g += self.tikhonov * (B.T @ (self.Wm @ x))
        return Unconstrained(x - B @ (g / h), B[:, rank:], (B, h, g), damped, r_norm,
                             float(s[-1]), rho, r)

    def least_squares(self, J: Array, p: Array, x: Array, Z: Array, lo: Array,
                      up: Array, sigma_gap: float = float("inf"), curved: Curved = None
                      ) -> Step:
        """min ‖J x − ṗ‖² over x̄ + Z c within the bounds (J, ṗ row-weighted); status
        "singular" when the request was damped (:mod:`qpik.singular`). ``sigma_gap`` is
        the smallest singular value kept by the levels above: near their singularities
        the step is shortened (:func:`qpik.singular.freeze`)."""
        step = self.unconstrained(J, p, x, Z, curved)
        gap = min(sigma_gap, step.sigma_min)
        if step.qp is None:
            return Step(x, Z, "singular" if step.damped else "optimal", "none", sigma_gap=gap)
        status = "singular" if step.damped else "optimal"
        gamma = step_freeze(sigma_gap, step.r_norm, self.step_damping, Z, x, lo, up)
        if gamma < GAMMA_SKIP:  # frozen: the higher levels' answer stands
            return Step(x, step.Z, status, "none", sigma_gap=gap)
        inside = self.qp.shortcut(step.x, lo, up)
        if not inside and self.step_damping > 0 and self.tikhonov == 0 and (
                curved is None or curved[0].size):
            # The step leaves the bounds: where the joints they leave free are near a
            # singularity that the whole level's rows hide (an arm whose shoulder sits at
            # its limit, its elbow stretched), damp for those (qpik.singular.room_share).
            share = room_share(x, step.x, lo, up)
            rho = curved_damping(*curved_part(J @ (share[:, None] * Z), step.r, curved),
                                 self.step_damping, self.rank_tol)
            if rho > step.rho:
                step = self.unconstrained(J, p, x, Z, curved, rho)
                status = "singular"
                inside = self.qp.shortcut(step.x, lo, up)
        if inside:
            return Step(x + gamma * (step.x - x), step.Z, status, "closed form",
                        sigma_gap=gap)
        B, h, g = step.qp
        try:
            c, name = self.qp.solve(np.diag(h), g, B, x, lo, up)
        except SolverError as exc:
            return Step(x, step.Z, "failed", exc.solver, f"level kept the higher levels' "
                        f"answer: {exc}", gap)
        # x̄ and x̄ + B c both lie in the box, so does every point between them
        return Step(fast_clip(x + gamma * (B @ c), lo, up), step.Z, status, name,
                    _recovered(self.qp), gap)

    def inequality(self, G: Array, h: Array, x: Array, Z: Array, lo: Array, up: Array
                   ) -> tuple[Array, Array, str, str]:
        """Make the rows G x <= h hold from here down, as well as the levels above and the
        bounds allow: (the new point, the rows' right-hand side from now on, status,
        backend). Where x̄ satisfies them they are kept as they are (status "optimal").
        Otherwise the point moves within x̄ + Z c, lexicographically: the violation first,
        then the least motion. Where some c makes the rows hold, the least such motion
        min ‖c‖² s.t. G (x̄ + Z c) <= h (status "optimal": a moving obstacle nearer than
        d_s pushes the arm back to d_s); else the smallest violation
        min ‖w‖² + ε‖c‖² s.t. G (x̄ + Z c) − w <= h, and the rows are kept at the
        violation reached, h + w* (status "relaxed": the levels above and the bounds do
        not let them hold)."""
        viol = G @ x - h
        tol = ROW_SLACK * np.maximum(1.0, np.abs(h))
        # Any violation, however small, is pushed back: the push is then continuous in x̄
        # (it vanishes with the violation), where a threshold would make it jump by the
        # threshold's size between two nearly equal steps.
        if (viol <= 0.0).all():
            return x, h, "optimal", "none"
        d, m = Z.shape[1], h.size
        higher = self.qp.rows
        held = 0 if higher is None else higher[1].size
        # rows: the bounds on x̄ + Z c, the own rows, then the higher rows (last: held
        # where x̄ is, SubspaceQP.solve); this QP stacks them itself
        Bs, xs = [Z, G @ Z], [x, G @ x]
        los, ups = [lo, np.full(m, -np.inf)], [up, h]
        if higher is not None:
            Gh, hh = higher
            Bs.append(Gh @ Z)
            xs.append(Gh @ x)
            los.append(np.full(held, -np.inf))
            ups.append(hh)
        B, xb = np.vstack(Bs), np.concatenate(xs)
        lb, ub = np.concatenate(los), np.concatenate(ups)
        try:
            self.qp.rows = None
            try:
                z, name = self.qp.solve(np.eye(d), np.zeros(d), B, xb, lb, ub,
                                        inequality_rows=held)
            except SolverError:  # no motion makes them hold: the smallest violation
                slack = np.zeros((B.shape[0], m))
                slack[self.n:self.n + m] = -np.eye(m)
                H = np.diag(np.concatenate([np.full(d, INEQUALITY_MOTION_WEIGHT),
                                            np.ones(m)]))
                z, name = self.qp.solve(H, np.zeros(d + m), np.hstack([B, slack]), xb, lb,
                                        ub, inequality_rows=held)
        except SolverError as exc:
            return x, np.maximum(h, viol + h), "failed", exc.solver
        finally:
            self.qp.rows = higher
        x_new = fast_clip(x + Z @ z[:d], lo, up)
        reached = G @ x_new
        status = "relaxed" if (reached - h > tol).any() else "optimal"
        return x_new, np.maximum(h, reached), status, name

    def w_min(self, x: Array, Z: Array, lo: Array, up: Array,
              sigma_gap: float = float("inf")) -> Step:
        """The W-smallest point of x̄ + Z c within the bounds: eq. 3-49's choice among
        the lexicographic optima (Hessian I: Z is W-orthonormal), shortened near the
        singularities of the levels above (:func:`qpik.singular.freeze`)."""
        d = Z.shape[1]
        g = Z.T @ (self.Wm @ x)
        gamma = step_freeze(sigma_gap, float(np.sqrt(g @ g)), self.step_damping, Z, x, lo, up)
        if gamma < GAMMA_SKIP:
            return Step(x, Z[:, :0], "optimal", "none")
        x_new = x - Z @ g
        if self.qp.shortcut(x_new, lo, up):
            return Step(x + gamma * (x_new - x), Z[:, :0], "optimal", "closed form")
        try:
            c, name = self.qp.solve(np.eye(d), g, Z, x, lo, up)
        except SolverError as exc:
            return Step(x, Z[:, :0], "failed", exc.solver, f"tie-break: {exc}")
        return Step(fast_clip(x + gamma * (Z @ c), lo, up), Z[:, :0], "optimal", name,
                    _recovered(self.qp))


def _recovered(qp: SubspaceQP) -> str:
    return f"recovered from {qp.recovered_from}" if qp.recovered_from else ""

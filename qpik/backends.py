"""QP backends for  min ½xᵀHx + gᵀx  s.t.  l <= C x <= u,  lb <= x <= ub.

qpik states every QP with inequalities only: the higher priority levels are eliminated
by working in their null space (:mod:`qpik.subspace`), so no backend ever sees an
equality that is consistent in exact arithmetic and inconsistent in floating point.
Rows C are dense; the box lb <= x <= ub is optional and reaches the solver as its own
simple bounds where it has them.

daqp, quadprog, osqp and proxqp are called directly and keep their buffers (osqp and
proxqp keep a persistent solver that is only updated between calls); any other solver
qpsolvers knows goes through qpsolvers. Tolerances and iteration limits are set
deliberately (see ``DEFAULT_SETTINGS``): every backend call is bounded.
"""

from __future__ import annotations

import abc
import functools
import inspect
import time
import warnings
from collections.abc import Sequence
from ctypes import c_int
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.optimize
import scipy.sparse

from .checks import Array
from .errors import SolverError

#: Settings passed to each backend unless overridden by the caller's options. Iteration
#: limits bound every call (ProxQP's inner loop included).
DEFAULT_SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 40000,
             "polish_refine_iter": 10, "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12,
             "verbose": False, "time_limit": 1.0},
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0, "max_iter": 300, "max_iter_in": 100},
    "daqp": {"primal_tol": 1e-10, "dual_tol": 1e-10, "iter_limit": 2000},
    "quadprog": {},
    "clarabel": {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11,
                 "tol_ktratio": 1e-9, "verbose": False, "max_iter": 200, "time_limit": 1.0},
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12, "verbose": False, "max_iter": 250},
}

#: Relative feasibility tolerance for the answers of inexact (first-order, interior-point)
#: backends; a larger violation counts as a failure of that backend.
FEASIBILITY_TOL = 1e-6

_BIG = 1e20  # stands for infinity where a solver wants finite numbers


def available_solvers() -> list[str]:
    """QP backends usable here (installed and known to qpsolvers), fastest first."""
    order = ["daqp", "quadprog", "proxqp", "osqp", "clarabel", "piqp"]
    have = set(qpsolvers.available_solvers)
    return [s for s in order if s in have] + sorted(have - set(order))


@functools.cache
def backend_options(name: str) -> tuple[str, ...] | None:
    """The settings a backend accepts, read from the installed solver itself (for the
    error on a misspelt option); None where they cannot be told (then not checked)."""
    def public(obj: Any) -> tuple[str, ...]:
        return tuple(sorted(k for k in dir(obj) if not k.startswith("_") and k != "default"))

    try:
        if name == "quadprog":
            return ()
        if name == "daqp":
            import daqp

            problem = {"H", "f", "A", "bupper", "blower", "sense", "break_points", "is_avi",
                       "primal_start", "dual_start"}
            return tuple(sorted(k for k in inspect.signature(daqp.solve).parameters
                                if k not in problem))
        if name == "osqp":
            import osqp
            import scipy.sparse as sp

            solver = osqp.OSQP()
            one = sp.csc_matrix(np.eye(1))
            solver.setup(one, np.zeros(1), one, -np.ones(1), np.ones(1), verbose=False)
            return public(solver.settings)
        if name == "proxqp":
            from proxsuite import proxqp

            return public(proxqp.Settings())
        if name == "clarabel":
            import clarabel

            return public(clarabel.DefaultSettings())
        if name == "piqp":
            import piqp

            return public(piqp.DenseSolver().settings)
    except Exception:  # a solver's API we do not know: do not guess
        return None
    return None


def check_options(solver: str | None, options: dict[str, Any], accepted: Sequence[str],
                  where: str) -> None:
    """Reject keywords that are neither ``accepted`` nor a setting of the backend that
    will run (``solver``, or the fastest available): a misspelt option must not be
    swallowed. TypeError names each unknown keyword, the closest accepted ones and the
    backend's settings."""
    name = solver or default_solver()
    known = backend_options(name)
    if known is None:
        return
    unknown = [k for k in options if k not in accepted and k not in known]
    if not unknown:
        return
    import difflib

    hints = []
    for k in unknown:
        close = difflib.get_close_matches(k, [*accepted, *known], n=2, cutoff=0.6)
        hints.append(f"{k!r}" + (f" (did you mean {' or '.join(map(repr, close))}?)"
                                 if close else ""))
    raise TypeError(f"{where} got unknown keyword(s) {', '.join(hints)}; it takes "
                    f"{sorted(accepted)} and the settings of QP backend {name!r}: "
                    f"{list(known) or 'none'}")


@dataclass
class BackendOutput:
    x: Array | None
    status: str
    solve_time: float


class Backend(abc.ABC):
    """One solver for QPs of fixed size: n variables, k rows, with or without a box."""

    name = "base"
    #: Active-set solvers are exact on their active set: their "solved" needs no re-check.
    exact = False

    def __init__(self, n: int, k: int, box: bool, settings: dict[str, Any]) -> None:
        self.n, self.k, self.box = n, k, box
        self.settings = {**DEFAULT_SETTINGS.get(self.name, {}), **settings}

    def solve(self, H: Array, g: Array, C: Array | None, l: Array | None, u: Array | None,
              lb: Array | None, ub: Array | None) -> BackendOutput:
        t0 = time.perf_counter()
        try:
            x, status = self._solve(H, g, C, l, u, lb, ub)
        except Exception as exc:  # a backend's own exception becomes a status
            x, status = None, f"raised {type(exc).__name__}: {exc}"
        return BackendOutput(x, status, time.perf_counter() - t0)

    @abc.abstractmethod
    def _solve(self, H: Array, g: Array, C: Array | None, l: Array | None,
               u: Array | None, lb: Array | None, ub: Array | None
               ) -> tuple[Array | None, str]:
        """(x or None, status) from the solver; may raise, which becomes a status."""


class DaqpBackend(Backend):
    """DAQP dual active-set solver, called directly: the box is its 'simple bounds'."""

    name = "daqp"
    exact = True

    def __init__(self, n: int, k: int, box: bool, settings: dict[str, Any]) -> None:
        super().__init__(n, k, box, settings)
        import daqp

        self._daqp = daqp
        self._upper = np.full(n + k, np.inf)  # daqp reads ±inf as "no bound"
        self._lower = np.full(n + k, -np.inf)
        self._sense = np.zeros(n + k, dtype=c_int)
        self._A = np.zeros((k, n))
        self.last_flag = 0

    def _solve(self, H, g, C, l, u, lb, ub):
        n = self.n
        if self.box:
            self._upper[:n] = ub
            self._lower[:n] = lb
        if self.k:
            self._A[:] = C
            self._upper[n:] = u
            self._lower[n:] = l
        x, _, flag, _ = self._daqp.solve(H, g, self._A, self._upper, self._lower,
                                         self._sense, **self.settings)
        self.last_flag = flag  # -1: primal infeasible
        return (x, "solved") if flag > 0 else (None, f"exitflag {flag}")


class QuadprogBackend(Backend):
    """Goldfarb–Idnani (quadprog): every finite row and bound as a one-sided row."""

    name = "quadprog"
    exact = True

    def __init__(self, n: int, k: int, box: bool, settings: dict[str, Any]) -> None:
        super().__init__(n, k, box, settings)
        import quadprog

        self._qp = quadprog
        eye = np.eye(n)
        blocks = [np.zeros((n, k)), np.zeros((n, k))]
        if box:
            blocks += [eye, -eye]
        self._Ct = np.hstack(blocks)
        self._rhs = np.zeros(self._Ct.shape[1])

    def _solve(self, H, g, C, l, u, lb, ub):
        n, k = self.n, self.k
        if k:
            self._Ct[:, :k] = C.T
            self._Ct[:, k:2 * k] = -C.T
            self._rhs[:k] = l
            self._rhs[k:2 * k] = -u
        if self.box:
            self._rhs[2 * k:2 * k + n] = lb
            self._rhs[2 * k + n:] = -ub
        keep = np.isfinite(self._rhs)
        Ct, rhs = (self._Ct, self._rhs) if keep.all() else (self._Ct[:, keep], self._rhs[keep])
        x = self._qp.solve_qp(H, -g, Ct, rhs, 0)[0]
        return x, "solved"


class OsqpBackend(Backend):
    """A persistent OSQP: set up once, then only its vectors and matrix values change."""

    name = "osqp"

    def __init__(self, n: int, k: int, box: bool, settings: dict[str, Any]) -> None:
        super().__init__(n, k, box, settings)
        import osqp
        import scipy.sparse as sp

        self._osqp = osqp
        self._solver: Any = None
        iu = np.triu_indices(n)
        # CSC order of the dense upper triangle: column by column.
        order = np.lexsort((iu[0], iu[1]))
        self._P_rows, self._P_cols = iu[0][order], iu[1][order]
        self._P = sp.csc_matrix((np.ones(len(order)), (self._P_rows, self._P_cols)), (n, n))
        pattern = np.vstack([np.ones((k, n))] + ([np.eye(n)] if box else []))
        self._A = sp.csc_matrix(pattern)
        self._A.sort_indices()
        rows = self._A.indices
        cols = np.repeat(np.arange(n), np.diff(self._A.indptr))
        self._row_mask = rows < k
        self._C_rows, self._C_cols = rows[self._row_mask], cols[self._row_mask]
        self._Ax = self._A.data.copy()
        self._l = np.empty(pattern.shape[0])
        self._u = np.empty(pattern.shape[0])

    def _solve(self, H, g, C, l, u, lb, ub):
        k = self.k
        Px = H[self._P_rows, self._P_cols]
        if k:
            self._Ax[self._row_mask] = C[self._C_rows, self._C_cols]
            self._l[:k] = l
            self._u[:k] = u
        if self.box:
            self._l[k:] = lb
            self._u[k:] = ub
        np.clip(self._l, -_BIG, _BIG, out=self._l)
        np.clip(self._u, -_BIG, _BIG, out=self._u)
        if self._solver is None:
            self._P.data[:] = Px
            self._A.data[:] = self._Ax
            self._solver = self._osqp.OSQP()
            self._solver.setup(self._P, g, self._A, self._l, self._u, **self.settings)
        else:
            self._solver.update(q=g, l=self._l, u=self._u, Px=Px, Ax=self._Ax)
        res = self._solver.solve(raise_error=False)  # a failure is a status here
        if res.info.status_val != self._osqp.SolverStatus.OSQP_SOLVED:
            return None, str(res.info.status)
        return res.x.copy(), "solved"  # res.x is overwritten by the next solve


class ProxqpBackend(Backend):
    """A persistent dense ProxQP with native box constraints, updated in place.

    Its initial guess is the equality-constrained one: warm starting from the previous
    result (stale bound multipliers) made ProxQP 0.8 report "solved" at the old point
    after the bounds moved.
    """

    name = "proxqp"

    def __init__(self, n: int, k: int, box: bool, settings: dict[str, Any]) -> None:
        super().__init__(n, k, box, settings)
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._qp = proxqp.dense.QP(n, 0, k, box)
        for key, value in self.settings.items():
            if not hasattr(self._qp.settings, key):
                raise ValueError(f"proxqp has no setting {key!r}")
            setattr(self._qp.settings, key, value)
        self._qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        self._ready = False
        self._C0 = np.zeros((0, n))
        self._e0 = np.zeros(0)

    def _solve(self, H, g, C, l, u, lb, ub):
        C = C if self.k else self._C0
        l = np.clip(l, -_BIG, _BIG) if self.k else self._e0
        u = np.clip(u, -_BIG, _BIG) if self.k else self._e0
        box = (np.clip(lb, -_BIG, _BIG), np.clip(ub, -_BIG, _BIG)) if self.box else (None, None)
        if self._ready:
            self._qp.update(H, g, None, None, C, l, u, *box)
        else:
            self._qp.init(H, g, None, None, C, l, u, *box)
            self._ready = True
        self._qp.solve()
        status = self._qp.results.info.status
        if status != self._proxqp.PROXQP_SOLVED:
            return None, str(status)
        return self._qp.results.x.copy(), "solved"


class QpsolversBackend(Backend):
    """Any solver known to qpsolvers (clarabel, piqp, ...), through its generic API."""

    def __init__(self, n: int, k: int, box: bool, settings: dict[str, Any],
                 name: str = "") -> None:
        self.name = name
        super().__init__(n, k, box, settings)

    def _solve(self, H, g, C, l, u, lb, ub):
        G = h = None
        if self.k:
            up, lo = np.isfinite(u), np.isfinite(l)
            G = np.vstack([C[up], -C[lo]])
            h = np.concatenate([u[up], -l[lo]])
            if not G.shape[0]:
                G = h = None
        if self.name in qpsolvers.sparse_solvers and self.name not in qpsolvers.dense_solvers:
            H = scipy.sparse.csc_matrix(H)
            G = scipy.sparse.csc_matrix(G) if G is not None else None
        problem = qpsolvers.Problem(
            H, g, G=G, h=h,
            lb=np.clip(lb, -_BIG, _BIG) if self.box else None,
            ub=np.clip(ub, -_BIG, _BIG) if self.box else None,
        )
        sol = qpsolvers.solve_problem(problem, solver=self.name, **self.settings)
        if not sol.found or sol.x is None:
            return None, "not found"
        return np.array(sol.x, dtype=float), "solved"  # a fresh, writable copy


# qpsolvers warns when a backend stops short of its tolerance ("Clarabel.rs terminated
# with status AlmostSolved"): every answer's feasibility is checked here and an inexact
# one re-solved, so that is not the user's news. Its other warnings (an unknown setting)
# still are. (A filter installed once: catch_warnings around each solve is not
# thread-safe.)
warnings.filterwarnings("ignore", message=r".* terminated with status", category=UserWarning,
                        module=r"qpsolvers\.")

_DIRECT: dict[str, type[Backend]] = {
    "daqp": DaqpBackend, "quadprog": QuadprogBackend, "osqp": OsqpBackend,
    "proxqp": ProxqpBackend,
}


def make_backend(name: str, n: int, k: int, box: bool, settings: dict[str, Any] | None = None,
                 direct: bool = True) -> Backend:
    """A backend for QPs with n variables, k rows and (if ``box``) simple bounds."""
    if name not in qpsolvers.available_solvers:
        raise ValueError(
            f"solver {name!r} is not available here; available: {available_solvers()}"
        )
    settings = settings or {}
    if direct and name in _DIRECT:
        return _DIRECT[name](n, k, box, settings)
    return QpsolversBackend(n, k, box, settings, name=name)


def default_solver() -> str:
    return available_solvers()[0]


def violation(x: Array, C: Array | None, l: Array | None, u: Array | None,
              lb: Array | None, ub: Array | None) -> float:
    """The largest violation of the rows and the box by x, relative to their scale."""
    worst = 0.0
    parts = []
    if C is not None and C.shape[0]:
        parts.append((C @ x, l, u))
    if lb is not None:
        parts.append((x, lb, ub))
    for v, lo, up in parts:
        with np.errstate(invalid="ignore"):
            scale = np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, 0.0)))
            worst = max(worst, float(np.max((lo - v) / scale, initial=0.0)))
            scale = np.maximum(1.0, np.abs(np.where(np.isfinite(up), up, 0.0)))
            worst = max(worst, float(np.max((v - up) / scale, initial=0.0)))
    return worst


def polish(H: Array, g: Array, C: Array | None, l: Array | None, u: Array | None,
           lb: Array | None, ub: Array | None, x: Array) -> Array | None:
    """The exact optimum on the active set of an approximate answer x, or None.

    First-order and interior-point backends stop at their tolerance (1e-5 of the cost
    here, where active-set ones are exact): the constraints x nearly meets are taken as
    equalities and the KKT system solved; the result is kept only if it is feasible and
    its multipliers have the right signs, i.e. if it is the optimum.
    """
    n = x.size
    rows, rhs = [], []
    parts = [] if C is None or not C.shape[0] else [(C, l, u)]
    if lb is not None:
        parts.append((np.eye(n), lb, ub))
    for M, lo, up in parts:  # every constraint as G x <= h
        for sign, bound in ((-1.0, lo), (1.0, up)):
            fin = np.isfinite(bound)
            rows.append(sign * M[fin])
            rhs.append(sign * bound[fin])
    G = np.vstack(rows) if rows else np.zeros((0, n))
    h = np.concatenate(rhs) if rhs else np.zeros(0)
    scale = np.maximum(1.0, np.abs(h))
    slack = (h - G @ x) / scale
    gscale = max(1.0, float(np.abs(g).max(initial=0.0)))
    for tol in (1e-6, 1e-8, 1e-4):  # which constraints x nearly meets
        active = slack <= tol
        Ga = G[active]
        k = Ga.shape[0]
        K = np.block([[H, Ga.T], [Ga, np.zeros((k, k))]])
        y = np.linalg.lstsq(K, np.concatenate([-g, h[active]]), rcond=None)[0][:n]
        if not np.all(G @ y <= h + 1e-9 * scale):
            continue
        # Optimal if -(H y + g) is a non-negative combination of the active normals (a
        # degenerate vertex has many such combinations: NNLS finds one if any).
        if k:
            _, res = scipy.optimize.nnls(Ga.T, -(H @ y + g))
        else:
            res = float(np.linalg.norm(H @ y + g))
        if res <= 1e-9 * gscale:
            return y
    return None


class SolverChain:
    """A backend and its fallbacks: the first that returns a finite, feasible x wins.

    An inexact backend's answer is checked against the rows and the box (relative
    ``FEASIBILITY_TOL``) and polished to the exact optimum on its active set
    (:func:`polish`); an answer that fails either, or a failed solve, moves on to the
    next backend, and when all fail a :class:`SolverError` names the last backend and
    its status. ``recovered_from`` says what the first backend reported when a later
    one took over.
    """

    def __init__(self, solver: str | None, fallback: Sequence[str], n: int, k: int,
                 box: bool, settings: dict[str, Any] | None = None,
                 direct: bool = True) -> None:
        if isinstance(fallback, str):
            fallback = (fallback,)
        names = [solver or default_solver(), *fallback]
        self.backends = [make_backend(s, n, k, box, settings if i == 0 else None, direct)
                         for i, s in enumerate(names)]
        self.recovered_from = ""

    @property
    def name(self) -> str:
        return self.backends[0].name

    def solve(self, H: Array, g: Array, C: Array | None = None, l: Array | None = None,
              u: Array | None = None, lb: Array | None = None, ub: Array | None = None
              ) -> tuple[Array, str, float]:
        """(x, backend name, total solve time) or SolverError."""
        spent, status, last = 0.0, "no backend", self.name
        self.recovered_from = ""
        for i, backend in enumerate(self.backends):
            out = backend.solve(H, g, C, l, u, lb, ub)
            spent += out.solve_time
            status = out.status
            if out.x is not None:
                worst = 0.0 if backend.exact else violation(out.x, C, l, u, lb, ub)
                if not np.isfinite(out.x).all():
                    status = "non-finite solution"
                elif worst > FEASIBILITY_TOL:
                    status = f"infeasible answer (violation {worst:.3g})"
                elif backend.exact:
                    return out.x, backend.name, spent
                else:
                    x = polish(H, g, C, l, u, lb, ub, out.x)
                    if x is not None:
                        return x, backend.name, spent
                    status = "inexact answer (no exact optimum on its active set)"
            if i == 0:
                self.recovered_from = f"{backend.name}: {status}"
            last = backend.name
        raise SolverError(last, status)

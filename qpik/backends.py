"""QP backends for  min ½xᵀHx + gᵀx  s.t.  A x = b,  lb <= x <= ub.

Bounds always reach the solver as box bounds (never as dense inequality rows) where
the solver has them. daqp, quadprog, osqp and proxqp are called directly and keep
their buffers (osqp and proxqp keep a persistent solver, OSQP warm-started, that is only
updated between calls); any other solver qpsolvers knows goes through qpsolvers.

Tolerances are set deliberately (defaults miss the closed form by up to 1e-2 for the
first-order solvers): see ``DEFAULT_SETTINGS``.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Callable, Sequence
from ctypes import c_int
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse

from .checks import Array
from .errors import SolverError

#: Settings passed to each backend unless overridden by the caller's options.
DEFAULT_SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 40000,
             "polish_refine_iter": 10, "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12,
             "verbose": False},
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0, "max_iter": 10000},
    "daqp": {"primal_tol": 1e-10, "dual_tol": 1e-10},
    "quadprog": {},
    "clarabel": {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11,
                 "tol_ktratio": 1e-9, "verbose": False},
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12, "verbose": False},
}

_BIG = 1e20  # stands for infinity where a solver wants finite numbers


def available_solvers() -> list[str]:
    """QP backends usable here (installed and known to qpsolvers), fastest first."""
    order = ["daqp", "quadprog", "proxqp", "osqp", "clarabel", "piqp"]
    have = set(qpsolvers.available_solvers)
    return [s for s in order if s in have] + sorted(have - set(order))


@dataclass
class BackendOutput:
    x: Array | None
    status: str
    solve_time: float


class Backend(abc.ABC):
    """One solver for QPs of fixed size (n variables, m equality rows)."""

    name = "base"
    #: Active-set solvers are exact on their active set: their "solved" needs no re-check.
    exact = False

    def __init__(self, n: int, m: int, settings: dict[str, Any]) -> None:
        self.n, self.m = n, m
        self.settings = {**DEFAULT_SETTINGS.get(self.name, {}), **settings}

    def solve(self, H: Array, g: Array, A: Array | None, b: Array | None,
              lb: Array, ub: Array) -> BackendOutput:
        t0 = time.perf_counter()
        try:
            x, status = self._solve(H, g, A, b, lb, ub)
        except Exception as exc:  # a backend's own exception becomes a status
            x, status = None, f"raised {type(exc).__name__}: {exc}"
        return BackendOutput(x, status, time.perf_counter() - t0)

    @abc.abstractmethod
    def _solve(self, H: Array, g: Array, A: Array | None, b: Array | None,
               lb: Array, ub: Array) -> tuple[Array | None, str]:
        """(x or None, status) from the solver; may raise, which becomes a status."""


class DaqpBackend(Backend):
    """DAQP dual active-set solver, called directly: bounds are its 'simple bounds'."""

    name = "daqp"
    exact = True

    def __init__(self, n: int, m: int, settings: dict[str, Any]) -> None:
        super().__init__(n, m, settings)
        import daqp

        self._daqp = daqp
        self._upper = np.empty(n + m)
        self._lower = np.empty(n + m)
        self._sense = np.zeros(n + m, dtype=c_int)
        self._sense[n:] = 5  # equality rows
        self._A = np.zeros((m, n))

    def _solve(self, H, g, A, b, lb, ub):
        n = self.n
        self._upper[:n] = ub  # daqp reads ±inf as "no bound"
        self._lower[:n] = lb
        if self.m:
            self._A[:] = A
            self._upper[n:] = b
            self._lower[n:] = b
        x, _, flag, _ = self._daqp.solve(H, g, self._A, self._upper, self._lower,
                                         self._sense, **self.settings)
        self.last_flag = flag  # -1: primal infeasible
        return (x, "solved") if flag > 0 else (None, f"exitflag {flag}")


class QuadprogBackend(Backend):
    """Goldfarb–Idnani (quadprog): equalities first, finite bounds as ±I rows."""

    name = "quadprog"
    exact = True

    def __init__(self, n: int, m: int, settings: dict[str, Any]) -> None:
        super().__init__(n, m, settings)
        import quadprog

        self._qp = quadprog
        eye = np.eye(n)
        self._C = np.zeros((n, m + 2 * n))
        self._C[:, m:m + n] = eye
        self._C[:, m + n:] = -eye
        self._rhs = np.zeros(m + 2 * n)

    def _solve(self, H, g, A, b, lb, ub):
        n, m = self.n, self.m
        if m:
            self._C[:, :m] = A.T
            self._rhs[:m] = b
        self._rhs[m:m + n] = lb
        self._rhs[m + n:] = -ub
        keep = np.isfinite(self._rhs)
        C, rhs = (self._C, self._rhs) if keep.all() else (self._C[:, keep], self._rhs[keep])
        x = self._qp.solve_qp(H, -g, C, rhs, m)[0]
        return x, "solved"


class OsqpBackend(Backend):
    """A persistent OSQP: set up once, then only its vectors and matrix values change."""

    name = "osqp"

    def __init__(self, n: int, m: int, settings: dict[str, Any]) -> None:
        super().__init__(n, m, settings)
        import osqp
        import scipy.sparse as sp

        self._osqp = osqp
        self._solver: Any = None
        iu = np.triu_indices(n)
        # CSC order of the dense upper triangle: column by column.
        order = np.lexsort((iu[0], iu[1]))
        self._P_rows, self._P_cols = iu[0][order], iu[1][order]
        self._P = sp.csc_matrix((np.ones(len(order)), (self._P_rows, self._P_cols)), (n, n))
        pattern = np.vstack([np.ones((m, n)), np.eye(n)])
        self._A = sp.csc_matrix(pattern)
        self._A.sort_indices()
        rows = self._A.indices
        cols = np.repeat(np.arange(n), np.diff(self._A.indptr))
        self._eq_mask = rows < m
        self._eq_rows, self._eq_cols = rows[self._eq_mask], cols[self._eq_mask]
        self._Ax = self._A.data.copy()
        self._l = np.empty(m + n)
        self._u = np.empty(m + n)

    def _solve(self, H, g, A, b, lb, ub):
        m = self.m
        Px = H[self._P_rows, self._P_cols]
        if m:
            self._Ax[self._eq_mask] = A[self._eq_rows, self._eq_cols]
            self._l[:m] = b
            self._u[:m] = b
        self._l[m:] = lb
        self._u[m:] = ub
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

    def __init__(self, n: int, m: int, settings: dict[str, Any]) -> None:
        super().__init__(n, m, settings)
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._qp = proxqp.dense.QP(n, m, 0, True)
        for key, value in self.settings.items():
            if not hasattr(self._qp.settings, key):
                raise ValueError(f"proxqp has no setting {key!r}")
            setattr(self._qp.settings, key, value)
        self._qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        self._ready = False
        self._A0 = np.zeros((0, n))
        self._b0 = np.zeros(0)

    def _solve(self, H, g, A, b, lb, ub):
        A = A if self.m else self._A0
        b = b if self.m else self._b0
        lo, up = np.clip(lb, -_BIG, _BIG), np.clip(ub, -_BIG, _BIG)
        if self._ready:
            self._qp.update(H, g, A, b, None, None, None, lo, up)
        else:
            self._qp.init(H, g, A, b, None, None, None, lo, up)
            self._ready = True
        self._qp.solve()
        status = self._qp.results.info.status
        if status != self._proxqp.PROXQP_SOLVED:
            return None, str(status)
        return self._qp.results.x.copy(), "solved"


class QpsolversBackend(Backend):
    """Any solver known to qpsolvers (clarabel, piqp, ...), through its generic API."""

    def __init__(self, n: int, m: int, settings: dict[str, Any], name: str = "") -> None:
        self.name = name
        super().__init__(n, m, settings)

    def _solve(self, H, g, A, b, lb, ub):
        fin_lo, fin_up = np.isfinite(lb), np.isfinite(ub)
        if self.name in qpsolvers.sparse_solvers and self.name not in qpsolvers.dense_solvers:
            H = scipy.sparse.csc_matrix(H)
            A = scipy.sparse.csc_matrix(A) if self.m else None
        problem = qpsolvers.Problem(
            H, g, A=A if self.m else None, b=b if self.m else None,
            lb=np.where(fin_lo, lb, -_BIG) if fin_lo.any() else None,
            ub=np.where(fin_up, ub, _BIG) if fin_up.any() else None,
        )
        sol = qpsolvers.solve_problem(problem, solver=self.name, **self.settings)
        if not sol.found or sol.x is None:
            return None, "not found"
        return np.array(sol.x, dtype=float), "solved"  # a fresh, writable copy


_DIRECT: dict[str, type[Backend]] = {
    "daqp": DaqpBackend, "quadprog": QuadprogBackend, "osqp": OsqpBackend,
    "proxqp": ProxqpBackend,
}


def make_backend(name: str, n: int, m: int, settings: dict[str, Any] | None = None,
                 direct: bool = True) -> Backend:
    """A backend for QPs with n variables and m equality rows."""
    if name not in qpsolvers.available_solvers:
        raise ValueError(
            f"solver {name!r} is not available here; available: {available_solvers()}"
        )
    settings = settings or {}
    if direct and name in _DIRECT:
        return _DIRECT[name](n, m, settings)
    return QpsolversBackend(n, m, settings, name=name)


def default_solver() -> str:
    return available_solvers()[0]


class SolverChain:
    """A backend and its fallbacks: the first that returns a finite, solved x wins.

    ``check`` decides whether an output is acceptable (finite, within tolerance); a
    rejected or failed output moves on to the next backend, and when all fail a
    :class:`SolverError` names the last backend and its status.
    """

    def __init__(self, solver: str | None, fallback: Sequence[str], n: int, m: int,
                 settings: dict[str, Any] | None = None, direct: bool = True) -> None:
        if isinstance(fallback, str):
            fallback = (fallback,)
        names = [solver or default_solver(), *fallback]
        self.backends = [make_backend(s, n, m, settings if i == 0 else None, direct)
                         for i, s in enumerate(names)]

    @property
    def name(self) -> str:
        return self.backends[0].name

    def solve(self, H: Array, g: Array, A: Array | None, b: Array | None, lb: Array,
              ub: Array, check: Callable[[Array], str | None] | tuple
              ) -> tuple[Array, str, float]:
        """(x, backend name, total solve time) or SolverError.

        ``check`` is a callable, or a tuple of arguments for ``make_check`` (so that the
        hot path builds no closure for the exact backends, which need no check).
        """
        first = self.backends[0]
        if first.exact:  # the common case, kept lean: one direct call
            t0 = time.perf_counter()
            try:
                x, status = first._solve(H, g, A, b, lb, ub)
            except Exception as exc:
                x, status = None, f"raised {type(exc).__name__}: {exc}"
            spent = time.perf_counter() - t0
            if x is not None and np.isfinite(x).all():
                return x, first.name, spent
            if x is not None:
                status = "non-finite solution"
            if len(self.backends) == 1:
                raise SolverError(first.name, status)
            return self._solve_from(1, H, g, A, b, lb, ub, check, spent, status)
        return self._solve_from(0, H, g, A, b, lb, ub, check, 0.0, "no backend")

    def _solve_from(self, start, H, g, A, b, lb, ub, check, spent, status):
        if isinstance(check, tuple):
            check = check[0](*check[1:])
        last = self.backends[start - 1].name if start else self.name
        for backend in self.backends[start:]:
            out = backend.solve(H, g, A, b, lb, ub)
            spent += out.solve_time
            status = out.status
            if out.x is not None:
                if not np.isfinite(out.x).all():
                    status = "non-finite solution"
                else:
                    problem = None if backend.exact else check(out.x)
                    if problem is None:
                        return out.x, backend.name, spent
                    status = problem
            last = backend.name
        raise SolverError(last, status)

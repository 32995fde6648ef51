"""Argument validation shared by every public function.

Each check names the argument and the expected shape, so that bad input fails here
with a clear message and never reaches Pinocchio's C++ assertions or a solver.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

Array = NDArray[np.float64]

#: The raw clip ufunc: np.clip's Python wrapper costs ~1 µs a call in the control loop.
fast_clip = np.clip if not isinstance(getattr(np, "_core", None), type(np)) else (
    np._core.umath.clip)


def number(x: Any, name: str, positive: bool = False) -> float:
    """A finite float (> 0 if ``positive``), or a ValueError naming the argument (a bool
    or a string is not a number: ``True`` is not 1 s, ``"0.06"`` not 6 cm)."""
    if isinstance(x, (bool, np.bool_, str, bytes)):
        raise ValueError(f"{name} must be a number, got {x!r}")
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not np.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{name} must be a finite number{' > 0' if positive else ''}, "
                         f"got {x!r}")
    return v


def count(x: Any, name: str) -> int:
    """A positive integer, or a ValueError naming the argument."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)) or x < 1:
        raise ValueError(f"{name} must be a positive integer, got {x!r}")
    return int(x)


def vector(x: Any, name: str, size: int | None = None) -> Array:
    """Return ``x`` as a finite float vector of the given size, or raise ValueError."""
    try:
        v = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric vector, got {type(x).__name__}") from exc
    if v.ndim != 1 or (size is not None and v.shape[0] != size):
        want = f"({size},)" if size is not None else "(k,)"
        raise ValueError(f"{name} must have shape {want}, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} contains NaN or inf: {v}")
    return v


def matrix(x: Any, name: str, rows: int | None = None, cols: int | None = None) -> Array:
    """Return ``x`` as a finite 2-D float array of the given shape, or raise ValueError."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric matrix, got {type(x).__name__}") from exc
    want = f"({rows if rows is not None else 'm'}, {cols if cols is not None else 'n'})"
    if a.ndim != 2 or (rows is not None and a.shape[0] != rows) or (
        cols is not None and a.shape[1] != cols
    ):
        raise ValueError(f"{name} must have shape {want}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf")
    return a


def bounds(
    lower: Any, upper: Any, n: int
) -> tuple[Array | None, Array | None]:
    """Validate optional box bounds of size n: finite or ±inf, and lower <= upper."""
    out = []
    for value, name in ((lower, "lower"), (upper, "upper")):
        if value is None:
            out.append(None)
            continue
        try:
            v = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number or a numeric vector, got "
                             f"{value!r}") from None
        if v.ndim == 0:
            v = np.full(n, float(v))
        if v.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},), got shape {v.shape}")
        if np.any(np.isnan(v)):
            raise ValueError(f"{name} contains NaN")
        if np.any(v == (np.inf if name == "lower" else -np.inf)):
            raise ValueError(f"{name} contains {'+' if name == 'lower' else '-'}inf: "
                             "no velocity satisfies it")
        out.append(v)
    lo, up = out
    if lo is not None and up is not None and np.any(lo > up):
        bad = np.flatnonzero(lo > up)
        raise ValueError(f"lower > upper at indices {bad.tolist()}: the box is empty")
    return lo, up


def weight(W: Any, n: int) -> Array | None:
    """Validate the joint-space weight W of eq. 3-43 (symmetric positive definite).

    Returns None for W=None (identity), a positive 1-D array for a diagonal W, or a
    symmetric positive definite (n, n) array. The error says which check failed.
    """
    if W is None:
        return None
    w = np.asarray(W, dtype=float)
    if w.ndim == 1:
        if w.shape != (n,):
            raise ValueError(f"W (diagonal) has wrong shape: expected ({n},), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("W contains NaN or inf")
        if np.any(w <= 0.0):
            raise ValueError(f"W is not positive definite: diagonal entries {w[w <= 0].tolist()}")
        return w
    if w.shape != (n, n):
        raise ValueError(f"W has wrong shape: expected ({n}, {n}) or ({n},), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("W contains NaN or inf")
    scale = float(np.abs(w).max())
    if float(np.abs(w - w.T).max()) > 1e-10 * max(1.0, scale):
        raise ValueError("W is not symmetric")
    w = (w + w.T) / 2  # the factorisations below all read the same symmetric matrix
    _, info = lapack.dpotrf(w, lower=0, clean=0)
    if info != 0:
        raise ValueError("W is not positive definite (Cholesky factorisation failed)")
    lam = np.linalg.eigvalsh(w)
    if not lam[0] > W_COND_MAX ** -1 * lam[-1]:
        # positive definite only by round-off: one factorisation may succeed, the next not
        raise ValueError(f"W is not positive definite to working precision: its smallest "
                         f"eigenvalue {lam[0]:.3g} is below 1e-12 of its largest "
                         f"({lam[-1]:.3g})")
    return w


def per_joint(value: Any, name: str, n: int) -> Array:
    """One number for every joint, or ``n`` of them: a finite (n,) array."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must be one number or {n} (one per joint), got shape "
                         f"{a.shape}")
    return vector(a, name, n)


#: The largest condition number of W that qpik accepts (its factorisations stay exact).
W_COND_MAX = 1e12


def finite_result(x: Array, what: str) -> Array:
    """x, or ResultOverflowError when finite input gave a non-finite answer."""
    if not np.all(np.isfinite(x)):
        from .errors import ResultOverflowError

        finite = np.abs(x[np.isfinite(x)])
        largest = f"{finite.max():.3g}" if finite.size else "none finite"
        raise ResultOverflowError(f"{what}: the answer overflows float64 (largest finite "
                                  f"entry: {largest}); scale the input down")
    return x

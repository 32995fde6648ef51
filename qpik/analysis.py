"""Singular-value analysis of a Jacobian: rank, range, null space, singular directions.

Everything here follows from one SVD J = U Σ Vᵀ, so the identity
dim R(J) + dim N(J) = n (eq. 3-41) holds by construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import checks
from .checks import Array

#: Default rank tolerance: singular values below ``DEFAULT_TOL * max(1, σ_max)`` count as zero.
DEFAULT_TOL = 1e-9


@dataclass(frozen=True)
class JacobianAnalysis:
    """What the SVD of an (m, n) Jacobian says about the arm's instantaneous motion."""

    rank: int
    singular_values: Array
    manipulability: float
    condition_number: float
    det: float | None
    blocked_directions: Array
    """(m, m - rank) unit task-space vectors the end effector cannot move along (eq. 3-38)."""
    range_space: Array
    """(m, rank) orthonormal basis of R(J): the achievable task velocities."""
    null_space: Array
    """(n, n - rank) orthonormal basis of N(J): the self-motions (eq. 3-42)."""
    tolerance: float

    @property
    def shape(self) -> tuple[int, int]:
        return (self.range_space.shape[0], self.null_space.shape[0])

    @property
    def sigma_min(self) -> float:
        """Smallest of the min(m, n) singular values (0 when rank deficient)."""
        return float(self.singular_values[-1]) if self.singular_values.size else 0.0


def analyze(J: Any, tol: float = DEFAULT_TOL) -> JacobianAnalysis:
    """Analyse J by its SVD.

    ``tol`` is relative: singular values below ``tol * max(1, σ_max)`` are treated as
    zero (default 1e-9). ``manipulability`` is sqrt(det(J Jᵀ)), the product of the
    singular values when m <= n and 0 otherwise; ``det`` is given for square J only.
    """
    J = checks.matrix(J, "J")
    m, n = J.shape
    U, s, Vt = np.linalg.svd(J, full_matrices=True)
    threshold = tol * max(1.0, float(s[0]) if s.size else 0.0)
    rank = int(np.count_nonzero(s > threshold))
    with np.errstate(over="ignore"):
        manip = float(np.prod(s)) if m <= n else 0.0
    if not np.isfinite(manip):
        from .errors import ResultOverflowError

        raise ResultOverflowError(f"analyze: J's manipulability (the product of its "
                                  f"singular values, the largest {s[0]:.3g}) overflows "
                                  "float64; scale J down")
    det = None
    if m == n:
        with np.errstate(divide="ignore", under="ignore"):  # tiny entries: it underflows to 0
            det = float(np.linalg.det(J))
    if rank == min(m, n) and s.size:
        cond = float(s[0] / s[-1])
    else:
        cond = float("inf")
    return JacobianAnalysis(
        rank=rank,
        singular_values=s,
        manipulability=manip,
        condition_number=cond,
        det=det,
        blocked_directions=U[:, rank:],
        range_space=U[:, :rank],
        null_space=Vt[rank:].T,
        tolerance=threshold,
    )

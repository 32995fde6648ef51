"""Closed-form inverse instantaneous kinematics (reference text §3.2).

- :func:`resolved_rate`: qdot = J⁻¹ ṗ for square J (eq. 3-33).
- :func:`weighted_min_norm`: qdot = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ṗ (eq. 3-49); W = I gives the
  pseudo-inverse solution Jᵀ(JJᵀ)⁻¹ṗ (eq. 3-50).
- :func:`nullspace_projector`: N = I − J_W⁺J, the self-motions of eq. 3-42.
- :func:`damped_least_squares`: the singularity-robust inverse W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹ṗ.

No explicit inverse is ever formed. With W = L Lᵀ (Cholesky) and B = J L⁻ᵀ, the
weighted problem min qdotᵀWqdot s.t. J qdot = ṗ becomes the plain minimum-norm
problem for y = Lᵀqdot, solved from the SVD of B; a diagonal W scales columns.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg

from . import checks
from .analysis import DEFAULT_TOL, analyze
from .checks import Array
from .errors import SingularJacobianError


def resolved_rate(J: Any, pdot: Any, tol: float = DEFAULT_TOL) -> Array:
    """Resolved motion rate control, qdot = J⁻¹ ṗ (eq. 3-33, ṗ = ``pdot``), for a square J.

    Raises :class:`SingularJacobianError` (analysis attached) when J is singular
    within ``tol`` (relative, as in :func:`qpik.analyze`).
    """
    J = checks.matrix(J, "J")
    m, n = J.shape
    if m != n:
        raise ValueError(f"J must be square for resolved_rate, got shape {J.shape}")
    pdot = checks.vector(pdot, "pdot", m)
    a = analyze(J, tol)
    if a.rank < n:
        raise SingularJacobianError(
            f"J is singular (rank {a.rank} < {n}, σ_min = {a.sigma_min:.3g}): "
            f"the end effector cannot move along {a.blocked_directions.shape[1]} direction(s)",
            a,
        )
    return checks.finite_result(np.linalg.solve(J, pdot), "resolved_rate")


def _whitened(J: Array, W: Array | None) -> tuple[Array, Any]:
    """B = J L⁻ᵀ with W = L Lᵀ, and a function mapping y back to qdot = L⁻ᵀ y."""
    if W is None:
        return J, lambda y: y
    if W.ndim == 1:
        s = 1.0 / np.sqrt(W)
        return J * s, lambda y: s * y if y.ndim == 1 else s[:, None] * y
    L = np.linalg.cholesky(W)
    B = scipy.linalg.solve_triangular(L, J.T, lower=True).T
    return B, lambda y: scipy.linalg.solve_triangular(L.T, y, lower=False)


def _prepare(J: Any, pdot: Any, W: Any) -> tuple[Array, Array, Array | None]:
    J = checks.matrix(J, "J")
    if J.shape[0] == 0 or J.shape[1] == 0:
        raise ValueError(f"J must have at least one row and one column, got shape {J.shape}")
    pdot = checks.vector(pdot, "pdot", J.shape[0])
    return J, pdot, checks.weight(W, J.shape[1])


def weighted_min_norm(J: Any, pdot: Any, W: Any = None, tol: float = DEFAULT_TOL) -> Array:
    """The optimal joint velocity of eq. 3-49, qdot = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ṗ (ṗ = ``pdot``;
    rank decided at the relative tolerance ``tol``).

    It minimises G(qdot) = qdotᵀ W qdot (eq. 3-43) subject to J qdot = ṗ (eq. 3-40).
    ``W=None`` gives the pseudo-inverse solution of eq. 3-50; a 1-D ``W`` is a diagonal
    weight. J must have full row rank: otherwise :class:`SingularJacobianError`.
    """
    J, pdot, W = _prepare(J, pdot, W)
    B, back = _whitened(J, W)
    U, s, Vt = np.linalg.svd(B, full_matrices=False)
    m = J.shape[0]
    if m > J.shape[1] or s[-1] <= tol * max(1.0, s[0]):
        a = analyze(J, tol)
        if a.rank < m:
            raise SingularJacobianError(
                f"J (shape {J.shape}) does not have full row rank (rank {a.rank}): "
                "eq. 3-49 needs J W⁻¹ Jᵀ invertible",
                a,
            )
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below
        qdot = back(Vt.T @ ((U.T @ pdot) / s))
    return checks.finite_result(qdot, "weighted_min_norm")


def weighted_pinv(J: Any, W: Any = None, tol: float = DEFAULT_TOL) -> Array:
    """J_W⁺ = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹, truncated to the numerical rank when J is deficient (the
    singular values above ``tol`` times the largest, relative)."""
    J = checks.matrix(J, "J")
    if J.shape[1] == 0:
        raise ValueError(f"J must have at least one column (joint), got shape {J.shape}")
    W = checks.weight(W, J.shape[1])
    B, back = _whitened(J, W)
    U, s, Vt = np.linalg.svd(B, full_matrices=False)
    keep = s > tol * max(1.0, s[0] if s.size else 0.0)
    with np.errstate(over="ignore", invalid="ignore"):
        Bp = (Vt[keep].T / s[keep]) @ U[:, keep].T
    return checks.finite_result(back(Bp), "weighted_pinv")


def nullspace_projector(J: Any, W: Any = None, tol: float = DEFAULT_TOL) -> Array:
    """N = I − J_W⁺ J: maps any z to a self-motion N z with J N z = 0 (eqs. 3-41, 3-42);
    J_W⁺ truncated at the relative rank tolerance ``tol``.

    N is idempotent and W-orthogonal (W N is symmetric), so qdot* + N z is the general
    solution of J qdot = ṗ and qdot* = weighted_min_norm(J, ṗ, W) is its W-smallest member.
    """
    J = checks.matrix(J, "J")
    return np.eye(J.shape[1]) - weighted_pinv(J, W, tol) @ J


def damped_least_squares(
    J: Any,
    pdot: Any,
    damping: float,
    W: Any = None,
    *,
    adaptive: bool = False,
    threshold: float = 0.05,
) -> Array:
    """Singularity-robust inverse qdot = W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹ṗ of ``J`` and ``pdot``
    (ṗ), λ = ``damping``.

    It minimises ‖J qdot − ṗ‖² + λ² qdotᵀWqdot, which bounds joint speeds near a
    singularity at the cost of tracking error. With ``adaptive=True`` the damping rises
    only as the smallest singular value σ_min falls below ``threshold``:
    λ² = damping² (1 − (σ_min/threshold)²) for σ_min < threshold, else 0, so regular
    configurations get the exact solution of eq. 3-49.
    """
    J, pdot, W = _prepare(J, pdot, W)
    damping = checks.number(damping, "damping")
    if damping < 0:
        raise ValueError(f"damping must be >= 0, got {damping}")
    if adaptive:
        threshold = checks.number(threshold, "threshold", positive=True)
    B, back = _whitened(J, W)
    U, s, Vt = np.linalg.svd(B, full_matrices=False)
    lam2 = damping_for(s[-1] if J.shape[0] <= J.shape[1] else 0.0, damping, adaptive, threshold)
    denom = s * s + lam2
    gain = np.divide(s, denom, out=np.zeros_like(s), where=denom > 1e-300)
    with np.errstate(over="ignore", invalid="ignore"):
        qdot = back(Vt.T @ (gain * (U.T @ pdot)))
    return checks.finite_result(qdot, "damped_least_squares")


def damping_for(sigma_min: float, damping: float, adaptive: bool, threshold: float) -> float:
    """λ² of the damped inverse: constant, or rising as σ_min drops below the threshold."""
    if not adaptive:
        return damping * damping
    if sigma_min >= threshold:
        return 0.0
    return damping * damping * (1.0 - (sigma_min / threshold) ** 2)

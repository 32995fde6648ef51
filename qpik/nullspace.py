"""The recursive closed form of strict priorities (eqs. 3-39 to 3-50), without bounds.

    qdot = J₁⁺ṗ₁ + N₁(J₂N₁)⁺(ṗ₂ − J₂J₁⁺ṗ₁) + ...

with W-weighted pseudo-inverses. It is computed in the coordinates of
:mod:`qpik.subspace`: Z (W-orthonormal) spans what the higher levels leave free, level
k takes the step B c with c_i = s_i (Uᵀr)_i / (s_i² + λ²) from the SVD J_k Z = U S Vᵀ,
and the next level works in the part of Z that J_k does not see, N_k = Z V₀ (so that
N₁ = I − J₁⁺J₁ of eq. 3-42 is Z V₀ V₀ᵀ Zᵀ W).

Two flavours of λ²:

``damped`` (the null-space method) — λ² = tikhonov + the adaptive damping of
    :func:`qpik.inverse.damping_for` on the level's smallest kept singular value
    (algorithmic singularities), on every level.
``exact`` (the QP cascade without active bounds) — the hard level 0 with λ² = 0 (eq.
    3-49 itself), every least-squares level with the floor μ of the cascade, so that this
    is exactly what the cascade computes when no bound is active.
"""

from __future__ import annotations

import numpy as np

from .checks import Array
from .inverse import damping_for
from .subspace import LevelSolver, decompose

#: One level as the hierarchy hands it over: row-weighted J and ṗ.
WeightedLevel = tuple[Array, Array]


def damped_closed_form(levels: list[WeightedLevel], Z0: Array, rank_tol: float,
                       damping: float, threshold: float, tikhonov: float) -> Array:
    """The null-space method: the recursion with adaptive damping on every level."""
    x = np.zeros(Z0.shape[0])
    Z = Z0
    last = len(levels) - 1
    for k, (J, p) in enumerate(levels):
        dec = decompose(J @ Z, rank_tol)
        r = dec.rank
        if r:
            s = dec.s[:r]
            lam2 = tikhonov + damping_for(s[-1], damping, True, threshold)
            c = (s / (s * s + lam2)) * (dec.U[:, :r].T @ (p - J @ x))
            x = x + Z @ (dec.Vt[:r].T @ c)
        if k < last:
            Z = Z @ dec.Vt[r:].T
            if Z.shape[1] == 0:  # nothing left for the lower levels
                break
    return x


def exact_closed_form(levels: list[WeightedLevel], Z0: Array, hard0: bool,
                      ls: LevelSolver) -> Array:
    """The cascade's answer when no bound is active (its optimality certificate)."""
    x = np.zeros(Z0.shape[0])
    Z = Z0
    for k, (J, p) in enumerate(levels):
        if k == 0 and hard0:
            dec = decompose(J @ Z, ls.rank_tol)
            r = dec.rank
            c = (dec.U[:, :r].T @ p) / dec.s[:r]
            x = Z @ (dec.Vt[:r].T @ c)
            Z = Z @ dec.Vt[r:].T
        else:
            x, Z, _ = ls.unconstrained(J, p, x, Z)
        if Z.shape[1] == 0:
            break
    if Z.shape[1] and ls_tie_break_needed(len(levels), hard0):
        x = x - Z @ (Z.T @ (ls.Wm @ x))
    return x


def ls_tie_break_needed(n_levels: int, hard0: bool) -> bool:
    """A least-squares level leaves its null part to the levels below; after the last one
    the W-norm decides it (a single hard level has minimised the W-norm itself)."""
    return not (n_levels == 1 and hard0)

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
from .singular import (
    GAMMA_SKIP,
    curved_damping,
    freeze,
    in_stop_band,
    request_gain,
    step_freeze,
    stop_ramp,
)
from .subspace import (
    Curved,
    LevelSolver,
    curved_part,
    decompose,
    projected_zero,
    singular_point,
)

#: One level as the hierarchy hands it over: row-weighted J and ṗ.
WeightedLevel = tuple[Array, Array]


def damped_closed_form(levels: list[WeightedLevel], Z0: Array, rank_tol: float,
                       damping: float, threshold: float, tikhonov: float,
                       step_h: float = 0.0, hard0: bool = True,
                       curved: list[Curved] | None = None) -> tuple[Array, list[bool]]:
    """The null-space method: the recursion with adaptive damping on every level, and
    the step damping of :mod:`qpik.singular` (h = ``step_h``) as the cascade has it: the
    request filter on a hard level 0, ρ of the curved rows (``curved[k]``) with the stop
    ramp on the levels below (:meth:`qpik.subspace.LevelSolver.unconstrained`). Returns
    qdot and, per level, whether the step damping acted."""
    x = np.zeros(Z0.shape[0])
    Z, gap = Z0, float("inf")
    last = len(levels) - 1
    damped = []
    for k, (J, p) in enumerate(levels):
        A = J @ Z
        dec = decompose(A, rank_tol)
        r = 0 if projected_zero(dec.fro2, J, Z) else dec.rank
        acted = False
        ck = None if curved is None else curved[k]
        if not r and singular_point(J, p - J @ x, p, ck):  # (subspace.singular_point)
            gap, acted = 0.0, step_h > 0
        if r:
            s = dec.s[:r]
            lam2 = tikhonov + damping_for(s[-1], damping, True, threshold)
            res = p - J @ x
            res_norm = float(np.sqrt(res @ res))
            if k == 0 and hard0:
                gain = request_gain(s, res_norm, step_h, dec.fro2, lam2)
                acted = gain is not None
                if gain is None:
                    gain = s / (s * s + lam2)
            else:
                rho = curved_damping(*curved_part(A, res, ck), step_h, rank_tol)
                gain = s / (s * s + lam2 + rho)
                acted = step_h > 0 and (rho > 0.0 or in_stop_band(float(s[-1]), dec.fro2))
                if acted:
                    gain = gain * stop_ramp(s, dec.fro2)
            step = Z @ (dec.Vt[:r].T @ (gain * (dec.U[:, :r].T @ res)))
            x = x + freeze(gap, res_norm, step_h) * step
            gap = min(gap, float(s[-1]))
        damped.append(acted)
        if k < last:
            Z = Z @ dec.Vt[r:].T
            if Z.shape[1] == 0:  # nothing left for the lower levels
                damped += [False] * (last - k)
                break
    return x, damped


def exact_closed_form(levels: list[WeightedLevel], Z0: Array, hard0: bool,
                      ls: LevelSolver, lo: Array, up: Array,
                      curved: list[Curved] | None = None) -> tuple[Array, list[bool]]:
    """The cascade's answer when no bound is active (its optimality certificate), and
    per level whether the step damping of :mod:`qpik.singular` acted (h = the level
    solver's ``step_damping``). The bounds enter as in the cascade: only through the
    freeze of the lower levels' steps (:func:`qpik.singular.bound_gap`), so that an
    answer inside them is the cascade's."""
    x = np.zeros(Z0.shape[0])
    Z, gap = Z0, float("inf")
    h = ls.step_damping
    damped = []
    for k, (J, p) in enumerate(levels):
        if k == 0 and hard0:
            dec = decompose(J @ Z, ls.rank_tol)
            r = dec.rank
            gain = request_gain(dec.s, float(np.sqrt(p @ p)), h, dec.fro2)
            if gain is None:
                c = dec.Vt[:r].T @ ((dec.U[:, :r].T @ p) / dec.s[:r])
            else:
                n_s = dec.s.size
                c = dec.Vt[:n_s].T @ (gain * (dec.U[:, :n_s].T @ p))
            x = Z @ c
            Z = Z @ dec.Vt[r:].T
            gap = float(dec.s[r - 1]) if r else gap
            damped.append(gain is not None)
        else:
            step = ls.unconstrained(J, p, x, Z, None if curved is None else curved[k])
            gamma = step_freeze(gap, step.r_norm, h, Z, x, lo, up)
            if gamma >= GAMMA_SKIP:
                x = x + gamma * (step.x - x)
            Z, gap = step.Z, min(gap, step.sigma_min)
            damped.append(step.damped)
        if Z.shape[1] == 0:
            break
    damped += [False] * (len(levels) - len(damped))
    if Z.shape[1] and ls_tie_break_needed(len(levels), hard0):
        g = Z.T @ (ls.Wm @ x)
        gamma = step_freeze(gap, float(np.sqrt(g @ g)), h, Z, x, lo, up)
        if gamma >= GAMMA_SKIP:
            x = x - gamma * (Z @ g)
    return x, damped


def ls_tie_break_needed(n_levels: int, hard0: bool) -> bool:
    """A least-squares level leaves its null part to the levels below; after the last one
    the W-norm decides it (a single hard level has minimised the W-norm itself)."""
    return not (n_levels == 1 and hard0)

"""Step-consistent damping of near-singular directions (eq. 3-38, Fig. 3-7).

Near a singular configuration the exact inverse asks for excessively large joint
velocities (§3.2): along the right singular vector vᵢ it moves the joints by
δ = dt·(uᵢᵀr)/σᵢ in one control period, trusting the first-order model that the task
then moves by σᵢ·δ. The second-order term of the task map, about ½κδ² with κ the
curvature of that map (for a frame's position, about the robot's reach), is larger than
the first-order one as soon as δ > 2σᵢ/κ, that is when σᵢ² < ½κ·dt·|uᵢᵀr|. There the
promised motion does not happen: the joints overshoot the singular configuration at
their velocity bounds and come back at the next step, while the hand stands still.
That is the chatter of an arm stretched toward an unreachable target.

The filter asks each level only for what the linearisation can deliver within one
step. The level's request r (in the whitened coordinates of :mod:`qpik.subspace`, with
the SVD A = U S Vᵀ) is replaced by

    r̃ = Σᵢ fᵢ uᵢ (uᵢᵀ r),   fᵢ = σᵢ² / (σᵢ² + λᵢ²),
    λ₀² = h·‖r‖  (h = dt·κ),   λᵢ² = λ₀²·(1 − σᵢ²/σ₀²) for σᵢ < σ₀ = 2λ₀, else 0,

so that the level's step along vᵢ is σᵢ(uᵢᵀr)/(σᵢ² + λᵢ²): the damped least-squares
(singularity-robust) inverse, with a damping that is zero wherever every σᵢ ≥ σ₀ (the
level is then solved exactly, eq. 3-49) and that grows toward λ₀ as σᵢ → 0, where the
request is dropped instead of chased. λ₀² > dt·κ·|uᵢᵀr| is what keeps the loop's gain
along vᵢ, dt·κ·|uᵢᵀr|/λ₀², below one: no overshoot. The filter is continuous in q, so
the command is too, and the loop descends ½‖e‖² to rest where Jᵀe = 0, the closest
reachable pose.
"""

from __future__ import annotations

import numpy as np

from .checks import Array

#: σ₀ = SIGMA0_RATIO·λ₀: the damping band's edge.
SIGMA0_RATIO = 2.0
#: σ_stop = STOP_RATIO·‖A‖_F: below it a direction's request is not asked for at all.
STOP_RATIO = 1e-6
#: σ_f = FREEZE_RATIO·h·‖r‖ of :func:`freeze`.
FREEZE_RATIO = 4.0
#: A row of Z shorter than this is a joint the levels above fix entirely: its bound
#: constrains nothing below (:func:`bound_gap`).
ROW_TOL = 1e-9
#: γ below this: the level's step is dropped without solving its QP (it would move qdot by
#: less than GAMMA_SKIP of the step, and a nearly frozen level's QP is degenerate).
GAMMA_SKIP = 1e-12


def request_gain(s: Array, request_norm: float, h: float, fro: float,
                 base: float = 0.0) -> Array | None:
    """Per singular direction of a level, the step per unit of request,
    ramp(σᵢ)·σᵢ/(σᵢ² + base + λᵢ²); None when the filter does not act (h = 0, r = 0,
    A = 0, or every σᵢ >= max(σ₀, 2σ_stop)). ``s`` holds min(m, d) values, zeros included, in
    decreasing order; ``fro`` is ‖A‖²_F; ``base`` is a damping of the caller's own.

    ramp(σ) = clip(σ/σ_stop − 1, 0, 1) stops the approach to the singular configuration
    at σ_stop, far above the rank tolerance: the loop would otherwise approach σ = 0
    until rounding decides the rank, and each change of rank would hand the levels
    below a new null direction for one step."""
    if h <= 0.0 or request_norm <= 0.0 or s.size == 0 or fro <= 0.0:
        return None  # (A = 0: nothing to damp; the level is least squares)
    lam0_sq = h * request_norm
    sigma0_sq = SIGMA0_RATIO * SIGMA0_RATIO * lam0_sq
    stop = STOP_RATIO * np.sqrt(fro)
    if s[-1] * s[-1] >= sigma0_sq and s[-1] >= 2.0 * stop:
        return None
    lam2 = lam0_sq * np.maximum(1.0 - (s * s) / sigma0_sq, 0.0)
    ramp = np.clip(s / stop - 1.0, 0.0, 1.0) if stop > 0 else np.ones_like(s)
    denom = s * s + base + lam2
    return ramp * np.divide(s, denom, out=np.zeros_like(s), where=denom > 0.0)


def curved_damping(A_c: Array, r_c: Array, omega: float, h: float, rank_tol: float) -> float:
    """ρ of a least-squares level: the damping ρ‖c‖² its step pays, 0 where it does not
    act (status "singular" where it does).

    The damping belongs to the rows whose task map is curved (``A_c``, ``r_c``: a frame's
    pose, an elbow; not a posture, whose map q ↦ q has no second-order term, nor any
    other joint-space row): only there does a long step along a weak direction promise a
    motion that does not happen. Their singular values are read with the rows' weights
    divided by the largest, ω (Â = A_c/√ω, r̂ = r_c/√ω: a level's overall weight does not
    move its singularities), against σ₀ = 2√ρ̂, ρ̂ = h‖r̂‖, and

        ρ = ω·β·ρ̂,   β = max(0, 1 − σ̂_min²/σ₀²),

    on every direction of the level, its null space's too (where bounds couple the two, a
    joint motion costs the same whichever part of Z it comes from). β is 0 wherever the
    curved rows are not near-singular, so that the level is then solved exactly (eq.
    3-49's least squares), whatever small-weight rows (a posture at 1e-3, pink's and
    mink's regularisation) add beside them; it grows continuously to 1 as σ̂_min → 0, the
    damped least squares of a stretched arm. σ̂_min is the smallest σ that Â keeps
    (σ > rank_tol·‖Â‖_F)."""
    if h <= 0.0 or A_c.size == 0:
        return 0.0
    scale = 1.0 / np.sqrt(omega)
    rho = h * float(np.linalg.norm(r_c)) * scale
    if rho <= 0.0:
        return 0.0
    s = np.linalg.svd(A_c * scale, compute_uv=False)
    fro = float(s @ s)
    s = s[s > rank_tol * np.sqrt(fro)]
    if s.size == 0:
        return 0.0
    beta = 1.0 - float(s[-1]) ** 2 / (SIGMA0_RATIO * SIGMA0_RATIO * rho)
    return omega * beta * rho if beta > 0.0 else 0.0


def room_share(x: Array, x_new: Array, lo: Array, up: Array) -> Array:
    """Per joint, the share of a level's step δ = x_new − x̄ that the bounds leave it,
    min(1, room/|δ|), the room measured from x̄ toward δ's side (1 where δ = 0).

    The step damping reads the level's rows with each joint's column scaled by its share
    (:meth:`qpik.subspace.LevelSolver.least_squares`): a joint held at its limit no
    longer counts, and the singularity of the joints left free shows. The share is
    continuous in x̄, x_new and the bounds, so the damping is too."""
    delta = x_new - x
    with np.errstate(invalid="ignore", divide="ignore"):  # inf room: share 1
        room = np.maximum(np.where(delta > 0.0, up - x, x - lo), 0.0)
        share = np.minimum(room / np.abs(delta), 1.0)
    return np.where(delta == 0.0, 1.0, share)


def in_stop_band(s_min: float, fro: float) -> bool:
    """Whether a level's smallest kept σ is below 2σ_stop, where the stop ramp acts
    (status "singular" whatever the damping)."""
    return bool(s_min < 2.0 * STOP_RATIO * np.sqrt(fro))


def stop_ramp(s: Array, fro: float) -> Array:
    """ramp(σᵢ) of :func:`request_gain` alone (least-squares levels, whose damping is
    :func:`curved_damping`)."""
    stop = STOP_RATIO * np.sqrt(fro)
    return np.clip(s / stop - 1.0, 0.0, 1.0) if stop > 0 else np.ones_like(s)


def freeze(sigma_gap: float, request_norm: float, h: float) -> float:
    """γ = min(1, (σ/2σ_f)²), σ_f = FREEZE_RATIO·h·‖r‖: the share of its step that a
    level below takes when the smallest kept singular value of the levels above is σ.

    The null space those levels leave turns at a rate κ/σ per radian of joint motion (its
    gap to the rest is σ), so a lower level's motion Z Zᵀr would change by about
    h‖r‖/σ of itself per step: a loop gain above one near a singular configuration of a
    higher level, where a posture task below a stretched arm shakes. Scaled by γ, the
    gain stays below 1/(2·FREEZE_RATIO); for σ >= 2σ_f, γ is exactly 1."""
    if h <= 0.0 or request_norm <= 0.0 or not np.isfinite(sigma_gap):
        return 1.0
    edge = 2.0 * FREEZE_RATIO * h * request_norm
    return 1.0 if sigma_gap >= edge else float((sigma_gap / edge) ** 2)


def step_freeze(sigma_gap: float, request_norm: float, h: float, Z: Array, x: Array,
                lo: Array, up: Array) -> float:
    """γ of :func:`freeze` for a lower level's step within Z from x: the levels above
    kept σ_gap, the bounds active at x see σ_b = :func:`bound_gap` of Z."""
    if h <= 0.0:
        return 1.0
    return freeze(sigma_gap * bound_gap(Z, x, lo, up), request_norm, h)


def bound_gap(Z: Array, x: Array, lo: Array, up: Array) -> float:
    """σ_min of the rows of Z of the joints at a bound at x (1 when none is): how much
    of the level's space those bounds still see.

    A lower level moves within Z and within those bounds. Where a bound's row in Z is
    small (the joint is almost fixed by the levels above: Jᵢ nearly in their row space),
    the half-space it leaves turns 1/σ_b times faster than Z itself, so the gap that
    :func:`freeze` weighs is σ·σ_b. A row below ROW_TOL (the joint fixed entirely) is
    left out: its bound constrains nothing in Z (as in :class:`qpik.subspace.SubspaceQP`)."""
    with np.errstate(invalid="ignore"):  # inf − inf where a bound is absent
        at = ((x <= lo + 1e-9 * np.maximum(1.0, np.abs(lo))) & np.isfinite(lo)) | (
            (x >= up - 1e-9 * np.maximum(1.0, np.abs(up))) & np.isfinite(up))
    if Z.shape[1]:
        at &= np.sqrt(np.einsum("ij,ij->i", Z, Z)) > ROW_TOL
    if not at.any() or Z.shape[1] == 0:
        return 1.0
    return float(min(1.0, np.linalg.svd(Z[at], compute_uv=False)[-1]))

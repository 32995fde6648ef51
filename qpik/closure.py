"""Loop closures: a closed-loop mechanism as a kinematic tree cut open, with the cut's
two frames held together (§3.3's closed-loop mechanisms).

A closure joins ``frame_a`` (on one branch) and ``frame_b`` (on the other). Its residual
is the pose of b in a, in a's axes: r = [R_aᵀ (p_b − p_a); log3(R_aᵀ R_b)], and a closure
type keeps some combinations of it at zero, the rows S r (S: k x 6, constant in a's axes):

``point``     3 rows: the two points coincide (a spherical joint at the cut);
``revolute``  5 rows: the points coincide and the rotation of b relative to a is about
              ``axis`` only (the two rotation rows normal to it), a hinge at the cut;
``planar``    2 rows: the points coincide within the plane normal to ``axis``, for a
              planar mechanism whose other rows vanish identically (a planar pin);
``frame``     6 rows: a weld;
``mask``      the listed rows of r ([x, y, z, rx, ry, rz] in a's axes).

``axis`` is in frame_a's coordinates. Closures are model data: ``[[closures]]`` in a
robot.toml (name, frame_a, frame_b, type, axis, mask), with ``actuated`` naming the
motors; every other joint of the mechanism is passive, a free variable of every QP.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .checks import Array
from .errors import RobotLoadError

TYPES = ("point", "revolute", "planar", "frame", "mask")
_KEYS = {"name": str, "frame_a": str, "frame_b": str, "type": str, "axis": list,
         "mask": list}


@dataclass(frozen=True)
class Closure:
    """One loop closure (see the module doc): its rows ``S`` (k x 6) in frame_a's axes."""

    name: str
    frame_a: str
    frame_b: str
    type: str = "point"
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    mask: tuple[int, ...] = ()
    S: Array = field(default_factory=lambda: np.eye(3, 6), compare=False, repr=False)

    @property
    def dim(self) -> int:
        """k, the closure's number of rows."""
        return self.S.shape[0]


def _normal_pair(axis: Array) -> Array:
    """Two unit vectors spanning the plane normal to ``axis`` (2 x 3)."""
    u = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(u, helper)
    t1 /= np.linalg.norm(t1)
    return np.vstack([t1, np.cross(u, t1)])


def closure_rows(kind: str, axis: Any = (0.0, 0.0, 1.0), mask: Any = ()) -> Array:
    """S (k x 6) of a closure type (module doc); ValueError naming what is wrong."""
    a = np.asarray(axis, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
        raise ValueError(f"axis must be 3 finite numbers, not all zero, got {axis!r}")
    S = np.zeros((0, 6))
    if kind in ("point", "revolute", "frame"):
        S = np.eye(3, 6)
    if kind == "revolute":
        R = np.zeros((2, 6))
        R[:, 3:] = _normal_pair(a)
        S = np.vstack([S, R])
    elif kind == "planar":
        S = np.zeros((2, 6))
        S[:, :3] = _normal_pair(a)
    elif kind == "frame":
        S = np.eye(6)
    elif kind == "mask":
        rows = [int(i) for i in mask]
        if not rows or len(set(rows)) != len(rows) or min(rows) < 0 or max(rows) > 5:
            raise ValueError(f"mask must list distinct rows in 0..5, got {list(mask)}")
        S = np.eye(6)[rows]
    elif kind != "point":
        raise ValueError(f"type must be one of {TYPES}, got {kind!r}")
    return S


def parse_closures(items: Any, where: str) -> list[Closure]:
    """The manifest's ``[[closures]]``: checked, each key named in the error."""
    if not isinstance(items, list):
        raise RobotLoadError(f"{where}: closures must be an array of tables ([[closures]])")
    out: list[Closure] = []
    for i, item in enumerate(items):
        key = f"{where}: closures[{i}]"
        if not isinstance(item, dict):
            raise RobotLoadError(f"{key}: expected a table")
        for k, v in item.items():
            if k not in _KEYS:
                raise RobotLoadError(f"{key}: unknown key {k!r}; known: {sorted(_KEYS)}")
            if not isinstance(v, _KEYS[k]):
                raise RobotLoadError(f"{key}.{k}: expected {_KEYS[k].__name__}, got "
                                     f"{type(v).__name__}")
        for k in ("name", "frame_a", "frame_b"):
            if k not in item:
                raise RobotLoadError(f"{key}: missing required key {k!r}")
        kind = item.get("type", "point")
        try:
            S = closure_rows(kind, item.get("axis", (0.0, 0.0, 1.0)), item.get("mask", ()))
        except (ValueError, TypeError) as exc:
            raise RobotLoadError(f"{key}: {exc}") from None
        if any(c.name == item["name"] for c in out):
            raise RobotLoadError(f"{key}.name: {item['name']!r} is already a closure's name")
        out.append(Closure(item["name"], item["frame_a"], item["frame_b"], kind,
                           tuple(float(x) for x in item.get("axis", (0.0, 0.0, 1.0))),
                           tuple(int(x) for x in item.get("mask", ())), S))
    return out


#: The closing step of a velocity-level step (:func:`close_step`): the residual it
#: reaches (m, rad), its cap of Gauss–Newton steps, and the damping λ² of each relative
#: to the largest diagonal entry of J_pᵀJ_p (the C++ twin: controller.hpp).
CLOSE_TOL = 1e-10
CLOSE_ITERATIONS = 4
CLOSE_DAMPING = 1e-12
#: Below this rotation angle (rad) a closure's drift takes the series of Hlog3
#: (:func:`qpik.tasks.closure.hlog3_along`): Pinocchio's Hlog3 divides by 1 − cos θ (NaN
#: at a closed weld, θ = 0) and loses its digits below about 3e-4 rad; the series' error
#: there is O(θ²‖w‖²), 2e-8 at 1e-3.
SMALL_ANGLE = 1e-3


def passive_index(robot: Any) -> Array:
    """The velocity coordinates of the passive joints (every one not actuated)."""
    return np.setdiff1d(np.arange(robot.nv), robot.actuated_index)


def _passive_solve(Jp: Array, r: Array) -> Array:
    """(J_pᵀJ_p + λ²I)⁻¹ J_pᵀ r, λ² = CLOSE_DAMPING·max(1, max diag J_pᵀJ_p)."""
    G = Jp.T @ Jp
    G[np.diag_indices_from(G)] += CLOSE_DAMPING * max(1.0, float(G.diagonal().max()))
    return np.linalg.solve(G, Jp.T @ r)


def close_step(robot: Any, q: Array, v: Array | None = None) -> Any:
    """q with its passive coordinates moved so that the loops close again: at most
    CLOSE_ITERATIONS Gauss–Newton steps Δ = −(J_pᵀJ_p + λ²I)⁻¹ J_pᵀ r on the stacked
    residual r (λ² = CLOSE_DAMPING·max(1, max diag J_pᵀJ_p): the minimum-norm step, also
    where closure rows are dependent), until ‖r‖∞ <= CLOSE_TOL. A step integrates to
    first order; this takes the second-order drift out of the integrated configuration
    (the closure rows' feedback still acts in the command). The motors' coordinates are
    not touched. With a velocity v (acceleration level): (q, v) with v's passive
    coordinates moved by the same rule so that J_c v = 0 at the closed q."""
    passive = passive_index(robot)
    if not passive.size:
        return q if v is None else (q, v)
    for it in range(CLOSE_ITERATIONS + 1):
        Jc = np.vstack([t.compute(q)[0] for t in robot._closures_at(q)])
        r = -np.concatenate([t._e for t in robot.closure_tasks()])
        if it == CLOSE_ITERATIONS or not float(np.abs(r).max()) > CLOSE_TOL:
            break
        dv = np.zeros(robot.nv)
        dv[passive] = -_passive_solve(Jc[:, passive], r)
        q = robot.integrate(q, dv, 1.0)
    if v is None:
        return q
    v = v.copy()
    v[passive] -= _passive_solve(Jc[:, passive], Jc @ v)
    return q, v


@dataclass
class ClosedConfiguration:
    """The outcome of :func:`close_loops`: the configuration ``q``, its ``status``
    ("solved": every closure's residual within tol; "unreachable": the passive joints'
    best, within their limits, still leaves a residual: no closed configuration near q
    for those motors), the largest closure residual (m or rad) and the residual's
    evaluations."""

    q: Array
    status: str
    residual: float
    iterations: int


#: close_loops starts the passive joints this share of their range inside their limits
#: (the trust-region method starts strictly inside its bounds).
INSIDE = 1e-9


def close_loops(robot: Any, q: Any, tol: float = 1e-10,
                max_iterations: int = 50) -> ClosedConfiguration:
    """Closed-loop forward kinematics: the actuated coordinates of ``q`` kept, the
    passive ones solved so that every closure of ``robot`` holds: the bounded nonlinear
    least squares of the stacked residuals S r over the passive joints within their
    limits, from q (scipy's trust-region reflective method with the closures' exact
    Jacobian), to ``tol`` (m, rad) in at most ``max_iterations`` evaluations. Returns a
    :class:`ClosedConfiguration`."""
    import scipy.optimize

    from . import checks

    q0 = robot.check_q(q).copy()
    tol = checks.number(tol, "tol", positive=True)
    max_iterations = checks.count(max_iterations, "max_iterations")
    if not robot.closures:
        raise ValueError(f"close_loops: {robot.name} has no loop closure")
    passive = passive_index(robot)
    # the passive joints' room to their limits from q0 (q0 moved inside them first)
    qt = q0[robot.tangent_index]
    lo, up = robot.tangent_q_min[passive], robot.tangent_q_max[passive]
    start = np.clip(qt[passive], lo, up)
    finite = np.isfinite(lo) & np.isfinite(up)
    inside = INSIDE * (up[finite] - lo[finite])
    start[finite] = np.clip(start[finite], lo[finite] + inside, up[finite] - inside)
    dv0 = np.zeros(robot.nv)
    dv0[passive] = start - qt[passive]
    base = robot.integrate(q0, dv0, 1.0)
    calls, last = [0], [None, None, None]  # (x, J, e) of the last evaluation

    def configuration(x: Array) -> Array:
        dv = np.zeros(robot.nv)
        dv[passive] = x
        return robot.integrate(base, dv, 1.0)

    def rows(x: Array) -> tuple[Array, Array]:
        # (the solver asks for the residual and then the Jacobian at one x: one update)
        if last[0] is None or not np.array_equal(last[0], x):
            qx = configuration(x)
            pairs = [t.compute(qx) for t in robot._closures_at(qx)]
            last[:] = [x.copy(), np.vstack([J for J, _ in pairs]),
                       np.concatenate([e for _, e in pairs])]
        return last[1], last[2]

    def residual(x: Array) -> Array:
        calls[0] += 1
        return -rows(x)[1]  # S r (e = −S r)

    def jacobian(x: Array) -> Array:
        return rows(x)[0][:, passive]

    x = np.zeros(passive.size)
    if passive.size and float(np.abs(residual(x)).max()) > tol:
        room = (lo - start, up - start)
        out = scipy.optimize.least_squares(residual, x, jacobian, bounds=room,
                                           method="trf", xtol=1e-15, ftol=1e-15,
                                           gtol=1e-15, max_nfev=max_iterations)
        x = out.x
    q_out = configuration(x)
    worst = float(np.abs(robot.closure_residual(q_out)).max())
    return ClosedConfiguration(q_out, "solved" if worst <= tol else "unreachable", worst,
                               calls[0])


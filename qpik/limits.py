"""Joint position and velocity limits as box bounds on qdot.

Position limits become velocity bounds through one step of length dt:
lower = gain·(q_min + margin − q)/dt and upper = gain·(q_max − margin − q)/dt,
intersected with ±v_max (and with qdot_prev ± accel_max·dt when given).

Why gain < 1: with gain = 1 a single step may land exactly on the limit, and the
bound then jumps from "far" to "zero" in one step, which is a velocity
discontinuity; with gain < 1 the remaining distance shrinks geometrically (by a
factor 1 − gain per step), so the joint approaches its limit smoothly and never
crosses it.

With ``accel_max`` the bounds are also intersected with qdot_prev ± accel_max·dt; where
that would empty the interval, the position and velocity limits win (the velocity
inside them closest to qdot_prev is the whole interval), so braking never pushes a joint
through its limit.

Position limits live in the tangent space: one per velocity coordinate, taken from the
joint's URDF limits for 1-DoF joints (nq = nv = 1) and ±inf for continuous joints, the
base and other multi-DoF joints (:attr:`qpik.Robot.tangent_q_min`), so that q_min − q is
read at ``q[robot.tangent_index]``; an unbounded coordinate is bounded by v_max alone.

A configuration already outside its limits never yields an empty interval: both
bounds then point back inside and both are capped at v_max, so the joint returns at
a bounded speed (between gain·distance/dt and v_max) instead of the QP becoming
infeasible.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import checks
from .checks import Array, fast_clip
from .robot import Robot

DEFAULT_GAIN = 0.5


def velocity_bounds(q: Array, q_min: Array, q_max: Array, v_max: Array, dt: float,
                    gain: float = DEFAULT_GAIN, margin: float = 0.0,
                    qdot_prev: Array | None = None, accel_max: Array | None = None,
                    out: tuple[Array, Array] | None = None) -> tuple[Array, Array]:
    """The array core of :func:`joint_velocity_bounds` (no validation, writes into ``out``);
    every argument is in the tangent space (nv entries; q as ``q[robot.tangent_index]``)."""
    lo, up = out if out is not None else (np.empty_like(q), np.empty_like(q))
    k = gain / dt
    np.multiply(k, q_min + margin - q, out=lo)
    np.multiply(k, q_max - margin - q, out=up)
    # Clip both to ±v_max: outside a limit the bound that points back inside is then
    # capped at v_max too, so the interval stays non-empty and the return speed bounded.
    fast_clip(lo, -v_max, v_max, out=lo)
    fast_clip(up, -v_max, v_max, out=up)
    if accel_max is not None and qdot_prev is not None:
        within_acceleration(lo, up, qdot_prev, accel_max, dt)
    return lo, up


def within_acceleration(lo: Array, up: Array, qdot_prev: Array, accel_max: Array,
                        dt: float) -> None:
    """Intersect [lo, up] (in place) with qdot_prev ± accel_max·dt. Where that empties it,
    the velocity inside [lo, up] closest to qdot_prev is the whole interval: the position
    and velocity limits win over the acceleration limit."""
    closest = fast_clip(qdot_prev, lo, up)
    np.maximum(lo, qdot_prev - accel_max * dt, out=lo)
    np.minimum(up, qdot_prev + accel_max * dt, out=up)
    bad = lo > up
    if bad.any():
        lo[bad] = up[bad] = closest[bad]


def joint_velocity_bounds(robot: Robot, q: Any, dt: float, gain: float = DEFAULT_GAIN,
                          margin: float = 0.0, qdot_prev: Any = None,
                          accel_max: Any = None) -> tuple[Array, Array]:
    """(lower, upper) bounds on qdot (rad/s, nv) that keep ``robot``'s q inside [q_min +
    ``margin``, q_max − ``margin``] after a step ``dt`` (s), closing at most the share
    ``gain`` of the distance to a limit per step, within ±v_max, and where ``accel_max``
    (rad/s²) is given within ``qdot_prev`` ± accel_max·dt."""
    q = robot.check_q(q)
    dt = checks.number(dt, "dt", positive=True)
    gain = checks.number(gain, "gain")
    margin = checks.number(margin, "margin")
    if not (0.0 < gain <= 1.0):
        raise ValueError(f"gain must be in (0, 1], got {gain}")
    if margin < 0 or np.any(2 * margin >= robot.tangent_q_max - robot.tangent_q_min):
        raise ValueError(f"margin must be >= 0 and smaller than half of every joint range, "
                         f"got {margin}")
    prev = None if qdot_prev is None else checks.vector(qdot_prev, "qdot_prev", robot.nv)
    acc = None
    if accel_max is not None:
        acc = checks.per_joint(accel_max, "accel_max", robot.nv)
        if np.any(acc <= 0):
            raise ValueError("accel_max must be positive")
        if prev is None:
            raise ValueError("accel_max needs qdot_prev (the previous joint velocity)")
    return velocity_bounds(q[robot.tangent_index], robot.tangent_q_min, robot.tangent_q_max,
                           robot.v_max, dt, gain, margin, prev, acc)

"""Resolved acceleration control: the hierarchy one derivative up (Luh, Walker and Paul,
the extension of resolved motion rate control that the chapter closes with).

At acceleration level the unknown is q̈. Each task asks J q̈ = ẍ with the reference of
:meth:`qpik.tasks.base.Task.compute_acceleration`, ẍ = ö + K_d (ȯ − J q̇) + K_p e − J̇ q̇,
J̇ q̇ from Pinocchio's classical frame acceleration at q̈ = 0; the levels, weights, strict
priorities (both methods), α scaling and the least-squares fallback are those of
:mod:`qpik.hierarchy`, with W weighing q̈ (eq. 3-43; W = M(q), the kinetic-energy
metric, with ``W="inertia"``).

The controller integrates semi-implicitly, q̇⁺ = q̇ + q̈ dt and q⁺ = q ⊕ q̇⁺ dt, so the
bounds on q̈ are those of the next velocity q̇⁺ (:func:`acceleration_bounds`): the
velocity level's position bound one step ahead and ±v_max, with an acceleration limit
the braking speed that lets it stop the joint at its position limit, and q̇ ± a_max dt;
where the acceleration limit cannot be met the position and velocity limits win
(:func:`qpik.limits.within_acceleration`).

Null-space braking. With the least-norm q̈ (eq. 3-49 one derivative up) the motion
that the tasks leave free is not controlled at all: it coasts, and at an unreachable
target, where the scaled or least-squares level 0 leaves the self-motion to itself, the
arm wanders at speed without end (the internal-motion instability of resolved
acceleration control). So the hierarchy is solved for y = q̈ − q̈₀, q̈₀ = −K_n q̇: each
level asks J y = ẍ − J q̈₀, the bounds and rows are shifted by q̈₀, and q̈ = y + q̈₀. For
one level this is q̈ = J⁺_W ẍ + (I − J⁺_W J)(−K_n q̇), eq. 3-42's general solution with
z = −K_n q̇: free joint velocities decay at the rate K_n (``null_damping``, 0: the plain
least-norm q̈), and the tasks' accelerations are unchanged.

Step damping. Near a singularity, and at a target out of reach, the least-squares q̈
in the direction the arm cannot move is huge; :mod:`qpik.singular`'s damping ρ = h‖r‖
prices it. Its h = dt·κ weighs a velocity residual; the acceleration reference carries
K_d times one, so the acceleration level takes h = dt·κ/K_d with the tasks' largest
K_d (:meth:`qpik.Controller.step_damping`). With both this and the braking, an arm
pulled toward an unreachable target stretches and comes to rest; without them it
wanders at 2 rad/s without end (tests/test_acceleration.py). A larger h (dt·κ itself)
over-damps a task with a large K_p e until it stalls.

Torques are τ = M(q) q̈ + h(q, q̇) (Pinocchio's RNEA); the torque limits |τ| <= τ_max are
the inequality rows [M; −M] q̈ <= [τ_max − h; τ_max + h] (:func:`torque_rows`), held
above every task. Where the bounds and the torque limits cannot both hold (a joint too
fast near its limit for its motor), the bounds win and the rows' status is "relaxed".
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from . import checks
from .checks import Array
from .limits import DEFAULT_GAIN, velocity_bounds, within_acceleration
from .robot import Robot

LEVELS = ("velocity", "acceleration")

#: K_n (1/s) of the null-space braking q̈₀ = −K_n q̇: the hierarchy's W-norm tie-break
#: is taken about q̈₀ instead of 0 (below).
NULL_DAMPING = 10.0


def braking_speed(distance: Array, accel_max: Array, dt: float) -> Array:
    """The largest next velocity q̇⁺ from which braking at accel_max, in steps of dt
    (q⁺ = q + q̇⁺ dt, then q̇ falling by a dt a step), stops within ``distance``.

    With x = q̇⁺/(a dt) and n = ⌊x⌋ more steps of braking, the travel is (n + 1)(x −
    n/2)·a dt², continuous and increasing in x; inverting it at u = d/(a dt²) gives
    n = ⌊(√(1 + 8u) − 1)/2⌋ and x = u/(n + 1) + n/2. On that curve every step brakes
    by exactly a dt, and one step from the limit (n = 0) it is q̇⁺ = d/dt."""
    u = np.maximum(distance, 0.0) / (accel_max * dt * dt)
    n = np.floor(0.5 * (np.sqrt(1.0 + 8.0 * u) - 1.0))
    return accel_max * dt * (u / (n + 1.0) + 0.5 * n)


def acceleration_bounds(q: Array, v: Array, q_min: Array, q_max: Array, v_max: Array,
                        dt: float, gain: float = DEFAULT_GAIN, margin: float = 0.0,
                        accel_max: Array | None = None,
                        out: tuple[Array, Array] | None = None) -> tuple[Array, Array]:
    """Bounds on q̈ (no validation, tangent-space arrays as :func:`qpik.limits.velocity_bounds`)
    that keep q and q̇ inside their limits after the step q̇⁺ = q̇ + q̈ dt."""
    # With an acceleration limit the braking speed replaces the velocity level's gain
    # line: following that line (the distance halving every step at gain 0.5) would
    # brake at q̇/(2 dt), beyond a_max at any speed above 2 a_max dt.
    lo, up = velocity_bounds(q, q_min, q_max, v_max, dt, gain if accel_max is None else 1.0,
                             margin, out=out)
    if accel_max is not None:
        np.minimum(up, braking_speed(q_max - margin - q, accel_max, dt), out=up)
        np.maximum(lo, -braking_speed(q - q_min - margin, accel_max, dt), out=lo)
        within_acceleration(lo, up, v, accel_max, dt)
    lo -= v
    lo /= dt
    up -= v
    up /= dt
    return lo, up


def joint_acceleration_bounds(robot: Robot, q: Any, v: Any, dt: float,
                              gain: float = DEFAULT_GAIN, margin: float = 0.0,
                              accel_max: Any = None) -> tuple[Array, Array]:
    """(lower, upper) bounds on q̈ that keep q and q̇ inside their limits after a step dt
    (validated form of :func:`acceleration_bounds`)."""
    q = robot.check_q(q)
    v = checks.vector(v, "v", robot.nv)
    dt = checks.number(dt, "dt", positive=True)
    gain = checks.number(gain, "gain")
    if not 0.0 < gain <= 1.0:
        raise ValueError(f"gain must be in (0, 1], got {gain}")
    margin = checks.number(margin, "margin")
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    acc = None
    if accel_max is not None:
        acc = checks.per_joint(accel_max, "accel_max", robot.nv)
        if np.any(acc <= 0):
            raise ValueError(f"accel_max must be positive, got {acc.tolist()}")
    return acceleration_bounds(q[robot.tangent_index], v, robot.tangent_q_min,
                               robot.tangent_q_max, robot.v_max, dt, gain, margin, acc)


def torque_rows(M: Array, h: Array, tau_max: Array, G: Array, b: Array) -> None:
    """Fill G (2n x n) and b (2n) with |M q̈ + h| <= τ_max as G q̈ <= b."""
    n = M.shape[0]
    G[:n] = M
    np.negative(M, out=G[n:])
    np.subtract(tau_max, h, out=b[:n])
    np.add(tau_max, h, out=b[n:])


def check_gains(name: str, kp: float, kd: float, dt: float) -> None:
    """The error dynamics ë + K_d ė + K_p e = 0, stepped as the controller integrates
    (ė⁺ = ė + dt ë, e⁺ = e + dt ė⁺), are stable iff K_d dt < 2 and K_p dt² < 4 − 2 K_d dt
    (Jury's test on their 2x2 step matrix: determinant 1 − K_d dt, trace 2 − K_d dt −
    K_p dt²). Gains outside that region are refused by name instead of diverging."""
    if kd * dt >= 2.0 or kp * dt * dt >= 4.0 - 2.0 * kd * dt:
        raise ValueError(f"task {name!r}: kp = {kp:g}, kd = {kd:g} at dt = {dt:g} s make the "
                         "acceleration level's error dynamics unstable (needs kd·dt < 2 and "
                         "kp·dt² < 4 − 2·kd·dt); give the task smaller kp and kd (defaults: "
                         "kp = gain², kd = 2·gain)")


def delayed_spectral_radius(kp: float, kd: float, dt: float, latency_steps: int) -> float:
    """The spectral radius of the error dynamics ë = −K_p e − K_d ė stepped as the plant
    steps (ė⁺ = ė + dt·u, e⁺ = e + dt·ė⁺) when the acceleration u that a step commands acts
    ``latency_steps`` periods later: the loop is stable iff it is below 1. Its state is
    (e, ė, the k commands in flight); k = 0 is :func:`check_gains`' 2x2 matrix."""
    k = int(latency_steps)
    n = 2 + k
    A = np.zeros((n, n))
    if k == 0:
        A[1, :2] = [-dt * kp, 1.0 - dt * kd]
        A[0, :2] = [1.0 + dt * A[1, 0], dt * A[1, 1]]
        return float(np.abs(np.linalg.eigvals(A)).max())
    A[1, 1], A[1, n - 1] = 1.0, dt  # ė⁺ = ė + dt·u (the oldest command in flight)
    A[0, 0], A[0, 1], A[0, n - 1] = 1.0, dt, dt * dt  # e⁺ = e + dt·ė⁺
    A[2, 0], A[2, 1] = -kp, -kd  # the new command
    for j in range(3, n):  # the others move one period on
        A[j, j - 1] = 1.0
    return float(np.abs(np.linalg.eigvals(A)).max())


def max_stable_latency(kp: float, kd: float, dt: float, limit: int = 1000) -> int:
    """The largest latency (periods) at which :func:`delayed_spectral_radius` < 1
    (−1: unstable even without latency)."""
    k = -1
    while k + 1 <= limit and delayed_spectral_radius(kp, kd, dt, k + 1) < 1.0:
        k += 1
    return k


def check_level(level: str) -> str:
    if level not in LEVELS:
        raise ValueError(f"level must be one of {LEVELS}, got {level!r}")
    return level


class Dynamics:
    """The reference engine's dynamics of one controller: M(q) by CRBA and h(q, q̇) by
    RNEA on a data of their own (apart from the kinematics), the torque rows above every
    level, the null-space braking q̈₀ = −K_n q̇ and the step's outputs (q̇⁺, q̈, τ).
    Buffers are allocated once."""

    def __init__(self, robot: Robot, tau_max: Array | None, null_damping: float) -> None:
        n = robot.nv
        self.robot, self.tau_max, self.null_damping = robot, tau_max, null_damping
        self._data = robot.model.createData()
        self.M = np.zeros((n, n))
        self.h = np.zeros(n)
        self._a0 = np.zeros(n)
        self._G, self._b = np.zeros((2 * n, n)), np.zeros(2 * n)
        self._lower = np.tril_indices(n, -1)

    def update(self, q: Array, v: Array | None) -> None:
        """M(q), and h(q, q̇) where v is given (only τ and the torque rows need it)."""
        model, data = self.robot.model, self._data
        pin.crba(model, data, q)
        M = self.M
        M[:] = data.M
        M[self._lower] = M.T[self._lower]  # the upper triangle mirrored, as the C++ twin
        # (CRBA's own output is only the upper one)
        if v is not None:
            self.h = pin.nonLinearEffects(model, data, q, v)

    def torque_rows(self) -> tuple[Array, Array] | None:
        """[M; −M] q̈ <= [τ_max − h; τ_max + h] at the last update (None: no limits)."""
        if self.tau_max is None:
            return None
        torque_rows(self.M, self.h, self.tau_max, self._G, self._b)
        return self._G, self._b

    def brake(self, v: Array, levels: list, lo: Array, up: Array,
              inequalities: list) -> tuple[Array, Array]:
        """The problem in y = q̈ − q̈₀, q̈₀ = −K_n q̇ (the module's null-space braking): the
        levels' ẍ − J q̈₀ (in place: they are this step's buffers), the inequality rows
        and the bounds shifted by q̈₀."""
        a0 = self._a0
        np.multiply(v, -self.null_damping, out=a0)
        for J, p, _ in levels:
            p -= J @ a0
        for i, (k, G, h) in enumerate(inequalities):
            inequalities[i] = (k, G, h - G @ a0)
        return lo - a0, up - a0

    def outputs(self, y: Array, v: Array, dt: float) -> tuple[Array, Array, Array]:
        """(q̇⁺, q̈, τ) from the hierarchy's y = q̈ − q̈₀: q̈ = y + q̈₀, q̇⁺ = q̇ + q̈ dt (the
        semi-implicit step) and τ = M q̈ + h."""
        qddot = y + self._a0
        return v + qddot * dt, qddot, self.M @ qddot + self.h

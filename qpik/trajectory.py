"""Simple reference trajectories for tasks: hold, offset, line, circle, sine.

A trajectory moves a task's reference by an offset o(t) in the task's own coordinates
(pose: [dx, dy, dz, rx, ry, rz] in base axes; position: [dx, dy, dz]; swivel: [ψ];
posture: one entry per joint) and supplies its rate ȯ(t) as feedforward, so that the
task asks for ṗ = ȯ(t) + K·e, and its second rate ö(t) (:meth:`Trajectory.acceleration`)
for the acceleration level (:mod:`qpik.acceleration`). Every trajectory starts at
o(0) = 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .checks import Array


@dataclass
class Trajectory:
    """Base: o(t) = 0. ``dim`` is set when the owning task is bound."""

    dim: int = field(default=0, init=False)
    kind: str = field(default="hold", init=False)

    def resize(self, dim: int) -> None:
        for attr in ("values", "delta"):
            if hasattr(self, attr) and len(getattr(self, attr)) != len(self.components()):
                raise ValueError(f"{self.kind} trajectory: {attr} has {len(getattr(self, attr))}"
                                 f" entries for {len(self.components())} components")
        self.dim = dim
        for c in self.components():
            if not 0 <= c < dim:
                raise ValueError(f"{self.kind} trajectory: component {c} out of range "
                                 f"0..{dim - 1}")

    def components(self) -> Sequence[int]:
        return ()

    def __call__(self, t: float) -> tuple[Array, Array]:
        return np.zeros(self.dim), np.zeros(self.dim)

    def acceleration(self, t: float) -> Array:
        """ö(t): zero for the piecewise-linear ones (their steps in ȯ are impulses that
        the acceleration level's velocity feedback absorbs)."""
        return np.zeros(self.dim)


Hold = Trajectory


@dataclass
class Offset(Trajectory):
    """A constant offset, reached at once: o(t) = values (on the listed components)."""

    values: Sequence[float] = ()
    comps: Sequence[int] = ()
    kind: str = field(default="offset", init=False)

    def components(self) -> Sequence[int]:
        return self.comps

    def __call__(self, t: float) -> tuple[Array, Array]:
        o = np.zeros(self.dim)
        o[list(self.comps)] = self.values
        return o, np.zeros(self.dim)


@dataclass
class Line(Trajectory):
    """A straight ramp from 0 to ``delta`` over ``duration`` seconds, then held."""

    delta: Sequence[float] = ()
    comps: Sequence[int] = ()
    duration: float = 1.0
    kind: str = field(default="line", init=False)

    def components(self) -> Sequence[int]:
        return self.comps

    def __call__(self, t: float) -> tuple[Array, Array]:
        o, v = np.zeros(self.dim), np.zeros(self.dim)
        s = min(max(t / self.duration, 0.0), 1.0)
        o[list(self.comps)] = s * np.asarray(self.delta)
        if 0.0 <= t < self.duration:
            v[list(self.comps)] = np.asarray(self.delta) / self.duration
        return o, v


@dataclass
class Circle(Trajectory):
    """A circle of ``radius`` in the plane of two components, starting at the centre's edge.

    The phase φ(t) turns at 2π/period; with ``ramp`` > 0 (s) its rate rises from 0 to
    that along a smoothstep, φ̇ = ω (3u² − 2u³) for u = t/ramp < 1, so that the reference
    starts at rest with a continuous acceleration instead of a velocity step.
    """

    radius: float = 0.05
    comps: Sequence[int] = (0, 1)
    period: float = 4.0
    ramp: float = 0.0
    kind: str = field(default="circle", init=False)

    def components(self) -> Sequence[int]:
        return self.comps

    def phase(self, t: float) -> tuple[float, float, float]:
        """(φ, φ̇, φ̈) at t."""
        w = 2 * np.pi / self.period
        if self.ramp <= 0.0 or t >= self.ramp:
            return w * (t - 0.5 * self.ramp), w, 0.0
        u = max(t, 0.0) / self.ramp
        return (w * self.ramp * (u**3 - 0.5 * u**4), w * (3 * u**2 - 2 * u**3),
                w * (6 * u - 6 * u**2) / self.ramp)

    def __call__(self, t: float) -> tuple[Array, Array]:
        o, v = np.zeros(self.dim), np.zeros(self.dim)
        phi, rate, _ = self.phase(t)
        a, b = self.comps
        o[a] = self.radius * (np.cos(phi) - 1.0)
        o[b] = self.radius * np.sin(phi)
        v[a] = -self.radius * rate * np.sin(phi)
        v[b] = self.radius * rate * np.cos(phi)
        return o, v

    def acceleration(self, t: float) -> Array:
        acc = np.zeros(self.dim)
        phi, rate, rate_dot = self.phase(t)
        a, b = self.comps
        c, s = np.cos(phi), np.sin(phi)
        acc[a] = self.radius * (-rate_dot * s - rate**2 * c)
        acc[b] = self.radius * (rate_dot * c - rate**2 * s)
        return acc


@dataclass
class Sine(Trajectory):
    """o_c(t) = amplitude · sin(2π t / period) on one component c."""

    amplitude: float = 0.1
    component: int = 0
    period: float = 4.0
    kind: str = field(default="sine", init=False)

    def components(self) -> Sequence[int]:
        return (self.component,)

    def __call__(self, t: float) -> tuple[Array, Array]:
        o, v = np.zeros(self.dim), np.zeros(self.dim)
        w = 2 * np.pi / self.period
        o[self.component] = self.amplitude * np.sin(w * t)
        v[self.component] = self.amplitude * w * np.cos(w * t)
        return o, v

    def acceleration(self, t: float) -> Array:
        acc = np.zeros(self.dim)
        w = 2 * np.pi / self.period
        acc[self.component] = -self.amplitude * w * w * np.sin(w * t)
        return acc

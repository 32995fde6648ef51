"""Simple reference trajectories for tasks: hold, offset, line, circle, sine.

A trajectory moves a task's reference by an offset o(t) in the task's own coordinates
(pose: [dx, dy, dz, rx, ry, rz] in base axes; position: [dx, dy, dz]; swivel: [ψ];
posture: one entry per joint) and supplies its rate ȯ(t) as feedforward, so that the
task asks for ṗ = ȯ(t) + K·e. Every trajectory starts at o(0) = 0.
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
    """A circle of ``radius`` in the plane of two components, starting at the centre's edge."""

    radius: float = 0.05
    comps: Sequence[int] = (0, 1)
    period: float = 4.0
    kind: str = field(default="circle", init=False)

    def components(self) -> Sequence[int]:
        return self.comps

    def __call__(self, t: float) -> tuple[Array, Array]:
        o, v = np.zeros(self.dim), np.zeros(self.dim)
        w = 2 * np.pi / self.period
        a, b = self.comps
        o[a] = self.radius * (np.cos(w * t) - 1.0)
        o[b] = self.radius * np.sin(w * t)
        v[a] = -self.radius * w * np.sin(w * t)
        v[b] = self.radius * w * np.cos(w * t)
        return o, v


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

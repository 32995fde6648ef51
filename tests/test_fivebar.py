"""The planar five-bar (robots/fivebar) against its closed-form inverse kinematics: each
motor angle from the effector's position by the triangle of its two links (the working
mode with both elbows outward), written here independently of the model."""

import math

import numpy as np
import pytest
from conftest import robot

import qpik
from qpik.tasks import PositionTask


def inverse(p: np.ndarray, d: float, a: float, b: float) -> np.ndarray:
    """(θ1, θ2): motor i at (∓d/2, 0) turned from +x to its proximal link, the elbow of
    arm 1 counter-clockwise of the base–effector line and arm 2's clockwise of it."""
    out = []
    for x0, side in ((-d / 2, 1.0), (d / 2, -1.0)):
        dx, dy = p[0] - x0, p[1]
        rho = math.hypot(dx, dy)
        out.append(math.atan2(dy, dx) + side * math.acos((a * a + rho * rho - b * b)
                                                          / (2 * a * rho)))
    return np.array(out)


def geometry(r) -> tuple[float, float, float]:
    return r.parameters["d"], r.parameters["a"], r.parameters["b"]


def test_the_homes_motors_are_the_inverse_of_its_effector():
    r = robot("fivebar")
    p = r.frame_pose(r.home).translation
    np.testing.assert_allclose(p, [0.0, 0.25, 0.0], atol=1e-12)
    np.testing.assert_allclose(r.home[r.actuated_q], inverse(p, *geometry(r)), atol=1e-12)


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_the_motor_velocities_are_the_inverse_kinematics_differentiated(engine):
    """The effector on a 4 cm circle (x, y; streamed with its velocity): at every step
    the motors' command equals the closed-form inverse kinematics differentiated along
    the effector's path, (IK(p⁺) − IK(p))/dt, to 1e-6 rad/s; the loop stays closed."""
    r = robot("fivebar")
    geo = geometry(r)
    dt, n, radius = 1e-2, 400, 0.04
    c = qpik.Controller(r, dt, engine=engine)
    hand = c.add_task(PositionTask(gain=30.0, mask=[0, 1]), 0)
    q = r.home.copy()
    p0 = r.frame_pose(q).translation.copy()
    worst = 0.0
    for k in range(n):
        phi, w = 2 * math.pi * k / n, 2 * math.pi / (n * dt)
        hand.set_target(p0 + radius * np.array([math.cos(phi) - 1, math.sin(phi), 0.0]),
                        radius * w * np.array([-math.sin(phi), math.cos(phi), 0.0]))
        q_next = c.step(q)
        assert c.last.status == "optimal"
        assert np.abs(r.closure_residual(q_next)).max() <= 1e-10
        rate = (inverse(r.frame_pose(q_next).translation, *geo)
                - inverse(r.frame_pose(q).translation, *geo)) / dt
        worst = max(worst, float(np.abs(rate - c.last.qdot_actuated).max()))
        q = q_next
    assert c.engine == engine and worst < 1e-6
    assert np.abs(r.frame_pose(q).translation - p0).max() < 1e-3  # once round

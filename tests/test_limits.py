"""Issue 3: joint limits as velocity bounds, recovery from outside, and invariance."""

import numpy as np
import pytest
from conftest import robot

import qpik


def test_bounds_formula():
    r = robot("srs7")
    q = r.home
    lo, up = qpik.joint_velocity_bounds(r, q, 0.01, gain=0.5)
    np.testing.assert_allclose(lo, np.maximum(0.5 * (r.q_min - q) / 0.01, -r.v_max))
    np.testing.assert_allclose(up, np.minimum(0.5 * (r.q_max - q) / 0.01, r.v_max))
    _lo2, up2 = qpik.joint_velocity_bounds(r, q, 0.01, qdot_prev=np.zeros(7), accel_max=10.0)
    np.testing.assert_allclose(up2, np.minimum(up, 0.1))


@pytest.mark.parametrize("outside", [0.01, 0.5])
def test_outside_the_limits_moves_back_at_bounded_speed(outside):
    r = robot("panda")
    dt = 1e-3
    for j in range(r.nv):
        for side in (-1, 1):
            q = r.home.copy()
            q[j] = (r.q_min[j] - outside) if side < 0 else (r.q_max[j] + outside)
            lo, up = qpik.joint_velocity_bounds(r, q, dt)
            assert np.all(lo <= up)
            assert (lo[j] > 0) if side < 0 else (up[j] < 0)  # pointed back inside
            assert np.all(np.abs(lo) <= r.v_max) and np.all(np.abs(up) <= r.v_max)
            # The QP stays feasible and the joint heads back.
            J = r.jacobian(q)
            res = qpik.solve_velocity_qp(J, np.zeros(6), None, lo, up)
            assert np.all(np.isfinite(res.qdot)) and np.all(res.qdot >= lo)
            assert np.all(res.qdot <= up)
            assert side * res.qdot[j] < 0


@pytest.mark.parametrize("name", ["srs7", "panda"])
def test_integrating_bounded_velocities_never_leaves_the_limits(name, rng):
    r = robot(name)
    dt = 1e-2
    q = r.home.copy()
    qp = qpik.VelocityQP(r.nv, 6, solver="daqp")
    closest = np.inf
    for k in range(10_000):
        if k % 500 == 0:
            pdot = rng.standard_normal(6) * rng.uniform(0.1, 3.0)  # random, often too fast
        lo, up = qpik.joint_velocity_bounds(r, q, dt)
        res = qp.solve(r.jacobian(q), pdot, None, lo, up)
        assert np.all(res.qdot >= lo) and np.all(res.qdot <= up)
        q = r.integrate(q, res.qdot, dt)
        assert np.all(q >= r.q_min) and np.all(q <= r.q_max), (k, q)
        closest = min(closest, float(np.min(np.minimum(q - r.q_min, r.q_max - q))))
    # The random targets drove joints onto their limits: the property was exercised.
    assert closest < 1e-3


def test_bad_dt_gain_margin():
    r = robot("srs7")
    with pytest.raises(ValueError, match="dt"):
        qpik.joint_velocity_bounds(r, r.home, 0.0)
    with pytest.raises(ValueError, match="gain"):
        qpik.joint_velocity_bounds(r, r.home, 0.01, gain=1.5)
    with pytest.raises(ValueError, match="margin"):
        qpik.joint_velocity_bounds(r, r.home, 0.01, margin=10.0)
    with pytest.raises(ValueError, match="qdot_prev"):
        qpik.joint_velocity_bounds(r, r.home, 0.01, accel_max=1.0)


def test_acceleration_bound_never_pushes_through_a_position_limit():
    r = robot("planar2r")
    q = r.q_max - 1e-3
    lo, up = qpik.joint_velocity_bounds(r, q, 1e-3, qdot_prev=np.ones(2), accel_max=1.0)
    assert np.all(q + 1e-3 * up <= r.q_max)  # the joint stops at its limit
    assert np.all(lo <= up)


def test_braking_at_a_limit_never_crosses_it():
    """A joint on its upper limit still moving up: the acceleration limit cannot stop it
    in one step, and the position limit wins (the bound is exactly the limit's 0)."""
    from qpik.limits import velocity_bounds

    lo, up = velocity_bounds(np.array([0.0]), np.array([-10.0]), np.array([0.0]),
                             np.array([2.0]), 1e-3, 0.5, 0.0, np.array([0.5]),
                             np.array([100.0]))
    assert up[0] <= 0.0 and lo[0] <= up[0]

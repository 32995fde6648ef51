"""Issue 3: closed forms of eqs. 3-49/3-50 and the null-space projector."""

import numpy as np
import pytest
from helpers import random_problem, w_norm

import qpik


def lagrange_solution(J, pdot, W):
    """Independent solve of eqs. 3-45/3-46 as one KKT system."""
    m, n = J.shape
    K = np.block([[2 * W, -J.T], [J, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([np.zeros(n), pdot]))[:n]


def test_weighted_min_norm_solves_the_kkt_system(rng):
    for _ in range(300):
        J, W, p = random_problem(rng)
        x = qpik.weighted_min_norm(J, p, W)
        np.testing.assert_allclose(x, lagrange_solution(J, p, W), atol=1e-9)
        np.testing.assert_allclose(J @ x, p, atol=1e-10)


def test_pseudo_inverse_and_diagonal_paths(rng):
    for _ in range(100):
        J, _, p = random_problem(rng)
        np.testing.assert_allclose(qpik.weighted_min_norm(J, p), np.linalg.pinv(J) @ p,
                                   atol=1e-10)  # eq. 3-50
        d = rng.uniform(0.1, 5.0, J.shape[1])
        np.testing.assert_allclose(qpik.weighted_min_norm(J, p, d),
                                   qpik.weighted_min_norm(J, p, np.diag(d)), atol=1e-10)


def test_nullspace_projector_properties(rng):
    for _ in range(100):
        J, W, p = random_problem(rng)
        N = qpik.nullspace_projector(J, W)
        n = J.shape[1]
        np.testing.assert_allclose(J @ N, 0, atol=1e-10)
        np.testing.assert_allclose(N @ N, N, atol=1e-10)
        np.testing.assert_allclose(W @ N, (W @ N).T, atol=1e-10)
        assert np.linalg.matrix_rank(N, tol=1e-8) == n - np.linalg.matrix_rank(J)
        best = qpik.weighted_min_norm(J, p, W)
        for _ in range(5):
            other = best + N @ rng.standard_normal(n)  # eq. 3-42
            np.testing.assert_allclose(J @ other, p, atol=1e-9)
            assert w_norm(other, W) >= w_norm(best, W) - 1e-12


def test_projector_of_rank_deficient_J(rng):
    J = rng.standard_normal((3, 2)) @ rng.standard_normal((2, 6))  # rank 2
    N = qpik.nullspace_projector(J)
    assert np.linalg.matrix_rank(N, tol=1e-8) == 4
    np.testing.assert_allclose(J @ N, 0, atol=1e-10)


def test_rank_deficient_J_raises_with_analysis():
    J = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]])
    with pytest.raises(qpik.SingularJacobianError) as err:
        qpik.weighted_min_norm(J, [1.0, 2.0])
    assert err.value.analysis.rank == 1


@pytest.mark.parametrize("W, match", [
    (np.array([[1.0, 0.5], [0.0, 1.0]]), "not symmetric"),
    (np.array([[1.0, 2.0], [2.0, 1.0]]), "not positive definite"),
    (np.array([1.0, -1.0]), "not positive definite"),
    (np.eye(3), "wrong shape"),
    (np.ones(3), "wrong shape"),
])
def test_bad_W(W, match):
    with pytest.raises(ValueError, match=match):
        qpik.weighted_min_norm(np.eye(2), [1.0, 1.0], W)


def test_damped_least_squares_formula_and_adaptive_damping(rng):
    for _ in range(50):
        J, W, p = random_problem(rng)
        lam = 0.3
        want = np.linalg.solve(W, J.T) @ np.linalg.solve(J @ np.linalg.solve(W, J.T)
                                                         + lam**2 * np.eye(6), p)
        np.testing.assert_allclose(qpik.damped_least_squares(J, p, lam, W), want, atol=1e-10)
        # Regular configuration: adaptive damping gives the exact solution.
        np.testing.assert_allclose(
            qpik.damped_least_squares(J, p, lam, W, adaptive=True, threshold=0.05),
            qpik.weighted_min_norm(J, p, W), atol=1e-10)
    # Near a singularity the adaptive damping switches on and bounds the speed.
    J = np.array([[1.0, 1.0], [0.0, 1e-4]])
    exact = qpik.resolved_rate(J, [0.0, 1.0])
    damped = qpik.damped_least_squares(J, [0.0, 1.0], 0.1, adaptive=True, threshold=0.05)
    assert np.abs(exact).max() > 1e3 and np.abs(damped).max() < 10

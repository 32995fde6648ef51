"""Issue 4: strict priorities on random matrices, both methods."""

import numpy as np
import pytest
from helpers import random_problem

import qpik
from qpik.hierarchy import solve_hierarchy


def well_posed(rng, dims, n=7):
    """Levels whose projected Jacobians are well conditioned (σ >= 0.1 after whitening)."""
    while True:
        levels = [(rng.standard_normal((m, n)), rng.standard_normal(m)) for m in dims]
        A = rng.standard_normal((n, n))
        W = A @ A.T / n + 0.3 * np.eye(n)
        L = np.linalg.cholesky(W)
        N = np.eye(n)
        ok = True
        for J, _ in levels:
            B = np.linalg.solve(L, J.T).T @ N
            s = np.linalg.svd(B, compute_uv=False)
            rank = min(np.linalg.matrix_rank(B), len(s))
            if s[:rank].min() < 0.1 or rank == 0:
                ok = False
                break
            N = N - np.linalg.pinv(B) @ B
        if ok:
            return levels, W


@pytest.mark.parametrize("dims", [[6, 1], [4, 2], [3, 2, 1], [2, 3, 7], [6, 3]])
def test_qp_and_nullspace_agree_without_active_bounds(dims, rng):
    for _ in range(60):
        levels, W = well_posed(rng, dims)
        big = 1e3
        a = solve_hierarchy(levels, W, -big, big, method="qp", solver="daqp")
        b = solve_hierarchy(levels, W, -big, big, method="nullspace")
        assert a.status == "optimal" and b.method_used == "nullspace"
        np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-8)


@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_level_one_alone_is_weighted_min_norm(method, rng):
    for _ in range(100):
        J, W, p = random_problem(rng)
        r = solve_hierarchy([(J, p)], W, method=method, solver="daqp")
        np.testing.assert_allclose(r.qdot, qpik.weighted_min_norm(J, p, W), atol=1e-9)


@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_lower_levels_never_change_higher_residuals(method, rng):
    for _ in range(60):
        levels, W = well_posed(rng, [3, 2])
        lo, up = -np.full(7, 3.0), np.full(7, 3.0)
        base = solve_hierarchy(levels[:1], W, lo, up, method=method, solver="daqp")
        for _ in range(3):
            extra = (rng.standard_normal((4, 7)), 10 * rng.standard_normal(4))
            r = solve_hierarchy([levels[0], extra], W, lo, up, method=method, solver="daqp")
            assert abs(r.residuals[0] - base.residuals[0]) <= 1e-9
        # and changing the second level's target leaves the first one's residual alone
        r1 = solve_hierarchy(levels, W, lo, up, method=method, solver="daqp")
        changed = [levels[0], (levels[1][0], levels[1][1] + 5.0)]
        r2 = solve_hierarchy(changed, W, lo, up, method=method, solver="daqp")
        assert abs(r1.residuals[0] - r2.residuals[0]) <= 1e-9


@pytest.mark.parametrize("solver", ["daqp", "quadprog", "osqp", "proxqp"])
@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_bounds_hold_at_every_level(method, solver, rng):
    for _ in range(40):
        levels, W = well_posed(rng, [3, 3, 7])
        lo, up = -rng.uniform(0.05, 0.5, 7), rng.uniform(0.05, 0.5, 7)
        r = solve_hierarchy(levels, W, lo, up, method=method, solver=solver)
        assert np.all(r.qdot >= lo) and np.all(r.qdot <= up)
        assert r.status in ("optimal", "scaled", "least_squares")
        assert len(r.residuals) == 3


def test_infeasible_primary_is_scaled_and_secondary_respects_it(rng):
    levels, W = well_posed(rng, [3, 2])
    J1, p1 = levels[0]
    lo, up = -0.1 * np.ones(7), 0.1 * np.ones(7)
    r = solve_hierarchy([(J1, 100 * p1), levels[1]], W, lo, up, solver="daqp")
    assert r.status == "scaled" and 0 < r.alpha < 1
    np.testing.assert_allclose(J1 @ r.qdot, r.alpha * 100 * p1, atol=1e-6)
    assert np.all(r.qdot >= lo - 1e-15) and np.all(r.qdot <= up + 1e-15)


def test_bad_levels():
    with pytest.raises(ValueError, match="levels"):
        solve_hierarchy([])
    with pytest.raises(ValueError, match=r"levels\[1\] pdot"):
        solve_hierarchy([(np.eye(3), np.ones(3)), (np.eye(3), np.ones(2))])
    with pytest.raises(ValueError, match="method"):
        solve_hierarchy([(np.eye(3), np.ones(3))], method="magic")


@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_row_weights_decide_between_conflicting_tasks_of_one_level(method):
    # Two tasks at the same priority ask x0 = 1 and x0 = 2 with weights 1 and 100:
    # the weighted least-squares answer is (1 + 200) / 101.
    J = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    p = np.array([1.0, 2.0])
    r = solve_hierarchy([(J, p, np.array([1.0, 100.0]))], None, -10.0, 10.0, method=method,
                        solver="daqp")
    assert r.qdot[0] == pytest.approx(201.0 / 101.0, abs=1e-7)

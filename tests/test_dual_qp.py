"""The compiled step's QP solver (qpik/_core/dual_qp.cpp, Goldfarb–Idnani) on its own,
held to quadprog through qpsolvers (an independent implementation of the same problem),
on degenerate problems of the kind that hung eiquadprog (issue 28), and to its cap."""

import numpy as np
import pytest
import qpsolvers

from qpik import _compiled


def reference(H, g, C, c0):
    """min ½xᵀHx + gᵀx s.t. C x + c0 >= 0, by quadprog (qpsolvers' G x <= h form)."""
    return qpsolvers.solve_qp(H, g, G=-C, h=c0, solver="quadprog")


def random_spd(rng, n, cond=1e3):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return Q @ np.diag(np.geomspace(1.0, 1.0 / cond, n)) @ Q.T


def unit_rows(C):
    return C / np.linalg.norm(C, axis=1, keepdims=True)


@pytest.mark.parametrize("seed", range(40))
def test_random_qps_equal_quadprog(seed):
    """Bounds and general rows binding: the minimiser of an independent solver to 1e-9
    (relative to the solution's size)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 12))
    m = int(rng.integers(1, 3 * n))
    H = random_spd(rng, n)
    g = 3.0 * rng.standard_normal(n)
    C = unit_rows(rng.standard_normal((m, n)))
    x_free = -np.linalg.solve(H, g)
    # offsets that leave the unconstrained minimum outside about half of the rows
    c0 = -C @ x_free + rng.uniform(-1.0, 0.5, m)
    x_ref = reference(H, g, C, c0)
    status, x, iterations = _compiled.dual_qp(H, g, C, c0)
    if x_ref is None:  # quadprog: infeasible
        assert status == "infeasible"
        return
    assert status == "optimal", status
    assert np.abs(x - x_ref).max() <= 1e-9 * max(1.0, np.abs(x_ref).max())
    assert (C @ x + c0 >= -1e-12 * np.maximum(1.0, np.abs(c0))).all()
    assert 1 <= iterations <= 10 * (n + m) + 10


@pytest.mark.parametrize("seed", range(10))
def test_an_identity_hessian_equals_quadprog(seed):
    """H = I exactly (the cascade's well-conditioned coordinates, where the solver skips
    its factorisation): the same minimiser as quadprog's."""
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 10))
    m = int(rng.integers(1, 3 * n))
    g = 3.0 * rng.standard_normal(n)
    C = unit_rows(rng.standard_normal((m, n)))
    c0 = C @ g + rng.uniform(-1.0, 0.5, m)
    x_ref = reference(np.eye(n), g, C, c0)
    status, x, _ = _compiled.dual_qp(np.eye(n), g, C, c0)
    if x_ref is None:
        assert status == "infeasible"
        return
    assert status == "optimal", status
    assert np.abs(x - x_ref).max() <= 1e-9 * max(1.0, np.abs(x_ref).max())
    assert np.abs(x + g).max() > 1e-6  # some row binds: the comparison is not vacuous


def test_more_rows_through_a_vertex_than_variables():
    """A degenerate vertex: 12 rows of a 3-variable QP pass through the minimiser (four
    copies of each bound, some scaled by round-off), the unconstrained minimum far
    outside. Each copy past the first is linearly dependent on the active set: the case
    where eiquadprog excluded the row, picked it again and never returned."""
    H = np.diag([1e-6, 1.0, 1e3])
    g = -np.array([40.0, 20.0, 5e3])
    base = np.eye(3)
    C = np.vstack([base * (1.0 + k * 1e-16) for k in range(4)])
    C = np.vstack([-C, C])  # x <= 1 and x >= -1, four times each
    c0 = np.ones(len(C))
    status, x, iterations = _compiled.dual_qp(H, g, C, c0)
    assert status == "optimal"
    np.testing.assert_allclose(x, [1.0, 1.0, 1.0], atol=1e-12)
    assert iterations < 50


def test_dependent_rows_with_different_offsets():
    """Parallel rows with different offsets (a tighter copy of a bound), and a row that is
    a combination of two others: the answer is quadprog's."""
    rng = np.random.default_rng(5)
    H = random_spd(rng, 4, cond=1e8)
    g = 100.0 * rng.standard_normal(4)
    r = unit_rows(rng.standard_normal((2, 4)))
    combo = unit_rows((r[0] + r[1])[None, :])
    C = np.vstack([r, r, combo, np.eye(4), -np.eye(4)])
    c0 = np.concatenate([[0.5, 0.5], [0.3, 0.2], [0.4], np.ones(4), np.ones(4)])
    status, x, _ = _compiled.dual_qp(H, g, C, c0)
    x_ref = reference(H, g, C, c0)
    assert status == "optimal"
    assert np.abs(x - x_ref).max() <= 1e-8 * max(1.0, np.abs(x_ref).max())


def test_infeasible_rows_are_a_status():
    H, g = np.eye(2), np.zeros(2)
    C = np.array([[1.0, 0.0], [-1.0, 0.0]])
    c0 = np.array([-1.0, -1.0])  # x >= 1 and x <= -1
    status, _, _ = _compiled.dual_qp(H, g, C, c0)
    assert status == "infeasible"


def test_the_iteration_cap_is_a_status():
    """Three rows to add, one pass allowed: the cap is reported, not exceeded."""
    H, g = np.eye(3), -10.0 * np.ones(3)
    C, c0 = -np.eye(3), np.ones(3)
    status, _, iterations = _compiled.dual_qp(H, g, C, c0, max_iterations=1)
    assert status == "iteration cap reached"
    assert iterations == 2  # the pass that found the cap
    status, x, _ = _compiled.dual_qp(H, g, C, c0)
    assert status == "optimal"
    np.testing.assert_allclose(x, 1.0, atol=1e-14)


def test_an_indefinite_hessian_is_a_status():
    status, _, _ = _compiled.dual_qp(np.diag([1.0, -1.0]), np.zeros(2), np.eye(2),
                                     np.ones(2))
    assert status == "Hessian not positive definite"


def test_mismatched_shapes_are_a_named_error():
    with pytest.raises(ValueError, match="dual_qp"):
        _compiled.dual_qp(np.eye(2), np.zeros(3), np.eye(2), np.ones(2))


def test_the_name_results_give_is_the_extensions():
    from qpik import engine

    assert engine.COMPILED_SOLVER == _compiled.COMPILED_QP

"""Issue 2: properties of analyze() on arbitrary matrices (hypothesis)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import qpik


@st.composite
def jacobians(draw):
    m = draw(st.integers(1, 7))
    n = draw(st.integers(1, 8))
    r = draw(st.integers(0, min(m, n)))
    A = draw(arrays(float, (m, max(r, 1)), elements=st.floats(-3, 3)))
    B = draw(arrays(float, (max(r, 1), n), elements=st.floats(-3, 3)))
    return A @ B if r > 0 else np.zeros((m, n))


@settings(max_examples=300, deadline=None)
@given(jacobians())
def test_rank_nullity_and_subspaces(J):
    a = qpik.analyze(J)
    m, n = J.shape
    assert a.rank + a.null_space.shape[1] == n  # eq. 3-41
    assert a.range_space.shape == (m, a.rank)
    assert a.blocked_directions.shape == (m, m - a.rank)
    scale = max(1.0, np.abs(J).max())
    np.testing.assert_allclose(J @ a.null_space, 0.0, atol=1e-8 * scale * n)
    # Blocked directions are orthogonal to everything J can produce.
    np.testing.assert_allclose(a.blocked_directions.T @ J, 0.0, atol=1e-8 * scale * n)
    np.testing.assert_allclose(a.null_space.T @ a.null_space, np.eye(n - a.rank), atol=1e-10)
    assert a.rank == np.linalg.matrix_rank(J, tol=a.tolerance)
    if m <= n:
        # sqrt(det(J Jᵀ)): compare squares, det itself is only accurate to eps·‖J‖^(2m).
        with np.errstate(divide="ignore"):  # entries near 1e-275 underflow in det's LU
            det = np.linalg.det(J @ J.T)
        np.testing.assert_allclose(a.manipulability**2, det,
                                   atol=1e-10 * (scale * n) ** (2 * m), rtol=1e-8)

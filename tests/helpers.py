"""Random problem generators shared by the resolution tests."""

import numpy as np


def random_problem(rng: np.random.Generator, m: int = 6, n: int = 7):
    """J of full row rank with σ_min >= 0.2, a random SPD W and a random ṗ."""
    while True:
        J = rng.standard_normal((m, n))
        if np.linalg.svd(J, compute_uv=False)[-1] > 0.2:
            break
    A = rng.standard_normal((n, n))
    W = A @ A.T / n + 0.3 * np.eye(n)
    return J, W, rng.standard_normal(m)


def w_norm(x, W):
    return float(x @ (W * x if W.ndim == 1 else W @ x))

"""Random problem generators shared by the resolution tests, and the peers' guard."""

import os

import numpy as np
import pytest

from qpik.bench import peers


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


def _not_here(msg: str) -> None:
    """Skip with ``msg`` (how to install), or fail under QPIK_REQUIRE_PEERS=1, set by
    .ci/run, which installs every peer."""
    if os.environ.get("QPIK_REQUIRE_PEERS") == "1":
        pytest.fail(msg + " (QPIK_REQUIRE_PEERS=1: not skipping)")
    pytest.skip(msg)


def require_peers():
    missing = peers.missing()
    if missing:
        _not_here(f"peers not installed ({', '.join(missing)}): pip install -e '.[bench]'")


def peer_python(env: str, peer: str) -> str:
    """The Python of a peer's own environment ($env), or a skip saying how to make one."""
    python = os.environ.get(env)
    if not python:
        _not_here(f"{peer}'s environment not given: set {env} (see the README)")
    return python

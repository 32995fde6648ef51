"""Random problem generators shared by the resolution tests, and the peers' guard."""

import contextlib
import io
import os
import subprocess

import numpy as np
from optional import unavailable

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


def lexicographic(levels, W, lo, up, solver="piqp"):
    """The strict-priority answer written from the definition, independently of qpik's
    cascade: a sequence of QPs through qpsolvers. Level k minimises ‖J_k x − ṗ_k‖²
    within the bounds while every higher level keeps its optimal value; since J_j x is
    the same at every optimum of level j (its objective is strictly convex in J_j x),
    keeping the value is the equality J_j x = J_j x_j*. The W-smallest point of what is
    left decides the rest (eq. 3-49). None when a QP fails."""
    import qpsolvers

    n = lo.size
    A, b = np.zeros((0, n)), np.zeros(0)
    for J, p in levels:
        x = qpsolvers.solve_qp(J.T @ J, -J.T @ p, A=A if b.size else None,
                               b=b if b.size else None, lb=lo, ub=up, solver=solver)
        if x is None:
            return None
        A, b = np.vstack([A, J]), np.concatenate([b, J @ x])
    return qpsolvers.solve_qp(W, np.zeros(n), A=A, b=b, lb=lo, ub=up, solver=solver)


def w_norm(x, W):
    return float(x @ (W * x if W.ndim == 1 else W @ x))


def _not_here(msg: str) -> None:
    """Skip with ``msg`` (how to install), or fail under QPIK_REQUIRE_PEERS, set by
    .ci/run, which installs every peer (tests/optional.py)."""
    unavailable("QPIK_REQUIRE_PEERS", msg)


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


def run_cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    """``qpik ARGS`` run by qpik.cli.main in this process, in ``cwd``, its stdout and
    stderr captured: what the command prints and returns, as a subprocess would show
    it, without a second interpreter and its 1.5 s of imports. For the commands that
    print a report or an error and end (a demo, a server or a pipe gets a process); an
    exception main() does not turn into a message fails the test as a traceback would."""
    from qpik.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse's --help, --version and usage errors
                # (as the interpreter maps it: None is 0, a message is 1)
                code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["qpik", *args], code, out.getvalue(), err.getvalue())

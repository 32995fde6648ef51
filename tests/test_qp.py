"""Issue 3: the velocity QP against the closed form, with bounds, infeasibility, fallbacks."""

import numpy as np
import pytest
from helpers import random_problem, w_norm
from scipy.optimize import lsq_linear

import qpik
from qpik import backends

ACCURACY = {"daqp": 1e-9, "quadprog": 1e-9, "clarabel": 1e-9, "piqp": 1e-9,
            "osqp": 1e-7, "proxqp": 1e-7}
SOLVERS = qpik.available_solvers()


def test_required_backends_available():
    assert {"osqp", "proxqp", "daqp", "quadprog", "clarabel"} <= set(SOLVERS)


@pytest.mark.parametrize("solver", SOLVERS)
def test_no_active_bound_equals_closed_form(solver, rng):
    worst = 0.0
    qp = qpik.VelocityQP(7, 6, solver=solver)
    for _ in range(500):
        J, W, p = random_problem(rng)
        x_closed = qpik.weighted_min_norm(J, p, W)
        box = 2 * np.abs(x_closed).max() + 1.0
        r = qp.solve(J, p, W, -box, box)
        assert r.status == "optimal" and r.alpha == 1.0
        assert r.active_lower.size == 0 and r.active_upper.size == 0
        worst = max(worst, np.abs(r.qdot - x_closed).max() / max(1.0, np.abs(x_closed).max()))
    assert worst <= ACCURACY.get(solver, 1e-7), worst


def reference_qp(J, p, W, lo, up):
    """An independent solve of the same QP: SciPy's trust-constr is too loose, so use
    clarabel through qpsolvers with its generic (not qpik's) interface."""
    import qpsolvers
    import scipy.sparse as sp

    return qpsolvers.solve_qp(sp.csc_matrix(W), np.zeros(len(lo)), A=sp.csc_matrix(J), b=p,
                              lb=lo, ub=up, solver="clarabel", tol_gap_abs=1e-12,
                              tol_gap_rel=1e-12, tol_feas=1e-12)


@pytest.mark.parametrize("solver", SOLVERS)
def test_active_bounds_feasible_by_construction(solver, rng):
    hits = 0
    for _ in range(100):
        J, W, _ = random_problem(rng)
        lo, up = -rng.uniform(0.2, 1.0, 7), rng.uniform(0.2, 1.0, 7)
        x_star = rng.uniform(lo, up)
        p = J @ x_star
        r = qpik.solve_velocity_qp(J, p, W, lo, up, solver=solver)
        assert r.status == "optimal"
        assert np.all(r.qdot >= lo) and np.all(r.qdot <= up)
        np.testing.assert_allclose(J @ r.qdot, p, atol=1e-6)
        ref = reference_qp(J, p, W, lo, up)
        assert w_norm(r.qdot, W) <= w_norm(ref, W) * (1 + 1e-6) + 1e-9
        assert w_norm(r.qdot, W) <= w_norm(x_star, W) + 1e-9
        hits += len(r.active_lower) + len(r.active_upper)
    assert hits > 0  # bounds really were active


@pytest.mark.parametrize("solver", ["daqp", "quadprog", "osqp", "proxqp"])
def test_too_fast_target_is_scaled(solver, rng, record_property):
    margins: dict = {}
    for _ in range(30):
        J, W, _ = random_problem(rng)
        lo, up = -np.ones(7), np.ones(7)
        p = J @ rng.uniform(-0.9, 0.9, 7) * 5.0  # surely out of reach at full speed
        r = qpik.solve_velocity_qp(J, p, W, lo, up, solver=solver)
        assert r.status == "scaled" and 0.0 < r.alpha < 1.0
        assert np.all(r.qdot >= lo) and np.all(r.qdot <= up)
        np.testing.assert_allclose(J @ r.qdot, r.alpha * p, atol=1e-6)
        assert r.residual < 1e-6
        # The largest feasible α, as an independent LP (HiGHS) finds it.
        alpha_max = qpik.qp.max_feasible_alpha(J, p, lo, up)
        assert abs(r.alpha - alpha_max) <= 1e-7 * alpha_max
        margins[solver] = max(margins.get(solver, 0), abs(1 - r.alpha / alpha_max))
    record_property("alpha_backoff", margins)
    print(solver, "largest relative alpha difference to HiGHS", margins)


def test_blocked_direction_gives_least_squares():
    # planar2r stretched out along x: it cannot move radially (eq. 3-38).
    r2 = qpik.load_robot("planar2r")
    J = r2.jacobian([0.0, 0.0])[:2]
    res = qpik.solve_velocity_qp(J, [1.0, 0.0], None, -np.ones(2), np.ones(2))
    assert res.status == "least_squares" and res.alpha == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.isfinite(res.qdot)) and np.all(np.abs(res.qdot) <= 1.0)
    # Mixed direction: least squares moves along the feasible component.
    res = qpik.solve_velocity_qp(J, [1.0, 0.5], None, -np.ones(2), np.ones(2))
    assert res.status == "least_squares"
    np.testing.assert_allclose((J @ res.qdot)[1], 0.5, atol=1e-6)


def test_bounds_excluding_zero_motion_give_least_squares(rng):
    J, W, _p = random_problem(rng)
    lo, up = np.full(7, 0.5), np.full(7, 1.0)  # e.g. every joint forced back inside
    res = qpik.solve_velocity_qp(J, np.zeros(6), W, lo, up)
    # ṗ = 0 asks for no motion and the box excludes it: no multiple of ṗ fits, so the
    # answer is the bounded least-squares one, checked against scipy's own solver.
    assert res.status == "least_squares"
    assert np.all(res.qdot >= lo - 1e-12) and np.all(res.qdot <= up + 1e-12)
    best = lsq_linear(J, np.zeros(6), bounds=(lo, up), tol=1e-14, lsmr_tol="auto")
    assert np.linalg.norm(J @ res.qdot) <= np.linalg.norm(J @ best.x) + 1e-7


class _Broken(backends.Backend):
    name = "daqp"

    def _solve(self, H, g, C, l, u, lb, ub):
        raise RuntimeError("deliberate failure")


class _NaNs(backends.Backend):
    name = "daqp"

    def _solve(self, H, g, C, l, u, lb, ub):
        return np.full(self.n, np.nan), "solved"


def _binding(rng):
    """A problem whose closed form leaves the box, so that a QP must run."""
    while True:
        J, W, _ = random_problem(rng)
        lo, up = -rng.uniform(0.2, 1.0, 7), rng.uniform(0.2, 1.0, 7)
        x = np.where(rng.random(7) < 0.5, lo, up)  # a corner: feasible, often binding
        p = J @ x
        closed = qpik.weighted_min_norm(J, p, W)
        if np.any(closed < lo) or np.any(closed > up):
            return J, W, p, lo, up


@pytest.mark.parametrize("bad", [_Broken, _NaNs])
def test_failing_backend_is_recovered_by_an_exact_one(monkeypatch, rng, bad):
    monkeypatch.setitem(backends._DIRECT, "daqp", bad)
    for _ in range(20):
        J, W, p, lo, up = _binding(rng)
        r = qpik.solve_velocity_qp(J, p, W, lo, up, solver="daqp")
        assert r.status == "optimal" and r.solver == "quadprog"
        why = "deliberate failure" if bad is _Broken else "non-finite"
        assert r.recovered_from.startswith("daqp:") and why in r.recovered_from
        np.testing.assert_allclose(r.qdot, reference_qp(J, p, W, lo, up), atol=1e-7)
        # A fallback named by the caller comes before the recovery (clarabel may stop at
        # "almost solved" on an LP-like QP; then quadprog takes over).
        r = qpik.solve_velocity_qp(J, p, W, lo, up, solver="daqp", fallback=["clarabel"])
        assert r.solver in ("clarabel", "quadprog") and r.status == "optimal"
        np.testing.assert_allclose(r.qdot, reference_qp(J, p, W, lo, up), atol=1e-7)


@pytest.mark.parametrize("bad", [_Broken, _NaNs])
def test_every_backend_failing_is_a_status_not_a_raise(monkeypatch, rng, bad):
    monkeypatch.setitem(backends._DIRECT, "daqp", bad)
    monkeypatch.setattr("qpik.subspace.RECOVERY_SOLVERS", ())
    J, W, p, lo, up = _binding(rng)
    r = qpik.solve_velocity_qp(J, p, W, lo, up, solver="daqp")
    assert r.status == "failed"
    assert np.all(np.isfinite(r.qdot)) and np.all(r.qdot >= lo) and np.all(r.qdot <= up)


def test_unknown_solver_and_empty_box():
    with pytest.raises(ValueError, match="not available"):
        qpik.solve_velocity_qp(np.eye(2), [1, 1], solver="nope")
    with pytest.raises(ValueError, match="not available"):
        qpik.solve_velocity_qp(np.eye(2), [1, 1], fallback=["nope"])
    with pytest.raises(ValueError, match="lower > upper"):
        qpik.solve_velocity_qp(np.eye(2), [1, 1], lower=[1, 1], upper=[0, 0])


@pytest.mark.parametrize("solver", ["osqp", "proxqp"])
def test_persistent_backends_are_set_up_once(solver, rng):
    qp = qpik.VelocityQP(7, 6, solver=solver)
    seen = None
    for _ in range(20):
        J, W, p, lo, up = _binding(rng)
        r = qp.solve(J, p, W, lo, up)
        assert r.status == "optimal" and r.solver == solver
        np.testing.assert_allclose(r.qdot, reference_qp(J, p, W, lo, up), atol=1e-6)
        backend = qp._qp.chain(2, box=True).backends[0]  # the (u, α) QP: 1 + 1 variables
        inner = backend._solver if solver == "osqp" else backend._qp
        assert seen is None or inner is seen
        seen = inner


@pytest.mark.parametrize("solver", SOLVERS)
def test_reused_solver_follows_changing_bounds(solver, rng):
    """A persistent backend must not return its previous answer after the bounds move."""
    qp = qpik.VelocityQP(7, 3, solver=solver)
    for _ in range(60):
        J = rng.standard_normal((3, 7))
        W = np.diag(rng.uniform(0.5, 2.0, 7))
        width = rng.uniform(0.05, 3.0)
        lo, up = -width * rng.uniform(0.2, 1.0, 7), width * rng.uniform(0.2, 1.0, 7)
        p = J @ rng.uniform(lo, up)
        r = qp.solve(J, p, W, lo, up)
        ref = reference_qp(J, p, W, lo, up)
        assert r.status == "optimal"
        np.testing.assert_allclose(r.qdot, ref, atol=ACCURACY.get(solver, 1e-7) * 100)


def test_scale_of_W_does_not_matter(rng):
    J, W, p = random_problem(rng)
    lo, up = -0.5 * np.ones(7), 0.5 * np.ones(7)
    for target in (J @ rng.uniform(-0.4, 0.4, 7), 20 * p):  # feasible, then too fast
        base = qpik.solve_velocity_qp(J, target, W, lo, up)
        for c in (1e-6, 1e6, 1e12):
            r = qpik.solve_velocity_qp(J, target, c * W, lo, up)
            assert r.status == base.status
            np.testing.assert_allclose(r.qdot, base.qdot, atol=1e-8)


# -- issue 11: every backend, one answer, bounded time ---------------------------------
from hypothesis import HealthCheck, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31), st.sampled_from([3, 7, 9]),
       st.sampled_from(["inside", "on a face", "dependent rows", "a single point"]))
@example(37266, 9, "a single point")  # α 0.9986 on every backend before ALPHA_REG_SHARE
def test_feasible_bounded_problems_on_every_backend(seed, n, kind):
    """J x with x inside the box, clipped onto it (active bounds at the solution), with
    dependent rows of J (a degenerate equality), or with the box pinning every joint J
    does not fix (a feasible set of one point): no backend raises, every answer is
    feasible and of the best backend's cost."""
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, n))
    J = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-1, 1)
    if kind == "dependent rows" and m > 1:
        J[-1] = 2.0 * J[0]
    W = rng.uniform(0.1, 10.0, n)
    lo, up = -rng.uniform(0.05, 2.0, n), rng.uniform(0.05, 2.0, n)
    x = rng.uniform(1.5 * lo, 1.5 * up) if kind == "on a face" else rng.uniform(lo, up)
    x = np.clip(x, lo, up)
    if kind == "a single point":  # n − m joints pinned: J x = p fixes the other m
        pinned = rng.permutation(n)[:n - m]
        lo[pinned] = up[pinned] = x[pinned]
    p = J @ x
    answers = {}
    for solver in SOLVERS:
        r = qpik.solve_velocity_qp(J, p, W, lo, up, solver=solver)
        assert r.status == "optimal", (solver, r.status, r.message)
        assert np.all(r.qdot >= lo) and np.all(r.qdot <= up)
        np.testing.assert_allclose(J @ r.qdot, p, atol=1e-6 * max(1.0, np.abs(p).max()))
        answers[solver] = r.qdot
    costs = {s: float(q @ (W * q)) for s, q in answers.items()}
    best = min(costs.values())
    assert all(c <= best * (1 + 1e-6) + 1e-12 for c in costs.values()), costs


def _one_free_joint(seed: int, n: int):
    """A box that pins every joint but one, whose column of J is small (0.02) against
    the others': J qdot = ṗ is feasible at one point, far from the W-smallest x_p, so the
    α-QP's null-space part u is large against x_p (hypothesis found one such case)."""
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((1, n))
    free = int(rng.integers(n))
    J[0, free] = 0.02 * rng.choice([-1.0, 1.0])
    W = rng.uniform(0.1, 10.0, n)
    lo, up = -rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    x = rng.uniform(0.5 * lo, 0.5 * up)
    pinned = np.arange(n) != free
    lo[pinned] = up[pinned] = x[pinned]
    return J, J @ x, W, lo, up


def test_a_feasible_ps_far_from_x_p_is_met_at_full_speed_on_both_engines(monkeypatch):
    """ε‖u‖² of the α-QP can outweigh the slope of its α-term where u ≫ x_p: its answer
    then stops short of the feasible α = 1 (scaled, even least squares). The second
    α-QP at a smaller ε (qp.ALPHA_REG_SHARE) meets ṗ exactly on every backend, and the
    compiled step does the same."""
    from qpik.engine import core
    from qpik.hierarchy import Hierarchy

    cases = [_one_free_joint(seed, n) for seed in range(200) for n in (5, 9)]
    monkeypatch.setattr(qpik.qp, "ALPHA_EPS_RETRY", 1.0)  # the second solve changes nothing
    short = [k for k, c in enumerate(cases)
             if qpik.solve_velocity_qp(*c, solver="daqp").status != "optimal"]
    assert len(short) >= 3, short  # the cases exist: without the retry these fall short
    monkeypatch.undo()
    mod = core()
    for k, (J, p, W, lo, up) in enumerate(cases):
        # every backend on the cases that fell short and on every tenth other one
        for solver in SOLVERS if k in short or k % 10 == 0 else ["daqp"]:
            r = qpik.solve_velocity_qp(J, p, W, lo, up, solver=solver)
            assert r.status == "optimal", (solver, r.status, r.message)
            np.testing.assert_allclose(J @ r.qdot, p, atol=1e-7)
        n = J.shape[1]
        ref = Hierarchy(n, [1], W).solve([(J, p)], lo, up)
        twin = mod.Hierarchy(n, [1], np.diag(W), mod.HierarchyParams()).solve(
            [J], [p], [], lo, up)
        assert ref.status == twin["status"] == "optimal"
        # (the free joint's column is 0.02: J's conditioning amplifies round-off 50×)
        assert np.abs(twin["qdot"] - ref.qdot).max() <= 1e-8


def test_rank_deficient_least_squares_is_the_same_on_every_backend():
    """The smallest residual, then the W-smallest qdot among its minimisers (issue 11)."""
    J = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    for solver in SOLVERS:
        r = qpik.solve_velocity_qp(J, [1.0, 3.0], [1.0, 2.0, 4.0], -1.0, 1.0, solver=solver)
        assert r.status == "least_squares"
        np.testing.assert_allclose(r.qdot, [1.0, 2.0 / 3.0, 1.0 / 3.0], atol=1e-6)
    rng = np.random.default_rng(3)
    for _ in range(40):
        J = rng.standard_normal((2, 5))
        J = np.vstack([J, J[0] + J[1]])  # rank 2 of 3 rows
        p = rng.standard_normal(3) * 3
        W = rng.uniform(0.5, 4.0, 5)
        ref = qpik.solve_velocity_qp(J, p, W, -0.5, 0.5, solver="daqp").qdot
        for solver in SOLVERS:
            r = qpik.solve_velocity_qp(J, p, W, -0.5, 0.5, solver=solver)
            np.testing.assert_allclose(r.qdot, ref, atol=1e-6)


def test_no_backend_call_hangs_on_huge_or_nearly_singular_input():
    """Inputs that made ProxQP run for minutes: a subprocess with a time limit."""
    code = """
import numpy as np, qpik, warnings
warnings.filterwarnings("ignore")
J = np.random.default_rng(0).standard_normal((3, 6))
for mag in (1e13, 1e15, 1e30):
    for s in qpik.available_solvers():
        r = qpik.solve_velocity_qp(J, mag * np.random.default_rng(0).standard_normal(3), None,
                                   -1, 1, solver=s)
        assert np.all(np.isfinite(r.qdot)) and np.all(np.abs(r.qdot) <= 1)
W = np.array([[1.0, 1.0 - 1e-9], [1.0 - 1e-9, 1.0]])
for s in qpik.available_solvers():
    r = qpik.solve_velocity_qp(np.array([[1.0, 0.3]]), [5.0], W, -1, 1, solver=s)
    assert np.all(np.abs(r.qdot) <= 1)
print("ok")
"""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]

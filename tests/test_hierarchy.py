"""Issue 4: strict priorities on random matrices, both methods."""

import numpy as np
import pytest
from helpers import lexicographic, random_problem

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
@pytest.mark.parametrize("solver", ["daqp", "proxqp"])
def test_qp_and_nullspace_agree_without_active_bounds(dims, solver, rng):
    """With the closed form turned off every level's QP runs on the backend (with
    inactive bounds the cascade would take the closed form and compare two closed forms
    of one decomposition): the QP path against the null-space projections."""
    for _ in range(20):
        levels, W = well_posed(rng, dims)
        big = 1e3
        a = solve_hierarchy(levels, W, -big, big, method="qp", solver=solver,
                            closed_form=False)
        b = solve_hierarchy(levels, W, -big, big, method="nullspace")
        assert a.status == "optimal" and b.method_used == "nullspace"
        assert a.solver == solver  # the backend solved it, not the closed form
        np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-8)


#: How much worse than the strict lexicographic optimum a level's squared residual may be,
#: relative to max(1, its optimum), where bounds bind below level 0: the cascade's
#: NULL_WEIGHT (qpik/subspace.py) trades ~1e-6 of a level for the levels below it where
#: bounds couple them, which a level two below can feel ~30 times over (3.2e-5 is the
#: worst of these 135 problems); the reference's interior-point QPs agree with
#: clarabel's to ~1e-6. A priority broken or a bound ignored costs O(1).
LEXICOGRAPHIC_TOL = 1e-4


@pytest.mark.filterwarnings("ignore::UserWarning")  # qpsolvers' sparse conversion notes
@pytest.mark.parametrize("engine", ["qp", "nullspace", "compiled"])
def test_bounds_binding_below_level_0_against_an_outside_lexicographic_reference(engine):
    """Random 2- and 3-level problems whose box lets level 0 hold but binds below it:
    every level's residual is the lexicographic optimum of helpers.lexicographic (a
    sequence of QPs through qpsolvers, no code of the cascade) within
    LEXICOGRAPHIC_TOL, level 0 is met exactly and the bounds hold."""
    from qpik.engine import core

    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(160):
        dims = [[3, 2], [2, 2, 2], [3, 3], [2, 3, 1]][trial % 4]
        levels, W = well_posed(rng, dims)
        free = solve_hierarchy(levels, W, solver="daqp").qdot
        x0 = solve_hierarchy(levels[:1], W, solver="daqp").qdot
        w = np.abs(x0).max() * rng.uniform(1.05, 1.5)  # level 0 fits, the rest may not
        if np.abs(free).max() <= w:
            continue
        lo, up = np.full(7, -w), np.full(7, w)
        if engine == "compiled":
            mod = core()
            x = mod.Hierarchy(7, dims, W, mod.HierarchyParams()).solve(
                [J for J, _ in levels], [p for _, p in levels], [np.zeros(0)] * len(dims),
                lo, up)["qdot"]
        else:
            x = solve_hierarchy(levels, W, lo, up, method=engine, solver="daqp").qdot
        ref = lexicographic(levels, W, lo, up)
        assert ref is not None
        assert (x >= lo - 1e-12).all() and (x <= up + 1e-12).all()
        J0, p0 = levels[0]
        assert np.linalg.norm(J0 @ x - p0) <= 1e-8 * max(1.0, np.linalg.norm(p0))
        for k, (J, p) in enumerate(levels):
            ours, best = (float(np.sum((J @ y - p) ** 2)) for y in (x, ref))
            assert ours <= best + LEXICOGRAPHIC_TOL * max(1.0, best), (trial, k, ours, best)
        checked += 1
    assert checked >= 100  # the bounds bound below level 0 in that many problems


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


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_a_level_the_levels_above_imply_does_not_stop_the_levels_below(engine, method):
    """The hand's position at priority 1 under its whole pose at priority 0, one target:
    level 1's rows, projected into what level 0 leaves free, are rounding (σ ~ 1e-17),
    which a rank test relative to their own size kept as a direction of the level; its
    freeze then stopped the posture below (q̇ = 0, every status 'optimal'). The posture
    acts as it does without level 1 (subspace.PROJECTED_ZERO)."""
    r = qpik.load_robot("panda")
    q = r.home.copy()
    q[0] += 0.3
    q[3] -= 0.2
    T = r.frame_pose(q)
    answers = []
    for implied in (False, True):
        c = qpik.Controller(r, 1e-3, engine=engine, method=method)
        c.add_task(qpik.PoseTask(target=T, gain=1.0), 0)
        if implied:
            c.add_task(qpik.PositionTask(target=T.translation, gain=1.0), 1)
        c.add_task(qpik.PostureTask(gain=1.0), 1 + implied)
        s = c.solve(q)
        assert set(s.level_status) == {"optimal"}
        answers.append(s.qdot)
    assert np.abs(answers[0]).max() > 0.1  # the posture moves the arm
    assert np.abs(answers[1] - answers[0]).max() <= 1e-9


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize("method", ["qp", "nullspace"])
def test_a_joint_space_level_with_nothing_left_is_no_singular_point(engine, method):
    """The first joint's posture row at priority 0 and again at priority 1 at another
    gain (its request unmet, its rows projected to exactly 0): joint-space rows have no
    second-order term and no dead point, so the whole posture below acts as it does
    without level 1, every status 'optimal'."""
    r = qpik.load_robot("panda")
    q = r.home + 0.2
    answers = []
    for between in (False, True):
        c = qpik.Controller(r, 1e-3, engine=engine, method=method)
        c.add_task(qpik.PostureTask(gain=1.0, mask=[0]), 0)
        if between:
            c.add_task(qpik.PostureTask(gain=3.0, mask=[0]), 1)
        c.add_task(qpik.PostureTask(r.home - 0.1, gain=1.0), 1 + between)
        s = c.solve(q)
        assert set(s.level_status) == {"optimal"}, s.level_status
        answers.append(s.qdot)
    assert np.abs(answers[0]).max() > 0.1
    assert np.abs(answers[1] - answers[0]).max() <= 1e-9

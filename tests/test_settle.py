"""Issue 12, item 1: at an unreachable target the arm settles, and the status says so.

Before the step damping of qpik.singular, the Panda stretched toward [3, 0, 0.5] flipped
joints 2, 4 and 6 between ±v_max every step (the exact inverse near the stretched-arm
singularity, eq. 3-38), with a status that never changed.
"""

import numpy as np
import pytest
from conftest import ALL_ROBOTS, robot
from helpers import run_cli

import qpik
from qpik.controller import Controller
from qpik.progress import STALL_PROGRESS, STALL_WINDOW, StallMonitor
from qpik.singular import bound_gap, freeze, request_gain, room_share
from qpik.tasks import PositionTask, PostureTask


def far_target(r, seed):
    """A point twice the robot's reach from its hand (in the plane of a planar arm)."""
    p0 = r.frame_pose(r.home).translation
    d = np.random.default_rng(seed).normal(size=3)
    planar = np.abs(r.jacobian(r.home)[2]).max() == 0
    if planar:
        d[2] = 0.0
    d /= np.linalg.norm(d)
    return p0 + 2.0 * r.reach * d, [0, 1] if planar else None


def drive(r, target, mask, method, posture, engine, dt=1e-3, seconds=4.0, gain=10.0):
    """Run the loop; per step of the last second: qdot, distance to the target, status."""
    c = Controller(r, dt, method=method, engine=engine)
    hand = c.add_task(PositionTask(target=target, gain=gain, mask=mask), 0)
    if posture:
        c.add_task(PostureTask(gain=1.0), 1)
    q = r.home.copy()
    n, tail = round(seconds / dt), round(1.0 / dt)
    qd, dist, status = [], [], []
    for k in range(n):
        lo, up = qpik.joint_velocity_bounds(r, q, dt)
        q = c.step(q)
        s = c.last
        assert np.all(s.qdot >= lo - 1e-12) and np.all(s.qdot <= up + 1e-12)
        if k >= n - tail:
            qd.append(s.qdot.copy())
            dist.append(np.linalg.norm((r.frame_pose(q).translation - target)[mask or slice(3)]))
            status.append(s.status)
    assert c.engine == engine
    return np.array(qd), np.array(dist), status, c, hand


def assert_settled(r, qd, dist, limit=1e-2):
    big = np.abs(qd) > 1e-3 * r.v_max
    flips = (qd[1:] * qd[:-1] < 0) & big[1:] & big[:-1]
    # a shake reverses a joint again and again; one reversal (the Kinova's joint 5 as
    # joint 1 reaches its 0.63 rad/s limit in the singular band) is a change of course
    assert flips.sum(axis=0).max() <= 1, \
        f"{int(flips.sum())} sign flips of qdot in the last second"
    assert np.diff(dist).max() <= 1e-9, "the distance to the target grew"
    assert np.max(np.abs(qd[-1]) / r.v_max) <= limit  # at rest, or a slow final descent


#: A target beyond reach exists for a fixed base only (a mobile or free base goes there).
FIXED = [n for n in ALL_ROBOTS if robot(n).base == "fixed"]
#: Each robot's far-target seed, fixed per robot (it was the robot's index in ALL_ROBOTS:
#: a robot added to robots/ moved every other's case).
SEED = {n: i for i, n in enumerate(["baxter", "kinova", "panda", "planar2r", "planar3r",
                                     "polar", "srs7", "talos", "tiago", "ur5", "allegro"])}


@pytest.mark.parametrize("name", FIXED)
@pytest.mark.parametrize("method", ["qp", "nullspace"])
@pytest.mark.parametrize("posture", [False, True])
def test_every_robot_settles_at_an_unreachable_target(name, method, posture):
    r = robot(name)
    target, mask = far_target(r, seed=SEED[name])
    qd, dist, status, c, hand = drive(r, target, mask, method, posture, "compiled")
    assert_settled(r, qd, dist)
    assert status[-1] == "stalled" and hand.name in c.last.stalled
    assert c.last.solve_status in ("scaled", "least_squares", "singular")


@pytest.mark.parametrize("method", ["qp", "nullspace"])
@pytest.mark.parametrize("posture", [False, True])
@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_the_issue_case_settles_on_both_engines(method, posture, engine):
    """Panda, target [3, 0, 0.5], gain 10, dt 1e-3: the case of the issue."""
    r = robot("panda")
    qd, dist, status, _, _ = drive(r, np.array([3.0, 0.0, 0.5]), None, method, posture,
                                   engine, seconds=2.5)
    assert_settled(r, qd, dist, limit=1e-3)
    assert dist[-1] == pytest.approx(2.07, abs=0.02)  # stretched toward it: the closest pose
    assert status[-1] == "stalled"


@pytest.mark.parametrize("method", ["qp", "nullspace"])
@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_shoulder_at_its_limit_leaves_a_stretched_arm_that_settles(method, engine):
    """planar3r toward seed 5's target: joint 0 runs into its limit at π, and joints 1
    and 2, a two-link arm of their own, stretch toward the target. The whole Jacobian is
    well conditioned (σ_min 0.59), that of the free joints is not (σ_min 1e-3): damped
    for the whole Jacobian alone, joints 1 and 2 flipped between ±v_max at every step
    of the last second, 999 times each, at 1.25 m from the target
    (qpik.singular.room_share)."""
    r = robot("planar3r")
    target, mask = far_target(r, seed=5)
    qd, dist, status, c, hand = drive(r, target, mask, method, False, engine)
    assert_settled(r, qd, dist, limit=1e-3)
    # at rest where the free two-link arm (unit links from the elbow at (-1, 0), joint 0
    # at π) is stretched toward the target: 2 m short of it
    assert dist[-1] == pytest.approx(np.hypot(target[0] + 1.0, target[1]) - 2.0, abs=1e-3)
    assert status[-1] == "stalled" and hand.name in c.last.stalled


@pytest.mark.parametrize(("name", "seed"), [(n, SEED[n]) for n in FIXED] + [("planar3r", 5)])
def test_engines_agree_near_the_stretched_arm(name, seed):
    """The damped, frozen and blended steps of both engines, from a nearly settled pose
    (planar3r's seed 5: its shoulder at the limit, the free joints' damping)."""
    r = robot(name)
    target, mask = far_target(r, seed=seed)
    for method in ("qp", "nullspace"):
        ref = Controller(r, 1e-3, method=method, engine="reference")
        comp = Controller(r, 1e-3, method=method, engine="compiled")
        for c in (ref, comp):
            c.add_task(PositionTask(target=target, gain=10.0, mask=mask), 0)
            c.add_task(PostureTask(gain=1.0), 1)
        q = r.home.copy()
        for _ in range(400):  # into the singular band, compiled
            q = comp.step(q)
        statuses = set()
        for _ in range(150):
            a, b = ref.solve(q), comp.solve(q)
            np.testing.assert_allclose(b.qdot, a.qdot, rtol=0, atol=1e-9)
            assert a.solve_status == b.solve_status
            statuses.add(a.solve_status)
            q = r.integrate(q, a.qdot, 1e-3)
            ref.time += 1e-3
            comp.time += 1e-3
        assert statuses & {"singular", "least_squares", "scaled"}


def test_request_gain_is_the_damped_least_squares_inverse():
    """σ/(σ² + λᵢ²) with λᵢ² = λ₀²(1 − σ²/σ₀²), λ₀² = h‖r‖, σ₀ = 2λ₀ (and zero above)."""
    h, r_norm = 1e-3, 2.0
    lam0_sq = h * r_norm
    s0 = 2.0 * np.sqrt(lam0_sq)
    s = np.array([3.0, 0.9 * s0, 0.3 * s0, 1e-9])
    fro2 = float(s @ s)
    g = request_gain(s, r_norm, h, fro2)
    stop = 1e-6 * np.sqrt(fro2)
    for si, gi in zip(s, g, strict=True):
        lam2 = lam0_sq * max(0.0, 1.0 - si ** 2 / s0 ** 2)
        ramp = min(max(si / stop - 1.0, 0.0), 1.0)
        assert gi == pytest.approx(ramp * si / (si ** 2 + lam2), rel=1e-14)
    assert g[0] == pytest.approx(1.0 / 3.0) and g[-1] == 0.0  # exact above, dropped at 0
    # continuity at the band's edge: the exact inverse on both sides
    assert request_gain(np.array([3.0, s0 * (1 + 1e-9)]), r_norm, h, fro2) is None
    below = request_gain(np.array([3.0, s0 * (1 - 1e-9)]), r_norm, h, fro2)
    assert below[1] == pytest.approx(1.0 / s0, rel=1e-6)
    # In the band the second-order task motion ½κδ² of the step δ = dt·k·‖r‖ stays below
    # half the first-order one σδ (h = dt·κ), and σk <= 1: the step never overshoots.
    for si in np.linspace(1e-4, s0 * (1 - 1e-9), 50):
        k = request_gain(np.array([3.0, si]), r_norm, h, si ** 2 + 9.0)[1]
        assert h * r_norm * k / (2 * si) <= 0.5 + 1e-12 and si * k <= 1.0 + 1e-12


def test_room_share_is_the_share_of_the_step_the_bounds_leave():
    lo, up = np.array([-1.0, -1.0, -1.0, -np.inf, -1.0]), np.array([1.0, 1.0, 0.0, np.inf, 1.0])
    x = np.array([0.0, 0.5, 0.0, 0.0, 0.2])
    x_new = np.array([0.5, 1.5, 0.3, 7.0, 0.2])
    # inside; half of the way past the bound; at a bound and pushed into it; no bound;
    # no motion asked
    np.testing.assert_array_equal(room_share(x, x_new, lo, up), [1.0, 0.5, 0.0, 1.0, 1.0])
    # pushed away from the bound it sits at: the room on the other side counts
    assert room_share(np.array([1.0]), np.array([-3.0]), np.array([-1.0]),
                      np.array([1.0]))[0] == 0.5
    assert room_share(np.array([1.0]), np.array([0.0]), np.array([-1.0]),
                      np.array([1.0]))[0] == 1.0


def test_freeze_and_bound_gap():
    h, r_norm = 1e-3, 0.5
    edge = 2 * 4.0 * h * r_norm
    assert freeze(edge, r_norm, h) == 1.0 and freeze(10 * edge, r_norm, h) == 1.0
    assert freeze(edge / 2, r_norm, h) == pytest.approx(0.25)
    assert freeze(0.0, r_norm, h) == 0.0 and freeze(np.inf, r_norm, h) == 1.0
    assert freeze(1e-9, r_norm, 0.0) == 1.0  # no damping asked for
    Z = np.array([[1.0, 0.0], [0.0, 1e-3], [0.0, 0.0]])
    lo, up = -np.ones(3), np.ones(3)
    assert bound_gap(Z, np.zeros(3), lo, up) == 1.0  # no bound active
    x = np.array([1.0, 1.0, -1.0])  # every joint at a bound; joint 2 fixed above (row 0)
    expected = np.linalg.svd(Z[[0, 1]], compute_uv=False)[-1]
    assert bound_gap(Z, x, lo, up) == pytest.approx(expected) == pytest.approx(1e-3)
    assert bound_gap(Z, np.array([0.0, 0.0, -1.0]), lo, up) == 1.0  # constrains nothing
    Z2 = np.array([[1.0, 0.0], [1.0, 1e-4], [0.0, 1.0]])  # two nearly dependent bound rows
    assert bound_gap(Z2, np.array([1.0, 1.0, 0.0]), lo, up) == pytest.approx(
        np.linalg.svd(Z2[:2], compute_uv=False)[-1])


def test_stall_monitor():
    """A blocked level (its task moving by less than a tenth of its request: here not at
    all) is stalled once ‖ṗ‖ has stopped falling for the window."""
    m = StallMonitor(1)
    dt, t = 1e-3, 0.0
    norm = 1.0
    for _ in range(int(STALL_WINDOW / dt) + 5):  # falling fast: progress
        norm *= 0.99
        assert m.update(t, ["least_squares"], [norm], [0.0]) == [False]
        t += dt
    flags = []
    for _ in range(int(STALL_WINDOW / dt) + 5):  # flat: stalled after the window
        norm *= 1.0 - STALL_PROGRESS / 1000
        flags.append(m.update(t, ["singular"], [norm], [0.0])[0])
        t += dt
    assert not any(flags[:int(STALL_WINDOW / dt) - 1]) and flags[-1]
    assert m.update(t, ["optimal"], [norm], [0.0]) == [False]  # unblocked: cleared
    assert m.update(t + dt, ["singular"], [0.5 * norm], [0.0]) == [False]
    m.update(t + 2 * dt, ["singular"], [norm], [0.0])
    assert m.update(0.0, ["singular"], [norm], [0.0]) == [False]  # clock went back: reset


def test_qpik_run_warns_about_a_stalled_task(tmp_path):
    import json

    f = tmp_path / "far.toml"
    f.write_text('description = "panda: the hand asked 3 m away"\nrobot = "panda"\n'
                 'dt = 0.001\nduration = 2.0\n\n[[levels]]\n[[levels.tasks]]\n'
                 'type = "position"\ngain = 10.0\n'
                 'target = { position = [3.0, 0.0, 0.5] }\n')
    for extra in ([], ["--json"]):
        p = run_cli("run", str(f), *extra)
        assert p.returncode == 0, p.stderr
        lines = [s for s in p.stderr.splitlines() if s.startswith("warning:")]
        assert len(lines) == 1 and "'position' stalled" in lines[0]
        assert "still is at the end" in lines[0]
    m = json.loads(p.stdout)
    assert m["stalled_at_end"] == ["position"] and m["status_counts"].get("stalled", 0) > 500


def test_a_moving_task_is_not_blocked():
    """Tracking a moving target near a singular configuration, damped, or slowed by its
    bounds: the lag keeps ‖ṗ‖ flat, but the task moves by a fifth of its request — not a
    stall; a task that moves by a twentieth is."""
    m = StallMonitor(2)
    for k in range(int(3 * STALL_WINDOW / 1e-3)):
        flags = m.update(k * 1e-3, ["singular", "scaled"], [1.0, 1.0], [0.2, 0.05])
    assert flags == [False, True]


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_six_row_level_settles_too(engine):
    """Position and (weight 0.1) orientation at a hard level 0, posture below, the target
    out of reach: the α-QP's null-space part once jumped between the vertices of a nearly
    degenerate feasible set, 49 steps of flips (ALPHA_EPS_DAMPED)."""
    import pinocchio as pin

    from qpik.tasks import OrientationTask

    r = robot("panda")
    c = Controller(r, 1e-3, engine=engine)
    c.add_task(PositionTask(target=[3.0, 0.0, 0.5], gain=10.0), 0)
    R = r.frame_pose(r.home).rotation @ pin.rpy.rpyToMatrix(1.0, 0.0, 0.0)
    c.add_task(OrientationTask(target=R, gain=10.0), 0, weight=0.1)
    c.add_task(PostureTask(gain=1.0), 1)
    q = r.home.copy()
    qd = []
    for k in range(2500):
        lo, up = qpik.joint_velocity_bounds(r, q, 1e-3)
        q = c.step(q)
        assert np.all(c.last.qdot >= lo - 1e-12) and np.all(c.last.qdot <= up + 1e-12)
        if k >= 1500:
            qd.append(c.last.qdot.copy())
    qd = np.array(qd)
    big = np.abs(qd) > 1e-3 * r.v_max
    assert not ((qd[1:] * qd[:-1] < 0) & big[1:] & big[:-1]).any()
    assert np.max(np.abs(qd[-1]) / r.v_max) < 0.05  # the orientation's slow last descent


def test_a_bound_on_a_joint_the_levels_above_fix_does_not_freeze_the_rest():
    """Polar arm, the prismatic joint at its lower limit and fixed by level 0: its bound
    constrains nothing below, so it must not freeze the posture level (it once did, in
    the cascade only: a false stall 0.3 m from a reachable target, and the two engines
    taking different branches)."""
    r = robot("polar")
    A = np.random.default_rng(3).normal(size=(3, 3))
    W = A @ A.T + 3 * np.eye(3)
    q0 = np.array([0.0, 0.0, 0.1])
    target = r.frame_pose(q0).translation + np.array([0.0, 0.3, 0.0])
    out = {}
    for engine in ("reference", "compiled"):
        c = Controller(r, 1e-3, W=W, engine=engine)
        c.add_task(PositionTask(target=target, gain=10.0), 0)
        c.add_task(PostureTask(), 1)
        first = c.solve(q0).qdot
        q = q0.copy()
        for _ in range(2000):
            q = c.step(q)
        out[engine] = first
        assert np.linalg.norm(r.frame_pose(q).translation - target) < 1e-3
        assert c.last.status != "stalled"
    np.testing.assert_allclose(out["compiled"], out["reference"], rtol=0, atol=1e-9)

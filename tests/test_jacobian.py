"""Issue 2: the manipulator Jacobian against the chapter's formulas and finite differences."""

import numpy as np
import pytest
from conftest import ALL_ROBOTS, fd_jacobian, robot

import qpik


def eq_3_6(t1: float, t2: float, l1: float = 1.0, l2: float = 1.0) -> np.ndarray:
    return np.array([
        [-l1 * np.sin(t1) - l2 * np.sin(t1 + t2), -l2 * np.sin(t1 + t2)],
        [l1 * np.cos(t1) + l2 * np.cos(t1 + t2), l2 * np.cos(t1 + t2)],
    ])


def eq_3_32(t1: float, t2: float, d3: float) -> np.ndarray:
    s1, c1, s2, c2 = np.sin(t1), np.cos(t1), np.sin(t2), np.cos(t2)
    return np.array([
        [-d3 * s1 * s2, d3 * c1 * c2, c1 * s2],
        [d3 * c1 * s2, d3 * s1 * c2, s1 * s2],
        [0.0, -d3 * s2, c2],
        [0.0, -s1, 0.0],
        [0.0, c1, 0.0],
        [1.0, 0.0, 0.0],
    ])


def test_planar2r_jacobian_is_eq_3_6(rng):
    r = robot("planar2r")
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 2)
        J = r.jacobian(q)
        np.testing.assert_allclose(J[:2], eq_3_6(*q), atol=1e-12)
        # Planar arm: no z velocity, rotation about z only.
        np.testing.assert_allclose(J[2:5], 0.0, atol=1e-12)
        np.testing.assert_allclose(J[5], [1.0, 1.0], atol=1e-12)
        assert qpik.analyze(J[:2]).det == pytest.approx(np.sin(q[1]), abs=1e-12)  # eq. 3-37


def test_planar2r_resolved_rate_is_eqs_3_35_3_36(rng):
    r = robot("planar2r")
    for _ in range(200):
        t1, t2 = rng.uniform(-np.pi, np.pi), rng.uniform(0.2, np.pi - 0.2)
        v = rng.standard_normal(2)
        qdot = qpik.resolved_rate(r.jacobian([t1, t2])[:2], v)
        th1 = (v[0] * np.cos(t1 + t2) + v[1] * np.sin(t1 + t2)) / np.sin(t2)
        th2 = -(v[0] * (np.cos(t1) + np.cos(t1 + t2))
                + v[1] * (np.sin(t1) + np.sin(t1 + t2))) / np.sin(t2)
        np.testing.assert_allclose(qdot, [th1, th2], rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("t2", [0.0, np.pi])
def test_planar2r_singular_configurations(t2, rng):
    r = robot("planar2r")
    for t1 in rng.uniform(-np.pi, np.pi, 20):
        J = r.jacobian([t1, t2])[:2]
        a = qpik.analyze(J)
        assert a.rank == 1
        assert a.det == pytest.approx(0.0, abs=1e-12)
        # The one movable direction is perpendicular to the links (eq. 3-38).
        movable = a.range_space[:, 0]
        link = np.array([np.cos(t1), np.sin(t1)])
        assert abs(movable @ link) < 1e-9
        blocked = a.blocked_directions[:, 0]
        assert abs(abs(blocked @ link) - 1.0) < 1e-9
        with pytest.raises(qpik.SingularJacobianError) as err:
            qpik.resolved_rate(J, [0.1, 0.0])
        assert err.value.analysis.rank == 1


def test_polar_jacobian_is_eq_3_32(rng):
    r = robot("polar")
    l0 = r.parameters["l0"]
    for _ in range(200):
        q = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-2.5, 2.5), rng.uniform(0.1, 1)])
        np.testing.assert_allclose(r.jacobian(q), eq_3_32(*q), atol=1e-12)
        np.testing.assert_allclose(qpik.axis_jacobian(r, q), eq_3_32(*q), atol=1e-12)
        # End effector at l0 b0 + d3 b2 (eq. 3-31) with the manifest's l0.
        b2 = np.array([np.cos(q[0]) * np.sin(q[1]), np.sin(q[0]) * np.sin(q[1]), np.cos(q[1])])
        np.testing.assert_allclose(r.frame_pose(q).translation, [0, 0, l0] + q[2] * b2,
                                   atol=1e-12)


def test_polar_command_line_example_prints_eq_3_32(capsys):
    """The README's `qpik jacobian polar --q 0.3 0.7 0.5`: the matrix it prints is eq. 3-32
    (to its six printed digits), and the axis-by-axis construction agrees with it."""
    from qpik.cli import main

    assert main(["jacobian", "polar", "--q", "0.3", "0.7", "0.5"]) == 0
    out = capsys.readouterr().out
    body = out[out.index("=\n[[") + 2:out.index("]]") + 2]
    J = np.array([[float(v) for v in row.strip(" []").split()] for row in body.splitlines()])
    np.testing.assert_allclose(J, eq_3_32(0.3, 0.7, 0.5), atol=1e-6)
    np.testing.assert_allclose(qpik.axis_jacobian(qpik.load_robot("polar"), [0.3, 0.7, 0.5]),
                               eq_3_32(0.3, 0.7, 0.5), atol=1e-12)
    assert "rank 3 of 3" in out


@pytest.mark.parametrize("name", ALL_ROBOTS)
def test_jacobian_axis_construction_and_finite_differences(name, rng):
    r = robot(name)
    frames = [None] + [f for f in (r.elbow,) if f]
    for _ in range(100):
        q = r.random_configuration(rng)
        for frame in frames:
            J = r.jacobian(q, frame)
            np.testing.assert_allclose(qpik.axis_jacobian(r, q, frame), J, atol=1e-10)
            np.testing.assert_allclose(fd_jacobian(r, q, frame), J, atol=1e-6)


def test_seven_robots_with_their_dof():
    dof = {name: robot(name).nv for name in ALL_ROBOTS}
    assert dof["planar2r"] == 2 and dof["planar3r"] == 3 and dof["polar"] == 3
    assert dof["srs7"] == 7 and dof["panda"] == 7 and dof["ur5"] == 6
    assert dof["baxter"] == 15
    assert len(dof) >= 7


def test_srs7_is_a_spherical_shoulder_elbow_spherical_wrist_arm(rng):
    r = robot("srs7")
    for _ in range(20):
        q = r.random_configuration(rng)
        s = r.frame_pose(q, "shoulder").translation
        w = r.frame_pose(q, "wrist").translation
        e = r.frame_pose(q, "elbow").translation
        np.testing.assert_allclose(s, [0, 0, 0.34], atol=1e-12)  # joints 1-3 don't move it
        assert np.linalg.norm(e - s) == pytest.approx(0.40)
        assert np.linalg.norm(w - e) == pytest.approx(0.40)
        f = r.frame_pose(q).translation
        assert np.linalg.norm(f - w) == pytest.approx(0.126)

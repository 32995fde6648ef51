"""Issue 2/3: every misuse gets a clear error that names the argument."""

import numpy as np
import pytest
from conftest import robot

import qpik


def test_unknown_frame_lists_closest_names():
    r = robot("srs7")
    with pytest.raises(qpik.FrameNotFoundError) as err:
        r.jacobian(r.home, "flang")
    assert "flang" in str(err.value) and "'flange'" in str(err.value)
    assert isinstance(err.value, qpik.QpikError)


@pytest.mark.parametrize("q", [np.zeros(6), np.zeros((7, 1)), [np.nan] * 7, [np.inf] * 7,
                               "abc"])
def test_bad_q(q):
    r = robot("srs7")
    for call in (r.jacobian, r.frame_pose, lambda q: qpik.axis_jacobian(r, q)):
        with pytest.raises(ValueError, match=r"\bq\b"):
            call(q)


@pytest.mark.parametrize("J", [np.zeros(3), np.full((2, 2), np.nan), [[1, 2], [3, np.inf]]])
def test_bad_J(J):
    for call in (qpik.analyze, lambda J: qpik.resolved_rate(J, [1, 2]),
                 lambda J: qpik.weighted_min_norm(J, [1, 2])):
        with pytest.raises(ValueError, match=r"\bJ\b"):
            call(J)


@pytest.mark.parametrize("pdot", [[1.0], [np.nan, 1.0], [[1.0, 2.0]]])
def test_bad_pdot(pdot):
    J = np.eye(2)
    for call in (qpik.resolved_rate, qpik.weighted_min_norm,
                 lambda J, p: qpik.solve_velocity_qp(J, p)):
        with pytest.raises(ValueError, match="pdot"):
            call(J, pdot)


def test_resolved_rate_needs_square_J():
    with pytest.raises(ValueError, match="square"):
        qpik.resolved_rate(np.ones((2, 3)), [1, 2])


def test_unknown_robot_and_urdf_without_end_effector(tmp_path):
    with pytest.raises(qpik.RobotLoadError, match="registry"):
        qpik.load_robot("no_such_robot")
    urdf = robot("planar2r").urdf_path
    with pytest.raises(qpik.RobotLoadError, match="end_effector"):
        qpik.load_robot(urdf)
    r = qpik.load_robot(urdf, end_effector="tip")
    assert r.nv == 2


def test_manifest_errors_name_the_key(tmp_path):
    bad = tmp_path / "robot.toml"
    bad.write_text('name = "x"\nurdf = "x.urdf"\nend_efector = "tip"\n')
    with pytest.raises(qpik.RobotLoadError, match="end_efector"):
        qpik.load_robot(bad)
    bad.write_text('name = "x"\nurdf = "x.urdf"\nend_effector = 3\n')
    with pytest.raises(qpik.RobotLoadError, match="end_effector"):
        qpik.load_robot(bad)


def test_missing_example_robot_data_says_what_to_install(monkeypatch):
    import importlib.metadata

    real = importlib.metadata.distribution

    def fake(name):
        if name == "example-robot-data":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", fake)
    with pytest.raises(qpik.RobotLoadError, match="pip install example-robot-data"):
        qpik.load_robot("panda")


def test_controller_and_solver_arguments_are_checked():
    from qpik.tasks import PoseTask

    r = robot("srs7")
    for kwargs, match in (({"limit_gain": float("nan")}, "limit_gain"),
                          ({"limit_gain": 5.0}, "limit_gain"), ({"margin": 3.0}, "margin"),
                          ({"dt": "fast"}, "dt")):
        args = {"dt": 1e-3, **kwargs}
        with pytest.raises(ValueError, match=match):
            qpik.Controller(r, args.pop("dt"), **args)
    with pytest.raises(TypeError, match="robot"):
        qpik.Controller("srs7", 1e-3)
    with pytest.raises(ValueError, match="gain"):
        PoseTask(gain="a")
    with pytest.raises(ValueError, match="damping"):
        qpik.damped_least_squares(np.eye(2), [1, 1], "a")
    with pytest.raises(ValueError, match="lower"):
        qpik.solve_velocity_qp(np.eye(2), [1, 1], lower=np.inf)
    with pytest.raises(ValueError, match="upper"):
        qpik.solve_velocity_qp(np.eye(2), [1, 1], upper=[-np.inf, 1.0])
    with pytest.raises(ValueError, match="lower"):
        qpik.solve_velocity_qp(np.eye(2), [1, 1], lower="a")
    with pytest.raises(ValueError, match="at least one row"):
        qpik.weighted_min_norm(np.zeros((0, 3)), [])


def test_straight_arm_is_a_status_not_a_crash():
    from qpik.tasks import PoseTask, SwivelTask

    r = robot("srs7")
    c = qpik.Controller(r, 1e-3, solver="daqp")
    c.add_task(PoseTask(gain=100.0), 0)
    c.add_task(SwivelTask(gain=10.0), 1)  # the swivel angle is undefined when straight
    sol = c.solve(np.zeros(7))
    # The swivel's row is zero there (elbow.py reports no gradient), so level 1 has
    # nothing it can change: both levels are solved as asked and a held pose moves nothing.
    assert sol.status == "optimal" and list(sol.level_status) == ["optimal", "optimal"]
    np.testing.assert_allclose(sol.qdot, 0.0, atol=1e-12)


def test_task_file_that_is_a_directory_or_has_bad_types(tmp_path):
    from qpik.taskfile import load_task_file

    with pytest.raises(qpik.TaskFileError, match="directory"):
        load_task_file(tmp_path)
    f = tmp_path / "t.toml"
    f.write_text('robot = "srs7"\ndt = 0.001\nduration = 1.0\n'
                 '[[levels]]\n[[levels.tasks]]\ntype = ["pose"]\n')
    with pytest.raises(qpik.TaskFileError, match=r"levels\[0\]\.tasks\[0\]\.type"):
        load_task_file(f)
    f.write_bytes(b"\xff\xfe\x00robot")
    with pytest.raises(qpik.TaskFileError, match="UTF-8"):
        load_task_file(f)

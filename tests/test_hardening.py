"""Issue 13 (part): bad task files get a TaskFileError naming the key, never a traceback;
what is legal but doubtful gets a warning."""


import numpy as np
import pytest
from helpers import run_cli

from qpik.errors import TaskFileError
from qpik.taskfile import load_task_file, shipped_task_files

BASE = """description = "srs7: hand held"
robot = "srs7"
dt = 0.001
duration = 1.0

[[levels]]
name = "hand"
[[levels.tasks]]
type = "pose"
gain = 100.0
"""


def write(tmp_path, text, name="t.toml", encoding="utf-8"):
    f = tmp_path / name
    f.write_text(text, encoding=encoding)
    return f


@pytest.mark.parametrize("change, key, match", [
    (("duration = 1.0", "duration = 1.0\nq0 = " + "[" * 3000 + "]" * 3000), "",
     "nested too deeply"),
    (("dt = 0.001", "dt = 1e-320"), "dt", "steps; at most"),
    (("dt = 0.001\nduration = 1.0", "dt = 1e-300\nduration = 1e300"), "dt", "steps"),
    (("dt = 0.001", "dt = 1e300"), "duration", "shorter than one control period"),
    (("duration = 1.0", "duration = 1.0\n[limits]\nmargin = 100"), "limits.margin",
     "below half of every joint's range"),
    (("gain = 100.0", "gain = 1e308"), "levels[0].tasks[0].gain", "diverge"),
    (("gain = 100.0", "gain = 2001.0"), "levels[0].tasks[0].gain", "at most 2000"),
    (("gain = 100.0\n", 'gain = 100.0\n[[levels]]\nname = "hand"\n[[levels.tasks]]\n'
      'type = "posture"\n'), "levels[1].name", r"already the name of levels\[0\]"),
])
def test_bad_files_name_the_key(tmp_path, change, key, match):
    f = write(tmp_path, BASE.replace(*change))
    with pytest.raises(TaskFileError, match=match) as info:
        load_task_file(f)
    assert info.value.key == key
    p = run_cli("run", str(f))
    assert p.returncode == 2 and "Traceback" not in p.stderr and match.split()[0] in p.stderr


def test_a_byte_order_mark_is_read(tmp_path):
    f = write(tmp_path, BASE, encoding="utf-8-sig")
    assert f.read_bytes()[:3] == b"\xef\xbb\xbf"
    assert load_task_file(f).description == "srs7: hand held"


@pytest.mark.parametrize("radius, far", [(0.05, False), (1.0, False), (50.0, True),
                                          (1e300, True)])
def test_a_path_far_beyond_the_reach_is_a_warning(tmp_path, radius, far):
    """A circle of radius 1e300 m is a finite number: loaded, but the user hears that the
    hand cannot follow it (the srs7 reaches about 1 m)."""
    text = shipped_task_files()["hand_circle"].read_text()
    assert "radius = 0.05" in text
    sc = load_task_file(write(tmp_path, text.replace("radius = 0.05", f"radius = {radius}")))
    assert sc.robot.reach < 25
    assert bool(sc.notes) == far, sc.notes
    if far:
        assert "levels[0].tasks[0].trajectory" in sc.notes[0] and "reach" in sc.notes[0]


def test_a_path_whose_target_overflows_is_an_error(tmp_path):
    text = shipped_task_files()["hand_circle"].read_text().replace("radius = 0.05",
                                                                   "radius = 1e308")
    with pytest.raises(TaskFileError, match=r"levels\[0\]\.tasks\[0\]\.trajectory: .*overflows"):
        load_task_file(write(tmp_path, text))


def test_q0_outside_the_limits_is_a_warning_and_is_brought_back(tmp_path):
    f = write(tmp_path, BASE.replace("duration = 1.0", "duration = 1.0\n"
                                     "q0 = [0.0, 0.3, 0.0, -3.5, 0.0, 0.5, 0.0]"))
    sc = load_task_file(f)
    assert len(sc.notes) == 1 and "q0 is outside the joint limits of" in sc.notes[0]
    p = run_cli("run", str(f), "--json")
    assert p.returncode == 0 and "warning:" in p.stderr and "bring it back" in p.stderr
    c = sc.controller()
    q = sc.q0.copy()
    j = 3
    assert q[j] < sc.robot.q_min[j]
    for _ in range(sc.steps):
        q = c.step(q)
    # back at the limit: the bound's gain (0.5) halves the distance every step, so the
    # joint reaches it to the rounding of q + dt·qdot (an ulp either side)
    assert sc.robot.q_min[j] - 1e-12 <= q[j] <= sc.robot.q_max[j]
    assert abs(q[j] - sc.robot.q_min[j]) < 1e-9


def test_misspelt_options_are_rejected_with_what_is_accepted():
    import qpik

    r = qpik.load_robot("panda")
    with pytest.raises(TypeError, match=r"'enigne' \(did you mean 'engine'\?\), 'max_iter'"
                       ) as info:
        qpik.Controller(r, 1e-3, solver="daqp", enigne="compiled", max_iter=3)
    assert "iter_limit" in str(info.value) and "'daqp'" in str(info.value)
    c = qpik.Controller(r, 1e-3, solver="daqp", iter_limit=500, tikhonov=0.0)  # real ones
    assert c.options == {"iter_limit": 500, "tikhonov": 0.0}
    with pytest.raises(TypeError, match=r"set_solver.*'iter_limit'.*'quadprog': none"):
        c.set_solver("quadprog")  # daqp's setting means nothing to quadprog
    J = r.jacobian(r.home)
    with pytest.raises(TypeError, match=r"'eps_abss' \(did you mean 'eps_abs'\?\)"):
        qpik.solve_hierarchy([(J, np.zeros(6))], solver="osqp", eps_abss=1e-3)
    res = qpik.solve_hierarchy([(J, np.full(6, 0.01))], solver="osqp", eps_abs=1e-9)
    assert res.status == "optimal"


# -- numeric functions: a named error or a finite answer inside the bounds ---------------------
def qpik_raised(exc: BaseException) -> bool:
    """A qpik error, or a ValueError/TypeError raised by qpik's own code (its checks) —
    not one that escaped from numpy, scipy or a solver."""
    import traceback

    import qpik
    from qpik.errors import QpikError

    if isinstance(exc, QpikError):
        return True
    frames = traceback.extract_tb(exc.__traceback__)
    root = qpik.__file__.rsplit("/", 1)[0]
    return isinstance(exc, (ValueError, TypeError)) and bool(frames) and \
        frames[-1].filename.startswith(root)


def test_an_overflowing_request_is_named():
    """J of 1e-12 and ṗ of 1e296: the unbounded answer overflows before the bounds act;
    it once came back as NaN with status optimal."""
    import qpik
    from qpik.errors import ResultOverflowError

    J, p = np.array([[8.52573010547087e-13, 8.52573010547087e-13]]), [2.167515131812957e+296]
    with pytest.raises(ResultOverflowError, match="solve_velocity_qp"):
        qpik.solve_velocity_qp(J, p, None, -np.ones(2), np.ones(2))


def test_the_issues_numeric_cases():
    import qpik
    from qpik.errors import ResultOverflowError

    rng = np.random.default_rng(17)
    v = rng.standard_normal((5, 4))
    W = v @ v.T + 1e-16 * np.eye(5)  # positive definite only by round-off
    with pytest.raises(ValueError, match="not positive definite to working precision"):
        qpik.weighted_min_norm(rng.standard_normal((2, 5)), [1, 1], W)
    for solver in ("piqp", "daqp", "quadprog"):
        J1 = rng.standard_normal((5, 4))
        r = qpik.solve_hierarchy([(np.zeros((5, 4)), np.ones(5)), (J1, np.ones(5))], None,
                                 -1.0, 1.0, solver=solver)
        assert np.all(np.abs(r.qdot) <= 1 + 1e-9)
        r = qpik.solve_hierarchy([(1e6 * J1, 1e150 * np.ones(5))], None, -1.0, 1.0,
                                 solver=solver)
        assert np.all(np.isfinite(r.qdot)) and np.all(np.abs(r.qdot) <= 1 + 1e-9)
    with pytest.raises(ValueError, match="accel_max must be one number or 3"):
        qpik.joint_velocity_bounds(qpik.load_robot("planar3r"), np.zeros(3), 1e-3,
                                   qdot_prev=np.zeros(3), accel_max=[1, 2])
    with pytest.raises(ValueError, match="at least one column"):
        qpik.weighted_pinv(np.zeros((0, 0)), np.zeros((0, 0)))
    for f in (lambda: qpik.weighted_min_norm([[0.1, 0]], [1e308]),
              lambda: qpik.damped_least_squares([[0.1, 0]], [1e308], 0.0),
              lambda: qpik.resolved_rate([[0.1]], [1e308]),
              lambda: qpik.analyze(1e150 * np.eye(3))):
        with pytest.raises(ResultOverflowError, match="overflows float64"):
            f()


def _fuzz_problem():
    from hypothesis import strategies as st
    from hypothesis.extra import numpy as hnp

    fl = st.floats(-1e300, 1e300, allow_nan=False) | st.floats(-10, 10)

    @st.composite
    def problem(draw):
        m, n = draw(st.integers(0, 5)), draw(st.integers(0, 5))
        return (draw(hnp.arrays(np.float64, (m, n), elements=fl)),
                draw(hnp.arrays(np.float64, (m,), elements=fl)))

    return problem()


def _check(call, bounded=False):
    try:
        x = call()
    except Exception as exc:  # the property is about which ones escape
        assert qpik_raised(exc), f"{type(exc).__name__} escaped: {exc}"
        return
    assert np.all(np.isfinite(x))
    if bounded:
        assert np.all(np.abs(x) <= 1 + 1e-9)


def _fuzz(name):
    import warnings

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    import qpik

    calls = {
        "weighted_min_norm": lambda J, p, k: qpik.weighted_min_norm(J, p),
        "damped_least_squares": lambda J, p, k: qpik.damped_least_squares(J, p, k / 10),
        "weighted_pinv": lambda J, p, k: qpik.weighted_pinv(J),
        "analyze": lambda J, p, k: np.array([qpik.analyze(J).manipulability]),
        "solve_hierarchy": lambda J, p, k: qpik.solve_hierarchy(
            [(J, p), (J[::-1], p[::-1])], None, -1.0, 1.0,
            solver=qpik.available_solvers()[k % len(qpik.available_solvers())]).qdot,
        "solve_velocity_qp": lambda J, p, k: qpik.solve_velocity_qp(
            J, p, None, -np.ones(J.shape[1]), np.ones(J.shape[1])).qdot,
    }

    # derandomized: the same 150 examples every run (CI must not flake); locally 80 random
    # seeds of 150 found nothing more
    @settings(max_examples=150, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(_fuzz_problem(), st.integers(0, 1000))
    def prop(problem, k):
        J, p = problem
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _check(lambda: calls[name](J, p, k), name.startswith("solve"))

    prop()


@pytest.mark.parametrize("name", ["weighted_min_norm", "damped_least_squares",
                                  "weighted_pinv", "analyze", "solve_hierarchy",
                                  "solve_velocity_qp"])
def test_fuzz_a_named_error_or_a_finite_answer_inside_the_bounds(name):
    _fuzz(name)

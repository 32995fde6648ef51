"""Issue 25.1: one definition per task type. Every registered type is swept: its
declaration, its Jacobian against finite differences, its compiled twin against the
reference engine, and its task-file table against the task built in Python."""

import textwrap

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot

import qpik
from qpik import engine
from qpik.taskfile import load_task_file, make_task
from qpik.tasks import registry

TYPES = sorted(registry.TASK_TYPES)
#: The robots a type is tried on, first that takes it: a base velocity needs a mobile base,
#: a closure a closed mechanism, a grasp a hand's fingertips.
ROBOTS = ("panda", "tiago", "fourbar", "allegro")
#: The keys a type's table must give (Task.file_required), for the first robot: a
#: relative task's root.
REQUIRED = {"relative_pose": {"root": "panda_link3"},
            "relative_position": {"root": "panda_link3"}}


def build(name: str, tmp_path, robot_name: str) -> qpik.Task:
    """A task of type ``name`` with its defaults: from a task file's one-line table
    where the type is in task files, else (a linear task) from random matrices."""
    cls = registry.TASK_TYPES[name]
    if cls.file_keys is None:
        r = robot(robot_name)
        rng = np.random.default_rng(3)
        return cls(rng.standard_normal((2, r.nv)), rng.standard_normal(2))
    path = tmp_path / f"{name}_{robot_name}.toml"
    extra = "".join(f', {k} = "{v}"' for k, v in REQUIRED.get(name, {}).items())
    path.write_text(textwrap.dedent(f"""
        robot = "{robot_name}"
        dt = 0.01
        duration = 0.1
        [[levels]]
        tasks = [{{ type = "{name}"{extra} }}]
        """))
    return make_task(load_task_file(path).levels[0][0])


def bound(name: str, tmp_path) -> tuple[qpik.Task, qpik.Robot]:
    for robot_name in ROBOTS:
        try:
            task = build(name, tmp_path, robot_name)
            task.bind(robot(robot_name))
        except (ValueError, qpik.TaskFileError):  # (the file binds its tasks: the same)
            continue
        return task, robot(robot_name)
    raise AssertionError(f"no robot of {ROBOTS} takes a {name} task")


def rows(task: qpik.Task, r: qpik.Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r.update(q)
    J, p = task.compute(q)
    return J.copy(), p.copy()


def test_every_type_is_declared_once_and_compiled():
    kinds = set(engine.core().TASK_KINDS)
    assert {c.compiled_kind for c in registry.TASK_TYPES.values()} == kinds
    files = registry.file_types()
    assert set(files) == set(TYPES) - {"linear"}
    for name, cls in registry.TASK_TYPES.items():
        assert cls.name == name and cls.compiled_kind in kinds
    with pytest.raises(registry.UnknownTaskTypeError, match=r"'teleport'.*'pose'"):
        registry.task_type("teleport")


def test_an_unknown_compiled_kind_is_a_named_error():
    c = qpik.Controller(robot("panda"), 0.01, engine="compiled")
    c.add_task(qpik.PostureTask(), 0)
    c.step(robot("panda").home)
    with pytest.raises(ValueError, match=r"unknown task kind 'teleport'.*frame"):
        c._compiled.core.add_task("teleport", 0, 1.0, 1.0, [], [], [])
    with pytest.raises(ValueError, match="frame task: expected 5 integers"):
        c._compiled.core.add_task("frame", 0, 1.0, 1.0, [], [1], [])


@pytest.mark.parametrize("name", TYPES)
def test_jacobian_against_finite_differences(name, tmp_path):
    """J = −∂e/∂q at the held target (where both error conventions are first-order exact)
    for a task with an error; a constant J (curved = False) stays constant."""
    rng = np.random.default_rng(11)
    h = 1e-6
    for _ in range(5):
        task, r = bound(name, tmp_path)  # (a fresh task holds the configuration it meets)
        q = r.random_configuration(rng, margin=0.05)
        J, _ = rows(task, r, q)
        if not task.asks_velocity:
            fd = np.zeros_like(J)
            for i in range(r.nv):
                dq = np.zeros(r.nv)
                dq[i] = h
                fd[:, i] = -(rows(task, r, pin.integrate(r.model, q, dq))[1]
                             - rows(task, r, pin.integrate(r.model, q, -dq))[1]) / (2 * h)
            np.testing.assert_allclose(J, fd, atol=2e-6, err_msg=name)
        if not type(task).curved:
            q2 = r.random_configuration(rng, margin=0.05)
            np.testing.assert_array_equal(rows(task, r, q2)[0], J, err_msg=name)


@pytest.mark.parametrize("name", TYPES)
def test_compiled_twin_equals_the_reference(name, tmp_path):
    """The type at priority 0 (holding where it starts, or asking its velocity) and a
    posture pulling towards home below it: 60 steps, the same to 1e-9."""
    _, r = bound(name, tmp_path)
    rng = np.random.default_rng(5)
    q0 = r.random_configuration(rng, margin=0.05)
    paths = []
    for eng in ("reference", "compiled"):
        task = build(name, tmp_path, r.name)
        c = qpik.Controller(r, 0.01, engine=eng)
        held = [t for level in c.levels for t in level]  # (a robot's closures: its own)
        if not any(type(t) is type(task) for t in held):
            c.add_task(task, 0)
        c.add_task(qpik.PostureTask(gain=2.0), 1)
        q, path = q0.copy(), []
        for _ in range(60):
            q = c.step(q)
            path.append(q.copy())
        assert c.engine == eng, c.engine_reason
        paths.append(np.array(path))
    assert np.abs(paths[1] - paths[0]).max() < 1e-9
    assert np.abs(paths[0][-1] - q0).max() > 1e-4  # (the loop moved)


@pytest.mark.parametrize("name", sorted(registry.file_types()))
def test_task_file_table_builds_the_python_task(name, tmp_path):
    """A task file's table of each type gives the task built by its class with the same
    arguments: the same rows at random configurations."""
    task, r = bound(name, tmp_path)
    cls = registry.TASK_TYPES[name]
    direct = cls(r.end_effector) if name == "contact" else cls(None, **REQUIRED[name]) \
        if name in REQUIRED else cls()
    direct.bind(r)
    assert type(task) is type(direct)
    rng = np.random.default_rng(2)
    q = r.random_configuration(rng, margin=0.05)
    rows(task, r, q), rows(direct, r, q)  # (both hold their first configuration's target)
    for _ in range(3):
        q = r.random_configuration(rng, margin=0.05)
        (J1, p1), (J2, p2) = rows(task, r, q), rows(direct, r, q)
        np.testing.assert_array_equal(J1, J2)
        np.testing.assert_array_equal(p1, p2)

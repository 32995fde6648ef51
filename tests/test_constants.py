"""Issue 25.6: what both engines must share is the same on both sides: every constant
the compiled step exposes equals its Python twin, the hierarchy's defaults are one set,
and qpik.Status has the C++ enum's members (and stalled, the loop's)."""

import importlib

import pytest

import qpik
from qpik import _compiled
from qpik.status import Status


@pytest.mark.parametrize("name", sorted(_compiled.CONSTANTS))
def test_every_compiled_constant_equals_its_python_twin(name):
    module, *path = name.split(".")
    value = importlib.import_module(f"qpik.{module}")
    for part in path:
        value = value[part] if isinstance(value, dict) else getattr(value, part)
    assert value == _compiled.CONSTANTS[name]


def test_the_hierarchy_defaults_are_one_set():
    from qpik.engine import HIERARCHY_OPTIONS
    from qpik.hierarchy import DEFAULTS

    assert set(HIERARCHY_OPTIONS) == set(DEFAULTS)
    params = _compiled.HierarchyParams()
    for key, value in DEFAULTS.items():
        assert getattr(params, key) == value, key


def test_status_mirrors_the_compiled_enum():
    assert {s.value for s in Status} == set(_compiled.STATUSES) | {"stalled"}
    r = qpik.load_robot("panda")
    for engine in ("compiled", "reference"):
        c = qpik.Controller(r, 1e-3, engine=engine)
        c.add_task(qpik.PoseTask())
        s = c.solve(r.home)
        assert s.status is Status.OPTIMAL and s.status == "optimal"
        assert s.level_status == ["optimal"] and isinstance(s.level_status[0], Status)
        assert f"{s.status}" == "optimal" and str(s.solve_status) == "optimal"

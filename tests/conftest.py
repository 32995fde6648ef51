import functools
import os

# One BLAS thread a process, set before numpy loads: the suite runs a process on every
# core (pytest-xdist), and OpenBLAS's own threads, spinning for work on the cores the
# other workers use, made it twice as slow (tests/test_qp.py: 13.7 s -> 7.5 s on two
# cores). The workers and every process a test starts inherit it.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np
import pinocchio as pin
import pytest

import qpik
from qpik.robot import read_manifest


@functools.cache
def robot(name: str) -> qpik.Robot:
    return qpik.load_robot(name)


#: The serial robots (kinematic trees). The closed mechanisms (a robot.toml with
#: [[closures]]) are checked by tests/test_closures.py: their singular and unreachable
#: cases are the rest of the closed-loop issue.
ALL_ROBOTS = sorted(n for n, p in qpik.list_robots().items()
                    if "closures" not in read_manifest(p))
CLOSED_ROBOTS = sorted(set(qpik.list_robots()) - set(ALL_ROBOTS))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


def fd_jacobian(r: qpik.Robot, q: np.ndarray, frame: str | None = None,
                h: float = 1e-6) -> np.ndarray:
    """Central differences of frame_pose: position difference and rotation log (base axes)."""
    J = np.zeros((6, r.nv))
    for i in range(r.nv):
        dq = np.zeros(r.nv)
        dq[i] = h
        Tp = r.frame_pose(pin.integrate(r.model, q, dq), frame)
        Tm = r.frame_pose(pin.integrate(r.model, q, -dq), frame)
        J[:3, i] = (Tp.translation - Tm.translation) / (2 * h)
        J[3:, i] = pin.log3(Tp.rotation @ Tm.rotation.T) / (2 * h)
    return J


@pytest.fixture(scope="session")
def browser():
    from browser import Browser, require_browser

    require_browser()
    b = Browser()
    yield b
    b.close()


def pytest_terminal_summary(terminalreporter) -> None:
    """Say at the end of every run which tests were skipped for want of a tool the test
    command cannot install, and how to run them (tests/optional.py)."""
    from optional import group

    counts: dict[tuple[str, str], int] = {}
    for rep in terminalreporter.stats.get("skipped", []):
        longrepr = rep.longrepr
        reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
        found = group(reason)
        if found:
            counts[found] = counts.get(found, 0) + 1
    if not counts:
        return
    terminalreporter.section("optional tests skipped")
    for (var, msg), n in sorted(counts.items()):
        terminalreporter.write_line(f"{n} skipped: {msg} ({var}=1 makes this a failure)")


def pytest_collection_modifyitems(items) -> None:
    """Under pytest-xdist (pyproject's addopts: ``-n auto --dist loadgroup``) the browser
    tests and every test that starts a MeshCat server (marked ``meshcat``) share one
    worker: a browser test starts a controller in real time and a software-WebGL page,
    and two at once on two cores starve each other's pages; MeshCat servers take the
    first free ports from 6000 and 7000, and one restarted on its port (the page
    reconnects there) finds it taken by a server of another worker."""
    for item in items:
        if item.get_closest_marker("browser") or item.get_closest_marker("meshcat"):
            item.add_marker(pytest.mark.xdist_group("browser"))

"""Issue 17: qpik's acceleration level against TSID (task-space inverse dynamics on
Pinocchio, PyPI ``tsid``, run in its own environment: tsid_peer) on the same tasks and
weights."""

import sys

import numpy as np
import pytest
from helpers import peer_python

from qpik.bench import tsid_peer


def test_acceleration_level_equals_tsid_on_the_same_tasks_and_weights():
    """Random Panda states, the flange's pose off in position and orientation plus a
    posture, weighted at one level and with the pose strictly above: q̈ and τ of both
    engines equal TSID's to 1e-6 (scaled by max(1, max |·|)), and TSID's own tasks solved
    exactly, without its solver's 1e-8 Hessian regularisation, to 1e-8. With qpik's
    default step damping (κ > 0, which TSID does not have) they agree as well: at these
    states the pose rows are far from their damping band and the damping does not act
    (the posture at 1e-3 once made the weighted level look singular: 2.7e-2 apart)."""
    res = tsid_peer.equivalence(peer_python("QPIK_TSID_PYTHON", "TSID"), n=6)
    assert res["version"] == "1.7.1"
    assert {(r["form"], r["engine"]) for r in res["rows"]} == {
        (f, e) for f in ("weighted", "strict") for e in ("reference", "compiled")}
    for row in res["rows"]:
        assert row["statuses"] == ["optimal"], row
        assert row["qdd"] <= 1e-6 and row["tau"] <= 1e-6, row
        assert row["qdd_exact"] <= 1e-8 and row["tau_exact"] <= 1e-8, row
        assert np.isclose(row["hessian_reg"], 1e-8, rtol=1e-3), row  # TSID's default
        assert row["qdd_damped"] == pytest.approx(row["qdd"], abs=1e-12), row


def test_the_tsid_worker_says_why_it_cannot_run():
    """No environment: a named error that says what to give; a Python without tsid: the
    worker's own last line (ModuleNotFoundError), not a traceback of ours."""
    from qpik.robot import load_robot

    robot = load_robot("panda")
    cases = tsid_peer.random_cases(robot, 1)
    with pytest.raises(tsid_peer.TsidUnavailable, match=r"--tsid-python.*QPIK_TSID_PYTHON"):
        tsid_peer.run(None, robot, cases, pose_priority=1)
    with pytest.raises(tsid_peer.TsidUnavailable, match=r"worker failed.*tsid"):
        tsid_peer.run(sys.executable, robot, cases, pose_priority=1)

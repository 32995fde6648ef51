"""Issue 6: the benchmark solves the peers' problem exactly (no timing is asserted)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import qpik
from qpik.bench import peers, scenarios


def require_peers():
    missing = peers.missing()
    if missing:
        msg = f"peers not installed ({', '.join(missing)}): pip install -e '.[bench]'"
        if os.environ.get("QPIK_REQUIRE_PEERS") == "1":  # set by .ci/run, which installs them
            pytest.fail(msg + " (QPIK_REQUIRE_PEERS=1: not skipping)")
        pytest.skip(msg)


def test_qpik_equals_pink_and_mink_at_every_step():
    require_peers()
    res = scenarios.peer(["daqp", "quadprog"], steps=300, warmup=20)
    assert set(res["velocity_difference"]) == {"pink/daqp", "mink/daqp", "pink/quadprog",
                                               "mink/quadprog"}
    assert res["max_velocity_difference"] <= 1e-6, res["velocity_difference"]
    assert len(res["ratios"]) == 4


def test_bench_json_output():
    out = subprocess.run([sys.executable, "-m", "qpik.cli", "bench", "peer", "--steps", "30",
                          "--solvers", "daqp", "--json"], capture_output=True, text=True,
                         check=True).stdout
    res = json.loads(out)
    assert res["scenario"] == "peer"
    assert {"system", "solver", "median_us", "p99_us"} <= set(res["rows"][0])
    assert "ratios" in res and "max_velocity_difference" in res


def test_synthetic_chain_kinematics():
    r = scenarios.chain_robot(14)
    q = r.home
    np.testing.assert_allclose(qpik.axis_jacobian(r, q), r.jacobian(q), atol=1e-12)
    assert r.nv == 14 and r.elbow == "link7"

"""Issues 6 and 10: the benchmark solves the peers' problem exactly (no timing is
asserted: speed is reported by ``qpik bench``, never tested)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import peer_python, require_peers

import qpik
from qpik.bench import peers, scenarios


@pytest.fixture(autouse=True)
def _no_warm_up(monkeypatch):
    """No second of busy CPU before each timed loop here (scenarios.WARM_SECONDS): these
    tests check what the bench computes, never its times."""
    monkeypatch.setattr(scenarios, "WARM_SECONDS", 0.0)


def test_qpik_equals_pink_and_mink_on_the_moving_target():
    """The moving-target peer problem, bounds inactive: qpik compiled, the reference, pink
    and mink give the same joint velocities (1e-6) at every step, so ratios are printed."""
    require_peers()
    res = scenarios.peer("inactive", ["daqp", "quadprog"], steps=150, warmup=10)
    diff = {r["system"]: r["max_velocity_difference"] for r in res["rows"]
            if "max_velocity_difference" in r}
    assert set(diff) == {f"{s}/{v}" for s in ("qpik reference", "pink", "mink")
                         for v in ("daqp", "quadprog")}
    assert max(diff.values()) <= 1e-6, diff
    assert {f"qpik compiled/pink/{v}" for v in ("daqp", "quadprog")} <= set(res["ratios"])


def test_binding_variant_saturates_the_bounds():
    require_peers()
    res = scenarios.peer("binding", ["daqp"], steps=60, warmup=10)
    assert res["bound_active_fraction"] > 0.9
    diff = {r["system"]: r["max_velocity_difference"] for r in res["rows"]
            if "max_velocity_difference" in r}
    assert diff["pink/daqp"] <= 1e-6 and diff["qpik reference/daqp"] <= 1e-6


def test_bench_json_output():
    out = subprocess.run([sys.executable, "-m", "qpik.cli", "bench", "peer", "overhead",
                          "--steps", "30", "--solvers", "daqp", "--json"],
                         capture_output=True, text=True, check=True).stdout
    res = json.loads(out)
    peer = res["peer"]
    assert [p["variant"] for p in peer] == ["inactive", "binding"]
    assert {"system", "median_us", "p99_us"} <= set(peer[0]["rows"][0])
    assert "ratios" in peer[0] and "bound_active_fraction" in peer[0]
    # PlaCo ran (its environment given) or the reason why not is reported.
    assert "placo" in peer[0] or any(r["system"] == "placo" for r in peer[0]["rows"])
    assert {r["problem"] for r in res["overhead"]["rows"]} == {"peer", "seed qp",
                                                               "seed nullspace"}


def test_synthetic_chain_kinematics():
    r = scenarios.chain_robot(14)
    q = r.home
    np.testing.assert_allclose(qpik.axis_jacobian(r, q), r.jacobian(q), atol=1e-12)
    assert r.nv == 14 and r.elbow == "link7"


def placo_python() -> str:
    return peer_python("QPIK_PLACO_PYTHON", "PlaCo")


def test_placo_solves_the_same_problem_as_qpik_in_its_form():
    """PlaCo (its own environment, a subprocess) on the moving-target Panda: its joint
    velocities equal qpik compiled's on PlaCo's formulation (split pose error, limits
    without gain, the same weights and damping)."""
    python = placo_python()
    res = scenarios.peer("inactive", [], steps=100, warmup=5, placo_python=python)
    row = next(r for r in res["rows"] if r["system"] == "placo")
    assert row["max_velocity_difference"] <= 1e-6 and row["version"] == "0.10.2"
    assert "qpik compiled, PlaCo's form/placo" in res["ratios"]


def test_the_binding_streaming_loop_times_the_same_problem_as_placos():
    """qpik bench stream's loop with the bounds binding: qpik and PlaCo replay the same
    configurations toward the far circle, each setting the target inside its clock; the
    bounds bind on every step and PlaCo's joint velocities are qpik's (1e-6), so the
    ratio compares one problem."""
    from qpik.bench import streaming

    robot = qpik.load_robot("panda")
    q0 = robot.home.copy()
    out = {"rows": []}
    streaming.binding_replay(out, robot, q0, robot.frame_pose(q0, peers.FRAME), 150, 10,
                             placo_python(), rounds=2)
    rows = {r["system"]: r for r in out["rows"]}
    assert out["binding_active_fraction"] == 1.0
    assert rows[f"placo, {streaming.BINDING}"]["max_velocity_difference"] <= 1e-6
    assert out["stream_over_placo_binding"] > 0
    assert [len(rows[name]["round_medians_us"]) for name in rows] == [2, 2]


def test_the_collision_bench_runs_qpik_and_mink_on_one_scene():
    """qpik.bench.collision on a short run: every row measured by the same watch; qpik
    keeps d_s in both scenes and tracks the hand to the micrometre while it is free."""
    from qpik.bench.collision import collision

    require_peers()
    res = collision(duration=0.6)
    assert set(res["scenes"]) == {"moving ball, hand circle",
                                  "static obstacles, hand pushed into the table"}
    for rows in res["scenes"].values():
        assert [r["name"].split()[0] for r in rows] == ["qpik", "qpik", "mink"]
        for row in rows:
            assert row["steps"] == 600 and np.isfinite(row["min_distance_m"])
        for row in rows[:2]:
            assert row["min_distance_m"] >= res["d_s"] - 1e-6
    free = res["scenes"]["moving ball, hand circle"]
    assert free[0]["hand_error_max_m"] < 1e-5 < free[2]["hand_error_max_m"]  # no feedforward


def test_the_dynamics_bench_times_both_levels_and_placo():
    """The acceleration-level bench: the reference replays the compiled step's q̈ (the
    same recorded states), PlaCo's DynamicsSolver runs on them in its environment."""
    from qpik.bench.dynamics import dynamics

    res = dynamics(steps=60, warmup=10, placo_python=placo_python(),
                   tsid_python=peer_python("QPIK_TSID_PYTHON", "TSID"))
    rows = {r["system"]: r for r in res["rows"]}
    assert rows["qpik reference, acceleration"]["max_qdd_difference"] < 1e-8
    assert rows["qpik compiled, acceleration"]["cpp_median_us"] > 0
    assert rows["qpik compiled, velocity"]["median_us"] > 0
    placo = rows["placo DynamicsSolver"]
    assert placo["version"] == "0.10.2" and placo["median_us"] > 0
    # TSID on the replay: the same weighted tasks without qpik's step damping, so close
    # to qpik's q̈ but not equal (its equivalence at κ = 0: tests/test_tsid.py)
    tsid = rows["tsid 1.7.1 (no limits)"]
    assert tsid["median_us"] > 0 and np.isfinite(tsid["max_qdd_difference"])
    assert [r["form"] for r in res["tsid"]["rows"]][:1] == ["weighted"]


def test_a_peers_failure_is_a_row_not_a_crash():
    """A peer that raises on some steps (pink's NoSolutionFound with proxqp ended the
    whole bench): _replay counts the steps and keeps the first error, the row says so, and
    its ratio is left out."""
    from qpik.bench import scenarios

    class Flaky:
        def __init__(self, every):
            self.every, self.k = every, 0

        def set_target(self, T):
            pass

        def solve(self, q, solver, options):
            self.k += 1
            if self.every and self.k % self.every == 0:
                raise RuntimeError("NoSolutionFound")
            return np.zeros(2)

    qs = [np.zeros(2)] * 40
    systems = {"qpik compiled": (Flaky(0), "", None),
               "pink/proxqp": (Flaky(4), "proxqp", np.zeros((40, 2)))}
    times, diff, failures = scenarios._replay(systems, qs, None, 0)
    assert failures == {"pink/proxqp": [10, "RuntimeError: NoSolutionFound"]}
    assert len(times["pink/proxqp"]) == 30 and len(times["qpik compiled"]) == 40
    rows = [scenarios._row(n, us, diff.get(n), failures.get(n)) for n, us in times.items()]
    pink = rows[1]
    assert pink["failed_steps"] == 10 and "max_us" in pink
    assert scenarios._ratios(rows) == {}
    rows[1].pop("failed_steps")
    assert "qpik compiled/pink/proxqp" in scenarios._ratios(rows)


def test_the_demos_bench_times_the_closed_chains_on_both_engines_and_pink():
    """``qpik bench demos``: every shipped closed-chain scene on both engines, the
    reference's path the compiled one's; pink on Baxter's box problem gives qpik's joint
    velocities (the equivalence of tests/test_relative.py, here in the bench's loop); the
    Delta beside PlaCo's cut-loop recipe on its own loop, both paths measured by qpik's
    model: qpik's closures held to 1e-8 (issue 26), PlaCo's within its linearisation's
    drift, both effectors on the circle."""
    require_peers()
    from qpik.bench.demos import FILES, demos

    res = demos(steps=20, warmup=5, placo_python=placo_python(), rounds=2)
    rows = {(r["system"], r["problem"]): r for r in res["rows"]}
    ours = rows[("qpik compiled", "delta_circle, PlaCo's cut loop")]
    theirs = rows[("PlaCo 0.10.2", "delta_circle, PlaCo's cut loop")]
    assert ours["closure_residual_max"] <= 1e-8 and theirs["closure_residual_max"] <= 1e-4
    assert ours["tracking_max_mm"] < 0.5 and theirs["tracking_max_mm"] < 0.5
    assert len(ours["round_medians_us"]) == len(theirs["round_medians_us"]) == 2
    assert theirs["ratio"] == pytest.approx(float(np.median(
        np.array(ours["round_medians_us"]) / np.array(theirs["round_medians_us"]))))
    for name in FILES:
        assert rows[("qpik compiled", name)]["median_us"] > 0
        assert rows[("qpik reference", name)]["max_path_difference"] < 1e-9
    pink = rows[("pink (daqp)", "baxter box, pink's form")]
    assert pink["failed_steps"] == 0 and pink["max_velocity_difference"] < 1e-6
    assert rows[("qpik compiled", "baxter box, pink's form")]["median_us"] > 0


def test_the_user_task_rows_time_one_problem_on_both_engines():
    """qpik bench stream's user-task rows: the user's own height task (called back) and
    the built-in z-position task in its place drive the arm along the same path (1e-9),
    which is the reference engine's; the loop that is timed runs compiled."""
    from qpik.bench import streaming
    from qpik.bench.scenarios import DT, circle_target

    robot = qpik.load_robot("panda")
    q0 = robot.home.copy()
    T0 = robot.frame_pose(q0, peers.FRAME)
    targets = [circle_target(T0, k * DT) for k in range(160)]
    out = {"rows": []}
    streaming.user_task(out, robot, q0, targets, 10, rounds=2, checked=160)
    assert out["user_task_vs_reference"] <= 1e-9
    assert out["user_task_vs_builtin"] <= 1e-9
    assert "'height' (Height) called back" in out["user_task_engine_reason"]
    assert [r["system"] for r in out["rows"]] == [f"qpik compiled, {k}"
                                                  for k in streaming.USER_KINDS]
    assert [len(r["round_medians_us"]) for r in out["rows"]] == [2, 2]
    assert out["user_task_over_builtin"] > 0

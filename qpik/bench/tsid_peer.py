"""TSID (PyPI ``tsid``, task-space inverse dynamics on Pinocchio) beside qpik's
acceleration level (issue 17), run in its own environment.

The only TSID wheels that run here are 1.7.1's, built on Pinocchio 3.4 (1.9 and 1.10 need
a libtsid that PyPI has only as source), so TSID runs in a subprocess with the Python of an
environment where it is installed (``$QPIK_TSID_PYTHON``; the README gives the command
that makes one) through ``tsid_worker.py``.

:func:`equivalence` poses one problem to both at random states of the Panda: its flange's
pose (K_p, K_d on all six components, a target off in position and orientation) and a
posture task, either weighted at one level or the pose strictly above the posture, and
compares q̈ and τ. Where the formulations differ:

- qpik's step damping (eq. 3-38's step-consistent damping; h = dt·κ/K_d) has no
  counterpart in TSID: the comparison sets κ = 0, and reports the default's difference,
  which is none at these states (the pose rows far from their damping band: since issue
  28 a small-weight posture beside them does not make them look singular);
- TSID's solver adds a Hessian regularisation (1e-8 on the diagonal of its QP, which on
  a fixed base is over q̈ alone) that biases q̈ by ~1e-7 relative here; the worker also
  solves TSID's own tasks without it, by their KKT system;
- TSID's priority 0 is a hard equality and 1 a weighted cost, qpik's levels are strict
  and each is least squares in the null space of those above: with the pose hard and the
  posture filling that null space the two coincide;
- joint and torque limits are not compared (TSID adds them as tasks of its own): the
  states are chosen where qpik's bounds are inactive, and torque rows are off.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..robot import Robot, load_robot
from .placo_peer import locked_urdf
from .worker import PeerUnavailable, run_worker

WORKER = Path(__file__).with_name("tsid_worker.py")
FRAME = "panda_link8"
KP, KD = 100.0, 20.0
POSTURE_WEIGHT = 0.1


class TsidUnavailable(PeerUnavailable):
    """TSID cannot be run (no environment given, or the worker failed): says why."""


def python() -> str | None:
    return os.environ.get("QPIK_TSID_PYTHON")


def run(python: str | None, robot: Robot, cases: list[dict[str, Any]],
        pose_priority: int, pose_weight: float = 1.0, posture_weight: float = POSTURE_WEIGHT,
        frame: str = FRAME, gains: tuple[float, float] = (KP, KD)) -> dict[str, Any]:
    """TSID's answers to ``cases`` ({"q", "v", "target" (4x4), "q_ref"}): {"version",
    "cases": [{"status", "qdd", "tau", "qdd_exact", "tau_exact", "hessian_reg", "us"}]}."""
    kp, kd = gains
    return run_worker(python, WORKER, {
        "urdf": locked_urdf(robot), "frame": frame, "kp": kp, "kd": kd, "posture_kp": kp,
        "posture_kd": kd, "pose_weight": pose_weight, "posture_weight": posture_weight,
        "pose_priority": pose_priority, "cases": cases}, "TSID", "--tsid-python",
        "QPIK_TSID_PYTHON", TsidUnavailable)


def random_cases(robot: Robot, n: int, seed: int = 0) -> list[dict[str, Any]]:
    """States near home (joints 0.3 rad off, 0.5 rad/s), the flange's target 5-6 cm and
    ~0.2 rad away, the posture's reference near home: qpik's bounds inactive."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = robot.home + 0.3 * rng.standard_normal(robot.nv)
        v = 0.5 * rng.standard_normal(robot.nv)
        T = robot.frame_pose(q, FRAME)
        target = pin.SE3(T.rotation @ pin.exp3(0.1 * rng.standard_normal(3)),
                         T.translation + 0.05 * rng.standard_normal(3))
        out.append({"q": q.tolist(), "v": v.tolist(), "target": target.homogeneous.tolist(),
                    "q_ref": (robot.home + 0.1 * rng.standard_normal(robot.nv)).tolist()})
    return out


def qpik_answer(robot: Robot, case: dict[str, Any], strict: bool, engine: str,
                curvature: float | None = 0.0) -> tuple[np.ndarray, np.ndarray, str]:
    """qpik's (q̈, τ, status) for the same problem at level="acceleration"."""
    from ..controller import Controller
    from ..tasks import PoseTask, PostureTask

    c = Controller(robot, 1e-3, level="acceleration", engine=engine, curvature=curvature,
                   torque_limits=False)
    pose = c.add_task(PoseTask(FRAME, gain=np.sqrt(KP)), 0, 1.0)
    posture = c.add_task(PostureTask(gain=np.sqrt(KP)), 1 if strict else 0,
                         1.0 if strict else POSTURE_WEIGHT)
    for task in (pose, posture):
        task.kp, task.kd = KP, KD
    pose.target = pin.SE3(np.array(case["target"]))
    posture.target = np.array(case["q_ref"])
    s = c.solve(np.array(case["q"]), np.array(case["v"]))
    return s.qddot, s.tau, s.status


def _scaled(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| / max(1, max |b|)."""
    return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))


def equivalence(python: str | None, n: int = 8, seed: int = 0,
                engines: tuple[str, ...] = ("reference", "compiled")) -> dict[str, Any]:
    """qpik against TSID on ``n`` random states, both formulations (weighted one level,
    strict priorities), every engine: the largest differences of q̈ and τ, scaled by
    max(1, max |·|), against TSID's solver and against its QP solved exactly; and qpik's
    default step damping's difference. Raises TsidUnavailable when TSID cannot run."""
    robot = load_robot("panda")
    cases = random_cases(robot, n, seed)
    rows = []
    version = ""
    for strict in (False, True):
        res = run(python, robot, cases, pose_priority=0 if strict else 1,
                  posture_weight=1.0 if strict else POSTURE_WEIGHT)
        version = res["version"]
        if any(r["status"] != 0 for r in res["cases"]):
            raise TsidUnavailable(f"TSID's solver failed: statuses "
                                  f"{[r['status'] for r in res['cases']]}")
        for engine in engines:
            row = {"form": "strict" if strict else "weighted", "engine": engine,
                   "qdd": 0.0, "tau": 0.0, "qdd_exact": 0.0, "tau_exact": 0.0,
                   "qdd_damped": 0.0, "statuses": set()}
            for case, t in zip(cases, res["cases"], strict=True):
                qdd, tau, status = qpik_answer(robot, case, strict, engine)
                row["statuses"].add(status)
                row["qdd"] = max(row["qdd"], _scaled(np.array(t["qdd"]), qdd))
                row["tau"] = max(row["tau"], _scaled(np.array(t["tau"]), tau))
                row["qdd_exact"] = max(row["qdd_exact"], _scaled(np.array(t["qdd_exact"]), qdd))
                row["tau_exact"] = max(row["tau_exact"], _scaled(np.array(t["tau_exact"]), tau))
                damped, _, _ = qpik_answer(robot, case, strict, engine, curvature=None)
                row["qdd_damped"] = max(row["qdd_damped"], _scaled(np.array(t["qdd"]), damped))
            row["statuses"] = sorted(row["statuses"])
            row["hessian_reg"] = max(r["hessian_reg"] for r in res["cases"])
            row["tsid_median_us"] = float(np.median([r["us"] for r in res["cases"]]))
            rows.append(row)
    return {"version": version, "cases": n, "rows": rows}


def print_equivalence(res: dict[str, Any]) -> None:
    print(f"\nTSID {res['version']} vs qpik at acceleration level ({res['cases']} random Panda "
          f"states; pose kp {KP:g} kd {KD:g} + posture; κ = 0; differences scaled by "
          f"max(1, max |·|))")
    for row in res["rows"]:
        print(f"  {row['form']:8s} {row['engine']:9s} q̈ {row['qdd']:.1e}  τ {row['tau']:.1e}"
              f"   TSID's QP without its regularisation ({row['hessian_reg']:.0e}): q̈ "
              f"{row['qdd_exact']:.1e}  τ {row['tau_exact']:.1e}   qpik's default damping: "
              f"q̈ {row['qdd_damped']:.1e}")

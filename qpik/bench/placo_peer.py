"""PlaCo as a bench peer, run in its own environment.

PlaCo 0.10.2 (PyPI ``placo``) pins ``pin==3.8.0`` while qpik's compiled step is built
against Pinocchio 4.1: the two cannot share a process. So PlaCo runs in a subprocess with
the Python of an environment where it is installed (``qpik bench --placo-python`` or
``$QPIK_PLACO_PYTHON``; the README gives the two commands that make one). The worker
(``placo_worker.py``, which imports neither qpik nor numpy from here) replays the
configurations and targets of qpik's run, solves PlaCo's own problem at each — the same
weights — and sends back its joint velocities and per-step times.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from ..robot import Robot
from .worker import PeerUnavailable, run_worker

WORKER = Path(__file__).with_name("placo_worker.py")


class PlacoUnavailable(PeerUnavailable):
    """PlaCo cannot be run (no environment given, or the worker failed): says why."""


def locked_urdf(robot: Robot) -> str:
    """The robot's URDF with its locked joints made fixed at their locked values: the
    joint's motion at that value is folded into its origin (as Pinocchio's reduced model
    does), so the kinematics are those of qpik's model."""
    import pinocchio as pin

    root = ET.fromstring(robot.urdf_xml)
    for joint in root.findall("joint"):
        name = joint.get("name")
        if name not in robot.locked_joints:
            continue
        value = robot.locked_joints[name]
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
        R = pin.rpy.rpyToMatrix(*[float(v) for v in origin.get("rpy", "0 0 0").split()])
        axis_el = joint.find("axis")
        axis = np.array([float(v) for v in (axis_el.get("xyz", "1 0 0") if axis_el is not None
                                            else "1 0 0").split()])
        axis = axis / np.linalg.norm(axis)
        kind = joint.get("type")
        if kind == "prismatic":
            xyz = xyz + R @ (value * axis)
        elif kind in ("revolute", "continuous"):
            R = R @ pin.exp3(value * axis)
        origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
        origin.set("rpy", " ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(R)))
        joint.set("type", "fixed")
        for tag in ("limit", "axis", "mimic", "dynamics", "safety_controller", "calibration"):
            for el in joint.findall(tag):
                joint.remove(el)
    return ET.tostring(root, encoding="unicode")


def run(python: str | None, robot: Robot, frame: str, qs: list[np.ndarray],
        targets: list[np.ndarray], dt: float, posture_cost: float,
        target_in_clock: bool = False) -> dict[str, Any]:
    """{"us": [...], "qdot": [[...], ...], "version": ...} from PlaCo, or PlacoUnavailable;
    with ``target_in_clock`` each timed step sets the frame task's target too."""
    return _worker(python, {"urdf": locked_urdf(robot), "frame": frame,
                            "target_in_clock": target_in_clock,
                            "joints": robot.joint_names, "q": [q.tolist() for q in qs],
                            "targets": [T.tolist() for T in targets], "dt": dt,
                            "posture_cost": posture_cost, "q0": qs[0].tolist(),
                            "v_max": robot.v_max.tolist()})


def run_stream(python: str | None, robot: Robot, frame: str, q0: np.ndarray,
               targets: list[np.ndarray], dt: float, posture_cost: float) -> dict[str, Any]:
    """PlaCo's own closed loop on the streamed targets (the worker's ``stream``):
    {"us": [...], "version": ...}, or PlacoUnavailable."""
    return _worker(python, {"mode": "stream", "urdf": locked_urdf(robot), "frame": frame,
                            "joints": robot.joint_names, "q": [q0.tolist()],
                            "targets": [T.tolist() for T in targets], "dt": dt,
                            "posture_cost": posture_cost, "q0": q0.tolist(),
                            "v_max": robot.v_max.tolist()})


def run_dynamics(python: str | None, robot: Robot, frame: str, qs: list[np.ndarray],
                 vs: list[np.ndarray], targets: list[np.ndarray], dt: float,
                 gains: dict[str, float]) -> dict[str, Any]:
    """PlaCo's DynamicsSolver replayed at (q, v) with the frame task's targets (see the
    worker's ``dynamics``): {"us", "qdd", "tau", "version"}, or PlacoUnavailable."""
    return _worker(python, {"solver": "dynamics", "urdf": locked_urdf(robot), "frame": frame,
                            "joints": robot.joint_names, "q": [q.tolist() for q in qs],
                            "v": [v.tolist() for v in vs], "q0": qs[0].tolist(),
                            "targets": [T.tolist() for T in targets], "dt": dt, **gains})


def run_mechanism(python: str | None, robot: Robot, frame: str, q0: np.ndarray,
                  targets: list[np.ndarray], dt: float) -> dict[str, Any]:
    """PlaCo's cut-loop recipe on the robot's closures (the worker's ``mechanism``): its
    own closed loop toward the effector's position targets, {"us": [...], "q": [[...],
    ...], "version": ...}, or PlacoUnavailable."""
    for c in robot.closures:
        if not np.array_equal(c.S, np.eye(3, 6)):
            raise ValueError(f"closure {c.name!r}: PlaCo's relative-position task holds "
                             f"two points together (type 'point'), not type {c.type!r}")
    return _worker(python, {"mode": "mechanism", "urdf": locked_urdf(robot),
                            "frame": frame, "joints": robot.joint_names,
                            "q0": q0.tolist(), "dt": dt,
                            "closures": [[c.frame_a, c.frame_b] for c in robot.closures],
                            "targets": [p.tolist() for p in targets]})


def _worker(python: str | None, payload: dict[str, Any]) -> dict[str, Any]:
    from . import scenarios

    # (the worker spins this long before its timed loop, as qpik's side does before its)
    payload = {**payload, "warm_seconds": scenarios.WARM_SECONDS}
    return run_worker(python, WORKER, payload, "PlaCo", "--placo-python", "QPIK_PLACO_PYTHON",
                      PlacoUnavailable)

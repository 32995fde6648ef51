"""A MuJoCo plant: the robot's own URDF with its inertias, torque motors, a fixed
control period, an optional latency and joint friction.

qpik integrates its own joint velocities; a plant shows whether its answers hold on a
body with inertia. :class:`MujocoPlant` loads the URDF into MuJoCo (visual and collision
geometry stripped, the locked joints fixed, static bodies kept so that every frame's
body survives), puts a torque motor on every joint with the URDF's effort limit as its
range, sets the joints' dry friction (MuJoCo's ``frictionloss``, N·m: a soft constraint,
so a joint pushed by less than it creeps rather than stops) and steps at the control
period. ``latency_steps`` = k delays every torque by k periods: what
:meth:`~MujocoPlant.apply` gets at step n acts during step n + k.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from . import checks
from .checks import Array
from .errors import QpikError
from .robot import Robot


class PlantError(QpikError):
    """The robot cannot be simulated as asked (says which link, joint or limit, and what
    to do)."""


def stripped_urdf(robot: Robot) -> str:
    """The robot's URDF for MuJoCo: no visual or collision geometry, locked joints
    fixed, and static bodies kept (fusestatic="false") so that every frame's body
    survives the import."""
    root = ET.parse(robot.urdf_path).getroot()
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    for joint in root.findall("joint"):
        if joint.get("name") in robot.locked_joints:
            joint.set("type", "fixed")
            for tag in ("limit", "axis", "mimic", "dynamics", "safety_controller"):
                for el in joint.findall(tag):
                    joint.remove(el)
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", {"fusestatic": "false", "discardvisual": "false"})
    return ET.tostring(root, encoding="unicode")


def check_inertias(robot: Robot, needed_by: str = "the MuJoCo plant") -> None:
    """Every link that a joint moves must carry an <inertial> with a positive mass, or
    there are no dynamics to simulate or invert: a PlantError naming the first that does
    not (``needed_by`` says what needs them)."""
    root = ET.parse(robot.urdf_path).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    for joint in root.findall("joint"):
        if joint.get("type") == "fixed" or joint.get("name") in robot.locked_joints:
            continue
        name = joint.find("child").get("link")
        mass = links[name].find("inertial/mass") if name in links else None
        if mass is None or float(mass.get("value", "0")) <= 0.0:
            raise PlantError(f"{robot.urdf_path}: link {name!r} (moved by joint "
                             f"{joint.get('name')!r}) has no inertia: {needed_by} needs "
                             "an <inertial> with a positive <mass> on every moving link "
                             "(the chapter's kinematic robots have none)")


def effort_limits(robot: Robot, without: str = "MujocoPlant(..., torque_limits=False), "
                  "qpik sim --no-torque-limits") -> Array:
    """The URDF's effort limits (N·m or N), one per joint; a PlantError where one is zero
    or missing, saying how to run ``without`` them."""
    tau = np.array(robot.model.effortLimit, dtype=float)
    bad = [robot.velocity_names[i] for i in range(robot.nv)
           if not (np.isfinite(tau[i]) and tau[i] > 0)]
    if bad:
        raise PlantError(f"{robot.name}: the URDF gives no effort limit (0 or missing) for "
                         f"{bad}: give them as <limit effort=...>, or run without torque "
                         f"limits ({without})")
    return tau


def mujoco_model(robot: Robot):  # -> mujoco.MjModel
    """The robot in MuJoCo, without actuators (the peers' kinematic model)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(stripped_urdf(robot))


class MujocoPlant:
    """The robot in MuJoCo, stepped at ``dt`` (s), driven by joint torques: a torque
    acts ``latency_steps`` periods after it is applied, each joint has Coulomb
    ``friction`` (N·m; one value or one per joint), and ``torque_limits`` saturates the
    motors at the URDF's effort limits."""

    def __init__(self, robot: Robot, dt: float, latency_steps: int = 0, friction: Any = 0.0,
                 torque_limits: bool = True) -> None:
        try:
            import mujoco
        except ImportError:
            raise PlantError("the MuJoCo plant needs MuJoCo: pip install mujoco (or the "
                             "bench extra, pip install -e '.[bench]')") from None

        if robot.base != "fixed" or robot.nq != robot.nv:
            raise PlantError(f"{robot.name}: the MuJoCo plant takes fixed-base robots with "
                             f"1-DoF joints (nq = nv); this one has a {robot.base} base and "
                             f"nq {robot.nq}, nv {robot.nv}")
        self.dt = checks.number(dt, "dt", positive=True)
        if isinstance(latency_steps, bool) or int(latency_steps) != latency_steps or \
                latency_steps < 0:
            raise ValueError(f"latency_steps must be a non-negative integer, got "
                             f"{latency_steps!r}")
        friction = checks.per_joint(friction, "friction", robot.nv)
        if np.any(friction < 0):
            raise ValueError(f"friction must be >= 0 (N·m), got {friction.tolist()}")
        check_inertias(robot)
        self.robot = robot
        self.tau_max = effort_limits(robot) if torque_limits else None
        self._mj = mujoco
        base = mujoco.MjModel.from_xml_string(stripped_urdf(robot))
        with tempfile.TemporaryDirectory() as tmp:
            path = str(Path(tmp) / "plant.xml")
            mujoco.mj_saveLastXML(path, base)
            spec = mujoco.MjSpec.from_file(path)
        names = [j.name for j in spec.joints]
        if sorted(names) != sorted(robot.velocity_names):
            raise PlantError(f"{robot.name}: MuJoCo's joints {names} are not the robot's "
                             f"{robot.velocity_names}")
        # MuJoCo orders the joints by its own tree walk (Baxter: the right arm first),
        # Pinocchio by the URDF's: MuJoCo's joint i is the robot's _to_mj[i].
        self._to_mj = np.array([robot.velocity_names.index(n) for n in names])
        self._from_mj = np.argsort(self._to_mj)
        for i, joint in enumerate(spec.joints):
            joint.frictionloss = float(friction[self._to_mj[i]])
            if self.tau_max is None:  # MuJoCo's URDF import limits a joint's force to its
                # effort as well: off too, or torque_limits=False would change nothing
                joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
            motor = spec.add_actuator()
            motor.name, motor.target = joint.name, joint.name
            motor.trntype = mujoco.mjtTrn.mjTRN_JOINT
            if self.tau_max is not None:
                limit = self.tau_max[self._to_mj[i]]
                motor.ctrllimited = True
                motor.ctrlrange = [-limit, limit]
        spec.option.timestep = self.dt
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.latency_steps = int(latency_steps)
        self.friction = friction
        self._queue: deque[Array] = deque()
        self._last = np.zeros(robot.nv)
        #: Steps so far, and those on which some commanded torque reached its limit.
        self.steps = 0
        self.saturated_steps = 0
        self.reset(robot.home, np.zeros(robot.nv))

    def reset(self, q: Any, v: Any) -> None:
        """Put the plant at (q, v), time 0, with no torque in flight."""
        q = self.robot.check_q(q)
        v = checks.vector(v, "v", self.robot.nv)
        self._mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q[self._to_mj]
        self.data.qvel[:] = v[self._to_mj]
        self._mj.mj_forward(self.model, self.data)
        self._queue = deque(np.zeros(self.robot.nv) for _ in range(self.latency_steps))
        self._last = np.zeros(self.robot.nv)
        self.steps = self.saturated_steps = 0

    def apply(self, tau: Any) -> None:
        """Command joint torques ``tau`` (N·m, nv), acting latency_steps periods from now; beyond
        the effort limits the motors saturate (counted in ``saturated_steps``)."""
        tau = checks.vector(tau, "tau", self.robot.nv)
        self._queue.append(tau.copy())

    def step(self) -> None:
        """Advance one control period with the torque due now."""
        if self._queue:
            self._last = self._queue.popleft()
        if self.tau_max is not None and np.any(np.abs(self._last) >= self.tau_max):
            self.saturated_steps += 1
        self.data.ctrl[:] = self._last[self._to_mj]
        self._mj.mj_step(self.model, self.data)
        self.steps += 1

    def state(self) -> tuple[Array, Array]:
        """(q, v): the plant's joint positions and velocities now, in the robot's order."""
        return self.data.qpos[self._from_mj], self.data.qvel[self._from_mj]

    @property
    def time(self) -> float:
        return float(self.data.time)

"""``qpik bench --scenario collision``: qpik against mink on tasks/panda_table.toml.

The same scene in both: the Panda URDF's collision meshes (convex hulls in both: MuJoCo
takes the hull of a mesh for collisions, qpik builds it with Coal), the table box and
the ball moving at 0.1 m/s toward the elbow, the same influence and security distances
d_i, d_s and the same damper. mink's damper bounds the approach per step,
−ḋ·dt <= gain·(d − d_s), so gain = ξ·dt/(d_i − d_s) gives qpik's ξ (d_i is mink's
detection distance). Both loops are measured by one independent watch (Coal distances
of every robot–obstacle pair at each configuration) and against the same hand target.

Where the two differ by design: mink weighs the hand against the posture (costs 1 and
1e-3) where qpik puts the hand strictly first; mink's frame task has no feedforward of
the circle's velocity (it lags by about v/gain); mink sees the ball where it is, not how
it moves (qpik adds nᵀv to the damper); mink pairs here are robot–obstacle only, so
qpik runs twice: with the same pairs, and with the task file's self-collision pairs too.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np

from ..collision import CollisionAvoidance
from ..robot import Robot
from ..taskfile import load_task_file

SCENE = "panda_table"
HAND = "panda_hand_tcp"


def mujoco_scene(robot: Robot, obstacles: list[Any]):
    """The Panda with its collision meshes (absolute paths, fingers fixed where qpik
    locks them) and the obstacles as geoms; the moving ones on mocap bodies."""
    import mujoco

    root = ET.parse(robot.urdf_path).getroot()
    share = robot.package_dirs[0]
    for link in root.findall("link"):
        for el in link.findall("visual"):
            link.remove(el)
        for mesh in link.iter("mesh"):
            fn = mesh.get("filename", "")
            if fn.startswith("package://"):
                mesh.set("filename", f"{share}/{fn[len('package://'):]}")
    for joint in root.findall("joint"):
        name = joint.get("name")
        if name in robot.locked_joints:  # fixed at qpik's locked value along its axis
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
            origin = joint.find("origin")
            xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
            origin.set("xyz", " ".join(str(v) for v in xyz + robot.locked_joints[name] * axis))
            joint.set("type", "fixed")
            for tag in ("limit", "axis", "mimic", "dynamics", "safety_controller"):
                for el in joint.findall(tag):
                    joint.remove(el)
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", {"fusestatic": "false", "discardvisual": "true",
                                    "strippath": "false"})
    spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    for o in obstacles:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, o.placement(0.0).rotation.ravel())
        body = spec.worldbody.add_body(name=o.name, pos=o.position, quat=quat,
                                       mocap=o.moving)
        s = list(o.size) + [0.0] * (3 - len(o.size))
        kind, size = {"sphere": (mujoco.mjtGeom.mjGEOM_SPHERE, [s[0], 0, 0]),
                      "box": (mujoco.mjtGeom.mjGEOM_BOX, s),
                      "capsule": (mujoco.mjtGeom.mjGEOM_CAPSULE, [s[0], s[1] / 2, 0])}[o.shape]
        body.add_geom(name=o.name, type=kind, size=size)
    return spec.compile()


def _watch(robot: Robot, q: np.ndarray, t: float, watch: CollisionAvoidance):
    robot.update(q)
    return min(watch.distances(t), key=lambda d: d.distance)


def run_qpik(scenario, self_collision: bool, engine: str = "compiled") -> dict[str, Any]:
    from ..controller import Controller
    from ..taskfile import make_task

    c = Controller(scenario.robot, scenario.dt, scenario.W, scenario.solver, engine=engine)
    for k, level in enumerate(scenario.levels):
        for spec in level:
            c.add_task(make_task(spec), k)
    kw = dict(scenario.collisions, self_collision=self_collision)
    c.add_collision_avoidance(obstacles=scenario.obstacles, **kw)
    return _loop(scenario, lambda q: c.step(q), c.levels[0][0], lambda: c.time,
                 f"qpik ({c.engine}{', self pairs too' if self_collision else ''})")


def run_mink(scenario, solver: str = "daqp") -> dict[str, Any]:
    import mink
    import mujoco

    r, col = scenario.robot, scenario.collisions
    model = mujoco_scene(r, scenario.obstacles)
    conf = mink.Configuration(model, scenario.q0.copy())
    # qpik's hand task: the task file's gain 100/s is a correction of gain·dt per step
    hand_spec = scenario.levels[0][0]
    frame = mink.FrameTask(HAND, "body", position_cost=1.0, orientation_cost=1.0,
                           gain=hand_spec["gain"] * scenario.dt)
    posture = mink.PostureTask(model, cost=1e-3, gain=scenario.levels[1][0]["gain"]
                               * scenario.dt)
    posture.set_target(scenario.q0)
    names = [o.name for o in scenario.obstacles]
    robot_geoms = [model.geom(i).name or i for i in range(model.ngeom)
                   if model.geom_bodyid[i] != 0 and model.geom(i).name not in names]
    gain = col["xi"] * scenario.dt / (col["d_i"] - col["d_s"])
    limits = [mink.ConfigurationLimit(model, gain=0.5),
              mink.VelocityLimit(model, {r.joint_names[j]: float(r.v_max[j])
                                         for j in range(r.nv)}),
              mink.CollisionAvoidanceLimit(model, [(robot_geoms, names)], gain=gain,
                                           minimum_distance_from_collisions=col["d_s"],
                                           collision_detection_distance=col["d_i"])]
    ref_task = _make_hand(scenario)
    t = [0.0]
    mocap = {o.name: model.body(o.name).mocapid[0] for o in scenario.obstacles if o.moving}

    def step(q: np.ndarray) -> np.ndarray:
        for o in scenario.obstacles:
            if o.moving:
                conf.data.mocap_pos[mocap[o.name]] = o.placement(t[0]).translation
        ref_task.set_time(t[0])
        frame.set_target(mink.SE3.from_matrix(ref_task.current_target().homogeneous))
        conf.update(q)
        v = mink.solve_ik(conf, [frame, posture], scenario.dt, solver=solver, limits=limits)
        t[0] += scenario.dt
        out = q.copy()
        mujoco.mj_integratePos(model, out, v, scenario.dt)
        return out

    return _loop(scenario, step, ref_task, lambda: t[0], f"mink ({solver})")


def _make_hand(scenario):
    from ..taskfile import make_task

    task = make_task(scenario.levels[0][0])
    task.bind(scenario.robot)
    task._target = scenario.robot.frame_pose(scenario.q0, task.frame)  # held from q0
    return task


def _loop(scenario, step, hand, now, name: str) -> dict[str, Any]:
    r = scenario.robot
    watch = CollisionAvoidance(r, scenario.dt, scenario.obstacles, False)
    ref = _make_hand(scenario)
    q = scenario.q0.copy()
    d_min, pair, errors, spent = np.inf, (), [], 0.0
    for _ in range(scenario.steps):
        t0 = time.perf_counter()
        q = step(q)
        spent += time.perf_counter() - t0
        t = now()
        near = _watch(r, q, t, watch)
        if near.distance < d_min:
            d_min, pair = near.distance, near.names
        ref.set_time(t)
        errors.append(float(np.linalg.norm(r.frame_pose(q, ref.frame).translation
                                           - ref.current_target().translation)))
    e = np.array(errors)
    return {"name": name, "steps": scenario.steps, "min_distance_m": float(d_min),
            "min_distance_pair": list(pair),
            "hand_error_max_m": float(e.max()), "hand_error_rms_m": float(np.sqrt((e ** 2)
                                                                                 .mean())),
            "us_per_step": spent / scenario.steps * 1e6}


def static_variant(scenario):
    """The scene with the ball at rest where it starts and the hand pushed down into the
    table instead of circling (a line 20 cm down in 2 s; the fingers start 7.7 cm above
    it): a static obstacle, what mink's damper is made for. Both must stop d_s short."""
    import copy

    from ..trajectory import Line

    sc = copy.copy(scenario)
    sc.obstacles = [copy.copy(o) for o in scenario.obstacles]
    for o in sc.obstacles:
        o.velocity = np.zeros(3)
    hand = dict(scenario.levels[0][0])
    line = Line(delta=[-0.2], comps=[2], duration=2.0)
    line.resize(6)
    hand["trajectory"] = line
    sc.levels = [[hand], *scenario.levels[1:]]
    return sc


def collision(solver: str = "daqp", duration: float | None = None) -> dict[str, Any]:
    """Both scenes, each run by qpik (two pair sets) and mink, for the task file's
    duration (or ``duration`` s)."""
    import copy

    out = {}
    base = load_task_file(SCENE)
    if duration is not None:
        base = copy.copy(base)
        base.duration = duration
    for label, scenario in (("moving ball, hand circle", base),
                            ("static obstacles, hand pushed into the table",
                             static_variant(base))):
        rows = [run_qpik(scenario, False), run_qpik(scenario, True)]
        try:
            rows.append(run_mink(scenario, solver))
        except ImportError as exc:
            rows.append({"name": "mink", "error": f"not installed: {exc}"})
        out[label] = rows
    return {"scene": SCENE, "d_i": base.collisions["d_i"], "d_s": base.collisions["d_s"],
            "xi": base.collisions["xi"], "scenes": out}

"""A MeshCat view of a qpik robot with overlays that explain what the controller does.

Overlays: target frames as triads, the hand's and the elbow's trails, the
shoulder–wrist axis and the swivel circle (arms that name shoulder, elbow and wrist),
and a sphere per joint that turns red within ``warn_margin`` of a limit.

The control loop never waits for the display: ``push`` only stores the latest state,
and a display thread sends it at most ``fps`` times a second (one display costs a few
milliseconds of zmq round trips). ``show`` displays synchronously (tests, recording).
"""

from __future__ import annotations

import secrets
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..geometry import geometry_model
from ..robot import Robot
from ..tasks.grasp import rigid_fit
from .camera import View, frame_robot
from .server import MeshcatServer, reconnect

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="zmq.eventloop.ioloop is deprecated")
    import meshcat.geometry as g
    import meshcat.transformations as tf
    import zmq
    from meshcat.animation import Animation, AnimationFrameVisualizer
    from pinocchio.visualize import MeshcatVisualizer

WARN_COLOR = 0xE02020
#: A closed mechanism (robot.toml's [[closures]]): its motors, its passive joints, and each
#: closure's two ends, frame_a's point inside frame_b's translucent ball.
MOTOR_COLOR, PASSIVE_COLOR = 0x283593, 0xECEFF1
CLOSURE_A_COLOR, CLOSURE_B_COLOR = 0x00897B, 0xF57C00
#: The mechanism's markers: this share of the radius of the view's bounding sphere.
MECHANISM_MARK = 0.035
#: Joints closer than this to a limit [rad or m] are drawn in the warning colour.
WARN_MARGIN = 0.1
#: How many times a dead MeshCat server is restarted before the view is given up.
RESTARTS = 3


def load_visuals(robot: Robot) -> tuple[pin.Model, pin.GeometryModel]:
    """The robot's model with its visual geometry, joints locked as in robot.model."""
    return geometry_model(robot, pin.GeometryType.VISUAL)


def distance_color(d: float, d_s: float, d_i: float) -> tuple[float, float, float]:
    """RGB in [0, 1]: red at d_s and below, yellow half-way, green at d_i."""
    u = min(max((d - d_s) / (d_i - d_s), 0.0), 1.0)
    return (1.0, 2 * u, 0.0) if u < 0.5 else (2 * (1 - u), 1.0, 0.0)


#: The gap line's length where the closure's two points coincide (m): MeshCat
#: decomposes a transform into a rotation and a scale, and a zero scale has no rotation.
GAP_MIN = 1e-9


def segment_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The transform taking the unit segment from the origin to (1, 0, 0) onto the segment
    from a to b: a rotation of +x onto b − a times a scale of its length along x (MeshCat
    decomposes every transform into translation, rotation and scale: a shear would not
    survive); GAP_MIN long where a and b coincide."""
    d = np.asarray(b, dtype=float) - a
    length = float(np.linalg.norm(d))
    M = np.eye(4)
    if length > GAP_MIN:
        M[:3, :3] = axis_rotation(d, 0)[:3, :3] * np.array([length, 1.0, 1.0])
    else:
        M[0, 0] = GAP_MIN
    M[:3, 3] = a
    return M


def axis_rotation(axis: np.ndarray, k: int = 1) -> np.ndarray:
    """A rotation (4 x 4) taking the k-th unit axis onto ``axis``: +y (k = 1) is the axis
    of MeshCat's cylinder, +x (k = 0) the gap line's."""
    u = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    p = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
    p /= np.linalg.norm(p)
    cols = [u, p, np.cross(u, p)] if k == 0 else [p, u, np.cross(p, u)]
    M = np.eye(4)
    M[:3, :3] = np.column_stack(cols)
    return M


def _draw_obstacle(node: Any, o: Any) -> None:
    """An obstacle as MeshCat geometry (a half-space as a 2 m square plate under its plane;
    a capsule as a cylinder with two spheres)."""
    mat = g.MeshLambertMaterial(color=0x8D6E63, opacity=0.55, transparent=True)
    s = o.size
    if o.shape == "sphere":
        node.set_object(g.Sphere(s[0]), mat)
    elif o.shape == "box":
        node.set_object(g.Box(2 * s), mat)
    elif o.shape == "capsule":  # MeshCat's cylinder lies along y; coal's capsule along z
        node["body"].set_object(g.Cylinder(s[1], s[0]), mat)
        node["body"].set_transform(tf.rotation_matrix(np.pi / 2, [1, 0, 0]))
        for k, z in (("top", s[1] / 2), ("bottom", -s[1] / 2)):
            node[k].set_object(g.Sphere(s[0]), mat)
            node[k].set_transform(tf.translation_matrix([0, 0, z]))
    elif o.shape == "halfspace":  # a plate 1 cm thick below the plane, normal = z
        z = np.array([0.0, 0.0, 1.0])
        R = pin.Quaternion.FromTwoVectors(z, np.asarray(s, dtype=float)).toRotationMatrix()
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = R @ np.array([0.0, 0.0, -0.005])
        node["plate"].set_object(g.Box([2.0, 2.0, 0.01]), mat)
        node["plate"].set_transform(T)
    else:  # mesh: the file as it is (the avoidance uses its convex hull)
        suffix = Path(o.mesh).suffix.lower()
        loader = {".stl": g.StlMeshGeometry, ".obj": g.ObjMeshGeometry,
                  ".dae": g.DaeMeshGeometry}.get(suffix)
        if loader is None:
            node.set_object(g.Sphere(0.02), mat)  # no MeshCat loader for it: a marker
        else:
            node["mesh"].set_object(loader.from_file(o.mesh), mat)
            node["mesh"].set_transform(np.diag([*s, 1.0]))


class Viewer:
    """Shows ``robot`` in a MeshCat scene served by ``server`` (started if not given)."""

    def __init__(self, robot: Robot, server: MeshcatServer | None = None, fps: float = 30.0,
                 overlays: bool = True, warn_margin: float = WARN_MARGIN, trail: int = 400,
                 host: str = "127.0.0.1", allow_ports: Sequence[int] = ()) -> None:
        if not 0 < fps <= 60:
            raise ValueError(f"fps must be in (0, 60], got {fps}")
        self.robot, self.fps, self.overlays = robot, fps, overlays
        self.warn_margin = warn_margin
        self._own_server = server is None
        self._host, self._allow_ports = host, tuple(allow_ports)
        self.server = server or MeshcatServer(host=host, allow_ports=allow_ports)
        self.vis = self.server.visualizer()
        self._visuals = load_visuals(robot)
        self._load_model()
        #: "ok", "restarting" (the MeshCat server died and is being restarted) or "lost"
        #: (it died RESTARTS times); ``restarts`` counts the restarts.
        self.state, self.restarts = "ok", 0
        self.view: View | None = None
        self._data = robot.model.createData()
        self._trails = {"hand": deque(maxlen=trail), "elbow": deque(maxlen=trail)}
        self._joint_warn: list[bool | None] = [None] * robot.nv
        self._targets: list[np.ndarray] = []
        self._latest: tuple[np.ndarray, dict[str, Any]] | None = None
        self._cond = threading.Condition()
        self._io = threading.RLock()  # one zmq REQ socket: one exchange at a time
        self._thread: threading.Thread | None = None
        self._stop = False
        self.frames_shown = 0
        self._pushed = 0
        self._shown_seq = 0
        self.errors = 0
        #: recorded frames: (q, time, target frames) at most ``fps`` a second
        self._recording: list[tuple[np.ndarray, float, list[np.ndarray]]] | None = None
        self._record_due = self._record_last = -np.inf  # (push: when the next frame is due)
        self._collisions: list[Any] = []
        self._obstacle_nodes: list[str] = []
        # (body, its frame's id or its GraspTask)
        self._carried: list[tuple[Any, Any]] = []
        self._collision_data = robot.model.createData()  # the display thread's own
        if overlays:
            self._init_overlays()

    @property
    def url(self) -> str:
        return self.server.web_url

    def _load_model(self) -> None:
        model, geom = self._visuals
        # no collision model: MeshCat would be sent every mesh twice, the copy hidden
        self.viz = MeshcatVisualizer(model, None, geom)
        self.viz.initViewer(viewer=self.vis)
        self.viz.loadViewerModel(rootNodeName="robot")

    def _revive(self) -> bool:
        """The MeshCat server this viewer started has died: start it again on the same
        port (the page reconnects there) and send the whole scene, at most RESTARTS
        times; say so on the terminal. Returns whether the view is back."""
        if self.state == "lost":
            return False
        if self.restarts >= RESTARTS:
            self.state = "lost"
            print(f"qpik: the MeshCat server died again after {RESTARTS} restarts: the 3-D "
                  "view is gone; the controller runs on", file=sys.stderr, flush=True)
            return False
        self.restarts += 1
        self.state = "restarting"
        port = self.server.web_port
        print(f"qpik: the MeshCat server (pid {self.server.pid}) died; restarting it on port "
              f"{port} ({self.restarts}/{RESTARTS})", file=sys.stderr, flush=True)
        try:
            self.server.stop()
            self.server = MeshcatServer(port=port, host=self._host,
                                        allow_ports=self._allow_ports)
            with self._io:
                self.vis = self.server.visualizer()
                self._load_model()
                self._joint_warn = [None] * self.robot.nv
                self._targets = []
                if self.overlays:
                    self._init_overlays()
                if self._collisions:
                    for o in {o.name: o for grp in self._collisions
                              for o in grp.obstacles}.values():
                        _draw_obstacle(self.vis["qpik/obstacles"][o.name], o)
                for o, _ in self._carried:
                    _draw_obstacle(self.vis["qpik/carried"][o.name], o)
                if self.view is not None:
                    self._apply_view(self.view)
                self.mark_ready()
        except Exception as exc:  # a port taken meanwhile, a server that does not start
            print(f"qpik: the MeshCat server could not be restarted: {exc}", file=sys.stderr,
                  flush=True)
            return self._revive()
        self.state = "ok"
        return True

    # -- scene set-up ------------------------------------------------------------------
    def _init_overlays(self) -> None:
        v = self.vis["qpik"]
        v["markers/hand"].set_object(g.Sphere(0.018), g.MeshLambertMaterial(color=0x1565C0))
        if self.robot.elbow:
            v["markers/elbow"].set_object(g.Sphere(0.025),
                                          g.MeshLambertMaterial(color=0xFF8F00))
        m = self.robot.model
        # a red halo at each joint that has position limits, shown only near one; keyed by
        # the joint's velocity coordinate
        self._halos = {int(m.joints[jid].idx_v): jid for jid in range(1, m.njoints)
                       if m.joints[jid].nv == 1 and m.joints[jid].idx_v in self.robot.limited}
        for j in self._halos:
            self.vis["qpik/joints"][str(j)].set_object(
                g.Sphere(0.095), g.MeshLambertMaterial(color=WARN_COLOR, opacity=0.45,
                                                       transparent=True))
            self._set_joint_color(j, False)
        self.frame(self.robot.home)
        if self.robot.closures:
            self._init_mechanism()

    def _init_mechanism(self) -> None:
        """A closed mechanism's markers: at each closure, frame_a's point, frame_b's ball
        around it and the gap between the two points (nothing where they coincide; for a
        planar or masked closure, the offset its rows leave free shows too); at each
        one-coordinate joint a disc along its axis, a motor's dark and thick, a passive
        joint's pale and thin."""
        r, v = self.robot, self.vis["qpik"]
        size = MECHANISM_MARK * self.view.radius
        self._closure_fids = [(c.name, r.frame_id(c.frame_a), r.frame_id(c.frame_b))
                              for c in r.closures]
        for c in r.closures:
            node = v["closures"][c.name]
            node["a"].set_object(g.Sphere(0.7 * size),
                                 g.MeshLambertMaterial(color=CLOSURE_A_COLOR))
            node["b"].set_object(g.Sphere(1.4 * size), g.MeshLambertMaterial(
                color=CLOSURE_B_COLOR, opacity=0.4, transparent=True))
            unit = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])  # (0, 0, 0)-(1, 0, 0)
            node["gap"].set_object(g.Line(g.PointsGeometry(unit),
                                          g.LineBasicMaterial(color=WARN_COLOR)))
        m, data = r.model, self._data
        motors = set(r.actuated_index.tolist())
        pin.computeJointJacobians(m, data, r.home)
        self._mechanism_joints = []  # (joint id, node path, placement of the marker in it)
        for jid in range(1, m.njoints):
            joint = m.joints[jid]
            if joint.nv != 1:
                continue
            # the joint's axis in its own frame: its column of the local joint Jacobian
            # (ω for a revolute joint, v for a prismatic one)
            col = pin.getJointJacobian(m, data, jid, pin.LOCAL)[:, joint.idx_v]
            axis = col[3:] if np.linalg.norm(col[3:]) > 1e-9 else col[:3]
            motor = joint.idx_v in motors
            path = f"{'motors' if motor else 'passive'}/{m.names[jid]}"
            v[path].set_object(g.Cylinder((1.6 if motor else 1.0) * size, 2.4 * size),
                            g.MeshLambertMaterial(color=MOTOR_COLOR if motor
                                                  else PASSIVE_COLOR))
            self._mechanism_joints.append((jid, path, axis_rotation(axis)))

    def frame(self, qs: np.ndarray | list[np.ndarray], aspect: float = 1.0) -> View:
        """Point the camera so that the robot at the configurations ``qs`` (or moving
        around one) fills the view (:mod:`qpik.viz.camera`); ``aspect`` is the view's
        width/height."""
        view = frame_robot(self.robot, qs, aspect)
        self._apply_view(view)
        self.view = view
        return view

    def _apply_view(self, view: View) -> None:
        # MeshCat's orbit controls always look at the world origin (their target is the
        # camera's parent origin, which three.js's lookAt reads in world coordinates):
        # the scene is moved instead, the robot's bounding sphere to the origin, the grid
        # and the axes with it, and the camera placed around it.
        shift = tf.translation_matrix(-view.target)
        with self._io:
            self.vis.set_transform(shift)
            for node in ("/Grid", "/Axes"):
                self.vis[node].set_transform(shift)
        self.set_camera((0.0, 0.0, 0.0), view.meshcat_offset())

    def set_camera(self, target=(0.0, 0.0, 0.5), position=(1.4, 0.7, 1.1)) -> None:
        """Look at ``target`` (base coordinates) from ``position`` (relative, three.js y-up)."""
        with self._io:
            self.vis["/Cameras/default"].set_transform(tf.translation_matrix(target))
            self.vis["/Cameras/default/rotated/<object>"].set_property("position",
                                                                      list(position))

    def _set_joint_color(self, j: int, warn: bool) -> None:
        if self._joint_warn[j] is warn:
            return
        self._joint_warn[j] = warn
        self.vis["qpik/joints"][str(j)].set_property("visible", warn)

    def set_targets(self, targets: list[np.ndarray]) -> None:
        """Draw target frames (4x4 homogeneous matrices) as triads."""
        for k, T in enumerate(targets):
            node = self.vis["qpik/targets"][str(k)]
            if k >= len(self._targets):
                node.set_object(g.triad(0.12))
            node.set_transform(np.asarray(T, dtype=float))
        self._targets = [np.asarray(T) for T in targets]

    def set_collisions(self, groups: Sequence[Any]) -> None:
        """Draw these collision groups' obstacles (moved to the time each frame's info
        carries) and, per frame, a line between the witness points of every pair nearer
        than its d_i, coloured from green (d_i) to red (d_s and below)."""
        with self._io:
            for name in self._obstacle_nodes:
                self.vis["qpik/obstacles"][name].delete()
            self.vis["qpik/pairs"].delete()
            self._collisions = [grp.display_twin() for grp in groups]
            self._obstacle_nodes = []
            for grp in self._collisions:
                for o in grp.obstacles:
                    if o.name not in self._obstacle_nodes:
                        _draw_obstacle(self.vis["qpik/obstacles"][o.name], o)
                        self._obstacle_nodes.append(o.name)
            self._draw_collisions(self.robot.home, 0.0)

    def set_carried(self, bodies: Sequence[Any], grasps: dict[str, Any] | None = None) -> None:
        """Draw these :class:`qpik.obstacle.Carried` bodies, each where its carrier puts it
        at every displayed configuration: its frame, or the object pose that its grasp's
        fingertips fit (``grasps``: the grasp tasks by name)."""
        with self._io:
            self.vis["qpik/carried"].delete()
            self._carried = [(o, self.robot.frame_id(o.frame) if o.frame else
                              (grasps or {})[o.task]) for o in bodies]
            for o, _ in self._carried:
                _draw_obstacle(self.vis["qpik/carried"][o.name], o)

    def _draw_carried(self, vis: Any, data: pin.Data) -> None:
        for o, carrier in self._carried:
            if isinstance(carrier, int):
                pose = data.oMf[carrier]
            elif carrier.contacts is None:  # (its contacts come with the first solve)
                continue
            else:
                pose = rigid_fit(carrier.contacts,
                                 np.array([data.oMf[f].translation for f in carrier.fids]))
            vis["qpik/carried"][o.name].set_transform(o.placement_on(pose).homogeneous)

    def _place_obstacles(self, vis: Any, t: float) -> None:
        for grp in self._collisions:
            for o in grp.obstacles:
                vis["qpik/obstacles"][o.name].set_transform(o.placement(t).homogeneous)

    def _draw_collisions(self, q: np.ndarray, t: float) -> None:
        if not self._collisions:
            return
        data = self._collision_data
        pin.forwardKinematics(self.robot.model, data, q)
        self._place_obstacles(self.vis, t)
        points, colors = [], []
        for grp in self._collisions:
            for d in grp.distances(t, grp.d_i, data):
                if d.distance >= grp.d_i:
                    continue
                points += [d.point_a, d.point_b]
                colors += [distance_color(d.distance, grp.d_s, grp.d_i)] * 2
        node = self.vis["qpik/pairs"]
        if points:
            node.set_object(g.LineSegments(
                g.PointsGeometry(np.array(points).T, color=np.array(colors).T),
                g.LineBasicMaterial(vertexColors=True, linewidth=3)))
        else:
            node.delete()

    def mark_ready(self) -> str:
        """Send a node carrying a fresh token, after everything else: a page that has it
        has the whole scene (the server replays the scene in order)."""
        token = secrets.token_hex(6)
        with self._io:
            self.vis["qpik/ready"].delete()
            self.vis["qpik/ready"][token].set_object(
                g.Box([1e-4] * 3), g.MeshBasicMaterial(opacity=0.0, transparent=True))
        return token

    # -- display -------------------------------------------------------------------------
    def show(self, q: np.ndarray, info: dict[str, Any] | None = None) -> None:
        """Display q now (synchronous) with the overlays."""
        q = np.asarray(q, dtype=float)
        with self._io:
            self.viz.display(q)
            if self.overlays:
                self._draw_overlays(q, info or {})
            self.frames_shown += 1

    def _draw_overlays(self, q: np.ndarray, info: dict[str, Any]) -> None:
        r, data = self.robot, self._data
        pin.forwardKinematics(r.model, data, q)
        pin.updateFramePlacements(r.model, data)
        v = self.vis["qpik"]
        self._place_markers(self.vis, data)
        self._trails["hand"].append(data.oMf[r.frame_id()].translation.copy())
        if r.elbow:
            self._trails["elbow"].append(data.oMf[r.frame_id(r.elbow)].translation.copy())
        for name, color in (("hand", 0x1565C0), ("elbow", 0xFF8F00)):
            pts = self._trails[name]
            if len(pts) >= 2:
                v["trail"][name].set_object(g.Line(g.PointsGeometry(np.array(pts).T),
                                                   g.LineBasicMaterial(color=color)))
        if r.shoulder and r.elbow and r.wrist:
            self._draw_swivel(data)
        near = self._near_limits(q)
        for j in self._halos:
            self._set_joint_color(j, bool(near[j]))
        if "targets" in info:
            self.set_targets(info["targets"])
        self._draw_collisions(q, info.get("time", 0.0))

    def _near_limits(self, q: np.ndarray) -> np.ndarray:
        """Per velocity coordinate, whether q is within ``warn_margin`` of a limit (its
        halo shown)."""
        r = self.robot
        qt = q[r.tangent_index]
        return np.minimum(qt - r.tangent_q_min, r.tangent_q_max - qt) < self.warn_margin

    def _place_markers(self, vis: Any, data: pin.Data) -> None:
        """Every overlay that moves with q as a transform: the hand and elbow markers, the
        joints' halos, the carried bodies and a mechanism's markers (``vis``: the scene,
        or a recording's animation frame, which holds transforms only)."""
        r, v = self.robot, vis["qpik"]
        v["markers/hand"].set_transform(tf.translation_matrix(data.oMf[r.frame_id()].translation))
        if r.elbow:
            v["markers/elbow"].set_transform(
                tf.translation_matrix(data.oMf[r.frame_id(r.elbow)].translation))
        for j, jid in self._halos.items():
            v["joints"][str(j)].set_transform(tf.translation_matrix(data.oMi[jid].translation))
        self._draw_carried(vis, data)
        if r.closures:
            self._draw_mechanism(v, data)

    def _draw_mechanism(self, v: Any, data: pin.Data) -> None:
        for name, fa, fb in self._closure_fids:
            a, b = data.oMf[fa].translation, data.oMf[fb].translation
            node = v["closures"][name]
            node["a"].set_transform(tf.translation_matrix(a))
            node["b"].set_transform(tf.translation_matrix(b))
            gap = segment_matrix(a, b)
            node["gap"].set_transform(gap)
            if isinstance(v, AnimationFrameVisualizer):  # (a frame keeps no scale of its own)
                length = float(np.linalg.norm(gap[:3, 0]))
                node["gap"].set_property("scale", "vector3", [length, 1.0, 1.0])
        for jid, path, M in self._mechanism_joints:
            v[path].set_transform(data.oMi[jid].homogeneous @ M)

    def _draw_swivel(self, data: pin.Data) -> None:
        r = self.robot
        s, e, w = (data.oMf[r.frame_id(f)].translation for f in (r.shoulder, r.elbow, r.wrist))
        u = (w - s) / np.linalg.norm(w - s)
        centre = s + ((e - s) @ u) * u
        d = e - centre
        radius = np.linalg.norm(d)
        v = self.vis["qpik"]
        v["axis"].set_object(g.Line(g.PointsGeometry(np.array([s, w]).T),
                                    g.LineBasicMaterial(color=0x555555)))
        if radius > 1e-6:
            a = d / radius
            b = np.cross(u, a)
            t = np.linspace(0, 2 * np.pi, 64)
            pts = centre[:, None] + radius * (np.outer(a, np.cos(t)) + np.outer(b, np.sin(t)))
            v["swivel_circle"].set_object(g.Line(g.PointsGeometry(pts),
                                                 g.LineBasicMaterial(color=0xAA00AA)))

    # -- the display thread ----------------------------------------------------------------
    def push(self, q: np.ndarray, info: dict[str, Any] | None = None) -> None:
        """Hand the latest state to the display thread (never blocks on the browser)."""
        with self._cond:
            self._latest = (np.array(q, dtype=float), info or {})
            self._pushed += 1
            self._cond.notify()
        if self._recording is not None:
            # A frame every 1/fps of the run's own time (info["time"]; the wall clock
            # without it): a headless run steps faster than real time, and frames taken
            # by the wall clock made its animation a few frames long.
            info = info or {}
            t = info.get("time")
            now = time.perf_counter() if t is None else float(t)
            due, period = self._record_due, 1.0 / self.fps
            if now >= due or now < self._record_last:  # (a reset's clock goes back)
                self.record_frame(q, info.get("time", 0.0), info.get("targets"))
                # at multiples of 1/fps, so that the animation keeps the run's pace; a
                # frame later than a period starts the count afresh
                self._record_due = due + period if due <= now < due + period else now + period
                self._record_last = now

    def start(self) -> None:
        if self._thread is None:
            self._stop = False
            self._thread = threading.Thread(target=self._loop, name="qpik-display", daemon=True)
            self._thread.start()

    def _loop(self) -> None:
        period = 1.0 / self.fps
        while True:
            with self._cond:
                while self._latest is None and not self._stop:
                    self._cond.wait(0.5)
                if self._stop:
                    return
                q, info = self._latest
                self._latest = None
                seq = self._pushed
            t0 = time.perf_counter()
            if self._own_server and not self.server.alive and not self._revive():
                self._shown_seq = seq  # nothing to show on: the loop runs on
                time.sleep(period)
                continue
            try:
                self.show(q, info)
            except zmq.ZMQError:  # a timeout leaves the REQ socket mid-exchange
                self.errors += 1
                reconnect(self.vis)
            except Exception:  # the display must never take the control loop down
                self.errors += 1
            self._shown_seq = seq
            time.sleep(max(0.0, period - (time.perf_counter() - t0)))

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until the display thread has shown the last pushed state."""
        end = time.perf_counter() + timeout
        while time.perf_counter() < end:
            if self._shown_seq >= self._pushed:
                return True
            time.sleep(0.005)
        return False

    # -- recording ----------------------------------------------------------------------
    def start_recording(self) -> None:
        self._recording = []
        self._record_due = self._record_last = -np.inf

    def record_frame(self, q: np.ndarray, t: float = 0.0,
                     targets: Sequence[np.ndarray] | None = None) -> None:
        """Add a frame: the configuration q at time t (the obstacles' motion) and the
        target frames drawn then (4x4 matrices)."""
        if self._recording is None:
            self._recording = []
        self._recording.append((np.array(q, dtype=float), float(t),
                                [np.array(T, dtype=float) for T in targets or ()]))

    def animation(self) -> Animation:
        """The recorded frames as a MeshCat animation: the robot's links and every overlay
        that moves as a transform (markers, halos, carried bodies, a mechanism's markers,
        obstacles, targets) and the halos' visibility. What a frame redraws as new geometry
        (the pairs' lines, the trails, the swivel circle) an animation cannot hold;
        ``save_recording`` leaves it out of the file."""
        frames = list(self._recording or [])
        if not frames:
            raise ValueError("nothing was recorded")
        anim = Animation(default_framerate=self.fps)
        r, data = self.robot, self.robot.model.createData()
        with self._io:
            real = self.viz.viewer
            most = max(frames, key=lambda f: len(f[2]))[2]
            if self.overlays and len(most) > len(self._targets):
                self.set_targets(most)  # (a headless run drew none: their triads)
            try:
                for i, (q, t, targets) in enumerate(frames):
                    with anim.at_frame(self.vis, i) as frame:
                        self.viz.viewer = frame
                        self.viz.display(q)
                        self._place_obstacles(frame, t)
                        if not self.overlays:
                            continue
                        pin.forwardKinematics(r.model, data, q)
                        pin.updateFramePlacements(r.model, data)
                        self._place_markers(frame, data)
                        for k, T in enumerate(targets):
                            frame["qpik/targets"][str(k)].set_transform(T)
                        near = self._near_limits(q)
                        for j in self._halos:
                            frame["qpik/joints"][str(j)].set_property(
                                "visible", "boolean", bool(near[j]))
            finally:
                self.viz.viewer = real
        return anim

    def save_recording(self, filename: str | Path) -> int:
        """Write the recorded frames as a standalone HTML animation; returns frame count."""
        if not self._recording:
            raise ValueError("nothing was recorded")
        self.stop_display()
        frames = len(self._recording)
        anim = self.animation()
        with self._io:
            # what each frame redraws as new geometry would stand frozen at the last one
            for node in ("qpik/pairs", "qpik/trail", "qpik/axis", "qpik/swivel_circle"):
                self.vis[node].delete()
            self.vis.set_animation(anim, play=True, repetitions=1000)
            html = self.vis.static_html()
        Path(filename).write_text(html)
        return frames

    def stop_display(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def close(self) -> None:
        self.stop_display()
        if self._own_server:
            self.server.stop()

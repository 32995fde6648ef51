"""A dashboard session: applies the page's commands to a running demo and snapshots it.

Threads: the control loop (``LiveRun.run``) calls ``apply_pending`` and ``snapshot``
every step — both cost nothing unless a command is queued or 1/50 s has passed; the
telemetry thread serialises the latest snapshot at ``rate`` Hz and hands it to the
server, which drops frames for a page that has not taken the previous one.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from typing import Any

import numpy as np

from ..analysis import analyze
from ..backends import available_solvers
from ..tasks import ContactTask, ElbowTask, SwivelTask
from ..tasks.frame import _FrameTask
from ..tasks.relative import _RelativeTask
from ..trajectory import Offset
from . import protocol

#: How fast (m/s) the obstacle the page moves glides to the sliders' offset: a jump could
#: put it inside the arm, which would have no time to give way; gliding, its velocity
#: (the scenario's plus the glide's) is in the velocity damper's rows.
OBSTACLE_SPEED = 0.2


class DashboardSession:
    def __init__(self, live: Any, rate: float = 25.0) -> None:
        self.live = live
        self.rate = rate
        self.commands: queue.Queue[protocol.Command] = queue.Queue()
        # "compiled" runs the compiled step (its QPs by its own Goldfarb–Idnani solver); a
        # backend name runs the reference engine with that backend.
        self.solvers = ["compiled", *available_solvers()]
        self.offset = np.zeros(3)
        self._snap: dict[str, Any] | None = None
        self._snap_lock = threading.Lock()
        self._last_snap = 0.0
        #: Counts resets: the page starts its plots afresh when it changes.
        self.epoch = 0
        self._bind_tasks()
        self.server: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent = 0

    def _bind_tasks(self) -> None:
        """The tasks the page's controls act on: the hand (the first frame task from the
        top priority down that is not a contact or a relative task, offset along the axes
        it controls) and the secondary (a swivel or an elbow task below it); None where the
        scenario has none, and then no control."""
        levels = self.live.controller.levels
        hands = [(k, t) for k, level in enumerate(levels) for t in level
                 if isinstance(t, _FrameTask)
                 and not isinstance(t, (ElbowTask, ContactTask, _RelativeTask))]
        self.hand = hands[0][1] if hands else None
        first = hands[0][0] + 1 if hands else 1
        self.offset_axes = ""
        if self.hand is not None:
            comps = np.arange(6)[self.hand.rows][self.hand.mask]
            if self.hand.mask_axes == "base":  # offsets are along the base's axes
                self.offset_axes = "".join("xyz"[i] for i in comps if i < 3)
        below = [t for level in levels[first:] for t in level]
        self.swivel = next((t for t in below if isinstance(t, SwivelTask)), None)
        self.elbow = next((t for t in below if isinstance(t, ElbowTask)
                           and 1 in np.arange(3)[t.mask]), None)
        self.secondary = "swivel" if self.swivel is not None else (
            "elbow" if self.elbow is not None else None)
        self._swivel0: float | None = None
        # the obstacle the page moves: the scenario's first moving one, else its first
        # that is not a half-space
        groups = self.live.controller.collision_groups
        self.collides = bool(groups)
        self.inequalities = self.collides or bool(self.live.controller.support_polygons)
        movable = sorted((o for o in self.live.scenario.obstacles if o.shape != "halfspace"),
                         key=lambda o: not o.moving)
        self.obstacle = movable[0] if movable and groups else None
        #: The sliders' offset of that obstacle (m), and the offset it is at now, gliding
        #: to theirs (_glide_obstacle).
        self.obstacle_goal = np.zeros(3)
        self.obstacle_offset = np.zeros(3)
        self._gliding = False

    # -- from the page (server thread) ---------------------------------------------
    def handle_message(self, text: str | bytes) -> dict[str, Any]:
        try:
            cmd = protocol.parse_command(text, self.secondary, self.solvers,
                                         self.offset_axes,
                                         None if self.obstacle is None else self.obstacle.name,
                                         self.inequalities)
        except protocol.CommandError as exc:
            return {"type": "error", "message": str(exc)}
        except Exception as exc:  # never a traceback and a closed socket for the page
            return {"type": "error", "message": f"message rejected: {type(exc).__name__}: "
                    f"{exc}"}
        self.commands.put(cmd)
        return {"type": "ack", "message": f"{cmd.name} accepted"}

    # -- in the control loop -----------------------------------------------------------
    def apply_pending(self) -> None:
        """Apply the page's queued commands, then (unless paused) glide the obstacle one
        step toward the sliders' offset."""
        while True:
            try:
                cmd = self.commands.get_nowait()
            except queue.Empty:
                break
            self._apply(cmd)
        if not self.live.paused:
            self._glide_obstacle()

    def _glide_obstacle(self) -> None:
        """Glide the obstacle toward the sliders' offset by at most OBSTACLE_SPEED · dt in
        the step about to run: placed where it is now, at the scenario's velocity plus
        the glide's, so that the step's velocity damper counts with where it will be at
        the step's end (placed there before the step, it would come a glide's step
        nearer than the damper knows)."""
        gap = self.obstacle_goal - self.obstacle_offset
        dist = float(np.linalg.norm(gap))
        if self.obstacle is None or (dist == 0.0 and not self._gliding):
            return
        c = self.live.controller
        reach = OBSTACLE_SPEED * c.dt
        move = gap if dist <= reach else gap * (reach / dist)
        c.move_obstacle(self.obstacle.name, self.obstacle.placement(c.time).translation
                        + self.obstacle_offset, self.obstacle.velocity + move / c.dt)
        self.obstacle_offset += move
        self._gliding = dist > 0.0  # one more step then, back at the scenario's velocity

    def _apply(self, cmd: protocol.Command) -> None:
        live, c = self.live, self.live.controller
        if cmd.name == "pause":
            live.set_paused(True)
        elif cmd.name == "resume":
            live.set_paused(False)
        elif cmd.name == "reset":
            live.reset()
            self.offset[:] = 0.0
            self._bind_tasks()  # (the obstacle's offset too: the reset put it back)
            self.epoch += 1
        elif cmd.name == "set_secondary":
            if self.swivel is not None and self.swivel.target is not None:
                if self._swivel0 is None:  # the angle the demo's sine swings about
                    self._swivel0 = self.swivel.target
                self.swivel.follow(None)  # the slider replaces the sine
                self.swivel.set_target(self._swivel0 + math.radians(cmd.value))
            elif self.elbow is not None:
                self.elbow.follow(Offset(values=[cmd.value], comps=[1]))
        elif cmd.name == "set_offset" and self.hand is not None:
            self.offset[:] = self._hand_offset()  # from where the target is now
            self.offset["xyz".index(cmd.axis)] = cmd.value
            axes = [i for i in range(3) if "xyz"[i] in self.offset_axes]
            self.hand.follow(Offset(values=[float(self.offset[i]) for i in axes], comps=axes))
        elif cmd.name == "set_solver":
            if cmd.value == "compiled":
                c.set_engine("auto")
            else:
                c.set_solver(cmd.value)
                c.set_engine("reference")
        elif cmd.name == "set_method":
            c.set_method(cmd.value)
        elif cmd.name == "move_obstacle" and self.obstacle is not None:
            self.obstacle_goal["xyz".index(cmd.axis)] = cmd.value  # (glides there)

    def snapshot(self, force: bool = False) -> None:
        now = time.perf_counter()
        if not force and now - self._last_snap < 0.02:
            return
        self._last_snap = now
        live, c, mon = self.live, self.live.controller, self.live.monitor
        sol = c.last
        r = c.robot
        elbow = r.data.oMf[r.frame_id(r.elbow)].translation.tolist() if r.elbow else None
        J0 = c.level_jacobian(0) if sol is not None else None
        snap = {
            "t": c.time, "step": mon.steps, "paused": live.paused,
            "status": sol.status if sol else "-", "alpha": sol.alpha if sol else 1.0,
            "solve_us": float(np.median(live.solve_us[-50:])) if live.solve_us else None,
            "method": c.method, "engine": c.engine,
            "solver": "compiled" if c.engine == "compiled" else (c.solver or (sol.solver if sol
                                                                            else "")),
            "qdot": sol.qdot.tolist() if sol else [0.0] * r.nv, "q": live.q.tolist(),
            # the limited joints' positions, for the bars (config's bar_names)
            "q_bars": live.q[r.tangent_index[r.limited]].tolist(),
            "residuals": list(sol.residuals) if sol else [],
            # None where the top level holds no frame task (the hand's grasp shape)
            "hand_drift_m": mon.last_pos_drift if mon.poses else None,
            "hand_drift_max_m": mon.pos_drift if mon.poses else None,
            "elbow": elbow, "swivel_deg": math.degrees(mon.swivel()) if mon._swivel_fids
            else None, "_J0": J0, "epoch": self.epoch,
            # the 3-D view's server: "ok", "restarting" or "lost" (qpik.viz.Viewer._revive)
            "viewer": getattr(live.viewer, "state", "ok"),
            "viewer_restarts": getattr(live.viewer, "restarts", 0),
            # what the controls act on, as it is now (a sine or a circle moves them)
            "offset": self._hand_offset().tolist(), "secondary_value": self._secondary_value(),
            # collision avoidance: the nearest pair now (m; None without), the obstacle's
            # offset as the page set it and where its glide has brought it
            "min_distance": sol.min_distance if sol is not None and self.collides
            else None,
            "min_distance_pair": list(sol.min_distance_pair) if sol is not None else [],
            "obstacle_goal": self.obstacle_goal.tolist(),
            "obstacle_offset": self.obstacle_offset.tolist(),
            # on the MuJoCo plant: its tracking error and torques (PlantRun.plant_state)
            "plant": live.plant_state() if hasattr(live, "plant_state") else None,
            # a closed mechanism: the norm of its stacked closure residual (m and rad)
            "closure_residual": float(np.linalg.norm(sol.closure_residual))
            if sol is not None and r.closures else None,
        }
        with self._snap_lock:
            self._snap = snap

    def _hand_offset(self) -> np.ndarray:
        """The hand target's offset from its base (m, base axes) at the controller's time:
        the slider's value, or where the scenario's trajectory has moved it."""
        out = np.zeros(3)
        if self.hand is None or self.hand.trajectory is None:
            return out
        self.hand.set_time(self.live.controller.time)
        off, _ = self.hand.reference_offset()
        n = min(3, len(off))
        out[:n] = off[:n]
        return out

    def _secondary_value(self) -> float | None:
        """The secondary's target as the slider shows it: the swivel angle's offset from
        the demo's base angle (deg), or the elbow's offset along y (m)."""
        task = self.swivel if self.secondary == "swivel" else self.elbow
        if task is None:
            return None
        off = 0.0
        if task.trajectory is not None:
            task.set_time(self.live.controller.time)
            off = float(task.reference_offset()[0][0 if task is self.swivel else 1])
        if task is self.elbow:
            return off
        if task.target is None:
            return None
        base = self._swivel0 if self._swivel0 is not None else task.target
        return math.degrees(task.target + off - base)

    # -- telemetry thread ------------------------------------------------------------------
    def start(self, server: Any) -> None:
        self.server = server
        self._thread = threading.Thread(target=self._telemetry, name="qpik-telemetry",
                                        daemon=True)
        self._thread.start()

    def _telemetry(self) -> None:
        period = 1.0 / self.rate
        while not self._stop.wait(period):
            with self._snap_lock:
                snap, self._snap = self._snap, None
            if snap is None:
                continue
            J0 = snap.pop("_J0")
            if J0 is not None:
                a = analyze(J0)
                snap["manipulability"], snap["sigma_min"] = a.manipulability, a.sigma_min
            self.server.broadcast(protocol.telemetry(snap))
            self.sent += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

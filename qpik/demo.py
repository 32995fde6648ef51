"""``qpik demo``: the elbow's null-space motion, live in the browser.

On the redundant arms the hand holds its pose (priority 0, a hard equality) while the
swivel angle (srs7, ``tasks/elbow_swing.toml``), the elbow position (panda, baxter) or a
middle joint (planar3r) follows a slow sine (priority 1); the arms without redundancy
(planar2r, polar, ur5) draw a circle with their hand, the only thing they can do
(``DEMO_FILES``). The control loop runs at its own rate in real time;
the display runs in its own thread at <= 60 Hz and never slows the controller.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from typing import Any

import numpy as np

from .paths import data_dir
from .runner import Monitor
from .taskfile import Scenario, load_task_file
from .tasks.frame import _FrameTask
from .viz.origins import is_loopback

#: The demo of every shipped robot.
DEMO_FILES = {"planar2r": "planar2r_circle.toml", "fourbar": "fourbar_crank.toml",
              "planar3r": "planar3r_redundant.toml",
              "polar": "polar_circle.toml", "fivebar": "fivebar_circle.toml",
              "srs7": "elbow_swing.toml",
              "delta": "delta_circle.toml",
              "kinova": "kinova_wrist_turn.toml", "ur5": "ur5_circle.toml",
              "panda": "panda_elbow.toml", "tiago": "tiago_reach.toml",
              "baxter": "baxter_elbow.toml", "allegro": "allegro_ball.toml",
              "talos": "talos_reach.toml"}


def demo_scenario(robot: str = "srs7") -> Scenario:
    """The demo's scenario for ``robot`` (any shipped robot: ``DEMO_FILES``)."""
    if robot not in DEMO_FILES:
        raise ValueError(f"--robot must be one of {list(DEMO_FILES)}, got {robot!r}")
    return load_task_file(data_dir("tasks") / DEMO_FILES[robot])


class LiveRun:
    """Runs a scenario's controller, optionally in real time, feeding a viewer."""

    def __init__(self, scenario: Scenario, viewer: Any = None, realtime: bool = True,
                 record_log: bool = False) -> None:
        self.scenario = scenario
        self.controller = scenario.controller()
        self.viewer = viewer
        self.realtime = realtime
        self.monitor = Monitor(self.controller, record=record_log)
        self.q = scenario.q0.copy()
        self.solve_us: list[float] = []
        self.paused = False
        self.session: Any = None  # a dashboard session, when the page is served
        self._record_log = record_log
        self._targets = [t for t in self.controller.levels[0] if isinstance(t, _FrameTask)]
        self._repace = False
        if viewer is not None and self.controller.collision_groups:
            viewer.set_collisions(self.controller.collision_groups)
        if viewer is not None and scenario.carried:
            viewer.set_carried(scenario.carried, self._grasps())

    def _grasps(self) -> dict[str, Any]:
        """The controller's grasp tasks by name (the carried bodies that they hold)."""
        from .tasks.grasp import GraspTask

        return {t.name: t for level in self.controller.levels for t in level
                if isinstance(t, GraspTask)}

    def set_paused(self, paused: bool) -> None:
        if self.paused and not paused:
            self._repace = True  # do not race to catch up with the paused wall time
        self.paused = paused

    def reset(self) -> None:
        """Back to the start: q0, t = 0, the scenario's own targets and trajectories."""
        c = self.controller
        self.controller = self.scenario.controller(c.method, c.solver, c.engine_request)
        self.monitor = Monitor(self.controller, record=self._record_log)
        self.q = self.scenario.q0.copy()
        self.solve_us.clear()
        self._targets = [t for t in self.controller.levels[0] if isinstance(t, _FrameTask)]
        self._repace = True
        if self.viewer is not None and self.controller.collision_groups:
            self.viewer.set_collisions(self.controller.collision_groups)  # back in place
        if self.viewer is not None and self.scenario.carried:  # the new grasps carry them
            self.viewer.set_carried(self.scenario.carried, self._grasps())
        # One solve (no step) primes the held targets and leaves the kinematics at q0,
        # so a paused page shows the reset state and can retarget it at once.
        self.controller.solve(self.q)

    def step(self) -> None:
        c = self.controller
        t0 = time.perf_counter()
        self.q = c.step(self.q)
        self.solve_us.append((time.perf_counter() - t0) * 1e6)
        self.monitor.after_step(self.q, c.last)
        if self.viewer is not None:
            targets = [t.drawn_target().homogeneous for t in self._targets
                       if t.target is not None]
            self.viewer.push(self.q, {"targets": targets, "time": c.time})

    def run(self, steps: int | None, status: bool = False) -> None:
        """Run ``steps`` steps (None: until interrupted), paced to wall-clock time if realtime."""
        start = time.perf_counter()
        sim0 = self.controller.time
        k = 0
        last_status = 0.0
        while steps is None or k < steps:
            if self.session is not None:
                self.session.apply_pending()
            if self._repace:
                start, sim0, self._repace = time.perf_counter(), self.controller.time, False
            if self.paused:
                if self.session is not None:
                    self.session.snapshot()
                time.sleep(0.002)
                continue
            self.step()
            k += 1
            if self.session is not None:
                self.session.snapshot()
            now = time.perf_counter()
            if self.realtime:
                ahead = (self.controller.time - sim0) - (now - start)
                if ahead > 2e-3:
                    time.sleep(ahead)
            if status and now - last_status > 0.2:
                last_status = now
                self.print_status()
        if status:
            self.print_status()
            sys.stdout.write("\n")

    def print_status(self) -> None:
        m = self.monitor
        # a robot without an elbow (the planar arms) has no swivel angle to show
        elbow = (f"elbow angle {np.degrees(m.swivel()):6.1f} deg  " if m._swivel_fids else "")
        drift = f"hand drift {m.last_pos_drift:.1e} m  " if m.poses else ""
        us = np.median(self.solve_us[-500:]) if self.solve_us else float("nan")
        sys.stdout.write(f"\rstep {m.steps:7d}  t {self.controller.time:7.2f} s  {drift}"
                         f"{elbow}solve {us:6.1f} µs  ")
        sys.stdout.flush()

    def metrics(self) -> dict[str, Any]:
        m = self.monitor.metrics(self.solve_us)
        m["scenario"] = str(self.scenario.path)
        m["warnings"] = self.monitor.warnings()
        return m


class PlantRun(LiveRun):
    """A :class:`LiveRun` on the MuJoCo plant (``qpik sim FILE --viz``): each step is a
    period of :class:`qpik.sim.PlantLoop`, the view shows the plant's configuration and
    the dashboard its tracking error and torques (:meth:`plant_state`)."""

    def __init__(self, scenario: Scenario, viewer: Any = None, realtime: bool = True,
                 plant: dict[str, Any] | None = None) -> None:
        self._options = dict(plant or {})
        super().__init__(scenario, viewer, realtime)
        self._new_loop()
        for w in self.loop.warnings:  # (once: a reset builds the same loop again)
            print(f"warning: {w}", file=sys.stderr, flush=True)

    def _new_loop(self) -> None:
        from .sim import PlantLoop

        self.loop = PlantLoop(self.scenario, **self._options)
        self.controller = self.loop.controller
        self.monitor = Monitor(self.controller)
        self.q = self.loop.q.copy()
        self._targets = [t for t in self.controller.levels[0] if isinstance(t, _FrameTask)]
        if self.viewer is not None and self.scenario.carried:
            self.viewer.set_carried(self.scenario.carried, self._grasps())

    def reset(self) -> None:
        """Back to the start: a new plant at q0 and rest, a new controller."""
        self._new_loop()
        self.solve_us.clear()
        self._repace = True

    def step(self) -> None:
        t0 = time.perf_counter()
        self.loop.step()
        self.solve_us.append((time.perf_counter() - t0) * 1e6)
        self.q = self.loop.q
        self.monitor.after_step(self.q, self.controller.last)
        if self.viewer is not None:
            targets = [t.drawn_target().homogeneous for t in self._targets
                       if t.target is not None]
            self.viewer.push(self.q, {"targets": targets, "time": self.controller.time})

    def plant_state(self) -> dict[str, Any]:
        """What the dashboard plots of the plant: its tracking error (m, the level-0
        frame tasks'), the largest torque as a share of its limit, the saturated steps."""
        loop = self.loop
        share = loop.torque_share()
        return {"mode": loop.mode, "tracking_error_m": loop.tracking_error,
                "tracking_error_max_m": loop.tracking_error_max,
                "torque_share": None if share != share else share,
                "saturated_steps": loop.plant.saturated_steps,
                "limit_violations": loop.violations, "v": loop.v.tolist()}

    def metrics(self) -> dict[str, Any]:
        return self.loop.report()


def _terminate_on_sigterm() -> None:
    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def swept_configurations(scenario: Scenario, seconds: float = 5.0,
                         samples: int = 50) -> list[np.ndarray]:
    """The configurations a scenario passes through in its first ``seconds`` (run
    headless on a controller of its own): what the camera must frame."""
    c = scenario.controller()
    n = max(1, min(scenario.steps, round(seconds / scenario.dt)))
    every = max(1, n // samples)
    q = scenario.q0.copy()
    out = [q.copy()]
    for k in range(n):
        q = c.step(q)
        if k % every == 0:
            out.append(q.copy())
    return out


def start_dashboard(live: LiveRun, viewer: Any, host: str = "127.0.0.1",
                    port: int = 0, sockets: list | None = None) -> tuple[Any, Any]:
    """Serve the dashboard (``viz/``) for ``live`` on host:port (0: a free port), or on
    ``sockets`` bound before (:func:`qpik.dashboard.server.bind`); returns (session,
    server)."""
    from .dashboard.protocol import OBSTACLE_LIMIT_M, OFFSET_LIMIT_M, SECONDARY_LIMITS
    from .dashboard.server import DashboardServer
    from .dashboard.session import DashboardSession
    from .hierarchy import METHODS
    from .viz.viewer import WARN_MARGIN

    session = DashboardSession(live)
    live.session = session
    r, sc = live.controller.robot, live.scenario
    meshcat_port = viewer.server.web_port
    config = {
        # qdot's coordinates (nv; a base's velocity components by name), their speed
        # limits (None: unbounded), and the bars: the joints that have position limits
        "robot": r.name, "description": sc.description, "joint_names": r.velocity_names,
        "v_max": [float(v) if np.isfinite(v) else None for v in r.v_max],
        "bar_names": [r.velocity_names[i] for i in r.limited],
        "q_min": r.tangent_q_min[r.limited].tolist(),
        "q_max": r.tangent_q_max[r.limited].tolist(),
        "warn_margin": WARN_MARGIN,
        "levels": [", ".join(t.name for t in level) for level in live.controller.levels],
        # Only the controls that act: no secondary slider without a secondary task, a
        # hand offset only along the axes the hand's task controls.
        "secondary": session.secondary,
        "secondary_limits": list(SECONDARY_LIMITS[session.secondary]) if session.secondary
        else None,
        "offset_axes": session.offset_axes,
        "offset_limit": OFFSET_LIMIT_M, "solvers": session.solvers,
        # no null-space method where the scenario avoids collisions (an inequality)
        "methods": ["qp"] if session.inequalities else list(METHODS),
        # collision avoidance: the obstacle the sliders move, the distances to plot
        "obstacle": None if session.obstacle is None else session.obstacle.name,
        "obstacle_limit": OBSTACLE_LIMIT_M,
        "collisions": [{"d_s": g.d_s, "d_i": g.d_i}
                       for g in live.controller.collision_groups],
        # on the MuJoCo plant (qpik sim --viz): its mode, and its tracking error to plot
        "plant": live.loop.mode if isinstance(live, PlantRun) else None,
        # a closed mechanism: its closures (their residual is plotted) and its motors
        "closures": [c.name for c in r.closures],
        "motors": [r.velocity_names[i] for i in r.actuated_index] if r.closures else [],
        # The page reaches the MeshCat server under the host name it was itself served
        # from (127.0.0.1, or the machine's name with --host).
        "meshcat_port": meshcat_port,
    }
    server = DashboardServer(session, config, port, host, sockets)
    session.start(server)
    return session, server


def run_live(scenario: Scenario, steps: int | None = None, viz: bool = True,
             record: str | None = None, plot: str | None = None, json_out: bool = False,
             realtime: bool | None = None, fps: float = 30.0, host: str = "127.0.0.1",
             port: int = 0, plant: dict[str, Any] | None = None) -> int:
    """The body of ``qpik demo``, ``qpik run FILE --viz`` and, with ``plant`` (the
    keywords of :class:`qpik.sim.PlantLoop`), ``qpik sim FILE --viz``; the servers listen
    on ``host`` (the dashboard on ``port``, 0: a free one)."""
    if steps is not None and steps < 1:
        raise ValueError(f"--steps must be >= 1, got {steps}")
    _terminate_on_sigterm()  # before the URL is printed: a caller may stop us at once
    viewer = None
    sockets = None
    if viz or record:
        from .viz import Viewer

        allow: tuple[int, ...] = ()
        if viz:  # the dashboard's port first: the MeshCat server accepts its page only
            from .dashboard.server import bind

            sockets = bind(port, host)
            allow = (sockets[0].getsockname()[1],)
        viewer = Viewer(scenario.robot, fps=fps, host=host, allow_ports=allow)
        if record:
            viewer.start_recording()
    realtime = viz if realtime is None else realtime
    live = (LiveRun(scenario, viewer, realtime=realtime, record_log=bool(plot))
            if plant is None else PlantRun(scenario, viewer, realtime, plant))
    session = server = None
    if viewer is not None:
        # Before the URL: a stop asked for right after it must not land in this start-up
        # work (it imports the compiled step and runs the scenario headless).
        viewer.frame(swept_configurations(scenario))  # the scenario's own motion
        live.controller.engine  # noqa: B018 (chooses the engine, imports it, now)
    if viz:
        viewer.start()
        session, server = start_dashboard(live, viewer, host, port, sockets)
    interactive = viz and sys.stdout.isatty()
    try:
        if viz:  # inside the try: a SIGTERM right after this line is a clean stop
            where = "127.0.0.1 only" if is_loopback(host) else (
                f"listening on {host}: any page served under this machine's name can "
                "drive the robot")
            print(f"open {server.url} in a browser (qpik dashboard; bare MeshCat view: "
                  f"{viewer.url}; {where})", flush=True)
        if viewer is not None:
            viewer.show(live.q)
            viewer.mark_ready()
        live.run(steps, status=interactive or (viz and steps is None))
    except KeyboardInterrupt:
        print("\ninterrupted", flush=True)
    finally:
        if session is not None:
            session.stop()
            server.stop()
        if viewer is not None:
            try:
                if record:
                    n = viewer.save_recording(record)
                    print(f"wrote {record} ({n} frames)", flush=True)
            finally:
                viewer.close()
    if plot:
        from .plots import plot_run

        plot_run(live.monitor.log, scenario.robot, plot, scenario.description,
                 scenario.level_names)
        print(f"wrote {plot}")
    metrics = live.metrics()
    if plant is not None:
        from .sim import report_lines

        print(json.dumps(metrics) if json_out else "\n".join(
            report_lines(metrics, scenario.description)), flush=True)
        return 0
    for line in metrics["warnings"]:
        print(line, file=sys.stderr)
    if json_out or not viz:
        print(json.dumps(metrics))
    else:
        from .cli.scenario import format_residuals, motion_summary

        print(f"{metrics['steps']} steps: {motion_summary(metrics)}, statuses "
              f"{metrics['status_counts']}, "
              "level residuals median / max: "
              f"{format_residuals(metrics['level_residuals'], scenario.level_names)}",
              flush=True)
    return 0


def demo_main(robot: str = "srs7", steps: int | None = None, record: str | None = None,
              viz: bool = True, plot: str | None = None, json_out: bool = False,
              host: str = "127.0.0.1", port: int = 0) -> int:
    return run_live(demo_scenario(robot), steps, viz, record, plot, json_out, host=host,
                    port=port)


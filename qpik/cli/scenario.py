"""``qpik run``: a task file, headless or live, on either engine."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def _run(args: argparse.Namespace) -> int:
    from ..plots import plot_run
    from ..runner import run_scenario
    from ..taskfile import load_task_file

    scenario = load_task_file(args.file)
    for note in scenario.notes:
        print(f"warning: {note}", file=sys.stderr)
    if args.viz:
        from ..demo import run_live

        # The file's duration, as without --viz (the demo is the one that runs until
        # Ctrl-C).
        return run_live(scenario, steps=args.steps or scenario.steps, record=args.record,
                        plot=args.plot, json_out=args.json, host=args.host, port=args.port)
    report = run_scenario(scenario, steps=args.steps, method=args.method, solver=args.solver,
                          record=bool(args.plot), engine=args.engine)
    if args.plot:
        plot_run(report.log, scenario.robot, args.plot, scenario.description,
                 scenario.level_names)
    for line in report.metrics["warnings"]:  # stderr: the JSON on stdout stays one object
        print(line, file=sys.stderr)
    if args.json:
        print(json.dumps(report.metrics))
    else:
        m = report.metrics
        print(f"{scenario.path}: {scenario.description}")
        print(f"  {m['steps']} steps of {m['dt'] * 1e3:g} ms, method {m['method']}, "
              f"solver {m['solver']}, engine {m['engine']}")
        print(f"  {motion_summary(m)}")
        print(f"  statuses {m['status_counts']}, final {m['final_status']}")
        print(f"  final errors: {format_errors(m['final_errors'])}")
        print("  level residuals ‖J qdot − ṗ‖ over the run, median / max: "
              f"{format_residuals(m['level_residuals'], scenario.level_names)}")
        if "min_distance" in m:
            pair = " - ".join(m["min_distance_pair"])
            print(f"  minimum distance {m['min_distance'] * 1e3:.2f} mm ({pair})")
        print(f"  solve time median {m['solve_us_median']:.1f} µs, p99 {m['solve_us_p99']:.1f} µs")
        if args.plot:
            print(f"  wrote {args.plot}")
    return 0


def motion_summary(m: dict[str, Any]) -> str:
    """The run's drift of its level-0 frames, its elbow's travel and its limit violations,
    each only where the run has it (a hand holding a grasp's shape has no level-0 frame
    and no elbow)."""
    parts = []
    if m["held_frames"]:
        parts.append(f"level-0 frame drift max ({', '.join(m['held_frames'])}) "
                     f"{m['ee_position_drift_max_m']:.3g} m, "
                     f"{m['ee_orientation_drift_max_rad']:.3g} rad")
    if m["elbow_travel_m"] is not None:
        parts.append(f"elbow travel {m['elbow_travel_m']:.3f} m")
    parts.append(f"joint-limit violations {m['joint_limit_violations']}")
    return "; ".join(parts)


def format_residuals(residuals: list[dict[str, float]], names: list[str]) -> str:
    """``hand 1.2e-16 / 6.9e-16; elbow 4.7e-11 / 6.6e-11`` from a report's
    level_residuals, each level by its name in the task file (else its number)."""
    return "; ".join(f"{names[k] if k < len(names) and names[k] else f'level {k}'} "
                     f"{r['median']:.2g} / {r['max']:.2g}" for k, r in enumerate(residuals))


def format_errors(errors: dict[str, dict[str, float]]) -> str:
    """``hand 1.5e-08 m 1.2e-07 rad; elbow 0.0021`` from a report's final_errors."""
    parts = []
    for name, e in errors.items():
        units = [f"{e[k]:.2g} {u}" for k, u in (("position_m", "m"), ("rotation_rad", "rad"))
                 if k in e]
        parts.append(f"{name} {' '.join(units) if units else format(e['error'], '.2g')}")
    return "; ".join(parts)


def _tasks(args: argparse.Namespace) -> int:
    from ..taskfile import describe_task_file, shipped_task_files

    shipped = shipped_task_files()
    width = max(len(n) for n in shipped)
    for name, path in shipped.items():
        print(f"{name:{width}s}  {describe_task_file(path)}")
    if args.paths:
        print(f"\n(in {next(iter(shipped.values())).parent})")
    return 0


def _sim(args: argparse.Namespace) -> int:
    from ..sim import report_lines, simulate
    from ..taskfile import load_task_file

    scenario = load_task_file(args.file)
    if args.viz:
        from ..demo import run_live

        plant = {"mode": args.mode, "latency_steps": args.latency_steps,
                 "friction": args.friction, "torque_limits": not args.no_torque_limits,
                 "engine": args.engine}
        return run_live(scenario, steps=args.steps or scenario.steps, json_out=args.json,
                        host=args.host, port=args.port, plant=plant)
    m = simulate(scenario, mode=args.mode, latency_steps=args.latency_steps,
                 friction=args.friction, torque_limits=not args.no_torque_limits,
                 steps=args.steps, engine=args.engine)
    for w in m["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(m))
        return 0
    print("\n".join(report_lines(m, scenario.description)))
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser("tasks", help="list the shipped task files",
                       description="List the task files shipped with qpik, each with its "
                       "one-line description; `qpik run NAME` runs one from any folder.")
    t.add_argument("--paths", action="store_true", help="also print the folder they are in")
    t.set_defaults(func=_tasks)
    m = sub.add_parser("sim", help="run a task file on a MuJoCo plant",
                       description="Run a task file's controller on the robot's URDF in "
                       "MuJoCo (qpik.MujocoPlant: inertias, torque motors limited by the "
                       "URDF's efforts, optional latency and joint friction). Velocity mode: "
                       "a computed-torque joint PD tracks the controller's configuration and "
                       "joint velocity. Acceleration mode: the controller resolves q̈ on the "
                       "plant's state and sends τ = M q̈ + h. Reports the tracking error of "
                       "the level-0 frame tasks on the plant, each task's largest error, "
                       "limit violations and torque saturation.")
    m.add_argument("file", help="a task file or the name of a shipped one")
    m.add_argument("--mode", choices=["velocity", "acceleration"], default="velocity",
                   help="how the controller drives the plant (velocity: joint PD; "
                   "acceleration: the hierarchy in q̈ and its torques)")
    m.add_argument("--latency-steps", type=int, default=0, metavar="K",
                   help="torques act K control periods after they are computed (default 0)")
    m.add_argument("--friction", type=float, default=0.0, metavar="NM",
                   help="dry friction of every joint [N·m] (default 0)")
    m.add_argument("--no-torque-limits", action="store_true",
                   help="run without the URDF's effort limits (for URDFs that give none)")
    m.add_argument("--steps", type=int, help="number of control steps (default: duration/dt)")
    m.add_argument("--engine", choices=["auto", "compiled", "reference"],
                   help="the controller's engine (default: the file's)")
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.add_argument("--viz", action="store_true",
                   help="show the plant live in the browser: the dashboard with the "
                   "plant's state, its tracking error and torques, in real time")
    from .live import add_server_options

    add_server_options(m)
    m.set_defaults(func=_sim)
    s = sub.add_parser("run", help="run a task file (tasks/*.toml) and report",
                       description="Run a scenario file: robot, tasks and priorities, "
                       "limits, solver. Reports hand drift, elbow travel, limit "
                       "violations, each task's final error, statuses and solve times.")
    s.add_argument("file", help="a task file (e.g. my_task.toml) or the name of a shipped "
                   "one (e.g. elbow_swing: see `qpik tasks`)")
    s.add_argument("--steps", type=int, help="number of control steps (default: duration/dt)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--plot", metavar="OUT.png", help="plot the run")
    s.add_argument("--method", choices=["qp", "nullspace"], help="override the file's method")
    s.add_argument("--solver", help="override the file's solver (reference engine)")
    s.add_argument("--engine", choices=["auto", "compiled", "reference"],
                   help="override the file's engine (default auto: compiled when every task "
                   "is built in)")
    s.add_argument("--viz", action="store_true", help="show it live in the browser")
    s.add_argument("--record", metavar="FILE.html", help="with --viz: save an HTML animation")
    add_server_options(s)
    s.set_defaults(func=_run)

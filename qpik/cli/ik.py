"""``qpik ik`` (one pose) and ``qpik reach`` (a reachability map): position-level IK."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def _ik(args: argparse.Namespace) -> int:
    from ..position_ik import IKSolver
    from ..tasks.frame import as_se3

    robot = _load_robot(args)
    target = as_se3({"position": args.position, "rpy_deg": args.rpy_deg}, "--position/--rpy-deg")
    solver = IKSolver(robot, args.tasks)
    res = solver.solve(target, args.q0, args.tol_position, args.tol_orientation,
                       args.time_budget, args.seed, args.max_iterations)
    if args.json:
        print(json.dumps({"robot": robot.name, "frame": robot.end_effector,
                          "joint_names": robot.joint_names, **res.as_dict()}))
    else:
        print(f"{robot.name}: {robot.end_effector} to position {list(args.position)} m, "
              f"rpy {list(args.rpy_deg)} deg")
        print(f"  status {res.status}: position error {res.position_error:.3g} m, "
              f"orientation error {res.orientation_error:.3g} rad")
        ended = f", ended by its {res.budget} budget" if res.budget else ""
        print(f"  {res.iterations} iterations, {res.restarts} restarts, "
              f"{res.time * 1e3:.3f} ms ({res.engine}){ended}")
        for name, e in res.task_errors.items():
            print(f"  task {name}: error {e['error']:.3g}")
        if res.status != "solved":
            p = res.pose.translation
            print(f"  closest pose found: position [{p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}] m, "
                  f"distance {res.distance:.4g} (m, rad)")
        print("  q:")
        names = _coordinate_names(robot)
        for name, v in zip(names, res.q, strict=True):
            print(f"    {name:24s} {v: .6f}")
    return 0 if res.status == "solved" else 1


def _load_robot(args: argparse.Namespace):  # -> Robot
    from ..robot import load_robot

    return load_robot(args.robot, **({"end_effector": args.frame} if args.frame else {}))


def _coordinate_names(robot) -> list[str]:  # robot: qpik.Robot
    """One name per entry of q: a joint's name, or name[k] for a multi-entry joint."""
    m = robot.model
    names = []
    for j in range(1, m.njoints):
        nq = m.joints[j].nq
        names += [m.names[j]] if nq == 1 else [f"{m.names[j]}[{k}]" for k in range(nq)]
    return names


def _reach(args: argparse.Namespace) -> int:
    from ..reach import reachability_map

    robot = _load_robot(args)
    print(f"{robot.name}: computing the map ({args.resolution} m cells, "
          f"{args.orientations} orientations; Ctrl-C stops it)", file=sys.stderr, flush=True)
    rmap = reachability_map(robot, resolution=args.resolution,
                            orientations=args.orientations, processes=args.processes,
                            time_budget=args.time_budget, seed=args.seed,
                            max_iterations=args.max_iterations)
    rmap.save(args.out)
    share = float(np.mean(rmap.index > 0))
    k = rmap.orientations.shape[0]
    problems = int(rmap.asked.sum()) * k
    print(f"{robot.name}: {rmap.index.size} cells of {args.resolution} m, "
          f"{int(rmap.asked.sum())} within reach x {k} orientations = {problems} IK "
          f"problems in {rmap.time:.1f} s ({problems / rmap.time:.0f} per s)")
    print(f"  {share:.1%} of the cells reachable in at least one orientation, "
          f"{float(np.mean(rmap.index == 1.0)):.1%} in all; wrote {args.out}")
    if args.plot:
        from ..reach import plot_slice

        plot_slice(rmap, args.plot)
        print(f"  wrote {args.plot}")
    if args.viz:
        from ..reach import show_voxels

        show_voxels(rmap, robot, host=args.host, port=args.port, hold=True)
    return 0


def _robot_args(s: argparse.ArgumentParser) -> None:
    s.add_argument("robot", help="a shipped robot's name (see `qpik robots`), a robot.toml or "
                   "a URDF file (then --frame names its end effector)")
    s.add_argument("--frame", help="the frame to place (default: the end effector)")
    s.add_argument("--time-budget", type=float, default=None, metavar="S",
                   help="seconds per IK solve, restarts included (default 0.005, or none "
                   "with --max-iterations)")
    s.add_argument("--max-iterations", type=int, default=None, metavar="N",
                   help="control steps per IK solve, restarts included: with it alone the "
                   "answers do not depend on the machine's speed or load")
    s.add_argument("--seed", type=int, default=None,
                   help="seed of the random restarts (default 0: reproducible)")


def add_commands(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("ik", help="a joint configuration for one end-effector pose",
                       description="Position-level inverse kinematics (qpik.ik): iterate the "
                       "control step with the joint limits, restart from random "
                       "configurations when an attempt stalls, print the best "
                       "configuration with its status (solved, unreachable, timeout). Exit "
                       "status 0 when solved, 1 otherwise.")
    _robot_args(s)
    s.add_argument("--position", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help="target position in the base frame [m]")
    s.add_argument("--rpy-deg", type=float, nargs=3, default=[0.0, 0.0, 0.0],
                   metavar=("R", "P", "Y"),
                   help="target roll, pitch, yaw [deg] (R = Rz(Y) Ry(P) Rx(R); default 0 0 0)")
    s.add_argument("--q0", type=float, nargs="+", metavar="Q",
                   help="start configuration, nq values (default: the robot's home)")
    s.add_argument("--tol-position", type=float, default=1e-6, metavar="M",
                   help="position tolerance [m] (default 1e-6)")
    s.add_argument("--tol-orientation", type=float, default=1e-5, metavar="RAD",
                   help="orientation tolerance [rad] (default 1e-5)")
    s.add_argument("--tasks", metavar="FILE",
                   help="a task file whose levels go below the target (e.g. an elbow task)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=_ik)

    s = sub.add_parser("reach", help="a reachability map of the workspace",
                       description="Solve IK on a grid of positions x orientations "
                       "(qpik.reach) with qpik.ik_batch and save the grid and the "
                       "reachability index of each cell (the share of orientations solved) "
                       "to a NumPy .npz file.")
    _robot_args(s)
    s.add_argument("--out", required=True, metavar="MAP.npz", help="the map file to write")
    s.add_argument("--resolution", type=float, default=0.1, metavar="M",
                   help="edge of a grid cell [m] (default 0.1)")
    s.add_argument("--orientations", type=int, default=8, metavar="N",
                   help="orientations tried per cell (default 8)")
    s.add_argument("--processes", type=int, default=None,
                   help="worker processes (default: every core)")
    s.add_argument("--plot", metavar="FILE.png", help="also draw a horizontal slice")
    s.add_argument("--viz", action="store_true",
                   help="also show the map as coloured voxels in MeshCat (Ctrl-C stops)")
    s.add_argument("--host", default="127.0.0.1", help="MeshCat server host (--viz)")
    s.add_argument("--port", type=int, default=None, help="MeshCat server port (--viz)")
    s.set_defaults(func=_reach)

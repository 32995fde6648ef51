"""``qpik robots``, ``jacobian``, ``example``, ``solve``: the chapter's objects, one at a time."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ..errors import QpikError


def robot_order() -> list[tuple[str, object]]:
    """The shipped robots as the README lists them: the chapter's own (source qpik) first,
    then the real arms of example-robot-data, each group by DoF, then by name; a robot
    that does not load comes last, with the reason."""
    from ..robot import list_robots, load_robot

    loaded = []
    for name, path in list_robots().items():
        try:
            loaded.append((name, load_robot(path)))
        except QpikError as exc:
            loaded.append((name, exc))

    def key(item: tuple[str, object]) -> tuple:
        name, r = item
        if isinstance(r, QpikError):
            return (2, 0, name)
        return (0 if r.source == "qpik" else 1, r.nv, name)

    return sorted(loaded, key=key)


def _load(name: str, frame: str | None):  # -> Robot
    """A registry name or robot.toml, or a URDF whose end effector is --frame."""
    from ..robot import load_robot

    if name.endswith(".urdf") and frame:
        return load_robot(name, end_effector=frame)
    return load_robot(name)


def _robots(args: argparse.Namespace) -> int:
    rows = []
    for name, r in robot_order():
        if isinstance(r, QpikError):
            rows.append((name, "?", "?", "?", "-", "-", f"unavailable: {r}"))
        else:
            rows.append((name, str(r.nq), str(r.nv), r.base, r.end_effector, r.elbow or "-",
                         r.source))
    head = ("name", "nq", "nv", "base", "end effector", "elbow", "source")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    for row in [head, *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
    return 0


def _print_matrix(name: str, M: np.ndarray) -> None:
    print(f"{name} =")
    with np.printoptions(precision=6, suppress=True, linewidth=120):
        print(M)


def _jacobian(args: argparse.Namespace) -> int:
    from ..analysis import analyze
    from ..jacobian import axis_jacobian

    robot = _load(args.robot, args.frame)
    q = robot.home if args.q is None else np.asarray(args.q, dtype=float)
    J = robot.jacobian(q, args.frame)
    Ja = axis_jacobian(robot, q, args.frame)
    a = analyze(J)
    print(f"robot {robot.name}, frame {args.frame or robot.end_effector}, q = {np.round(q, 6)}")
    _print_matrix("J (rows vx vy vz wx wy wz, base coordinates)", J)
    print(f"rank {a.rank} of {min(J.shape)}; singular values {np.round(a.singular_values, 6)}")
    m, n = J.shape
    if m <= n:
        print(f"manipulability √det(J Jᵀ) = {a.manipulability:.6g}; condition number "
              f"{a.condition_number:.6g}")
    else:  # √det(J Jᵀ) is exactly 0 for a tall J: its range is n-dimensional
        print(f"manipulability √det(J Jᵀ) = 0 (J is {m}x{n}, more task rows than joints); "
              f"√det(Jᵀ J) = {float(np.prod(a.singular_values)):.6g}; condition number "
              f"{a.condition_number:.6g}")
    if a.det is not None:
        print(f"det J = {a.det:.6g}")
    print(f"dim R(J) + dim N(J) = {a.rank} + {a.null_space.shape[1]} = {J.shape[1]} (eq. 3-41)")
    if a.blocked_directions.shape[1]:
        _print_matrix("blocked task directions (columns)", a.blocked_directions)
    print(f"axis_jacobian (eqs. 3-26..3-29) max |difference| = {np.abs(J - Ja).max():.3g}")
    return 0


def _example(args: argparse.Namespace) -> int:
    from ..examples import example_3_2

    if args.number != "3-2":
        print(f"unknown example {args.number!r}; available: 3-2", file=sys.stderr)
        return 2
    ex = example_3_2.run(offset=args.offset, speed=args.speed, damping=args.damping)
    peaks = ex.peaks()
    if args.plot:
        example_3_2.plot(ex, args.plot)
        print(f"wrote {args.plot}")
    print("peak joint speeds [rad/s] (exact, eqs. 3-35/3-36):")
    for seg, label in (("A", "near A"), ("BC", "between B and C"), ("D", "near D"),
                       ("mid", "elsewhere")):
        print(f"  {label:16s} |θ̇1| = {peaks[f'exact_theta1_{seg}']:7.3f}   "
              f"|θ̇2| = {peaks[f'exact_theta2_{seg}']:7.3f}")
    print(f"damped (λ = {args.damping}): max |θ̇1| = {peaks['damped_theta1_max']:.3f}, "
          f"max |θ̇2| = {peaks['damped_theta2_max']:.3f}, "
          f"max tracking error = {peaks['damped_error_max_m'] * 1000:.2f} mm")
    print("peaks-json " + json.dumps(peaks))
    return 0


def _solve(args: argparse.Namespace) -> int:
    from ..inverse import weighted_min_norm
    from ..limits import joint_velocity_bounds
    from ..qp import solve_velocity_qp

    robot = _load(args.robot, args.frame)
    q = robot.home if args.q is None else np.asarray(args.q, dtype=float)
    J = robot.jacobian(q, args.frame)
    W = None if args.weights is None else np.asarray(args.weights, dtype=float)
    lo, up = joint_velocity_bounds(robot, q, args.dt)
    try:
        closed = weighted_min_norm(J, args.pdot, W)
    except QpikError as exc:
        closed = None
        print(f"closed form (eq. 3-49): unavailable: {exc}")
    res = solve_velocity_qp(J, args.pdot, W, lo, up, solver=args.solver)
    print(f"{'joint':>14s} {'closed form':>12s} {'QP':>12s} {'difference':>11s} "
          f"{'lower':>9s} {'upper':>9s}")
    for i, name in enumerate(robot.joint_names):
        c = closed[i] if closed is not None else float("nan")
        print(f"{name:>14s} {c:12.6f} {res.qdot[i]:12.6f} {res.qdot[i] - c:11.3g} "
              f"{lo[i]:9.3f} {up[i]:9.3f}")
    print(f"status {res.status}, alpha {res.alpha:.6g}, solver {res.solver}, "
          f"residual {res.residual:.3g}, solve time {res.solve_time * 1e6:.1f} µs")
    print(f"active lower bounds {[robot.joint_names[i] for i in res.active_lower]}, "
          f"active upper bounds {[robot.joint_names[i] for i in res.active_upper]}")
    return 0


def _robot_and_q(s: argparse.ArgumentParser) -> None:
    s.add_argument("robot", help="a shipped robot's name (see `qpik robots`), a robot.toml or "
                   "a URDF file (then --frame names its end effector)")
    s.add_argument("--q", type=float, nargs="+", metavar="Q",
                   help="joint configuration, one value per joint [rad or m] (default: the "
                   "robot's home)")


def add_commands(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("robots", help="list the shipped robots",
                       description="List the shipped robots: name, DoF, end effector, "
                       "elbow frame and where the model comes from.")
    s.set_defaults(func=_robots)

    s = sub.add_parser("jacobian", help="print a robot's Jacobian and its analysis",
                       description="Print J at q (default: home), its rank, singular values, "
                       "manipulability and blocked directions, and how well the "
                       "axis-by-axis construction of eqs. 3-26..3-29 agrees.")
    _robot_and_q(s)
    s.add_argument("--frame", help="frame name (default: the end effector)")
    s.set_defaults(func=_jacobian)

    s = sub.add_parser("example", help="run a worked example of the chapter",
                       description="Example 3-2 part 3: planar2r tracks the straight line "
                       "y = OFFSET from A (x = +sqrt(1.99²−OFFSET²), arm almost extended) "
                       "through B (x = 0.3) and C (x = −0.3), passing OFFSET from the "
                       "origin, to D (the mirror of A), at constant speed. Plots exact joint "
                       "velocities (eqs. 3-35/3-36) and the damped least-squares ones with "
                       "their tracking error, and prints the peak speeds.")
    s.add_argument("number", help="example number, e.g. 3-2")
    s.add_argument("--plot", metavar="FILE.png", help="write the figure here")
    s.add_argument("--offset", type=float, default=0.1, help="distance of the path from "
                   "the origin [m] (default 0.1)")
    s.add_argument("--speed", type=float, default=0.5, help="tangential speed [m/s]")
    s.add_argument("--damping", type=float, default=0.1, help="λ of the damped inverse")
    s.set_defaults(func=_example)

    s = sub.add_parser("solve", help="closed form vs QP joint velocity for one ṗ",
                       description="Solve eq. 3-43 for one end-effector velocity both in "
                       "closed form (eq. 3-49) and as a QP with joint-limit bounds, and print "
                       "them side by side with status, alpha and active bounds.")
    _robot_and_q(s)
    s.add_argument("--frame", help="the frame whose velocity ṗ is (default: the end effector)")
    s.add_argument("--pdot", type=float, nargs=6, required=True,
                   metavar=("VX", "VY", "VZ", "WX", "WY", "WZ"),
                   help="end-effector velocity [m/s, rad/s], base axes")
    s.add_argument("--weights", type=float, nargs="+", help="diagonal of W")
    s.add_argument("--dt", type=float, default=1e-3,
                   help="control period [s]: the bounds keep q inside its limits after one "
                   "step of dt at the joint velocity limits (default 1e-3)")
    s.add_argument("--solver", help="QP backend (default: fastest available)")
    s.set_defaults(func=_solve)

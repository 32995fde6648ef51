"""``qpik bench``: run the scenarios and print tables (or one JSON object)."""

from __future__ import annotations

import argparse
import json
import math
import platform
from typing import Any

from ..backends import available_solvers

SCENARIOS = ("peer", "seed", "scale", "overhead", "static", "qp", "collision", "ik",
             "dynamics", "stream", "demos")
DEFAULT = ("peer", "seed", "scale", "overhead", "stream")
PEER_SOLVERS = ("daqp", "quadprog", "proxqp", "osqp")


def machine() -> str:
    import os

    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def run(args: argparse.Namespace) -> int:
    import warnings

    with warnings.catch_warnings():
        # qpsolvers warns at every step that the peers hand dense matrices to OSQP.
        warnings.filterwarnings("ignore", message="Converted matrix")
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    import os

    from . import peers, scenarios

    chosen = args.scenario or list(DEFAULT)
    unknown = [c for c in chosen if c not in SCENARIOS]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; choose from {list(SCENARIOS)}")
    if args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    solvers = [s for s in (args.solvers or PEER_SOLVERS) if s in available_solvers()]
    placo = args.placo_python or os.environ.get("QPIK_PLACO_PYTHON")
    results: dict[str, Any] = {"machine": machine()}
    if "peer" in chosen:
        results["peer"] = [scenarios.peer(v, solvers, steps=args.steps, placo_python=placo)
                           for v in scenarios.VARIANTS]
    if "seed" in chosen:
        results["seed"] = scenarios.seed(steps=args.steps)
    if "scale" in chosen:
        results["scale"] = scenarios.scale(steps=max(100, args.steps // 4), placo_python=placo)
    if "overhead" in chosen:
        results["overhead"] = scenarios.overhead(steps=args.steps)
    if "static" in chosen:
        results["static"] = scenarios.static(solvers, steps=args.steps)
    if "qp" in chosen:
        results["qp"] = scenarios.qp(available_solvers())
    if "collision" in chosen:
        from .collision import collision

        results["collision"] = collision()
    if "dynamics" in chosen:
        from .dynamics import dynamics

        results["dynamics"] = dynamics(steps=args.steps, placo_python=placo,
                                       tsid_python=args.tsid_python
                                       or os.environ.get("QPIK_TSID_PYTHON"))
    if "stream" in chosen:
        from .streaming import stream

        results["stream"] = stream(steps=max(args.steps, 1000), placo_python=placo)
    if "demos" in chosen:
        from .demos import demos

        results["demos"] = demos(steps=args.steps, placo_python=placo)
    if "ik" in chosen:
        from .ik import ik_benchmark

        results["ik"] = ik_benchmark(n=args.ik_targets, peer_targets=args.ik_peer_targets,
                                     ikpy_targets=args.ik_ikpy_targets,
                                     robots=tuple(args.ik_robots))
    if args.json:
        print(json.dumps(results))
        return 0
    print(f"machine: {results['machine']}")
    missing = peers.missing()
    if missing:
        print(f"peers not installed ({', '.join(missing)}): pip install -e '.[bench]'")
    for res in results.get("peer", []):
        _print_peer(res)
    if "seed" in results:
        print("\nseed scenario (Panda: hard pose equality with W at priority 0, elbow at "
              "priority 1, limits; dt 1 ms)")
        for row in results["seed"]["rows"]:
            extra = (f"   max |Δqdot| vs compiled {row['max_velocity_difference']:.1e}"
                     if "max_velocity_difference" in row else "")
            print(f"  {row['method']:10s} {row['system']:24s} median {row['median_us']:7.2f} µs"
                  f"   p99 {row['p99_us']:7.2f} µs   max {row['max_us']:7.2f} µs{extra}"
                  + _failed(row))
    if "scale" in results:
        print("\nscale scenario (the peer problem, 2 cm circle, on growing models)")
        for row in results["scale"]["rows"]:
            extra = (f"   max |Δqdot| vs compiled {row['max_velocity_difference']:.1e}"
                     if "max_velocity_difference" in row else "")
            print(f"  {row['system']:16s} {row['robot']:8s} n = {row['n']:3d}   median "
                  f"{row['median_us']:8.2f} µs   p99 {row.get('p99_us', math.nan):8.2f} µs   "
                  f"max {row.get('max_us', math.nan):8.2f} µs{extra}" + _failed(row))
        for name, k in results["scale"]["growth_exponent"].items():
            print(f"  growth exponent over the chains, {name}: {k:.2f}")
    if "overhead" in results:
        print("\ncalling overhead: Controller.step from Python vs the same step timed in C++")
        for row in results["overhead"]["rows"]:
            print(f"  {row['problem']:15s} Python {row['python_median_us']:6.2f} µs   C++ "
                  f"{row['cpp_median_us']:6.2f} µs   overhead {row['overhead_us']:5.2f} µs")
    if "static" in results:
        _print_static(results["static"])
    if "collision" in results:
        _print_collision(results["collision"])
    if "stream" in results:
        from .streaming import print_stream

        print_stream(results["stream"])
    if "dynamics" in results:
        from .dynamics import print_dynamics

        print_dynamics(results["dynamics"])
    if "demos" in results:
        from .demos import print_demos

        print_demos(results["demos"])
    if "ik" in results:
        from .ik import print_ik

        print_ik(results["ik"])
    if "qp" in results:
        print("\nvelocity QP, 6 x 7: reusable VelocityQP vs one-shot solve_velocity_qp "
              "(reference engine)")
        for row in results["qp"]["rows"]:
            print(f"  {row['solver']:9s} reusable {row['reusable_median_us']:7.1f} µs   "
                  f"one-shot {row['one_shot_median_us']:7.1f} µs")
    return 0


def _print_peer(res: dict[str, Any]) -> None:
    print(f"\npeer scenario, bounds {res['variant']} (Panda, flange pose + posture 1e-3, "
          f"limits, target on a 10 cm circle{' 1.5 m away' if res['variant'] == 'binding' else ''}"
          f", {res['steps']} steps, dt {res['dt'] * 1e3:g} ms; a bound active on "
          f"{100 * res['bound_active_fraction']:.0f}% of the steps)")
    print(f"  {'system':26s} {'median µs':>10s} {'p99 µs':>10s} {'max µs':>10s}   "
          "max |Δqdot| vs compiled")
    for row in res["rows"]:
        d = row.get("max_velocity_difference")
        print(f"  {row['system']:26s} {row['median_us']:10.2f} {row['p99_us']:10.2f} "
              f"{row.get('max_us', math.nan):10.2f}   {'' if d is None else f'{d:.1e}'}"
              + _failed(row))
    for key, ratio in res["ratios"].items():
        print(f"  ratio {key} = {ratio:.3f}")
    if "placo" in res:
        print(f"  placo: {res['placo']}")


def _failed(row: dict[str, Any]) -> str:
    """A row's failures, said (its ratio is left out)."""
    if not row.get("failed_steps"):
        return ""
    return f"   failed on {row['failed_steps']} steps ({row['failure']}); no ratio"


def _print_collision(res: dict[str, Any]) -> None:
    print(f"\ncollision scenario (tasks/{res['scene']}.toml: d_i {res['d_i']} m, d_s "
          f"{res['d_s']} m, xi {res['xi']} m/s; distances by one watch, Coal)")
    for scene, rows in res["scenes"].items():
        print(f"  {scene}")
        for row in rows:
            if "error" in row:
                print(f"    {row['name']:34s} {row['error']}")
                continue
            print(f"    {row['name']:34s} min distance {1e3 * row['min_distance_m']:7.2f} mm"
                  f" ({' – '.join(row['min_distance_pair'])})   hand error max "
                  f"{1e3 * row['hand_error_max_m']:7.3f} mm  rms "
                  f"{1e3 * row['hand_error_rms_m']:7.3f} mm   {row['us_per_step']:7.1f} µs/step"
                  f"   {row['steps']} steps")


def _print_static(res: dict[str, Any]) -> None:
    print(f"\nstatic scenario (extra: a fixed target 10 cm away, {res['steps']} steps, "
          "dt 1 ms)")
    for row in res["rows"]:
        d = row.get("max_velocity_difference")
        print(f"  {row['system']:16s} {row['solver']:9s} median {row['median_us']:8.2f} µs  "
              f"p99 {row['p99_us']:8.2f} µs   {'' if d is None else f'{d:.1e}'}")


def add_command(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("bench", help="benchmark qpik against pink, mink and PlaCo",
                       description="Time qpik (compiled and reference), pink, mink and PlaCo "
                       "step by step on the same configurations: the moving-target peer "
                       "problem with bounds inactive and binding (peer), the chapter's "
                       "problem with both methods (seed), growing chains (scale), the "
                       "calling overhead (overhead), a user's own loop: streamed targets, "
                       "solve(q).qdot, the garbage collector's tail, a streamed feedforward "
                       "on the plant (stream); extras: static, qp, collision (qpik and mink "
                       "avoiding a table and a moving ball), ik (position-level IK on random "
                       "reachable targets against TRAC-IK, ikpy and pink's loop, and "
                       "ik_batch's throughput). Joint velocities "
                       "are compared with qpik's first; a ratio is printed only where they "
                       "agree to 1e-6.")
    s.add_argument("scenario", nargs="*", metavar="SCENARIO",
                   help=f"scenarios to run, of {', '.join(SCENARIOS)} (default: "
                   f"{' '.join(DEFAULT)})")
    s.add_argument("--steps", type=int, default=2000, help="timed steps (after warm-up)")
    s.add_argument("--solvers", nargs="+", help=f"peer solvers (default: {PEER_SOLVERS})")
    s.add_argument("--placo-python", metavar="PYTHON",
                   help="the Python of an environment with placo installed (it pins pin "
                   "3.8, so it runs in a subprocess); default: $QPIK_PLACO_PYTHON")
    s.add_argument("--tsid-python", metavar="PYTHON",
                   help="dynamics: the Python of an environment with tsid installed (its "
                   "wheels pin pin 3.4); default: $QPIK_TSID_PYTHON")
    s.add_argument("--ik-targets", type=int, default=10000,
                   help="ik: random reachable targets per robot for qpik (default 10000)")
    s.add_argument("--ik-peer-targets", type=int, default=1000,
                   help="ik: how many of them TRAC-IK and pink's loop get (default 1000)")
    s.add_argument("--ik-ikpy-targets", type=int, default=200,
                   help="ik: how many of them ikpy gets (default 200: it is slow)")
    s.add_argument("--ik-robots", nargs="+", default=["panda", "ur5", "srs7", "baxter"],
                   help="ik: the robots (default panda ur5 srs7 baxter)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=run)

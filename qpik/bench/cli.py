"""``qpik bench``: run the scenarios and print tables (or one JSON object)."""

from __future__ import annotations

import argparse
import json
import platform
from typing import Any

from ..backends import available_solvers

SCENARIOS = ("peer", "seed", "scale", "qp")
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
    from . import peers, scenarios

    chosen = args.scenario or ["peer", "seed", "scale"]
    unknown = [c for c in chosen if c not in SCENARIOS]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; choose from {list(SCENARIOS)}")
    if args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    solvers = [s for s in (args.solvers or PEER_SOLVERS) if s in available_solvers()]
    results: dict[str, Any] = {"machine": machine()}
    if "peer" in chosen:
        results["peer"] = scenarios.peer(solvers, steps=args.steps)
    if "seed" in chosen:
        results["seed"] = scenarios.seed(steps=args.steps)
    if "scale" in chosen:
        results["scale"] = scenarios.scale(steps=max(100, args.steps // 4))
    if "qp" in chosen:
        results["qp"] = scenarios.qp(available_solvers())
    if args.json:
        out = results["peer"] if chosen == ["peer"] else results
        print(json.dumps(out))
        return 0
    print(f"machine: {results['machine']}")
    missing = peers.missing()
    if missing:
        print(f"peers not installed ({', '.join(missing)}): pip install -e '.[bench]'")
    if "peer" in results:
        _print_peer(results["peer"])
    if "seed" in results:
        print("\nseed scenario (Panda: hard pose equality with W + elbow task, limits)")
        for row in results["seed"]["rows"]:
            print(f"  {row['method']:10s} median {row['median_us']:7.1f} µs   "
                  f"p99 {row['p99_us']:7.1f} µs")
    if "scale" in results:
        print("\nscale scenario (the peer problem on growing models, daqp)")
        for row in results["scale"]["rows"]:
            extra = (f"   max |Δqdot| vs qpik {row['max_velocity_difference']:.1e}"
                     if "max_velocity_difference" in row else "")
            print(f"  {row['system']:5s} {row['robot']:8s} n = {row['n']:3d}   median "
                  f"{row['median_us']:7.1f} µs{extra}")
        for name, k in results["scale"]["growth_exponent"].items():
            print(f"  growth exponent over the chains, {name}: {k:.2f}")
    if "qp" in results:
        print("\nvelocity QP, 6 x 7: reusable VelocityQP vs one-shot solve_velocity_qp")
        for row in results["qp"]["rows"]:
            print(f"  {row['solver']:9s} reusable {row['reusable_median_us']:7.1f} µs   "
                  f"one-shot {row['one_shot_median_us']:7.1f} µs")
    return 0


def _print_peer(res: dict[str, Any]) -> None:
    print(f"\npeer scenario (Panda, flange pose + posture 1e-3, limits, "
          f"{res['steps']} steps, dt 1 ms)")
    print(f"  {'system':6s} {'solver':9s} {'median µs':>10s} {'p99 µs':>10s}")
    for row in res["rows"]:
        print(f"  {row['system']:6s} {row['solver']:9s} {row['median_us']:10.1f} "
              f"{row['p99_us']:10.1f}")
    for key, diff in res["velocity_difference"].items():
        ratio = res["ratios"].get(f"qpik/{key}")
        text = f"ratio qpik/{key.split('/')[0]} = {ratio:.3f}" if ratio is not None else (
            "NOT the same problem (> 1e-6): no ratio printed")
        print(f"  max |qdot_qpik − qdot_{key}| = {diff:.1e}   {text}")


def add_command(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser("bench", help="benchmark qpik against pink and mink",
                       description="Time qpik, pink and mink step by step on identical "
                       "problems in one process (peer), the chapter's problem with both "
                       "methods (seed), growing chains (scale) and the velocity QP (qp). "
                       "Checks first that qpik's joint velocities equal the peers' to 1e-6 "
                       "at every step; no speed ratio is printed otherwise.")
    s.add_argument("scenario", nargs="*", metavar="SCENARIO",
                   help=f"scenarios to run, of {', '.join(SCENARIOS)} (default: peer seed scale)")
    s.add_argument("--steps", type=int, default=2000, help="timed steps (after warm-up)")
    s.add_argument("--solvers", nargs="+", help=f"peer solvers (default: {PEER_SOLVERS})")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=run)

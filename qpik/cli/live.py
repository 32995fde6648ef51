"""``qpik demo``: the main job, live in the browser."""

from __future__ import annotations

import argparse


def _demo(args: argparse.Namespace) -> int:
    from ..demo import demo_main

    return demo_main(args.robot, args.steps, args.record, not args.no_viz, args.plot,
                     args.json)


def add_commands(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "demo", help="watch the elbow move in the null space, live in the browser",
        description="The hand of a 7-DoF arm holds its pose (hard priority 0) while the "
        "elbow's swivel angle (srs7) or position (panda) follows a slow sine (priority 1). "
        "Starts qpik's MeshCat server on 127.0.0.1, prints the URL to open, and runs in "
        "real time until Ctrl-C, with a live status line.")
    s.add_argument("--robot", default="srs7", choices=["srs7", "panda"])
    s.add_argument("--steps", type=int, help="stop after N control steps (1 ms each)")
    s.add_argument("--record", metavar="FILE.html",
                   help="save the run as a standalone HTML animation that plays offline")
    s.add_argument("--no-viz", action="store_true",
                   help="headless, as fast as possible; prints the metrics of qpik run --json")
    s.add_argument("--plot", metavar="OUT.png", help="plot the run")
    s.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    s.set_defaults(func=_demo)

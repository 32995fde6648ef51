"""``qpik demo``: the main job, live in the browser."""

from __future__ import annotations

import argparse


def _demo(args: argparse.Namespace) -> int:
    from ..demo import demo_main

    return demo_main(args.robot, args.steps, args.record, not args.no_viz, args.plot,
                     args.json, args.host, args.port)


def add_server_options(s: argparse.ArgumentParser) -> None:
    """--host and --port of the dashboard (``qpik demo``, ``qpik run --viz``)."""
    s.add_argument("--host", default="127.0.0.1",
                   help="interface the dashboard and the MeshCat view listen on (default "
                   "127.0.0.1, this machine only; 0.0.0.0: every interface, so that "
                   "another machine can open the page — and drive the robot)")
    s.add_argument("--port", type=int, default=0,
                   help="the dashboard's port (default: a free one; the URL is printed)")


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..demo import DEMO_FILES

    s = sub.add_parser(
        "demo", help="watch the elbow move in the null space, live in the browser",
        description="The hand of a redundant arm holds its pose (hard priority 0) while "
        "its elbow's swivel angle (srs7), position (panda, baxter) or middle joint "
        "(planar3r) follows a slow sine (priority 1); the arms without redundancy "
        "(planar2r, polar, ur5) draw a circle. Starts the dashboard and qpik's MeshCat "
        "server on 127.0.0.1, prints the URL to open, and runs in real time until Ctrl-C, "
        "with a live status line.")
    s.add_argument("--robot", default="srs7", choices=list(DEMO_FILES),
                   help="which shipped robot (default srs7); each has its task file, see "
                   "`qpik tasks`")
    s.add_argument("--steps", type=int, help="stop after N control steps (1 ms each)")
    s.add_argument("--record", metavar="FILE.html",
                   help="save the run as a standalone HTML animation that plays offline")
    s.add_argument("--no-viz", action="store_true",
                   help="headless, as fast as possible; prints the metrics of qpik run --json")
    s.add_argument("--plot", metavar="OUT.png", help="plot the run")
    s.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    add_server_options(s)
    s.set_defaults(func=_demo)

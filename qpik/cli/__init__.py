"""The ``qpik`` command line: one module per group of subcommands.

``chapter`` (robots, jacobian, example, solve), ``scenario`` (run), ``live`` (demo) and
``qpik.bench.cli`` (bench).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..errors import QpikError
from . import chapter, live, scenario


def build_parser() -> argparse.ArgumentParser:
    from ..bench import cli as bench

    p = argparse.ArgumentParser(
        prog="qpik",
        description="Redundancy resolution of robot arms by quadratic programming "
        "(Asada & Slotine, ch. 3).")
    sub = p.add_subparsers(dest="command", required=True)
    for group in (chapter, scenario, live):
        group.add_commands(sub)
    bench.add_command(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (QpikError, ValueError, FileNotFoundError) as exc:
        print(f"qpik: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130

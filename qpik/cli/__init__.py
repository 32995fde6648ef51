"""The ``qpik`` command line: one module per group of subcommands.

``chapter`` (robots, jacobian, example, solve), ``scenario`` (run), ``ik`` (ik, reach),
``live`` (demo) and
``qpik.bench.cli`` (bench).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Sequence

from ..errors import QpikError
from . import chapter, ik, live, scenario


def build_parser() -> argparse.ArgumentParser:
    from ..bench import cli as bench

    p = argparse.ArgumentParser(
        prog="qpik",
        description="Redundancy resolution of robot arms by quadratic programming "
        "(Asada & Slotine, ch. 3).")
    p.add_argument("--version", action="version", version=_version())
    sub = p.add_subparsers(dest="command", required=True)
    for group in (chapter, scenario, ik, live):
        group.add_commands(sub)
    bench.add_command(sub)
    return p


def _flags(parser: argparse.ArgumentParser, args: argparse.Namespace, message: str) -> str:
    """The message with the library's argument names (time_budget) as the command's flags
    (--time-budget) where the command has that flag."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    options = sub.choices[args.command]._option_string_actions
    for dest in vars(args):
        flag = "--" + dest.replace("_", "-")
        if flag in options:
            message = re.sub(rf"(?<![\w-]){re.escape(dest)}(?!\w)", flag, message)
    return message


def _version() -> str:
    from .. import __version__

    return f"qpik {__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()  # here, where a closed pipe is caught, not at exit
        return code
    except (QpikError, ValueError, FileNotFoundError) as exc:
        print(f"qpik: error: {_flags(parser, args, str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`qpik example 3-2 | head -3`): that is not an error.
        # Point stdout at /dev/null so that the interpreter's final flush stays quiet.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0

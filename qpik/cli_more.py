"""Subcommands added by later layers (run, demo, bench), registered on the main parser."""

from __future__ import annotations

import argparse


def add_commands(sub: argparse._SubParsersAction) -> None:
    return None

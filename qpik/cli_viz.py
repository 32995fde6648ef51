"""Subcommands of the visual layer (registered when qpik.viz is importable)."""

from __future__ import annotations

import argparse


def add_commands(sub: argparse._SubParsersAction) -> None:
    return None

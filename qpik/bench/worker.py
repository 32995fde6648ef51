"""Peers that run in environments of their own (PlaCo and TSID pin Pinocchio 3.x, qpik's
compiled step is built on 4.1): a worker script run by that environment's Python reads one
JSON job on stdin and prints one JSON answer."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any


class PeerUnavailable(RuntimeError):
    """A peer cannot be run (no environment given, or its worker failed): says why."""


def run_worker(python: str | None, script: Path, payload: dict[str, Any], peer: str,
               option: str, env: str, error: type[PeerUnavailable]) -> dict[str, Any]:
    """The answer of ``python script`` to ``payload``, or ``error`` saying why there is none
    (``option`` and ``$env`` name where the environment's Python is given)."""
    if not python:
        raise error(f"not run: give {option} (or ${env}), the Python of an environment "
                    f"with {peer} installed")
    try:
        p = subprocess.run([python, str(script)], input=json.dumps(payload),
                           capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise error(f"the {peer} worker could not run: {exc}") from None
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["no output"])[-1]
        raise error(f"the {peer} worker failed: {tail}")
    return json.loads(p.stdout)

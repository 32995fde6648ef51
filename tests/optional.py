"""One policy for the tools the README's test command cannot install.

What that command installs (pip's extras: Playwright, ray, ruff, ...) must be there: a
missing one fails its test. What it cannot install — Debian's chromium, the peers'
own environments (PlaCo, TSID) — skips the tests that need it, with the command that
provides it, and the end of every run lists those skips (conftest.py). Setting
``QPIK_REQUIRE_<GROUP>`` to any truthy value (1, true, yes, on) turns the skip into a
failure, as .ci/run does.
"""

from __future__ import annotations

import os

import pytest

#: How a skip of this policy begins: the group's variable in brackets.
TAG = "[optional {var}] "
TRUTHY = {"1", "true", "yes", "on", "y"}


def required(var: str) -> bool:
    """Whether ``var`` asks for the group's tests to run (any truthy value)."""
    return os.environ.get(var, "").strip().lower() in TRUTHY


def unavailable(var: str, msg: str) -> None:
    """Skip with ``msg`` (what is missing and how to provide it), or fail when ``var``
    requires the group."""
    if required(var):
        pytest.fail(f"{msg} ({var}={os.environ[var]}: not skipping)")
    pytest.skip(TAG.format(var=var) + msg)


def group(reason: str) -> tuple[str, str] | None:
    """(variable, message) of a skip reason of this policy, or None."""
    text = reason.removeprefix("Skipped: ")
    if not text.startswith("[optional "):
        return None
    var, _, msg = text[len("[optional "):].partition("] ")
    return var, msg

"""The code base stays ruff-clean (the project's lint rules in pyproject.toml)."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_ruff_clean():
    if importlib.util.find_spec("ruff") is None:
        pytest.fail("ruff is not installed: pip install -e '.[test]'")
    p = subprocess.run([sys.executable, "-m", "ruff", "check", "qpik", "tests"], cwd=ROOT,
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.mark.parametrize("value, required", [("1", True), ("true", True), ("Yes", True),
                                             ("on", True), ("", False), ("0", False),
                                             ("no", False)])
def test_a_missing_optional_tool_skips_unless_required(value, required, monkeypatch):
    from optional import group, unavailable

    monkeypatch.setenv("QPIK_REQUIRE_DEMO", value)
    kind = pytest.fail.Exception if required else pytest.skip.Exception
    with pytest.raises(kind) as info:
        unavailable("QPIK_REQUIRE_DEMO", "the demo tool is missing: install it")
    if not required:  # the end-of-run summary finds it
        assert group(str(info.value)) == ("QPIK_REQUIRE_DEMO",
                                          "the demo tool is missing: install it")

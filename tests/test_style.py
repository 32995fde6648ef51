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


def _parameters(f) -> list[str]:
    import inspect

    try:
        sig = inspect.signature(f)
    except (TypeError, ValueError):  # (a builtin without a signature)
        return []
    skip = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return [p for p, v in sig.parameters.items()
            if p not in ("self", "cls") and not p.startswith("_") and v.kind not in skip]


def test_the_public_api_says_its_arguments():
    """Issue 25.8: every public function, class and method exported by qpik has a
    docstring that names each of its arguments (a class's in its own docstring or its
    __init__'s; dataclass results excepted, their fields are documented as attributes)."""
    import dataclasses
    import inspect
    import re

    import qpik

    def names(arg: str, doc: str) -> bool:
        return re.search(rf"(?<![\w]){re.escape(arg)}(?![\w])", doc) is not None

    missing = []
    for name in sorted(n for n in dir(qpik) if not n.startswith("_")):
        obj = getattr(qpik, name)
        if inspect.isclass(obj) and not issubclass(obj, Exception):
            doc = (inspect.getdoc(obj) or "") + (inspect.getdoc(obj.__init__) or "")
            if not dataclasses.is_dataclass(obj) and obj.__init__ is not object.__init__:
                missing += [f"{name}({a})" for a in _parameters(obj.__init__)
                            if not names(a, doc)]
            for m, raw in vars(obj).items():
                if m.startswith("_") or isinstance(raw, property):
                    continue
                f = getattr(obj, m)
                if not callable(f):
                    continue
                d = inspect.getdoc(f) or ""
                missing += [f"{name}.{m}: no docstring"] if not d else [
                    f"{name}.{m}({a})" for a in _parameters(f) if not names(a, d)]
        elif callable(obj) and not inspect.isclass(obj):
            d = inspect.getdoc(obj) or ""
            missing += [f"{name}: no docstring"] if not d else [
                f"{name}({a})" for a in _parameters(obj) if not names(a, d)]
    assert not missing, missing
